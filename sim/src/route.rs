//! Routes: the reference of a commanded manoeuvre instead of the swoop, as a multirotor flies
//! them: **goto** (fly the chain's centre to a point of its plane and hold there), **Land**
//! (stop where it is and descend to the ground) and **Return** (fly back over the start at the
//! return altitude, then land).
//!
//! A route is up to [`MAX_LEGS`] legs: goto is one, Return two, a ground station's plan of
//! waypoints ([`Route::path`]) one per waypoint and its end (hold, Land, or Return), an offboard
//! setpoint ([`Route::offboard`]) one. In a leg each axis of the chain's centre, x and z, moves on its
//! own from where the reference is (position and rate, so nothing jumps) to the leg's target, at
//! most at its speed (x at the cruise speed v_h, z at `timing.vertical_speed`, the landing descent
//! at `timing.land_speed`), each change of speed a quintic smoothstep (zero acceleration at both
//! ends, at most [`ACCEL`]). The chain stays flat: Θ^d = 0 and its rates are zero throughout. The
//! second leg begins when the first arrives (both axes at rest). Pure functions of time, like the
//! swoop's [`crate::trajectory::Trajectory`].

use crate::dynamics::Q5;
use crate::trajectory::{Phase, Reference, Start, smoothstep};

/// Largest acceleration a route's speed changes demand, per axis, m/s².
pub const ACCEL: f64 = 0.5;
/// Shortest speed change of a route, s.
const MIN_RAMP: f64 = 1.0;
/// Peak of the smoothstep's derivative, S'(½) = 15/8.
const PEAK_SLOPE: f64 = 1.875;

/// The speeds a route flies at, m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speeds {
    /// Horizontal, |ẋ^d| (the mission's cruise speed v_h).
    pub horizontal: f64,
    /// Vertical, |ż^d|, climbing or descending to a leg's altitude.
    pub vertical: f64,
    /// The landing descent, |ż^d|.
    pub land: f64,
}

/// One axis moving from (p0, v0) at t0 to p1 at rest: its speed smoothstepped from v0 to vc over
/// `ramp`, held for `cruise`, smoothstepped to 0 over `ramp`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    t0: f64,
    p0: f64,
    v0: f64,
    vc: f64,
    ramp: f64,
    cruise: f64,
    p1: f64,
}

impl Axis {
    fn new(t0: f64, p0: f64, v0: f64, p1: f64, vmax: f64) -> Self {
        let ramp = MIN_RAMP.max(PEAK_SLOPE * (v0.abs() + vmax) / ACCEL);
        // Distance = ramp v0 / 2 + vc (ramp + cruise): what is left after the first ramp's share
        // of v0 is covered at vc.
        let rest = (p1 - p0) - 0.5 * ramp * v0;
        let (vc, cruise) = if vmax > 0.0 && rest.abs() >= ramp * vmax {
            let vc = vmax.copysign(rest);
            (vc, rest / vc - ramp)
        } else {
            (rest / ramp, 0.0)
        };
        Self { t0, p0, v0, vc, ramp, cruise, p1 }
    }

    /// Braking from (p0, v0) at t0 to rest, as soon as [`ACCEL`] allows.
    fn stop(t0: f64, p0: f64, v0: f64) -> Self {
        let ramp = MIN_RAMP.max(PEAK_SLOPE * v0.abs() / ACCEL);
        Self { t0, p0, v0, vc: 0.0, ramp, cruise: 0.0, p1: p0 + 0.5 * ramp * v0 }
    }

    /// When the axis is at rest at p1, s.
    fn arrival(&self) -> f64 {
        if self.v0 == 0.0 && self.p0 == self.p1 { self.t0 } else { self.t0 + 2.0 * self.ramp + self.cruise }
    }

    /// (p, ṗ, p̈) at t.
    fn at(&self, t: f64) -> (f64, f64, f64) {
        let tau = (t - self.t0).max(0.0);
        let (r, vc, v0) = (self.ramp, self.vc, self.v0);
        let after_first = self.p0 + 0.5 * r * (v0 + vc);
        if t >= self.arrival() {
            return (self.p1, 0.0, 0.0);
        }
        if tau < r {
            let (s, ds, int) = smoothstep(tau / r);
            let dv = vc - v0;
            return (self.p0 + v0 * tau + dv * r * int, v0 + dv * s, dv * ds / r);
        }
        if tau < r + self.cruise {
            return (after_first + vc * (tau - r), vc, 0.0);
        }
        let u = tau - r - self.cruise;
        let (s, ds, int) = smoothstep(u / r);
        let cruised = after_first + vc * self.cruise;
        (cruised + vc * u - vc * r * int, vc * (1.0 - s), -vc * ds / r)
    }
}

