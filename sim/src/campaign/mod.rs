//! Monte-Carlo campaigns: a base scenario, the parameters to vary with their distributions, and
//! the sample each index stands for. Pure: sample `i` of a campaign is a function of the campaign
//! (its seed included) and `i` alone, so any sample can be re-run by itself, on any machine, in any
//! shard, and give the same numbers. Running the samples and writing their rows is the server's
//! (`mluas-server campaign`).
//!
//! **Parameters** address any field of the scenario by its path in the config file:
//! `plant.m_r`, `mission.object_masses[1]`, `wind.mean_speed`, `aismc.eta0[1]`,
//! `faults[0].thrust_scale`, `controller`. Each has one distribution: `uniform = [lo, hi]`,
//! `normal = { mean, std, min, max }` (truncated to [min, max] by rejection), `choice = [...]` (one
//! of the values, equally likely; numbers or names) or `grid = [...]` (every value: the campaign is
//! the full grid of its `grid` parameters, with `samples` random draws in each cell). With
//! `sampling = "latin_hypercube"` the uniform parameters are drawn by Latin hypercube over the
//! samples of each cell. Every path and range is checked before anything runs.
//!
//! **Indices and seeds.** Sample i lies in grid cell i / samples and is draw i mod samples of it;
//! its random values come from ChaCha8 seeded by the campaign's seed on stream i (each parameter in
//! order), and its own seed (the noise's, the wind's and the tracker's, unless varied) is splitmix64 of
//! (seed, i).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::Value;

mod draw;
mod spec;

use crate::rule::Range;
use crate::scenario::{ConfigError, ScenarioConfig};

use draw::{Draw, slot};
pub use spec::{CampaignSpec, Derived, Parameter, Paths, Sampling, TruncatedNormal};

/// Most samples a campaign may have (grid cells × samples), so that its plan and results stay
/// within memory.
pub const MAX_RUNS: u64 = 10_000_000;
/// Most parameters a campaign may vary.
pub const MAX_PARAMETERS: usize = 32;
/// Most values a `choice` or `grid` may list.
pub const MAX_VALUES: usize = 1000;

/// A campaign ready to give its samples: the base scenario as a value tree and the checked
/// distributions.
#[derive(Debug, Clone)]
pub struct Campaign {
    spec: CampaignSpec,
    base: Value,
    draws: Vec<Draw>,
    /// Number of grid cells (1 without a grid).
    cells: u64,
    /// Latin hypercube: for each parameter (uniform ones only), the stratum of each draw.
    strata: Vec<Option<Vec<u32>>>,
}

/// One sample: its index, its own seed, each varied parameter's value and the scenario to run.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Its index in the campaign.
    pub index: u64,
    /// Its seed (the noise's and the wind's, unless varied).
    pub seed: u64,
    /// The value of each parameter, in order.
    pub values: Vec<Value>,
    /// The scenario.
    pub scenario: ScenarioConfig,
}

fn bad(field: impl Into<String>, rule: impl Into<String>) -> ConfigError {
    ConfigError::Field { field: field.into(), rule: rule.into() }
}

