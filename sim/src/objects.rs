//! The objects the hooks pick: where the mission places them, how they move (at rest, at a constant
//! velocity, through timed waypoints), and when the cruising chain meets a moving one (the
//! intercept the plan flies to).
//!
//! An object's motion starts with its mission (t₀ = the mission's start time): its position is
//! p(t) = p₀ + d(t − t₀), with d = 0 at rest, d(τ) = v τ at constant velocity, and d piecewise
//! linear through the waypoints (from d(0) = 0, held after the last). z never goes below the
//! ground: an object moving down stops on it. Along x every motion is piecewise linear in t, so
//! the cruise x^d(t) = x_c + v_h (t − t_c) meets it where a line crosses a line, leg by leg.

use crate::geometry::Point;

pub use mluas_protocol::mission::{MAX_WAYPOINTS, ObjectMotion, Waypoint};

/// Fastest object accepted, m/s (on any leg of a path).
pub const MAX_OBJECT_SPEED: f64 = 5.0;
/// Latest waypoint accepted after the mission's start, s.
pub const MAX_WAYPOINT_TIME: f64 = 86_400.0;

/// A motion that breaks a rule: the field (below `object_motions[j]`) and the rule.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionError {
    /// The field, e.g. `object_motions[1].vx` or `object_motions[2].waypoints[3].t`.
    pub field: String,
    /// The rule, with the offending value.
    pub rule: String,
}

/// Checks object j's motion: finite numbers, speeds within [`MAX_OBJECT_SPEED`], waypoint times
/// increasing from after 0 to at most [`MAX_WAYPOINT_TIME`].
pub fn validate(j: usize, motion: &ObjectMotion) -> Result<(), MotionError> {
    let at =
        |name: &str, rule: String| Err(MotionError { field: format!("object_motions[{j}]{name}"), rule });
    match motion {
        ObjectMotion::Rest => Ok(()),
        ObjectMotion::Velocity { vx, vz } => {
            for (name, v) in [(".vx", vx), (".vz", vz)] {
                if !v.is_finite() {
                    return at(name, format!("must be a finite number (got {v})"));
                }
            }
            let speed = vx.hypot(*vz);
            if speed > MAX_OBJECT_SPEED {
                return at("", format!("its speed must be at most {MAX_OBJECT_SPEED} m/s (got {speed})"));
            }
            Ok(())
        }
        ObjectMotion::Path { waypoints } => {
            let (mut t, mut d) = (0.0, Point::zeros());
            for (k, w) in waypoints.as_slice().iter().enumerate() {
                let name = |f: &str| format!(".waypoints[{k}].{f}");
                for (f, v) in [("t", w.t), ("dx", w.dx), ("dz", w.dz)] {
                    if !v.is_finite() {
                        return at(&name(f), format!("must be a finite number (got {v})"));
                    }
                }
                if w.t <= t || w.t > MAX_WAYPOINT_TIME {
                    return at(
                        &name("t"),
                        format!(
                            "must be after the previous waypoint's ({t} s) and at most {MAX_WAYPOINT_TIME} s (got {})",
                            w.t
                        ),
                    );
                }
                let next = Point::new(w.dx, w.dz);
                let speed = (next - d).norm() / (w.t - t);
                if speed > MAX_OBJECT_SPEED {
                    return at(
                        &format!(".waypoints[{k}]"),
                        format!("the leg to it would move at {speed:.3} m/s, more than {MAX_OBJECT_SPEED}"),
                    );
                }
                (t, d) = (w.t, next);
            }
            Ok(())
        }
    }
}

/// One leg of a motion: from `t` (absolute, s) the displacement is `d + rate (t' − t)`, until the
/// next leg's `t`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Leg {
    t: f64,
    d: Point,
    rate: Point,
}

/// An object's motion from its place: the legs of its displacement, held in place (no heap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    placed: Point,
    legs: [Leg; MAX_WAYPOINTS + 1],
    len: usize,
}

