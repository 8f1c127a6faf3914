//! Missions: what the chain is asked to pick up and how to fly there, their validation, and where
//! the objects are placed.
//!
//! A mission is the object location (x_o, z_o), the cruise speed v_h and the cruise altitude A_z
//! (Table I defaults), plus the dip duration t_g, the trajectory variant and the mass of the object
//! waiting for each hook (0 = no object for that hook). Hook 2's object is at (x_o, z_o); the objects
//! of hooks 1 and 3 lie at the same height, at the x their hooks have in the reference shape at the
//! bottom of the dip, so one pass can pick all three (ERRATA §10: the outer hooks then pass 8.3 cm
//! above their objects, inside the default capture radius).

use serde::{Deserialize, Serialize};

use super::geometry::{IBETA, Point, Q, payload};
use super::params::PlantParams;
use super::trajectory::{Start, Trajectory, TrajectoryKind, TrajectorySpec};

/// Object location, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectLocation {
    /// x_o, m.
    pub x: f64,
    /// z_o, m.
    pub z: f64,
}

/// A picking mission.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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
            object_masses: PlantParams::default().m_p,
            trajectory: TrajectoryKind::Paper,
        }
    }
}

/// Timing constants of the reference that are not part of a mission.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Duration of the phase-1 climb to A_z, s (ERRATA §10 used 20).
    pub climb_time: f64,
    /// Duration of the speed ramp of the `smooth` reference, s.
    pub ramp_time: f64,
}

impl Default for Timing {
    fn default() -> Self {
        Self { climb_time: 20.0, ramp_time: 10.0 }
    }
}

/// A mission that failed validation: the field and the rule it broke.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {rule}")]
pub struct MissionError {
    /// The field, as spelled on the wire (`object.x`, `cruise_speed`, ...).
    pub field: String,
    /// The rule, with the offending value.
    pub rule: String,
}

/// Height of the dip bottom above the object that A_z must at least leave, m.
pub const ALTITUDE_MARGIN: f64 = 0.5;
/// Highest cruise speed accepted, m/s.
pub const MAX_CRUISE_SPEED: f64 = 5.0;
/// Highest cruise altitude accepted, m.
pub const MAX_ALTITUDE: f64 = 120.0;
/// Heaviest object accepted per hook, kg.
pub const MAX_OBJECT_MASS: f64 = 2.0;

fn err(field: &str, rule: String) -> MissionError {
    MissionError { field: field.to_string(), rule }
}

impl Mission {
    /// The trajectory spec of this mission on a plant with `params`.
    pub fn spec(&self, params: &PlantParams, timing: &Timing) -> TrajectorySpec {
        TrajectorySpec {
            kind: self.trajectory,
            x_o: self.object.x,
            z_o: self.object.z,
            v_h: self.cruise_speed,
            a_z: self.altitude,
            t_g: self.dip_duration,
            climb_time: timing.climb_time,
            ramp_time: timing.ramp_time,
            l_p: params.l_p[1],
            l_l: params.l_l,
        }
    }

