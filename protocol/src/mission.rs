//! Missions: what the chain is asked to pick up and how to fly there, the request that submits or
//! changes one (over HTTP and Zenoh, and later MAVLink), and the controller and allocation choices.
//! Validation and planning live in the server (`sim::mission`), so that every interface applies
//! exactly the same rules.

use serde::{Deserialize, Serialize};

/// Object location, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ObjectLocation {
    /// x_o: along the flight direction, m: within ±10 km of the origin.
    #[cfg_attr(feature = "openapi", schema(minimum = -10000.0, maximum = 10000.0))]
    pub x: f64,
    /// z_o: height above the ground, m.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 120.0))]
    pub z: f64,
}

/// Most waypoints in an object's path.
pub const MAX_WAYPOINTS: usize = 16;

/// A point of an object's path: where it is `t` s after its mission starts, as a displacement
/// (dx, dz) from the place the mission gives it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Time after the mission's start, s: after the previous waypoint's.
    pub t: f64,
    /// Displacement along x, m.
    pub dx: f64,
    /// Displacement along z, m (0 if omitted: the object stays at its height).
    #[serde(default)]
    pub dz: f64,
}

/// The waypoints of a path: 1 to [`MAX_WAYPOINTS`], held in place (no heap, so a mission stays
/// `Copy`); on the wire, a JSON array.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<Waypoint>", into = "Vec<Waypoint>")]
pub struct Waypoints {
    len: usize,
    items: [Waypoint; MAX_WAYPOINTS],
}

impl Waypoints {
    /// The waypoints, in order.
    pub fn as_slice(&self) -> &[Waypoint] {
        &self.items[..self.len]
    }

    /// Appends `w`; `false` (and nothing appended) if there are [`MAX_WAYPOINTS`] already.
    pub fn push(&mut self, w: Waypoint) -> bool {
        let room = self.len < MAX_WAYPOINTS;
        if room {
            self.items[self.len] = w;
            self.len += 1;
        }
        room
    }
}

impl TryFrom<Vec<Waypoint>> for Waypoints {
    type Error = String;
    fn try_from(v: Vec<Waypoint>) -> Result<Self, String> {
        Self::try_from(v.as_slice())
    }
}

impl TryFrom<&[Waypoint]> for Waypoints {
    type Error = String;
    fn try_from(v: &[Waypoint]) -> Result<Self, String> {
        if v.is_empty() || v.len() > MAX_WAYPOINTS {
            return Err(format!("a path has 1 to {MAX_WAYPOINTS} waypoints (got {})", v.len()));
        }
        let mut items = [Waypoint::default(); MAX_WAYPOINTS];
        items[..v.len()].copy_from_slice(v);
        Ok(Self { len: v.len(), items })
    }
}

impl From<Waypoints> for Vec<Waypoint> {
    fn from(w: Waypoints) -> Self {
        w.as_slice().to_vec()
    }
}

/// How an object moves, from the moment its mission starts (the mission's `start_time`). The
/// physics moves it so; the plan predicts it so (until a live estimate says otherwise).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
#[expect(
    clippy::large_enum_variant,
    reason = "a path's waypoints are held in place (bounded, no heap) so that a mission stays Copy"
)]
pub enum ObjectMotion {
    /// It waits where the mission places it.
    #[default]
    Rest,
    /// Constant velocity from where the mission places it, m/s (|v| ≤ 5). An object on the ground
    /// stays on it: z never goes below 0.
    Velocity {
        /// v_x, m/s.
        vx: f64,
        /// v_z, m/s (0 if omitted).
        #[serde(default)]
        vz: f64,
    },
    /// Through timed waypoints, linear between them, from its place at the mission's start, held
    /// at the last (at most 5 m/s on any leg, never below the ground).
    Path {
        /// 1 to 16 waypoints, their times increasing.
        #[cfg_attr(feature = "openapi", schema(value_type = Vec<Waypoint>, min_items = 1, max_items = 16))]
        waypoints: Waypoints,
    },
}

/// Oldest fix a target estimate may carry, s before now.
pub const MAX_TARGET_AGE: f64 = 60.0;

/// A live estimate of the target, hook 2's object (the one the plan aims at), as a tracker or a
/// ground station reports it (`PUT /api/v1/target`, MAVLink FOLLOW_TARGET, Zenoh `target`). The
/// latest estimate drives the plan; the object's true motion drives the physics, so an estimate
/// that is wrong or late makes a real miss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TargetEstimate {
    /// Where the target was at `t`, m.
    pub position: crate::state::Vec2,
    /// Its velocity, m/s (at rest if omitted; |v| ≤ 5).
    #[serde(default)]
    pub velocity: crate::state::Vec2,
    /// Sim time of the fix, s: not in the future, at most 60 s old (now if omitted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
}

/// What an estimate did to the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum TargetOutcome {
    /// The plan now meets the estimate.
    Replanned,
    /// Kept: the plan is re-made from the latest estimate at `replan_at` (at most once a second).
    Pending,
    /// Kept, not planned from: the swoop is under way (a re-plan would jump Θ^d), or the swoop
    /// that would meet it should have begun already (`reason`): the planned swoop is flown.
    Committed,
    /// The intercept it implies cannot be flown (`reason`): the chain holds its altitude and
    /// cruises on without a swoop (an `intercept_aborted` event).
    Aborted,
}