impl Track {
    /// The object placed at `placed` when its mission starts at `t0` (s), moving by `motion` (valid).
    pub fn new(placed: Point, motion: &ObjectMotion, t0: f64) -> Self {
        let mut legs = [Leg { t: t0, ..Leg::default() }; MAX_WAYPOINTS + 1];
        let len = match motion {
            ObjectMotion::Rest => 1,
            ObjectMotion::Velocity { vx, vz } => {
                legs[0].rate = Point::new(*vx, *vz);
                1
            }
            ObjectMotion::Path { waypoints } => {
                let w = waypoints.as_slice();
                let (mut t, mut d) = (0.0, Point::zeros());
                for (k, p) in w.iter().enumerate() {
                    let next = Point::new(p.dx, p.dz);
                    legs[k] = Leg { t: t0 + t, d, rate: (next - d) / (p.t - t) };
                    (t, d) = (p.t, next);
                }
                legs[w.len()] = Leg { t: t0 + t, d, rate: Point::zeros() };
                w.len() + 1
            }
        };
        Self { placed, legs, len }
    }

    /// The leg in force at `t` (the first before the motion starts).
    fn leg(&self, t: f64) -> &Leg {
        let k = self.legs[..self.len].iter().rposition(|l| l.t <= t).unwrap_or(0);
        &self.legs[k]
    }

    /// Where the mission placed the object (its position when the mission started), m.
    pub fn placed(&self) -> Point {
        self.placed
    }

    /// Whether the object never moves.
    pub fn at_rest(&self) -> bool {
        self.legs[..self.len].iter().all(|l| l.rate == Point::zeros() && l.d == Point::zeros())
    }

    /// Position at time `t` (s), m: never below the ground.
    pub fn position(&self, t: f64) -> Point {
        let leg = self.leg(t);
        let p = self.placed + leg.d + leg.rate * (t - leg.t).max(0.0);
        Point::new(p.x, p.y.max(0.0))
    }

    /// Velocity at time `t` (s), m/s: zero vertically while it rests on the ground.
    pub fn velocity(&self, t: f64) -> Point {
        let leg = self.leg(t);
        if t < leg.t {
            return Point::zeros();
        }
        let on_ground = self.position(t).y <= 0.0 && leg.rate.y < 0.0;
        Point::new(leg.rate.x, if on_ground { 0.0 } else { leg.rate.y })
    }

