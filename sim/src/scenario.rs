//! The scenario: everything a closed-loop run needs (the `[scenario]` part of the config file), its
//! validation, and when a run ends ([`RunLength`]).
//!
//! A scenario is validated once, where it enters (a file, an HTTP or MAVLink or Zenoh mission); a
//! [`crate::simulation::Simulation`] is only ever built from a valid one.

use serde::{Deserialize, Serialize};

use crate::allocation::AllocationConfig;
use crate::attitude::AttitudeGains;
use crate::control::{AismcConfig, ControllerKind, PdConfig};
use crate::mission::{MissionError, Timing};
use crate::params::{ParamError, PlantParams};
use crate::route::Route;
use crate::tracker::TrackerConfig;
use crate::trajectory::Trajectory;
use crate::wind::WindConfig;

pub use mluas_protocol::disturbance::Fault;

pub use crate::mission::Mission;

/// When a run is declared lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest |e_x|, |e_z| before the run has diverged, m.
    pub max_position_error: f64,
    /// Largest |e_Θj| before the run has diverged, rad.
    pub max_angle_error: f64,
    /// Largest MAV |θ_i| before the run has diverged (the MAV has flipped), rad.
    pub max_attitude: f64,
    /// Longest a MAV may stay at a thrust limit without a break, s.
    pub max_saturation_time: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self { max_position_error: 5.0, max_angle_error: 1.2, max_attitude: 1.4, max_saturation_time: 2.0 }
    }
}

/// Gaussian measurement noise on what the controller observes (zero by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Standard deviation on x and z, m.
    pub position_std: f64,
    /// Standard deviation on Θ_j, rad.
    pub angle_std: f64,
    /// Standard deviation on every rate, m/s or rad/s.
    pub rate_std: f64,
    /// Seed of the noise generator: the same config and seed give the same run, bit for bit.
    pub seed: u64,
}

impl Noise {
    /// Whether any standard deviation is non-zero.
    pub fn is_active(&self) -> bool {
        self.position_std > 0.0 || self.angle_std > 0.0 || self.rate_std > 0.0
    }
}

/// Everything a closed-loop run needs. Its TOML form is the `[scenario]` part of the config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// Physics step, s (default 1 ms).
    pub dt: f64,
    /// Control period, s: a whole multiple of `dt` (default 1 ms).
    pub control_period: f64,
    /// Which built-in controller flies.
    pub controller: ControllerKind,
    /// Radius within which an empty hook acquires its object, m.
    pub capture_radius: f64,
    /// Fastest hook-to-object speed at which a hook still closes on its object, m/s: a faster
    /// contact is not a capture (a miss `too_fast` if no slower one follows).
    pub max_capture_speed: f64,
    /// Plant parameters (Table I).
    pub plant: PlantParams,
    /// AISMC gains and options.
    pub aismc: AismcConfig,
    /// PD gains.
    pub pd: PdConfig,
    /// Thrust allocation and limits.
    pub allocation: AllocationConfig,
    /// MAV attitude loop.
    pub attitude: AttitudeGains,
    /// The mission flown from t = 0.
    pub mission: Mission,
    /// Reference timing constants.
    pub timing: Timing,
    /// Failure limits.
    pub limits: Limits,
    /// Measurement noise.
    pub noise: Noise,
    /// The wind (`[wind]`; calm by default).
    pub wind: WindConfig,
    /// Timed faults (`[[faults]]`, at most [`crate::faults::MAX_FAULTS`]; none by default).
    pub faults: Vec<Fault>,
    /// A simulated tracker of the target feeding the plan live estimates (`[tracker]`; none by
    /// default).
    pub tracker: TrackerConfig,
    /// The geofence and its breach action (`[fence]`; none by default).
    pub fence: crate::fence::FenceConfig,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            control_period: 1e-3,
            controller: ControllerKind::Aismc,
            capture_radius: 0.15,
            max_capture_speed: 1.0,
            plant: PlantParams::default(),
            aismc: AismcConfig::default(),
            pd: PdConfig::default(),
            allocation: AllocationConfig::default(),
            attitude: AttitudeGains::default(),
            mission: Mission::default(),
            timing: Timing::default(),
            limits: Limits::default(),
            noise: Noise::default(),
            wind: WindConfig::default(),
            faults: Vec::new(),
            tracker: TrackerConfig::default(),
            fence: crate::fence::FenceConfig::default(),
        }
    }
}

/// A configuration that cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A plant parameter is out of range.
    #[error("plant.{0}")]
    Plant(ParamError),
    /// The mission is invalid.
    #[error("mission.{0}")]
    Mission(MissionError),
    /// Another field is out of range.
    #[error("{field}: {rule}")]
    Field {
        /// The field.
        field: String,
        /// The rule it broke.
        rule: String,
    },
}

// Not `#[from]`: that would make the inner error the source too, and a report of the chain
// (`{:#}`) would say it twice.
impl From<ParamError> for ConfigError {
    fn from(e: ParamError) -> Self {
        ConfigError::Plant(e)
    }
}