/// An estimate accepted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TargetAccepted {
    /// Sim time it was taken, s.
    pub received: f64,
    /// What it did.
    pub outcome: TargetOutcome,
    /// When a pending estimate will be planned from, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replan_at: Option<f64>,
    /// The plan's grasp time after it, s.
    pub grasp_time: f64,
    /// Where the plan meets the target after it, m.
    pub intercept: crate::state::Vec2,
    /// Why the intercept was aborted, or the planned swoop kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// Which reference to fly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryKind {
    /// Eq (18) and the printed Θ^d, ERRATA §10 reading (iv).
    #[default]
    Paper,
    /// This project's jump-free variant (README, "Departures from the paper").
    Smooth,
}

/// Which built-in controller flies the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    /// How each hook's object moves (all at rest by default, as in the paper).
    pub object_motions: [ObjectMotion; 3],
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
            object_motions: [ObjectMotion::Rest; 3],
            trajectory: TrajectoryKind::Paper,
        }
    }
}

/// A commanded manoeuvre, flown instead of the swoop until the next mission
/// (`POST /api/v1/sim/manoeuvre`; MAVLink's DO_REPOSITION, NAV_LAND, NAV_RETURN_TO_LAUNCH and the
/// Land and Return modes). Refused in the swoop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Manoeuvre {
    /// Fly the chain's centre to (x, z) and hold there.
    Goto {
        /// x, m along the heading from the start.
        x: f64,
        /// z, m above the ground.
        z: f64,
    },
    /// Stop and land where the chain is, setting its payloads down; the run ends `landed`.
    Land,
    /// Fly back over the start at `altitude`, m, then land.
    Return {
        /// Return altitude of the chain's centre, m (absent: the mission's cruise altitude).
        #[serde(default)]
        altitude: Option<f64>,
    },
}

/// A mission submitted to the running server (`POST /api/v1/mission`). Every field is optional:
/// a missing field keeps the value of the active mission (the configured one after a reset).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct MissionRequest {
    /// Where hook 2's object is, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object: Option<ObjectLocation>,
    /// v_h, m/s: (0, 5].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 5.0))]
    pub cruise_speed: Option<f64>,
    /// A_z, m: [z_o + l_p + 0.5, 120].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 120.0))]
    pub altitude: Option<f64>,
    /// t_g, s: (0, 3600].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 3600.0))]
    pub dip_duration: Option<f64>,
    /// Mass of the object waiting for each hook, kg: three, each in [0, 2].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    pub object_masses: Option<[f64; 3]>,
    /// How each hook's object moves, from the mission's start: three.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    pub object_motions: Option<[ObjectMotion; 3]>,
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
            object_motions: self.object_motions.unwrap_or(base.object_motions),
            trajectory: self.trajectory.unwrap_or(base.trajectory),
        }
    }
}

/// How an accepted mission was started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum MissionStart {
    /// A new run from rest on the ground at the origin, t = 0.
    NewRun,
    /// Re-planned in flight from the current reference (position and rate continuous).
    Replanned,
}

/// The mission being flown, as planned.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    /// Where the plan meets each hook's object, m (x, z): where it waits, or for a moving one
    /// where it is predicted at the grasp (the intercept).
    pub objects: [crate::state::Vec2; 3],
    /// The planned swoop: the reference centre (x^d, z^d) at [`SWOOP_PATH_POINTS`] evenly spaced
    /// times from `swoop_start` to `swoop_end`, m (re-planned with the intercept).
    pub swoop_path: [crate::state::Vec2; SWOOP_PATH_POINTS],
}

/// Points of [`ActiveMission::swoop_path`].
pub const SWOOP_PATH_POINTS: usize = 32;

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

    #[test]
    fn motions_read_from_json_and_a_path_has_a_bound() {
        let req: MissionRequest = serde_json::from_str(
            r#"{"object_motions": [{"kind": "rest"}, {"kind": "velocity", "vx": -0.2},
                {"kind": "path", "waypoints": [{"t": 10, "dx": 1}, {"t": 20, "dx": 1, "dz": 0.5}]}]}"#,
        )
        .unwrap();
        let m = req.apply(&Mission::default());
        assert_eq!(m.object_motions[1], ObjectMotion::Velocity { vx: -0.2, vz: 0.0 });
        let ObjectMotion::Path { waypoints } = m.object_motions[2] else {
            panic!("{:?}", m.object_motions[2])
        };
        assert_eq!(waypoints.as_slice()[1], Waypoint { t: 20.0, dx: 1.0, dz: 0.5 });
        let back: Mission = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!(back, m);
        let many =
            format!(r#"{{"kind": "path", "waypoints": [{}]}}"#, vec![r#"{"t": 1, "dx": 0}"#; 17].join(","));
        let e = serde_json::from_str::<ObjectMotion>(&many).unwrap_err().to_string();
        assert!(e.contains("1 to 16 waypoints (got 17)"), "{e}");
        assert!(serde_json::from_str::<ObjectMotion>(r#"{"kind": "path", "waypoints": []}"#).is_err());
        assert!(
            serde_json::from_str::<ObjectMotion>(r#"{"kind": "velocity", "vx": 1, "speed": 2}"#).is_err()
        );
        assert!(serde_json::from_str::<ObjectMotion>(r#"{"kind": "teleport"}"#).is_err());
    }
}