/// splitmix64: a sample's seed from the campaign's and its index.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Campaign {
    /// The campaign of `spec` over `base`; every path, range and the size are checked (a path must
    /// name a number or a name that the base scenario has: a fault's field needs the fault in the
    /// base's `[[faults]]`).
    pub fn new(spec: CampaignSpec, base: &ScenarioConfig) -> Result<Self, ConfigError> {
        base.validate()?;
        let tree = serde_json::to_value(base).map_err(|e| bad("base", e.to_string()))?;
        if spec.samples == 0 {
            return Err(bad("samples", "must be at least 1"));
        }
        Range::above(0.0, 86_400.0, "s").check(spec.duration).map_err(|r| bad("duration", r))?;
        if spec.parameters.len() > MAX_PARAMETERS {
            return Err(bad("parameters", format!("at most {MAX_PARAMETERS}")));
        }
        let mut draws = Vec::with_capacity(spec.parameters.len());
        let mut cells: u64 = 1;
        for (k, p) in spec.parameters.iter().enumerate() {
            let draw = p.draw(k, &tree)?;
            if let Draw::Grid(values) = &draw {
                cells = cells.saturating_mul(values.len() as u64);
            }
            draws.push(draw);
        }
        let total = cells.saturating_mul(spec.samples);
        if total > MAX_RUNS {
            return Err(bad("samples", format!("the campaign would be {total} runs: at most {MAX_RUNS}")));
        }
        let strata = draws
            .iter()
            .enumerate()
            .map(|(k, d)| match (spec.sampling, d) {
                (Sampling::LatinHypercube, Draw::Uniform(..)) => {
                    Some(permutation(spec.samples, spec.seed, k as u64))
                }
                _ => None,
            })
            .collect();
        let campaign = Self { spec, base: tree, draws, cells, strata };
        // Every value a grid or choice lists must make a valid scenario with the base (a wrong
        // name, a mass out of range): found now, not at run 1234.
        for (k, d) in campaign.draws.iter().enumerate() {
            if let Draw::Choice(values) | Draw::Grid(values) = d {
                for v in values {
                    let mut tree = campaign.base.clone();
                    campaign.put(&mut tree, k, v);
                    scenario_of(tree).map_err(|e| bad(format!("parameters[{k}]"), e.to_string()))?;
                }
            }
        }
        Ok(campaign)
    }

    /// Writes `v` at every path of parameter `k`, and the fields it derives (checked in
    /// [`Campaign::new`]).
    fn put(&self, tree: &mut Value, k: usize, v: &Value) {
        let p = &self.spec.parameters[k];
        for path in p.path.all() {
            *slot(tree, path).expect("checked in new") = v.clone();
        }
        if let Some(x) = v.as_f64() {
            for d in &p.derived {
                *slot(tree, &d.path).expect("checked in new") = Value::from(d.offset + d.scale * x);
            }
        }
    }

    /// The campaign.
    pub fn spec(&self) -> &CampaignSpec {
        &self.spec
    }

    /// How many runs: grid cells × samples.
    pub fn len(&self) -> u64 {
        self.cells * self.spec.samples
    }

    /// Whether it has no runs (never: a campaign has at least one sample).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Sample `index` (< [`Campaign::len`]): its values and the scenario; `Err` if the values make
    /// a scenario that does not validate (a draw of a wide range can: it is a failed run to report,
    /// not a reason to stop the campaign).
    pub fn sample(&self, index: u64) -> Result<Sample, (Vec<Value>, ConfigError)> {
        let (cell, draw) = (index / self.spec.samples, index % self.spec.samples);
        let mut rng = ChaCha8Rng::seed_from_u64(self.spec.seed);
        rng.set_stream(index);
        let seed = mix(self.spec.seed ^ mix(index));
        let mut tree = self.base.clone();
        for key in ["noise", "wind", "tracker"] {
            if let Some(s) = tree.get_mut(key).and_then(|t| t.get_mut("seed")) {
                *s = Value::from(seed & crate::wind::MAX_SEED);
            }
        }
        let mut stride = 1;
        let mut values = Vec::with_capacity(self.draws.len());
        for (k, d) in self.draws.iter().enumerate() {
            let v = match d {
                Draw::Uniform(lo, hi) => {
                    let u: f64 = rng.random();
                    let x = match &self.strata[k] {
                        Some(perm) => (f64::from(perm[draw as usize]) + u) / self.spec.samples as f64,
                        None => u,
                    };
                    Value::from(lo + (hi - lo) * x)
                }
                Draw::Normal(n) => {
                    let normal = Normal::new(n.mean, n.std).expect("checked std");
                    let x = loop {
                        let x: f64 = normal.sample(&mut rng);
                        if (n.min..=n.max).contains(&x) {
                            break x;
                        }
                    };
                    Value::from(x)
                }
                Draw::Choice(values) => values[rng.random_range(0..values.len())].clone(),
                Draw::Grid(values) => {
                    let n = values.len() as u64;
                    let v = values[((cell / stride) % n) as usize].clone();
                    stride *= n;
                    v
                }
            };
            self.put(&mut tree, k, &v);
            values.push(v);
        }
        match scenario_of(tree) {
            Ok(scenario) => Ok(Sample { index, seed, values, scenario }),
            Err(e) => Err((values, e)),
        }
    }
}

/// A permutation of 0..n from `seed` and the parameter `k` (Fisher–Yates).
fn permutation(n: u64, seed: u64, k: u64) -> Vec<u32> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ 0x4C48_5300));
    rng.set_stream(k);
    let mut p: Vec<u32> = (0..n as u32).collect();
    for i in (1..p.len()).rev() {
        p.swap(i, rng.random_range(0..=i));
    }
    p
}