/// A leg: both axes to its target, in its phase.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    phase: Phase,
    x: Axis,
    z: Axis,
}

impl Leg {
    fn new(phase: Phase, from: Start, to: (f64, f64), vx: f64, vz: f64) -> Self {
        Self {
            phase,
            x: Axis::new(from.t, from.x, from.xd, to.0, vx),
            z: Axis::new(from.t, from.z, from.zd, to.1, vz),
        }
    }

    fn arrival(&self) -> f64 {
        self.x.arrival().max(self.z.arrival())
    }

    /// Where the leg ends, at rest, as the start of the next.
    fn end(&self) -> Start {
        Start { t: self.arrival(), x: self.x.p1, xd: 0.0, z: self.z.p1, zd: 0.0 }
    }
}

/// Most legs of a route: [`MAX_WAYPOINTS`] waypoints and a Return's two.
pub const MAX_LEGS: usize = MAX_WAYPOINTS + 2;
/// Most waypoints of a path.
pub const MAX_WAYPOINTS: usize = 32;

/// How a path ends, after its last waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PathEnd {
    /// Hold at the last waypoint.
    Hold,
    /// Land there.
    Land,
    /// Return over `home_x` at `altitude`, m, and land.
    Return {
        /// x of the start, m.
        home_x: f64,
        /// Return altitude, m.
        altitude: f64,
    },
}

/// An offboard setpoint of the chain's centre, in its plane (PX4's SET_POSITION_TARGET_*).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setpoint {
    /// Fly to (x, z), m, and hold there.
    Position {
        /// Along the heading, m.
        x: f64,
        /// Altitude, m.
        z: f64,
    },
    /// Fly at (ẋ, ż), m/s, until the next setpoint (or the edge of the [`Bounds`]).
    Velocity {
        /// Along the heading, m/s.
        vx: f64,
        /// Up, m/s.
        vz: f64,
    },
}

/// Where a route may take the chain's centre, m: |x| ≤ `reach`, `floor` ≤ z ≤ `ceiling`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Farthest from the origin along the heading.
    pub reach: f64,
    /// Lowest altitude.
    pub floor: f64,
    /// Highest altitude.
    pub ceiling: f64,
}

/// A commanded manoeuvre's reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Route {
    legs: [Leg; MAX_LEGS],
    count: usize,
    /// The offboard setpoint it follows, if it is one.
    setpoint: Option<Setpoint>,
}

impl Route {
    /// Goto: to (x, z) from `from`, then hold there ([`Phase::Reposition`]).
    pub fn goto(from: Start, x: f64, z: f64, speeds: Speeds) -> Self {
        let leg = Leg::new(Phase::Reposition, from, (x, z), speeds.horizontal, speeds.vertical);
        Self::of(&[leg])
    }

    fn of(legs: &[Leg]) -> Self {
        let mut all = [legs[0]; MAX_LEGS];
        all[..legs.len()].copy_from_slice(legs);
        Self { legs: all, count: legs.len(), setpoint: None }
    }

    /// Hold: both axes brake to rest as soon as [`ACCEL`] allows, and stay there
    /// ([`Phase::Reposition`]).
    pub fn hold(from: Start) -> Self {
        let (x, z) = (Axis::stop(from.t, from.x, from.xd), Axis::stop(from.t, from.z, from.zd));
        Self::of(&[Leg { phase: Phase::Reposition, x, z }])
    }