impl From<MissionError> for ConfigError {
    fn from(e: MissionError) -> Self {
        ConfigError::Mission(e)
    }
}

impl From<crate::wind::WindError> for ConfigError {
    fn from(e: crate::wind::WindError) -> Self {
        ConfigError::Field { field: format!("wind.{}", e.field), rule: e.rule }
    }
}

impl From<crate::faults::FaultError> for ConfigError {
    fn from(e: crate::faults::FaultError) -> Self {
        ConfigError::Field { field: e.field, rule: e.rule }
    }
}

impl ConfigError {
    /// The same error with its field inside `prefix` (`duration` within `serve` is `serve.duration`).
    #[must_use]
    pub fn within(self, prefix: &str) -> Self {
        match self {
            ConfigError::Field { field, rule } => {
                ConfigError::Field { field: format!("{prefix}.{field}"), rule }
            }
            other => other,
        }
    }

    /// The field at fault (`plant.m_r`, `dt`, ...; a mission's as a mission's body spells it,
    /// `altitude`, where the file says `mission.altitude`).
    pub fn field(&self) -> String {
        match self {
            ConfigError::Plant(p) => format!("plant.{}", p.field),
            ConfigError::Mission(m) => m.field.clone(),
            ConfigError::Field { field, .. } => field.clone(),
        }
    }

    /// The rule the field broke.
    pub fn rule(&self) -> String {
        match self {
            ConfigError::Plant(p) => p.rule.clone(),
            ConfigError::Mission(m) => m.rule.clone(),
            ConfigError::Field { rule, .. } => rule.clone(),
        }
    }
}

/// The top-level tables of a server's configuration file that belong to its services rather than
/// to the scenario (every other key and table is the scenario's): a scenario read from such a file
/// (`mluas.Simulation` in Python) leaves them out.
pub const SERVICE_TABLES: [&str; 8] =
    ["serve", "http", "zenoh", "mavlink", "lockstep", "access", "record", "foxglove"];

/// A run completes this long after the end of its swoop at the earliest under `serve`, s: the
/// chain has settled at A_z by then (the stabilise phase of Table II).
pub const SETTLE_HOLD: f64 = 20.0;

/// How long a served run holds where a goto brought it before it completes, s.
pub const HOLD_LIMIT: f64 = 3600.0;

/// When a run completes: the end policy, owned by the simulation, which applies it to every plan
/// (the first one and each re-plan).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunLength {
    duration: f64,
    settle_hold: Option<f64>,
}

impl RunLength {
    /// Exactly `duration` seconds from the start of the reference (headless runs).
    pub fn fixed(duration: f64) -> Result<Self, ConfigError> {
        Self::new(duration, None)
    }

    /// At least `duration` seconds from the start of the reference and at least [`SETTLE_HOLD`]
    /// after the swoop ends (served runs, whose missions may move the swoop).
    pub fn settling(duration: f64) -> Result<Self, ConfigError> {
        Self::new(duration, Some(SETTLE_HOLD))
    }

    fn new(duration: f64, settle_hold: Option<f64>) -> Result<Self, ConfigError> {
        if !(duration.is_finite() && duration > 0.0) {
            return Err(field_err("duration", "must be positive", duration));
        }
        Ok(Self { duration, settle_hold })
    }

    /// Shortest run, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The sim time at which a run flying `tr` completes, s.
    pub fn end_time(&self, tr: &Trajectory) -> f64 {
        self.after(tr.start().t, tr.swoop_window().1 + self.settle_hold.unwrap_or(0.0))
    }

    /// The sim time at which a run flying route `r` completes, s: a route that holds holds for
    /// [`HOLD_LIMIT`] after it arrives under `serve`, one that lands completes [`SETTLE_HOLD`] after
    /// it should have landed (if it has not: landing ends the run at once).
    pub fn route_end_time(&self, r: &Route) -> f64 {
        let hold = if r.lands() { SETTLE_HOLD } else { HOLD_LIMIT };
        self.after(r.start_time(), r.arrival() + hold)
    }

    /// `duration` after `start`, and under `serve` no earlier than `settled`.
    fn after(&self, start: f64, settled: f64) -> f64 {
        let end = start + self.duration;
        if self.settle_hold.is_some() { end.max(settled) } else { end }
    }
}

fn field_err(field: &str, rule: &str, v: f64) -> ConfigError {
    ConfigError::Field { field: field.into(), rule: format!("{rule} (got {v})") }
}

impl ScenarioConfig {
    /// The seeds of the noise, the wind and the tracker set to `seed`, as a campaign's sample, a
    /// Python `reset(seed=)` or an episode of a batch sets them.
    pub fn reseed(&mut self, seed: u64) {
        (self.noise.seed, self.wind.seed, self.tracker.seed) = (seed, seed, seed);
    }