    /// The first time in [t_min, t_max] at which the cruise x(t) = x_c + v (t − t_c) has caught up
    /// with the object's x (x(t) ≥ x_object(t)), and whether it had already at `t_min`. `None` if it
    /// does not within the window (the object stays ahead).
    pub fn meet(&self, t_c: f64, x_c: f64, v: f64, t_min: f64, t_max: f64) -> Option<(f64, bool)> {
        let gap = |t: f64| x_c + v * (t - t_c) - self.position(t).x;
        if gap(t_min) >= 0.0 {
            return Some((t_min, true));
        }
        for (k, leg) in self.legs[..self.len].iter().enumerate() {
            let end = if k + 1 < self.len { self.legs[k + 1].t } else { f64::INFINITY };
            let (lo, hi) = (leg.t.max(t_min), end.min(t_max));
            if lo > hi {
                continue;
            }
            // On the leg both are lines: gap(t) = gap(lo) + (v − rate_x)(t − lo).
            let (g, closing) = (gap(lo), v - leg.rate.x);
            if g >= 0.0 {
                return Some((lo, false));
            }
            if closing > 0.0 && lo - g / closing <= hi {
                return Some((lo - g / closing, false));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mluas_protocol::mission::Waypoints;

    fn path(points: &[(f64, f64, f64)]) -> ObjectMotion {
        let w: Vec<Waypoint> = points.iter().map(|&(t, dx, dz)| Waypoint { t, dx, dz }).collect();
        ObjectMotion::Path { waypoints: Waypoints::try_from(w).unwrap() }
    }

    #[test]
    fn tracks_move_as_their_motion_says_and_stay_above_the_ground() {
        let placed = Point::new(10.0, 0.5);
        let still = Track::new(placed, &ObjectMotion::Rest, 5.0);
        assert!(still.at_rest());
        assert_eq!(still.position(100.0), placed);
        let v = Track::new(placed, &ObjectMotion::Velocity { vx: -0.2, vz: -0.1 }, 5.0);
        assert_eq!(v.position(3.0), placed, "before its mission it waits");
        assert!((v.position(7.0) - Point::new(9.6, 0.3)).norm() < 1e-12);
        assert_eq!(v.position(20.0).y, 0.0, "it lands and slides");
        assert_eq!(v.velocity(20.0), Point::new(-0.2, 0.0));
        let p = Track::new(placed, &path(&[(10.0, 1.0, 0.0), (20.0, 1.0, 1.0)]), 0.0);
        assert!((p.position(5.0) - Point::new(10.5, 0.5)).norm() < 1e-12);
        assert!((p.position(15.0) - Point::new(11.0, 1.0)).norm() < 1e-12);
        assert!((p.position(99.0) - Point::new(11.0, 1.5)).norm() < 1e-12);
        assert!((p.velocity(15.0) - Point::new(0.0, 0.1)).norm() < 1e-12);
        assert_eq!(p.velocity(99.0), Point::zeros());
    }

    #[test]
    fn the_cruise_meets_an_object_where_the_lines_cross() {
        let placed = Point::new(12.5, 0.5);
        // Cruise from x = 0 at t = 0 at 0.25 m/s against an object moving away at 0.1 m/s:
        // 0.25 t = 12.5 + 0.1 t → t = 83.3 s.
        let away = Track::new(placed, &ObjectMotion::Velocity { vx: 0.1, vz: 0.0 }, 0.0);
        let (t, already) = away.meet(0.0, 0.0, 0.25, 30.0, 1e4).unwrap();
        assert!((t - 12.5 / 0.15).abs() < 1e-9 && !already, "{t}");
        // Faster than the chain: never.
        let fleeing = Track::new(placed, &ObjectMotion::Velocity { vx: 0.3, vz: 0.0 }, 0.0);
        assert_eq!(fleeing.meet(0.0, 0.0, 0.25, 30.0, 1e4), None);
        // Coming towards it, met before the earliest grasp: caught up already at t_min.
        let coming = Track::new(placed, &ObjectMotion::Velocity { vx: -0.5, vz: 0.0 }, 0.0);
        assert_eq!(coming.meet(0.0, 0.0, 0.25, 30.0, 1e4), Some((30.0, true)));
        // A path that stops: met on its held last leg.
        let stops = Track::new(placed, &path(&[(10.0, 2.0, 0.0)]), 0.0);
        let (t, _) = stops.meet(0.0, 0.0, 0.25, 30.0, 1e4).unwrap();
        assert!((t - 14.5 / 0.25).abs() < 1e-9, "{t}");
    }

    #[test]
    fn bad_motions_name_their_field() {
        let cases = [
            (ObjectMotion::Velocity { vx: f64::NAN, vz: 0.0 }, "object_motions[2].vx"),
            (ObjectMotion::Velocity { vx: 4.0, vz: 4.0 }, "object_motions[2]"),
            (path(&[(0.0, 1.0, 0.0)]), "object_motions[2].waypoints[0].t"),
            (path(&[(5.0, 1.0, 0.0), (4.0, 1.0, 0.0)]), "object_motions[2].waypoints[1].t"),
            (path(&[(1.0, 10.0, 0.0)]), "object_motions[2].waypoints[0]"),
            (path(&[(1.0, 1.0, f64::INFINITY)]), "object_motions[2].waypoints[0].dz"),
        ];
        for (m, field) in cases {
            assert_eq!(validate(2, &m).unwrap_err().field, field, "{m:?}");
        }
        assert!(validate(0, &path(&[(10.0, 1.0, 0.0), (20.0, 2.0, 0.5)])).is_ok());
    }
}
