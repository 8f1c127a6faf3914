//! What a campaign file says: its samples, seed, duration and sampling, and the parameters it
//! varies, each with its paths, its distribution and the fields it derives.

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// How the uniform parameters are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// Independently.
    #[default]
    Random,
    /// By Latin hypercube over the samples of each grid cell.
    LatinHypercube,
}

/// A truncated normal distribution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruncatedNormal {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (> 0).
    pub std: f64,
    /// Lowest value kept.
    pub min: f64,
    /// Highest value kept.
    pub max: f64,
}

/// Where a parameter's value goes: one field, or several that take the same value (the three
/// object masses as one "payload mass").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Paths {
    /// One field.
    One(String),
    /// Several fields, one value.
    Many(Vec<String>),
}

impl Paths {
    /// The fields.
    pub fn all(&self) -> &[String] {
        match self {
            Paths::One(p) => std::slice::from_ref(p),
            Paths::Many(ps) => ps,
        }
    }
}

/// One varied parameter: its path (or paths) and exactly one distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    /// The field's path in the scenario (`wind.mean_speed`, `mission.object_masses[1]`), or a
    /// list of paths that all take the value.
    pub path: Paths,
    /// Its name in the results (default: the path, or the paths joined by `+`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Uniform on [lo, hi].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uniform: Option<[f64; 2]>,
    /// Truncated normal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<TruncatedNormal>,
    /// One of these values, equally likely.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub choice: Option<Vec<Value>>,
    /// Every one of these values (the full grid).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<Vec<Value>>,
    /// Fields that follow a numeric parameter's value v, each set to `offset + scale · v` (an
    /// object placed where a cruise at v_h meets it at a set time, x_o = v_h T − T·v_x): at most
    /// [`MAX_PARAMETERS`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub derived: Vec<Derived>,
}

/// A field set from a parameter's value v: `offset + scale · v`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Derived {
    /// The field's path in the scenario (a number).
    pub path: String,
    /// Its value per unit of the parameter's (1 if omitted).
    #[serde(default = "one")]
    pub scale: f64,
    /// Its value when the parameter's is 0 (0 if omitted).
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}

/// A campaign (`campaign.toml`), without its base scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignSpec {
    /// Random draws per grid cell (the whole campaign without a grid).
    pub samples: u64,
    /// The campaign's seed.
    #[serde(default)]
    pub seed: u64,
    /// Simulated duration of each run, s.
    #[serde(default = "default_duration")]
    pub duration: f64,
    /// How uniform parameters are drawn.
    #[serde(default)]
    pub sampling: Sampling,
    /// The varied parameters.
    #[serde(default)]
    pub parameters: Vec<Parameter>,
}

fn default_duration() -> f64 {
    100.0
}

impl Parameter {
    /// Its name in the results.
    pub fn column(&self) -> String {
        self.name.clone().unwrap_or_else(|| self.path.all().join("+"))
    }

    /// The unit of its field (the first path's), for figures' axes: `None` for a name or a
    /// number without one.
    pub fn unit(&self) -> Option<&'static str> {
        unit_of(self.path.all().first()?)
    }
}

/// The unit of the scenario field at `path`, where the scenario documents one.
pub fn unit_of(path: &str) -> Option<&'static str> {
    let field = path.rsplit('.').next()?;
    let field = field.split('[').next()?;
    Some(match (path.split('.').next()?, field) {
        (_, "mean_speed" | "vertical" | "cruise_speed" | "vx" | "vz" | "max_capture_speed") => "m/s",
        (_, "direction") => "deg",
        (_, "object_masses" | "m_r" | "m_l" | "m_p") => "kg",
        (_, "altitude" | "capture_radius" | "l_l" | "l_p") | ("mission", "x" | "z") => "m",
        (_, "dip_duration" | "delay" | "period" | "climb_time" | "ramp_time") => "s",
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_parameter_knows_its_fields_unit() {
        let p = |path: &str| {
            toml::from_str::<Parameter>(&format!("path = \"{path}\"\nuniform = [0.1, 0.2]\n")).unwrap()
        };
        assert_eq!(p("wind.mean_speed").unit(), Some("m/s"));
        assert_eq!(p("mission.object_masses[1]").unit(), Some("kg"));
        assert_eq!(p("tracker.delay").unit(), Some("s"));
        assert_eq!(p("mission.object_motions[0].vx").unit(), Some("m/s"));
        assert_eq!(p("mission.object.x").unit(), Some("m"));
        assert_eq!(p("noise.seed").unit(), None);
    }

    #[test]
    fn a_parameter_is_named_by_its_paths_unless_it_names_itself() {
        let p: Parameter =
            toml::from_str("path = [\"plant.m_r\", \"plant.m_l\"]\nuniform = [0.1, 0.2]\n").unwrap();
        assert_eq!(p.column(), "plant.m_r+plant.m_l");
        assert_eq!(p.path.all().len(), 2);
        let named: Parameter =
            toml::from_str("path = \"wind.mean_speed\"\nname = \"wind\"\ngrid = [0, 1]\n").unwrap();
        assert_eq!(named.column(), "wind");
        let d: Derived = toml::from_str("path = \"mission.object.x\"\n").unwrap();
        assert_eq!((d.scale, d.offset), (1.0, 0.0), "the defaults");
        let spec: CampaignSpec = toml::from_str("samples = 3\n").unwrap();
        assert_eq!((spec.duration, spec.sampling), (100.0, Sampling::Random));
    }
}