    /// Checks the fields a run depends on, and that its mission plans; the number of physics steps
    /// per control period.
    pub fn validate(&self) -> Result<u64, ConfigError> {
        self.plant.validate()?;
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.01) {
            return Err(field_err("dt", "must be in (0, 0.01] s", self.dt));
        }
        let ratio = self.control_period / self.dt;
        if !(ratio.is_finite() && ratio >= 1.0 - 1e-9 && (ratio - ratio.round()).abs() < 1e-6) {
            return Err(field_err("control_period", "must be a whole multiple of dt", self.control_period));
        }
        if !(self.capture_radius.is_finite() && self.capture_radius > 0.0) {
            return Err(field_err("capture_radius", "must be positive", self.capture_radius));
        }
        if !(self.max_capture_speed.is_finite() && self.max_capture_speed > 0.0) {
            return Err(field_err("max_capture_speed", "must be positive", self.max_capture_speed));
        }
        let a = &self.allocation;
        if !(a.f_min.is_finite() && a.f_max.is_finite() && a.f_min >= 0.0 && a.f_max > a.f_min) {
            return Err(field_err("allocation.f_max", "need 0 ≤ f_min < f_max, both finite", a.f_max));
        }
        if !(a.min_cos > 0.0 && a.min_cos < 1.0) {
            return Err(field_err("allocation.min_cos", "must be in (0, 1)", a.min_cos));
        }
        let ac = &self.aismc;
        for i in 0..5 {
            for (name, v, positive) in [
                ("aismc.lambda", ac.lambda[i], true),
                ("aismc.eta0", ac.eta0[i], false),
                ("aismc.alpha", ac.alpha[i], true),
                ("aismc.boundary_layer", ac.boundary_layer[i], true),
                ("pd.kp", self.pd.kp[i], false),
                ("pd.kv", self.pd.kv[i], false),
            ] {
                if !v.is_finite() || v < 0.0 || (positive && v == 0.0) {
                    let rule = if positive { "must be positive" } else { "must not be negative" };
                    return Err(field_err(&format!("{name}[{i}]"), rule, v));
                }
            }
        }
        let t = self.timing;
        if !(t.climb_time.is_finite() && (1.0..=3600.0).contains(&t.climb_time)) {
            return Err(field_err("timing.climb_time", "must be in [1, 3600] s", t.climb_time));
        }
        if !(t.ramp_time == 0.0 || (1.0..=3600.0).contains(&t.ramp_time)) {
            return Err(field_err("timing.ramp_time", "must be 0 (no ramp) or in [1, 3600] s", t.ramp_time));
        }
        for (name, v) in [("timing.vertical_speed", t.vertical_speed), ("timing.land_speed", t.land_speed)] {
            crate::rule::Range::above(0.0, crate::mission::MAX_CRUISE_SPEED, "m/s")
                .check(v)
                .map_err(|rule| ConfigError::Field { field: name.into(), rule })?;
        }
        self.fence.validate().map_err(|(field, rule)| ConfigError::Field { field, rule })?;
        let l = self.limits;
        let g = self.attitude;
        for (name, v) in [
            ("limits.max_position_error", l.max_position_error),
            ("limits.max_angle_error", l.max_angle_error),
            ("limits.max_attitude", l.max_attitude),
            ("limits.max_saturation_time", l.max_saturation_time),
            ("attitude.kp", g.kp),
            ("attitude.kv", g.kv),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(field_err(name, "must be a finite, positive number", v));
            }
        }
        let n = self.noise;
        for (name, v) in [
            ("noise.position_std", n.position_std),
            ("noise.angle_std", n.angle_std),
            ("noise.rate_std", n.rate_std),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(field_err(name, "must be a finite, non-negative number", v));
            }
        }
        crate::wind::validate(&self.wind)?;
        self.tracker.validate().map_err(|(field, rule)| ConfigError::Field { field, rule })?;
        crate::faults::Faults::new(&self.faults)?;
        // The outcome too: the mission must plan (a finite reference within its limits).
        crate::mission::plan(&self.mission, &self.plant, &self.timing, crate::trajectory::Start::default())?;
        Ok(ratio.round() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_gives_the_steps_per_control_period_and_names_a_bad_field() {
        let mut cfg = ScenarioConfig::default();
        cfg.control_period = 10.0 * cfg.dt;
        assert_eq!(cfg.validate(), Ok(10));
        cfg.control_period = 1.5 * cfg.dt;
        assert_eq!(cfg.validate().unwrap_err().field(), "control_period");
        let cfg = ScenarioConfig { dt: 0.5, ..ScenarioConfig::default() };
        let e = cfg.validate().unwrap_err();
        assert_eq!((e.field(), e.rule()), ("dt".to_string(), "must be in (0, 0.01] s (got 0.5)".to_string()));
    }

    #[test]
    fn a_settling_run_lasts_past_its_swoop() {
        let cfg = ScenarioConfig::default();
        let tr =
            crate::mission::plan(&cfg.mission, &cfg.plant, &cfg.timing, crate::trajectory::Start::default())
                .unwrap();
        assert_eq!(RunLength::fixed(100.0).unwrap().end_time(&tr), 100.0);
        let short = RunLength::settling(10.0).unwrap().end_time(&tr);
        assert!(short >= tr.swoop_window().1 + SETTLE_HOLD - 1e-9, "{short}");
        assert!(RunLength::fixed(f64::NAN).is_err());
    }
}