    /// Offboard ([`Phase::Offboard`]): a position setpoint is a goto within `bounds` (a point
    /// beyond them is flown to their edge); a velocity setpoint flies each axis at its rate (at
    /// most `speeds`' horizontal and vertical) towards the edge of `bounds` it points at, where it
    /// stops; a zero rate brakes the axis.
    pub fn offboard(from: Start, setpoint: Setpoint, speeds: Speeds, bounds: Bounds) -> Self {
        let (lo, hi) = ((-bounds.reach, bounds.floor), (bounds.reach, bounds.ceiling));
        let axis = |p0: f64, v0: f64, v: f64, k: usize, vmax: f64| {
            if v == 0.0 {
                Axis::stop(from.t, p0, v0)
            } else {
                let edge = if v > 0.0 { [hi.0, hi.1][k] } else { [lo.0, lo.1][k] };
                Axis::new(from.t, p0, v0, edge, v.abs().min(vmax))
            }
        };
        let leg = match setpoint {
            Setpoint::Position { x, z } => {
                let to = (x.clamp(lo.0, hi.0), z.clamp(lo.1, hi.1));
                Leg::new(Phase::Offboard, from, to, speeds.horizontal, speeds.vertical)
            }
            Setpoint::Velocity { vx, vz } => Leg {
                phase: Phase::Offboard,
                x: axis(from.x, from.xd, vx, 0, speeds.horizontal),
                z: axis(from.z, from.zd, vz, 1, speeds.vertical),
            },
        };
        Self { setpoint: Some(setpoint), ..Self::of(&[leg]) }
    }

    /// The offboard setpoint the route follows, if it is one.
    pub fn setpoint(&self) -> Option<Setpoint> {
        self.setpoint
    }

    /// A ground station's plan: through each of `points` (x, z), m, in turn ([`Phase::Path`]),
    /// at rest at each, then as `end` says. At most [`MAX_WAYPOINTS`] points (more are not flown).
    pub fn path(from: Start, points: &[(f64, f64)], end: PathEnd, speeds: Speeds) -> Self {
        let first = Leg::new(Phase::Path, from, (from.x, from.z), speeds.horizontal, speeds.vertical);
        let mut route = Self { legs: [first; MAX_LEGS], count: 0, setpoint: None };
        let mut at = from;
        for &p in points.iter().take(MAX_WAYPOINTS) {
            route.push(Leg::new(Phase::Path, at, p, speeds.horizontal, speeds.vertical));
            at = route.legs[route.count - 1].end();
        }
        let tail = match end {
            PathEnd::Hold if route.count > 0 => return route,
            PathEnd::Hold => Self::goto(at, at.x, at.z, speeds),
            PathEnd::Land => Self::land(at, speeds),
            PathEnd::Return { home_x, altitude } => Self::return_to(at, home_x, altitude, speeds),
        };
        for leg in &tail.legs[..tail.count] {
            route.push(*leg);
        }
        route
    }

    fn push(&mut self, leg: Leg) {
        self.legs[self.count] = leg;
        self.count += 1;
    }

    /// Land: stop (x brakes to rest) and descend to the ground at the landing speed ([`Phase::Land`]).
    pub fn land(from: Start, speeds: Speeds) -> Self {
        let (x, z) =
            (Axis::stop(from.t, from.x, from.xd), Axis::new(from.t, from.z, from.zd, 0.0, speeds.land));
        Self::of(&[Leg { phase: Phase::Land, x, z }])
    }

    /// Return: to x = `home_x` at `altitude` ([`Phase::Return`]), then land there.
    pub fn return_to(from: Start, home_x: f64, altitude: f64, speeds: Speeds) -> Self {
        let back = Leg::new(Phase::Return, from, (home_x, altitude), speeds.horizontal, speeds.vertical);
        let end = back.end();
        let down = Leg::new(Phase::Land, end, (home_x, 0.0), speeds.horizontal, speeds.land);
        Self::of(&[back, down])
    }

    fn leg(&self, t: f64) -> &Leg {
        let legs = &self.legs[..self.count];
        legs.iter().find(|l| t < l.arrival()).unwrap_or(&legs[self.count - 1])
    }

    /// The reference at t: the chain flat, its centre on the route.
    pub fn at(&self, t: f64) -> Reference {
        let leg = self.leg(t);
        let (x, z) = (leg.x.at(t), leg.z.at(t));
        let mut q = Q5::zeros();
        let mut qd = Q5::zeros();
        let mut qdd = Q5::zeros();
        (q[0], qd[0], qdd[0]) = x;
        (q[1], qd[1], qdd[1]) = z;
        Reference { q, qd, qdd, phase: leg.phase }
    }