/// The scenario of a value tree, validated.
fn scenario_of(tree: Value) -> Result<ScenarioConfig, ConfigError> {
    let cfg: ScenarioConfig = serde_json::from_value(tree).map_err(|e| bad("scenario", e.to_string()))?;
    cfg.validate()?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(toml_text: &str) -> CampaignSpec {
        toml::from_str(toml_text).unwrap()
    }

    #[test]
    fn a_sample_is_a_function_of_the_seed_and_its_index() {
        let s = spec(
            "samples = 50\nseed = 3\n[[parameters]]\npath = \"wind.mean_speed\"\nuniform = [0.0, 5.0]\n\
             [[parameters]]\npath = \"mission.object_masses[1]\"\nnormal = { mean = 0.3, std = 0.1, min = 0.1, max = 0.5 }\n\
             [[parameters]]\npath = \"controller\"\ngrid = [\"aismc\", \"pd\"]\n",
        );
        let c = Campaign::new(s.clone(), &ScenarioConfig::default()).unwrap();
        assert_eq!(c.len(), 100);
        let a = c.sample(57).unwrap();
        let b = Campaign::new(s, &ScenarioConfig::default()).unwrap().sample(57).unwrap();
        assert_eq!(a.values, b.values);
        assert_eq!(a.scenario, b.scenario);
        assert_eq!(a.scenario.wind.mean_speed, a.values[0].as_f64().unwrap());
        assert_eq!(a.scenario.mission.object_masses[1], a.values[1].as_f64().unwrap());
        assert_eq!(a.scenario.controller, crate::control::ControllerKind::Pd, "index 57 is in cell 1");
        assert_eq!(a.scenario.noise.seed, a.seed & crate::wind::MAX_SEED);
        assert_ne!(c.sample(58).unwrap().values[0], a.values[0]);
        let m: Vec<f64> = (0..100).map(|i| c.sample(i).unwrap().values[1].as_f64().unwrap()).collect();
        assert!(m.iter().all(|x| (0.1..=0.5).contains(x)), "truncated");
    }

    #[test]
    fn a_latin_hypercube_puts_one_draw_in_each_stratum() {
        let s = spec(
            "samples = 20\nsampling = \"latin_hypercube\"\n[[parameters]]\npath = \"plant.m_r\"\nuniform = [0.5, 0.7]\n",
        );
        let c = Campaign::new(s, &ScenarioConfig::default()).unwrap();
        let mut strata: Vec<usize> = (0..20)
            .map(|i| ((c.sample(i).unwrap().values[0].as_f64().unwrap() - 0.5) / 0.01) as usize)
            .collect();
        strata.sort_unstable();
        assert_eq!(strata, (0..20).collect::<Vec<_>>());
    }

    #[test]
    fn bad_paths_ranges_and_values_are_named_before_anything_runs() {
        let base = ScenarioConfig::default();
        let err = |t: &str| Campaign::new(spec(t), &base).unwrap_err().to_string();
        let e = err("samples = 5\n[[parameters]]\npath = \"plant.mass\"\nuniform = [0, 1]\n");
        assert!(e.starts_with("parameters[0].path: `plant.mass` is not a field"), "{e}");
        let e = err("samples = 5\n[[parameters]]\npath = \"faults[0].thrust_scale\"\nuniform = [0, 1]\n");
        assert!(e.contains("not a field"), "no fault in the base: {e}");
        let e = err("samples = 5\n[[parameters]]\npath = \"wind.mean_speed\"\nuniform = [2, 1]\n");
        assert!(e.starts_with("parameters[0].uniform"), "{e}");
        let e = err("samples = 5\n[[parameters]]\npath = \"controller\"\nchoice = [\"aismc\", \"lqr\"]\n");
        assert!(e.starts_with("parameters[0]") && e.contains("lqr"), "{e}");
        let e = err("samples = 5\n[[parameters]]\npath = \"plant\"\nuniform = [0, 1]\n");
        assert!(e.contains("a table or a list"), "{e}");
        let e = err("samples = 5\n[[parameters]]\npath = \"controller\"\nuniform = [0, 1]\n");
        assert!(e.contains("is a name"), "{e}");
        let e = err("samples = 0\n");
        assert!(e.starts_with("samples"), "{e}");
        let e = err("samples = 10000000\n[[parameters]]\npath = \"plant.g\"\ngrid = [9.7, 9.8]\n");
        assert!(e.contains("at most"), "{e}");
    }

    #[test]
    fn a_parameter_derives_fields_from_its_value() {
        // Objects at v_x, placed where the paper's cruise meets hook 2's at 50 s.
        let s = spec(
            "samples = 1\n[[parameters]]\npath = \"mission.object_motions[1].vx\"\ngrid = [-0.5, 0.1]\n\
             derived = [{ path = \"mission.object.x\", scale = -50.0, offset = 12.5 }]\n",
        );
        let mut base = ScenarioConfig::default();
        base.mission.object_motions[1] = crate::objects::ObjectMotion::Velocity { vx: 0.0, vz: 0.0 };
        let c = Campaign::new(s, &base).unwrap();
        let xs: Vec<f64> = (0..2).map(|i| c.sample(i).unwrap().scenario.mission.object.x).collect();
        assert_eq!(xs, [37.5, 7.5]);
        let err = |t: &str| Campaign::new(spec(t), &base).unwrap_err().to_string();
        let e = err("samples = 1\n[[parameters]]\npath = \"plant.m_r\"\nuniform = [0.5, 0.6]\n\
                     derived = [{ path = \"controller\" }]\n");
        assert!(e.starts_with("parameters[0].derived[0].path") && e.contains("not a number"), "{e}");
        let e = err("samples = 1\n[[parameters]]\npath = \"controller\"\ngrid = [\"pd\"]\n\
                     derived = [{ path = \"plant.m_r\" }]\n");
        assert!(e.contains("only a numeric parameter"), "{e}");
    }

    #[test]
    fn a_draw_that_breaks_a_rule_is_a_failed_sample_not_a_panic() {
        let s = spec("samples = 10\n[[parameters]]\npath = \"plant.m_r\"\nuniform = [-1.0, -0.5]\n");
        let c = Campaign::new(s, &ScenarioConfig::default()).unwrap();
        let (values, e) = c.sample(0).unwrap_err();
        assert_eq!(values.len(), 1);
        assert_eq!(e.field(), "plant.m_r");
    }
}