    /// Checks the mission and plans its reference from `start`.
    pub fn plan(
        &self,
        params: &PlantParams,
        timing: &Timing,
        start: Start,
    ) -> Result<Trajectory, MissionError> {
        let finite = [
            ("object.x", self.object.x),
            ("object.z", self.object.z),
            ("cruise_speed", self.cruise_speed),
            ("altitude", self.altitude),
            ("dip_duration", self.dip_duration),
            ("object_masses[0]", self.object_masses[0]),
            ("object_masses[1]", self.object_masses[1]),
            ("object_masses[2]", self.object_masses[2]),
        ];
        for (field, v) in finite {
            if !v.is_finite() {
                return Err(err(field, format!("must be a finite number (got {v})")));
            }
        }
        if self.cruise_speed <= 0.0 || self.cruise_speed > MAX_CRUISE_SPEED {
            return Err(err(
                "cruise_speed",
                format!("must be in (0, {MAX_CRUISE_SPEED}] m/s (got {})", self.cruise_speed),
            ));
        }
        if self.object.z < 0.0 {
            return Err(err(
                "object.z",
                format!("must be at or above the ground, z ≥ 0 (got {})", self.object.z),
            ));
        }
        let lowest = self.object.z + params.l_p[1] + ALTITUDE_MARGIN;
        if self.altitude < lowest || self.altitude > MAX_ALTITUDE {
            return Err(err(
                "altitude",
                format!(
                    "must be in [z_o + l_p + {ALTITUDE_MARGIN}, {MAX_ALTITUDE}] = [{lowest}, {MAX_ALTITUDE}] m (got {})",
                    self.altitude
                ),
            ));
        }
        if self.dip_duration <= 0.0 {
            return Err(err("dip_duration", format!("must be positive (got {})", self.dip_duration)));
        }
        for (j, m) in self.object_masses.iter().enumerate() {
            if !(0.0..=MAX_OBJECT_MASS).contains(m) {
                return Err(err(
                    &format!("object_masses[{j}]"),
                    format!("must be in [0, {MAX_OBJECT_MASS}] kg (got {m})"),
                ));
            }
        }
        let tr = Trajectory::new(self.spec(params, timing), start);
        let (t1, _) = tr.swoop_window();
        if t1 < tr.earliest_swoop() {
            let ahead = tr.earliest_swoop() - t1;
            return Err(err(
                "object.x",
                format!(
                    "unreachable: the swoop would begin {ahead:.2} s before the chain has reached A_z and v_h; \
                     the object must be at least {:.2} m further ahead (got {})",
                    ahead * self.cruise_speed,
                    self.object.x
                ),
            ));
        }
        Ok(tr)
    }
}

/// Where each hook's object lies: hook j's x in the reference shape at the grasp time, at z_o.
pub fn object_positions(tr: &Trajectory, params: &PlantParams) -> [Point; 3] {
    let r = tr.at(tr.grasp_time());
    let mut q = Q::zeros();
    q.fixed_rows_mut::<5>(0).copy_from(&r.q);
    q.fixed_rows_mut::<3>(IBETA).fill(0.0);
    core::array::from_fn(|j| {
        let hook = payload(j).position(&q, params.l_l, &params.l_p);
        Point::new(hook.x, tr.spec().z_o)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(m: &Mission) -> Result<Trajectory, MissionError> {
        m.plan(&PlantParams::default(), &Timing::default(), Start::default())
    }

    #[test]
    fn table_one_mission_is_valid_and_places_the_objects_under_the_hooks() {
        let m = Mission::default();
        let tr = plan(&m).unwrap();
        let objects = object_positions(&tr, &PlantParams::default());
        assert!((objects[1] - Point::new(12.5, 0.5)).norm() < 1e-9);
        // The outer hooks are a chord of the U-shape apart: cos(0.1663)/2 + 1/2 ≈ 0.9931 m.
        assert!((objects[2].x - 12.5 - 0.99310).abs() < 1e-4, "{}", objects[2].x);
        assert!((objects[0].x - 12.5 + 0.99310).abs() < 1e-4);
    }

    #[test]
    fn bad_missions_name_the_field() {
        let cases = [
            (Mission { cruise_speed: 0.0, ..Default::default() }, "cruise_speed"),
            (Mission { cruise_speed: f64::NAN, ..Default::default() }, "cruise_speed"),
            (Mission { altitude: 1.2, ..Default::default() }, "altitude"),
            (Mission { object: ObjectLocation { x: 12.5, z: -1.0 }, ..Default::default() }, "object.z"),
            (Mission { object: ObjectLocation { x: 3.0, z: 0.5 }, ..Default::default() }, "object.x"),
            (Mission { object_masses: [0.3, -0.1, 0.0], ..Default::default() }, "object_masses[1]"),
            (Mission { dip_duration: 0.0, ..Default::default() }, "dip_duration"),
        ];
        for (m, field) in cases {
            assert_eq!(plan(&m).unwrap_err().field, field);
        }
        let e =
            plan(&Mission { object: ObjectLocation { x: 3.0, z: 0.5 }, ..Default::default() }).unwrap_err();
        assert!(e.rule.contains("unreachable"), "{e}");
    }
}