    /// The phase at t.
    pub fn phase(&self, t: f64) -> Phase {
        self.leg(t).phase
    }

    /// When the route begins, s.
    pub fn start_time(&self) -> f64 {
        self.legs[0].x.t0
    }

    /// When the last leg arrives (holding at its target, or on the ground), s.
    pub fn arrival(&self) -> f64 {
        self.legs[self.count - 1].arrival()
    }

    /// Where the route ends, m (x, z).
    pub fn target(&self) -> (f64, f64) {
        let last = &self.legs[self.count - 1];
        (last.x.p1, last.z.p1)
    }

    /// Whether the route ends on the ground.
    pub fn lands(&self) -> bool {
        self.legs[self.count - 1].phase == Phase::Land
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEEDS: Speeds = Speeds { horizontal: 0.25, vertical: 0.5, land: 0.3 };

    /// Central differences agree with the analytic rates, and no step jumps.
    fn check_smooth(r: &Route, t0: f64, t1: f64) {
        let h = 1e-4;
        let mut t = t0 + 2.0 * h;
        while t < t1 {
            let (a, b, now) = (r.at(t - h), r.at(t + h), r.at(t));
            for k in 0..2 {
                let qd = (b.q[k] - a.q[k]) / (2.0 * h);
                let qdd = (b.qd[k] - a.qd[k]) / (2.0 * h);
                assert!((qd - now.qd[k]).abs() < 1e-5, "q̇{k} at {t}: {qd} vs {}", now.qd[k]);
                assert!((qdd - now.qdd[k]).abs() < 1e-4, "q̈{k} at {t}: {qdd} vs {}", now.qdd[k]);
                assert!(now.qdd[k].abs() <= ACCEL + 1e-9, "q̈{k} = {} at {t}", now.qdd[k]);
            }
            assert_eq!(now.q.fixed_rows::<3>(2).amax(), 0.0, "the chain stays flat");
            t += 0.113;
        }
    }

    #[test]
    fn a_goto_starts_from_the_reference_moves_at_the_speeds_and_holds_at_the_target() {
        let from = Start { t: 10.0, x: 2.0, xd: 0.25, z: 7.0, zd: 0.0 };
        let r = Route::goto(from, 12.0, 20.0, SPEEDS);
        let first = r.at(10.0);
        assert_eq!((first.q[0], first.qd[0], first.q[1], first.qd[1]), (2.0, 0.25, 7.0, 0.0));
        check_smooth(&r, 10.0, r.arrival() + 5.0);
        let mid = r.at(30.0);
        assert!((mid.qd[0] - 0.25).abs() < 1e-12 && (mid.qd[1] - 0.5).abs() < 1e-12, "{mid:?}");
        // 10 m at 0.25 m/s, already cruising: 40 s, and half the braking ramp (1.875 s) more.
        assert!((r.arrival() - 10.0 - 40.9375).abs() < 1e-9, "{}", r.arrival());
        let held = r.at(r.arrival() + 100.0);
        assert_eq!((held.q[0], held.q[1], held.qd[0], held.qd[1]), (12.0, 20.0, 0.0, 0.0));
        assert_eq!(r.phase(11.0), Phase::Reposition);
        assert!(!r.lands());
    }

    #[test]
    fn a_short_goto_and_one_behind_the_chain_turn_back_smoothly() {
        let from = Start { t: 0.0, x: 0.0, xd: 0.25, z: 7.0, zd: 0.3 };
        for x in [0.1, -3.0] {
            let r = Route::goto(from, x, 7.0, SPEEDS);
            check_smooth(&r, 0.0, r.arrival() + 1.0);
            assert!((r.at(r.arrival()).q[0] - x).abs() < 1e-12);
            assert!(r.at(r.arrival() - 0.5).qd[0].abs() <= 0.25 + 1e-12);
        }
    }

    #[test]
    fn land_brakes_and_descends_to_the_ground() {
        let from = Start { t: 5.0, x: 3.0, xd: 0.25, z: 7.0, zd: 0.0 };
        let r = Route::land(from, SPEEDS);
        check_smooth(&r, 5.0, r.arrival() + 1.0);
        assert!(r.lands());
        let end = r.at(r.arrival());
        assert_eq!((end.q[1], end.qd[0], end.qd[1]), (0.0, 0.0, 0.0));
        assert!(end.q[0] > 3.0 && end.q[0] < 3.5, "stops ahead: {}", end.q[0]);
        assert!(r.at(20.0).qd[1] >= -0.3 - 1e-12);
    }

    #[test]
    fn a_path_passes_each_waypoint_at_rest_then_ends_as_asked() {
        let from = Start { t: 0.0, x: 0.0, xd: 0.0, z: 0.0, zd: 0.0 };
        let points = [(0.0, 5.0), (4.0, 6.0), (8.0, 5.0)];
        let r = Route::path(from, &points, PathEnd::Return { home_x: 0.0, altitude: 5.0 }, SPEEDS);
        check_smooth(&r, 0.0, r.arrival() + 1.0);
        assert_eq!(r.count, 5, "three waypoints, Return's two legs");
        for (k, p) in points.iter().enumerate() {
            let at = r.at(r.legs[k].arrival());
            assert_eq!((at.q[0], at.q[1], at.qd[0], at.qd[1]), (p.0, p.1, 0.0, 0.0), "waypoint {k}");
            assert_eq!(r.phase(r.legs[k].arrival() - 0.01), Phase::Path);
        }
        assert!(r.lands() && r.target() == (0.0, 0.0));
        let held = Route::path(from, &points, PathEnd::Hold, SPEEDS);
        assert_eq!((held.count, held.target()), (3, (8.0, 5.0)));
        let many = [(1.0, 5.0); MAX_WAYPOINTS + 5];
        assert_eq!(Route::path(from, &many, PathEnd::Land, SPEEDS).count, MAX_WAYPOINTS + 1, "bounded");
    }

    #[test]
    fn offboard_setpoints_fly_within_the_bounds_and_hold_brakes() {
        let from = Start { t: 0.0, x: 1.0, xd: 0.2, z: 5.0, zd: 0.0 };
        let bounds = Bounds { reach: 50.0, floor: 2.0, ceiling: 100.0 };
        let low = Route::offboard(from, Setpoint::Position { x: 3.0, z: -4.0 }, SPEEDS, bounds);
        check_smooth(&low, 0.0, low.arrival() + 1.0);
        assert_eq!((low.target(), low.phase(1.0)), ((3.0, 2.0), Phase::Offboard), "to the floor, not below");
        let sp = Setpoint::Velocity { vx: -1.0, vz: -0.2 };
        let v = Route::offboard(from, sp, SPEEDS, bounds);
        check_smooth(&v, 0.0, v.arrival() + 1.0);
        assert_eq!(v.setpoint(), Some(sp));
        let cruising = v.at(10.0);
        assert!((cruising.qd[0] + 0.25).abs() < 1e-12, "at most the horizontal speed: {cruising:?}");
        assert!((cruising.qd[1] + 0.2).abs() < 1e-12, "{cruising:?}");
        assert_eq!(v.at(30.0).qd[1], 0.0, "at the floor by then");
        assert_eq!(v.target(), (-50.0, 2.0), "it stops at the edges");
        let h = Route::hold(from);
        check_smooth(&h, 0.0, h.arrival() + 1.0);
        let held = h.at(h.arrival());
        assert_eq!((held.qd[0], held.qd[1], held.q[1]), (0.0, 0.0, 5.0));
        assert!(held.q[0] > 1.0 && held.q[0] < 1.5 && h.setpoint().is_none(), "{held:?}");
    }

    #[test]
    fn return_flies_home_at_the_altitude_then_lands() {
        let from = Start { t: 0.0, x: 14.0, xd: 0.25, z: 7.0, zd: 0.0 };
        let r = Route::return_to(from, 0.0, 10.0, SPEEDS);
        check_smooth(&r, 0.0, r.arrival() + 1.0);
        assert_eq!(r.phase(1.0), Phase::Return);
        assert_eq!(r.phase(r.arrival() - 0.1), Phase::Land);
        let over_home = r.legs[0].arrival();
        let at = r.at(over_home);
        assert_eq!((at.q[0], at.q[1]), (0.0, 10.0));
        assert_eq!(r.target(), (0.0, 0.0));
    }
}
