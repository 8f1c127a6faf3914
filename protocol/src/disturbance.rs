//! What the world does to the chain besides gravity: the wind (a mean, Dryden turbulence and
//! "1 − cosine" gusts) and the faults injected into its hardware, sensors and data link. These are
//! the shapes of `[wind]` and `[[faults]]` in a config and of `/api/v1/wind`, `/api/v1/faults` and
//! their Zenoh queryables; the simulation (`mluas_sim::wind`, `mluas_sim::faults`) validates them
//! and makes them act.

use serde::{Deserialize, Serialize};

use crate::whole;

/// A Dryden turbulence intensity (MIL-F-8785C), by its wind speed at 20 ft.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Intensity {
    /// No turbulence.
    #[default]
    None,
    /// W₂₀ = 15 kt.
    Light,
    /// W₂₀ = 30 kt.
    Moderate,
    /// W₂₀ = 45 kt.
    Severe,
}

/// One "1 − cosine" discrete gust: v(t) = (A/2)(1 − cos(2π (t − start)/duration)) in its window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Gust {
    /// When it starts, s of sim time (≥ 0).
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 1e6))]
    pub start: f64,
    /// How long it lasts, s, in (0, 3600].
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 3600.0))]
    pub duration: f64,
    /// Its peak along x, m/s, within ±50.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(minimum = -50.0, maximum = 50.0))]
    pub amplitude_x: f64,
    /// Its peak along z (up), m/s, within ±50.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(minimum = -50.0, maximum = 50.0))]
    pub amplitude_z: f64,
}

/// The wind of a run (`[wind]`, `PUT /api/v1/wind`). Calm by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    /// Mean horizontal speed, m/s, within ±50.
    #[cfg_attr(feature = "openapi", schema(minimum = -50.0, maximum = 50.0))]
    pub mean_speed: f64,
    /// Where the mean wind blows *towards*, deg from the sim's +x (only speed · cos(direction)
    /// acts on the planar chain), within ±36 000.
    #[cfg_attr(feature = "openapi", schema(minimum = -36000.0, maximum = 36000.0))]
    pub direction: f64,
    /// Mean vertical wind, m/s (up positive), within ±50.
    #[cfg_attr(feature = "openapi", schema(minimum = -50.0, maximum = 50.0))]
    pub vertical: f64,
    /// Dryden turbulence intensity.
    pub turbulence: Intensity,
    /// The altitude the turbulence scales are taken at, m, in [0, 300] (floored at 10 ft).
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 300.0))]
    pub turbulence_altitude: f64,
    /// Seed of the turbulence: the same seed, the same gust history. At most 2⁵³ − 1, so that a
    /// JavaScript client carries it exactly.
    #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 9_007_199_254_740_991_u64))]
    #[serde(deserialize_with = "whole")]
    pub seed: u64,
    /// Discrete gusts, at most 8.
    #[cfg_attr(feature = "openapi", schema(max_items = 8))]
    pub gusts: Vec<Gust>,
}

impl Default for WindConfig {
    fn default() -> Self {
        Self {
            mean_speed: 0.0,
            direction: 0.0,
            vertical: 0.0,
            turbulence: Intensity::None,
            turbulence_altitude: 7.0,
            seed: 0,
            gusts: Vec::new(),
        }
    }
}

/// The wind now: its setting and the air's velocity at the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct WindState {
    /// The setting.
    pub config: WindConfig,
    /// The air's velocity (mean + turbulence + gusts), m/s in (x, z).
    pub velocity: [f64; 2],
}

/// Which way a data-link fault acts, seen from the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum LinkDirection {
    /// Frames the vehicle sends (telemetry).
    Downlink,
    /// Frames the vehicle receives (commands).
    Uplink,
    /// Both.
    #[default]
    Both,
}

impl LinkDirection {
    /// Whether the fault acts on frames the vehicle sends.
    pub fn downlink(self) -> bool {
        matches!(self, Self::Downlink | Self::Both)
    }
    /// Whether the fault acts on frames the vehicle receives.
    pub fn uplink(self) -> bool {
        matches!(self, Self::Uplink | Self::Both)
    }
}

