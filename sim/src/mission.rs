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

use crate::geometry::{IBETA, Point, Q, payload};
use crate::objects::{self, Track};
use crate::params::PlantParams;
use crate::rule::Range;
use crate::trajectory::{Start, Trajectory, TrajectorySpec};

pub use mluas_protocol::mission::{Mission, ObjectLocation, TABLE_I_OBJECT_MASSES};

/// Timing constants and speeds of the reference that are not part of a mission.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Duration of the phase-1 climb to A_z, s (ERRATA §10 used 20).
    pub climb_time: f64,
    /// Duration of the speed ramp of the `smooth` reference, s.
    pub ramp_time: f64,
    /// Climb and descent speed of a commanded manoeuvre (goto, Return), m/s ([`crate::route`]).
    pub vertical_speed: f64,
    /// Descent speed of a landing, m/s (PX4's `MPC_LAND_SPEED` is 0.7; the payloads swing less
    /// slower).
    pub land_speed: f64,
}

impl Default for Timing {
    fn default() -> Self {
        Self { climb_time: 20.0, ramp_time: 10.0, vertical_speed: 0.5, land_speed: 0.3 }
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
/// Farthest object accepted, |x_o|, m.
pub const MAX_OBJECT_DISTANCE: f64 = 10_000.0;
/// Longest dip accepted, s.
pub const MAX_DIP_DURATION: f64 = 3600.0;
/// Latest a plan may grasp, after its start, s: a plan that needs longer is refused as absurd.
pub const MAX_PLAN_HORIZON: f64 = 86_400.0;
/// Largest vertical acceleration the reference may demand, m/s²: g (the chain cannot be asked to
/// dive faster than it falls, nor to climb that hard).
pub const MAX_REFERENCE_ACCEL: f64 = 9.81;
/// Instants at which a plan's reference is checked.
const CHECK_SAMPLES: usize = 400;

/// The lowest A_z that leaves the dip's bottom [`ALTITUDE_MARGIN`] above an object at height z_o
/// (hook 2 hangs l_p below the chain's centre), m.
fn lowest_altitude(z_o: f64, params: &PlantParams) -> f64 {
    z_o + params.l_p[1] + ALTITUDE_MARGIN
}

fn err(field: &str, rule: String) -> MissionError {
    MissionError { field: field.to_string(), rule }
}

/// The trajectory spec of mission `m` on a plant with `params`.
pub fn spec(m: &Mission, params: &PlantParams, timing: &Timing) -> TrajectorySpec {
    TrajectorySpec {
        kind: m.trajectory,
        x_o: m.object.x,
        z_o: m.object.z,
        v_h: m.cruise_speed,
        a_z: m.altitude,
        t_g: m.dip_duration,
        climb_time: timing.climb_time,
        ramp_time: timing.ramp_time,
        l_p: params.l_p[1],
        l_l: params.l_l,
    }
}

/// Checks mission `m` and plans its reference from `start`.
pub fn plan(
    m: &Mission,
    params: &PlantParams,
    timing: &Timing,
    start: Start,
) -> Result<Trajectory, MissionError> {
    let finite = [
        ("object.x", m.object.x),
        ("object.z", m.object.z),
        ("cruise_speed", m.cruise_speed),
        ("altitude", m.altitude),
        ("dip_duration", m.dip_duration),
        ("object_masses[0]", m.object_masses[0]),
        ("object_masses[1]", m.object_masses[1]),
        ("object_masses[2]", m.object_masses[2]),
    ];
    for (field, v) in finite {
        if !v.is_finite() {
            return Err(err(field, format!("must be a finite number (got {v})")));
        }
    }
    Range::above(0.0, MAX_CRUISE_SPEED, "m/s")
        .check(m.cruise_speed)
        .map_err(|r| err("cruise_speed", format!("the cruise speed v_h {r}")))?;
    if m.object.x.abs() > MAX_OBJECT_DISTANCE {
        return Err(err(
            "object.x",
            format!("must be within ±{MAX_OBJECT_DISTANCE} m of the origin (got {})", m.object.x),
        ));
    }
    if m.object.z < 0.0 {
        return Err(err("object.z", format!("must be at or above the ground, z ≥ 0 (got {})", m.object.z)));
    }
    let lowest = lowest_altitude(m.object.z, params);
    if m.altitude < lowest || m.altitude > MAX_ALTITUDE {
        return Err(err(
            "altitude",
            format!(
                "the cruise altitude A_z must be in [z_o + l_p + {ALTITUDE_MARGIN}, {MAX_ALTITUDE}] = [{lowest}, {MAX_ALTITUDE}] m (got {})",
                m.altitude
            ),
        ));
    }
    Range::above(0.0, MAX_DIP_DURATION, "s").check(m.dip_duration).map_err(|r| err("dip_duration", r))?;
    for (j, &m) in m.object_masses.iter().enumerate() {
        if let Err(rule) = Range::closed(0.0, MAX_OBJECT_MASS, "kg").check(m) {
            return Err(err(&format!("object_masses[{j}]"), rule));
        }
    }
    for (j, motion) in m.object_motions.iter().enumerate() {
        objects::validate(j, motion).map_err(|e| err(&e.field, e.rule))?;
    }
    let tr = intercept(m, params, timing, start)?;
    // The outcome, not only the fields: every time of the plan finite, the grasp within the horizon.
    let (t1, t2) = tr.swoop_window();
    let horizon = tr.grasp_time() - start.t;
    if !(t1.is_finite() && t2.is_finite() && horizon.is_finite()) || horizon > MAX_PLAN_HORIZON {
        return Err(err(
            "object.x",
            format!(
                "unreachable: at {} m/s the grasp would come {horizon:.3e} s after the plan starts \
                 (at most {MAX_PLAN_HORIZON} s)",
                m.cruise_speed
            ),
        ));
    }
    check_reference(&tr, m)?;
    if t1 < tr.earliest_swoop() {
        let ahead = tr.earliest_swoop() - t1;
        return Err(err(
            "object.x",
            format!(
                "unreachable: the swoop would begin {ahead:.2} s before the chain has reached A_z and v_h; \
                     the object must be at least {:.2} m further ahead (got {})",
                ahead * m.cruise_speed,
                m.object.x
            ),
        ));
    }
    Ok(tr)
}

/// The plan's trajectory: for an object 2 at rest, the cruise's grasp over (x_o, z_o); for a
/// moving one, over the place where the cruise meets it (the intercept: the first t at which
/// x^d(t) = x_o(t), no earlier than the earliest swoop allows), refused with the rule where the
/// object is already behind the chain then, or never falls behind it.
fn intercept(
    m: &Mission,
    params: &PlantParams,
    timing: &Timing,
    start: Start,
) -> Result<Trajectory, MissionError> {
    let at_rest = Trajectory::new(spec(m, params, timing), start);
    let track = Track::new(Point::new(m.object.x, m.object.z), &m.object_motions[1], start.t);
    if track.at_rest() {
        return Ok(at_rest);
    }
    let (t_c, x_c) = at_rest.cruise_start();
    let t_min = at_rest.earliest_swoop() + 0.5 * m.dip_duration;
    let v = m.cruise_speed;
    match track.meet(t_c, x_c, v, t_min, start.t + MAX_PLAN_HORIZON) {
        Some((t, false)) => {
            let p = track.position(t);
            let lowest = lowest_altitude(p.y, params);
            if m.altitude < lowest {
                return Err(err(
                    "altitude",
                    format!(
                        "the object would be at z = {:.3} m at the intercept (t = {t:.2} s): A_z must be at least {lowest:.3} m (got {})",
                        p.y, m.altitude
                    ),
                ));
            }
            let mut s = spec(m, params, timing);
            (s.x_o, s.z_o) = (p.x, p.y);
            Ok(Trajectory::new(s, start))
        }
        Some((t, true)) => Err(err(
            "object.x",
            format!(
                "no intercept: at the earliest grasp (t = {t:.2} s, after the climb and half the dip) the object \
                 would be at x = {:.2} m, already behind hook 2's x^d = {:.2} m; place it further ahead",
                track.position(t).x,
                x_c + v * (t - t_c)
            ),
        )),
        None => Err(err(
            "object_motions[1]",
            format!(
                "no intercept: the object stays ahead of the chain cruising at {v} m/s for the {MAX_PLAN_HORIZON} s \
                 horizon (it moves away as fast or faster)"
            ),
        )),
    }
}

/// Where each hook's object is when its mission starts: hook 2's at (x_o, z_o), hooks 1 and 3's
/// where their hooks pass in the reference shape at the grasp, displaced back by how far object 2
/// will have moved by then (so objects that move together are all met), each moving as `m` says.
pub fn object_tracks(tr: &Trajectory, m: &Mission, params: &PlantParams) -> [Track; 3] {
    let middle = Track::new(Point::new(m.object.x, m.object.z), &m.object_motions[1], tr.start().t);
    let moved = middle.position(tr.grasp_time()) - middle.placed();
    let at_grasp = object_positions(tr, params);
    core::array::from_fn(|j| Track::new(at_grasp[j] - moved, &m.object_motions[j], tr.start().t))
}

/// The reference of plan `tr` of mission `m`: sampled from its start to the end of its swoop,
/// every value finite; the vertical acceleration of the climb (sampled) and of the dip (its peak,
/// exactly) at most [`MAX_REFERENCE_ACCEL`]: in the climb `altitude` is at fault, in the dip
/// `dip_duration`, with the shortest dip that would do.
fn check_reference(tr: &Trajectory, m: &Mission) -> Result<(), MissionError> {
    let (t0, (t1, t2)) = (tr.start().t, tr.swoop_window());
    let mut climb = 0.0f64;
    for k in 0..=CHECK_SAMPLES {
        let t = t0 + (t2 - t0) * k as f64 / CHECK_SAMPLES as f64;
        let r = tr.at(t);
        if !r.q.iter().chain(r.qd.iter()).chain(r.qdd.iter()).all(|v| v.is_finite()) {
            return Err(err("object.x", format!("the planned reference is not finite at t = {t:.3} s")));
        }
        if t < t1 {
            climb = climb.max(r.qdd[1].abs());
        }
    }
    if climb > MAX_REFERENCE_ACCEL {
        return Err(err(
            "altitude",
            format!(
                "the climb to {} m in {:.3} s (timing.climb_time, for the height left to climb) would demand \
                 {climb:.3} m/s² vertically, more than {MAX_REFERENCE_ACCEL}: lower the altitude or lengthen the climb",
                m.altitude,
                tr.climb_duration()
            ),
        ));
    }
    let dip = tr.peak_dip_accel();
    if dip.is_nan() || dip > MAX_REFERENCE_ACCEL {
        let shortest = tr.shortest_dip(MAX_REFERENCE_ACCEL);
        return Err(err(
            "dip_duration",
            format!(
                "a dip of {} s from {} m would demand {dip:.3e} m/s² vertically, more than {MAX_REFERENCE_ACCEL}: \
                 it must last at least {shortest:.2} s",
                m.dip_duration, m.altitude
            ),
        ));
    }
    Ok(())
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

    fn plan_default(m: &Mission) -> Result<Trajectory, MissionError> {
        plan(m, &PlantParams::default(), &Timing::default(), Start::default())
    }

    #[test]
    fn the_wire_default_masses_are_table_one() {
        assert_eq!(TABLE_I_OBJECT_MASSES, PlantParams::default().m_p);
    }

    #[test]
    fn table_one_mission_is_valid_and_places_the_objects_under_the_hooks() {
        let m = Mission::default();
        let tr = plan_default(&m).unwrap();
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
            (Mission { dip_duration: 1e300, ..Default::default() }, "dip_duration"),
            (Mission { object: ObjectLocation { x: 1e308, z: 0.5 }, ..Default::default() }, "object.x"),
            (Mission { cruise_speed: 1e-300, ..Default::default() }, "object.x"),
            (Mission { dip_duration: 5e-324, ..Default::default() }, "dip_duration"),
            (Mission { dip_duration: 2.0, ..Default::default() }, "dip_duration"),
        ];
        for (m, field) in cases {
            assert_eq!(plan_default(&m).unwrap_err().field, field);
        }
        let e = plan_default(&Mission { object: ObjectLocation { x: 3.0, z: 0.5 }, ..Default::default() })
            .unwrap_err();
        assert!(e.rule.contains("unreachable"), "{e}");
    }
}
