//! Missions: what the chain is asked to pick up and how to fly there, the request that submits or
//! changes one (over HTTP and Zenoh, and later MAVLink), and the controller and allocation choices.
//! Validation and planning live in the server (`sim::mission`), so that every interface applies
//! exactly the same rules.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Object location, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectLocation {
    /// x_o: along the flight direction, m: within ±10 km of the origin.
    #[schema(minimum = -10000.0, maximum = 10000.0)]
    pub x: f64,
    /// z_o: height above the ground, m.
    #[schema(minimum = 0.0, maximum = 120.0)]
    pub z: f64,
}

/// Which reference to fly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryKind {
    /// Eq (18) and the printed Θ^d, ERRATA §10 reading (iv).
    #[default]
    Paper,
    /// This project's jump-free variant (README, "Departures from the paper").
    Smooth,
}

/// Which built-in controller flies the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Adaptive integral sliding mode (§III).
    #[default]
    Aismc,
    /// PD with model feed-forward (§V).
    Pd,
    /// An external controller over Zenoh, in lockstep (`mluas/v1/{chain}/control/*`).
    External,
}

impl ControllerKind {
    /// The name used on the command line, in files and on the wire.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Aismc => "aismc",
            ControllerKind::Pd => "pd",
            ControllerKind::External => "external",
        }
    }
}

/// Which thrust allocation turns u into MAV thrusts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AllocationKind {
    /// Inverse of the true generalized-force map (ERRATA §8).
    #[default]
    Exact,
    /// The printed 4×4 matrix (diverges on the exact plant; kept to show it).
    Paper,
}

/// Table I: the mass of the object waiting for each hook, kg.
pub const TABLE_I_OBJECT_MASSES: [f64; 3] = [0.3, 0.3, 0.4];

/// A picking mission.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Mission {
    /// (x_o, z_o): where hook 2's object is (Table I: 12.5 m, 0.5 m).
    pub object: ObjectLocation,
    /// v_h: cruise speed, m/s (Table I: 0.25).
    pub cruise_speed: f64,
    /// A_z: cruise altitude of the chain centre, m (Table I: 7).
    pub altitude: f64,
    /// t_g: duration of the dip, s (Table I: 40; ERRATA §10).
    pub dip_duration: f64,
    /// Mass of the object waiting for each hook, kg (Table I: 0.3, 0.3, 0.4; 0 = none).
    pub object_masses: [f64; 3],
    /// Reference variant.
    pub trajectory: TrajectoryKind,
}

impl Default for Mission {
    fn default() -> Self {
        Self {
            object: ObjectLocation { x: 12.5, z: 0.5 },
            cruise_speed: 0.25,
            altitude: 7.0,
            dip_duration: 40.0,
            object_masses: TABLE_I_OBJECT_MASSES,
            trajectory: TrajectoryKind::Paper,
        }
    }
}

/// A mission submitted to the running server (`POST /api/v1/mission`). Every field is optional:
/// a missing field keeps the value of the active mission (the configured one after a reset).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MissionRequest {
    /// Where hook 2's object is, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object: Option<ObjectLocation>,
    /// v_h, m/s: (0, 5].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0, maximum = 5.0)]
    pub cruise_speed: Option<f64>,
    /// A_z, m: [z_o + l_p + 0.5, 120].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0.0, maximum = 120.0)]
    pub altitude: Option<f64>,
    /// t_g, s: (0, 3600].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0, maximum = 3600.0)]
    pub dip_duration: Option<f64>,
    /// Mass of the object waiting for each hook, kg: three, each in [0, 2].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_items = 3, max_items = 3)]
    pub object_masses: Option<[f64; 3]>,
    /// Reference variant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<TrajectoryKind>,
    /// Controller for the run. A change starts a new run from the ground; it is refused in flight.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerKind>,
    /// Thrust allocation for the run. Same rule as `controller`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub allocation: Option<AllocationKind>,
}

impl MissionRequest {
    /// `base` with the fields this request gives replaced.
    pub fn apply(&self, base: &Mission) -> Mission {
        Mission {
            object: self.object.unwrap_or(base.object),
            cruise_speed: self.cruise_speed.unwrap_or(base.cruise_speed),
            altitude: self.altitude.unwrap_or(base.altitude),
            dip_duration: self.dip_duration.unwrap_or(base.dip_duration),
            object_masses: self.object_masses.unwrap_or(base.object_masses),
            trajectory: self.trajectory.unwrap_or(base.trajectory),
        }
    }
}

/// How an accepted mission was started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum MissionStart {
    /// A new run from rest on the ground at the origin, t = 0.
    NewRun,
    /// Re-planned in flight from the current reference (position and rate continuous).
    Replanned,
}

/// The mission being flown, as planned.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ActiveMission {
    /// Run number: 1 for the run the server started with, +1 on each reset or new run.
    pub run: u64,
    /// How this mission was started.
    pub start: MissionStart,
    /// The mission.
    pub mission: Mission,
    /// The controller flying it.
    pub controller: ControllerKind,
    /// The allocation in use.
    pub allocation: AllocationKind,
    /// Sim time the mission's reference starts at, s.
    pub start_time: f64,
    /// Sim time the swoop begins, s.
    pub swoop_start: f64,
    /// Sim time the swoop ends, s.
    pub swoop_end: f64,
    /// Sim time hook 2 is planned to reach its object, s.
    pub grasp_time: f64,
    /// Sim time the run completes if nothing fails first, s.
    pub end_time: f64,
    /// Where each hook's object waits, m (x, z).
    pub objects: [crate::state::Vec2; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_overrides_only_the_fields_it_gives() {
        let base = Mission::default();
        let req: MissionRequest =
            serde_json::from_str(r#"{"object": {"x": 20, "z": 1}, "cruise_speed": 0.5}"#).unwrap();
        let m = req.apply(&base);
        assert_eq!(m.object, ObjectLocation { x: 20.0, z: 1.0 });
        assert_eq!(m.cruise_speed, 0.5);
        assert_eq!(m.altitude, base.altitude);
        assert_eq!(m.object_masses, base.object_masses);
        assert!(serde_json::from_str::<MissionRequest>(r#"{"speed": 1}"#).is_err());
    }
}