/// What fails. MAVs are numbered 1–4 left to right, hooks 1–3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FaultKind {
    /// Thrust loss: MAV `mav` delivers `thrust_scale` ∈ [0, 1] of the thrust it is asked for
    /// (0: a dead motor).
    Motor {
        /// The MAV, 1–4.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 4))]
        #[serde(deserialize_with = "whole")]
        mav: u8,
        /// k ∈ [0, 1].
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 1.0))]
        thrust_scale: f64,
    },
    /// Thrust stuck at the value it had when the fault began.
    MotorStuck {
        /// The MAV, 1–4.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 4))]
        #[serde(deserialize_with = "whole")]
        mav: u8,
    },
    /// An added first-order motor lag: ḟ = (f_asked − f)/τ.
    MotorLag {
        /// The MAV, 1–4.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 4))]
        #[serde(deserialize_with = "whole")]
        mav: u8,
        /// τ, s, in (0, 10].
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 10.0))]
        time_constant: f64,
    },
    /// Attitude-loop degradation: MAV `mav`'s attitude gains scaled by `gain_scale` ∈ [0, 1].
    Attitude {
        /// The MAV, 1–4.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 4))]
        #[serde(deserialize_with = "whole")]
        mav: u8,
        /// Scale on k_p and k_v, in [0, 1].
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 1.0))]
        gain_scale: f64,
    },
    /// The object for hook `hook` weighs `mass_scale` × the mission's (nominal) mass: the
    /// controller and the plan are not told. Acts on the object's capture.
    ObjectMass {
        /// The hook, 1–3.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 3))]
        #[serde(deserialize_with = "whole")]
        hook: u8,
        /// Scale on the nominal mass, in (0, 10].
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 10.0))]
        mass_scale: f64,
    },
    /// Hook `hook` releases its object (a drop, without an impulse: the chain keeps its velocity).
    Release {
        /// The hook, 1–3.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 3))]
        #[serde(deserialize_with = "whole")]
        hook: u8,
    },
    /// A bias on the measured chain position (what the controller observes), m.
    PositionBias {
        /// On x, m, within ±10.
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = -10.0, maximum = 10.0))]
        x: f64,
        /// On z, m, within ±10.
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = -10.0, maximum = 10.0))]
        z: f64,
    },
    /// The position measurement (x, z and their rates) drops out: the controller sees the last
    /// value held.
    PositionDropout {},
    /// The data link loses this fraction of frames, in [0, 1].
    LinkLoss {
        /// Which way.
        #[serde(default)]
        direction: LinkDirection,
        /// Fraction lost, in [0, 1].
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 1.0))]
        rate: f64,
    },
    /// The data link delays every frame by this long, s, in [0, 5].
    LinkLatency {
        /// Which way.
        #[serde(default)]
        direction: LinkDirection,
        /// Added latency, s.
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 5.0))]
        latency: f64,
    },
    /// The data link is down: no frame leaves the vehicle and none reaches it.
    LinkDown {},
}

impl FaultKind {
    /// The kind's name on the wire.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Motor { .. } => "motor",
            Self::MotorStuck { .. } => "motor_stuck",
            Self::MotorLag { .. } => "motor_lag",
            Self::Attitude { .. } => "attitude",
            Self::ObjectMass { .. } => "object_mass",
            Self::Release { .. } => "release",
            Self::PositionBias { .. } => "position_bias",
            Self::PositionDropout {} => "position_dropout",
            Self::LinkLoss { .. } => "link_loss",
            Self::LinkLatency { .. } => "link_latency",
            Self::LinkDown {} => "link_down",
        }
    }
}

impl std::fmt::Display for FaultKind {
    /// A short description, for STATUSTEXT and logs: `motor 4 thrust x0.50`, `link down`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Motor { mav, thrust_scale } => write!(f, "motor {mav} thrust x{thrust_scale:.2}"),
            Self::MotorStuck { mav } => write!(f, "motor {mav} stuck"),
            Self::MotorLag { mav, time_constant } => write!(f, "motor {mav} lag {time_constant:.2} s"),
            Self::Attitude { mav, gain_scale } => write!(f, "attitude {mav} gains x{gain_scale:.2}"),
            Self::ObjectMass { hook, mass_scale } => write!(f, "object {hook} mass x{mass_scale:.2}"),
            Self::Release { hook } => write!(f, "release hook {hook}"),
            Self::PositionBias { x, z } => write!(f, "position bias {x:.2},{z:.2} m"),
            Self::PositionDropout {} => write!(f, "position dropout"),
            Self::LinkLoss { direction, rate } => write!(f, "link loss {:.0}% {direction:?}", rate * 100.0),
            Self::LinkLatency { direction, latency } => {
                write!(f, "link latency {latency:.2} s {direction:?}")
            }
            Self::LinkDown {} => write!(f, "link down"),
        }
    }
}

/// A fault and when it acts: `[[faults]]` in a config, the body of `POST /api/v1/faults`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(try_from = "FaultFields")]
pub struct Fault {
    /// When it begins, s of sim time, not before now (absent: at once).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 1e6))]
    pub at: Option<f64>,
    /// When it ends, s of sim time, after `at` (absent: until cleared).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 1e6))]
    pub until: Option<f64>,
    /// What fails.
    #[serde(flatten)]
    pub kind: FaultKind,
}

/// What a fault is read from: its fields, with `kind` checked to be a name (serde would take a
/// variant's index for an internally tagged enum's tag: `"kind": 0` would be a motor fault).
#[derive(Deserialize)]
struct FaultFields {
    #[serde(default)]
    at: Option<f64>,
    #[serde(default)]
    until: Option<f64>,
    #[serde(flatten)]
    rest: serde_json::Map<String, serde_json::Value>,
}

impl TryFrom<FaultFields> for Fault {
    type Error = String;

    fn try_from(f: FaultFields) -> Result<Self, String> {
        if !f.rest.get("kind").is_some_and(serde_json::Value::is_string) {
            return Err("kind: must be the name of a fault kind (`motor`, `link_down`, ...)".into());
        }
        let kind = serde_json::from_value(serde_json::Value::Object(f.rest)).map_err(|e| e.to_string())?;
        Ok(Fault { at: f.at, until: f.until, kind })
    }
}

/// Where a fault stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum FaultPhase {
    /// Waiting for its `at`.
    Pending,
    /// Acting.
    Active,
    /// Over (its `until` passed, it was cleared, or it was a one-off such as a release).
    Cleared,
}

/// A fault of the run, numbered.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FaultRecord {
    /// Its number in this run (1, 2, ...), for clearing it.
    pub id: u32,
    /// The fault, `at` filled in.
    pub fault: Fault,
    /// Where it stands.
    pub phase: FaultPhase,
}
