//! The avian-inspired reference trajectory of §IV (eq 18) with the reading of ERRATA §10, and a
//! `smooth` variant without the jumps.
//!
//! Phases (Table II): **reach** A_z and v_h; **swoop** (the dip and the picking); **stabilise** at A_z.
//!
//! - `paper`: x^d = x_s + v_h (t − t_s) (speed reached instantly); z^d climbs from z_s to A_z with a
//!   quintic over `climb_time` (the paper gives no phase-1 profile; ERRATA §10 uses 20 s) from the
//!   ground, and over the same share of it as of A_z is left to climb from z_s (at least
//!   [`MIN_CLIMB`]) when a re-plan starts in the air, so a new speed or object does not make the
//!   chain climb anew; in the swoop
//!   window z^d = A_z + A cos(π (t − t_0)/t_g) with A = A_z − (l_p + z_o) and t_0 = t_grasp − t_g, so the
//!   dip lasts t_g and its bottom (hook 2 at z_o) is reached where x^d = x_o (reading iv).
//!   Θ_2^d = atan(A (π/t_g) sin(π (t − t_0)/t_g)) = atan(−ż^d), Θ_1,3^d = Θ_2^d ± (π − 2 atan(2A/l_l)) as
//!   printed, inside the window only: Θ^d and ż^d jump at both window edges.
//! - `smooth`: the speed ramps from the start speed to v_h with a quintic smoothstep over `ramp_time`;
//!   the dip is z^d = A_z − A sin⁴(π τ), τ = (t − t_start)/t_g ∈ [0, 1], whose first three derivatives
//!   vanish at both edges; Θ_2^d = atan(−ż^d) and the U-shape offset is scaled by sin⁴(π τ) too. No
//!   reference or rate jumps anywhere, so no impulsive demands at the phase boundaries.

pub use mluas_protocol::{Phase, TrajectoryKind};

use crate::dynamics::Q5;

/// The reference at one instant: q^d, q̇^d, q̈^d over [x, z, Θ1, Θ2, Θ3].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// q^d: m and rad.
    pub q: Q5,
    /// q̇^d.
    pub qd: Q5,
    /// q̈^d.
    pub qdd: Q5,
    /// The phase this instant belongs to.
    pub phase: Phase,
}

/// Where the reference starts: the time and the reference's own x, ẋ, z, ż then, so that a new
/// mission continues the previous reference without a jump.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Start {
    /// t_s, s.
    pub t: f64,
    /// x_s, m.
    pub x: f64,
    /// ẋ_s, m/s.
    pub xd: f64,
    /// z_s, m.
    pub z: f64,
    /// ż_s, m/s.
    pub zd: f64,
}

/// Shape parameters of a trajectory (resolved from a mission and the plant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySpec {
    /// Variant.
    pub kind: TrajectoryKind,
    /// x_o: object (hook 2's) x, m.
    pub x_o: f64,
    /// z_o: object height, m.
    pub z_o: f64,
    /// v_h: cruise speed, m/s.
    pub v_h: f64,
    /// A_z: cruise altitude of the chain centre, m.
    pub a_z: f64,
    /// t_g: dip duration, s (ERRATA §10).
    pub t_g: f64,
    /// Duration of the phase-1 climb to A_z, s.
    pub climb_time: f64,
    /// Duration of the speed ramp (`smooth` only), s.
    pub ramp_time: f64,
    /// l_p of the middle pendulum, m: hook 2 is at z^d − l_p.
    pub l_p: f64,
    /// l_l, m (for the U-shape offset of Θ_1,3^d).
    pub l_l: f64,
}

/// Shortest climb of a re-plan, s.
pub const MIN_CLIMB: f64 = 1.0;

/// A planned reference: pure function of time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trajectory {
    spec: TrajectorySpec,
    start: Start,
    climb: Quintic,
    climb_duration: f64,
    ramp: f64,
    t_grasp: f64,
}

/// A scalar with its first three time derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Jet {
    v: f64,
    d1: f64,
    d2: f64,
    d3: f64,
}

/// A quintic p(τ) between two (position, velocity, acceleration) states over a duration.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Quintic {
    c: [f64; 6],
    duration: f64,
}

impl Quintic {
    fn new(p0: f64, v0: f64, p1: f64, duration: f64) -> Self {
        let t = duration;
        let h = p1 - p0;
        // Rest at the end, zero acceleration at both ends.
        let c3 = (20.0 * h - 12.0 * v0 * t) / (2.0 * t.powi(3));
        let c4 = (-30.0 * h + 16.0 * v0 * t) / (2.0 * t.powi(4));
        let c5 = (12.0 * h - 6.0 * v0 * t) / (2.0 * t.powi(5));
        Self { c: [p0, v0, 0.0, c3, c4, c5], duration }
    }

    fn eval(&self, t: f64) -> Jet {
        if t >= self.duration {
            return Jet { v: self.eval_poly(self.duration).v, ..Jet::default() };
        }
        self.eval_poly(t.max(0.0))
    }

    fn eval_poly(&self, t: f64) -> Jet {
        let c = &self.c;
        Jet {
            v: c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5])))),
            d1: c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5]))),
            d2: 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5])),
            d3: 6.0 * c[3] + t * (24.0 * c[4] + t * 60.0 * c[5]),
        }
    }
}

/// Quintic smoothstep S(τ) = 10τ³ − 15τ⁴ + 6τ⁵, S' and its integral ∫₀^τ S, for τ clamped to [0, 1].
pub(crate) fn smoothstep(tau: f64) -> (f64, f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let s = t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
    let ds = 30.0 * t * t * (1.0 - t) * (1.0 - t);
    let integral = t.powi(4) * (2.5 + t * (-3.0 + t));
    (s, ds, integral)
}

/// atan of a jet (first two derivatives).
fn atan_jet(x: Jet) -> Jet {
    let k = 1.0 / (1.0 + x.v * x.v);
    Jet { v: x.v.atan(), d1: x.d1 * k, d2: x.d2 * k - 2.0 * x.v * x.d1 * x.d1 * k * k, d3: 0.0 }
}

impl Trajectory {
    /// Plans the reference from `start`.
    pub fn new(spec: TrajectorySpec, start: Start) -> Self {
        let ramp = match spec.kind {
            TrajectoryKind::Paper => 0.0,
            TrajectoryKind::Smooth => spec.ramp_time,
        };
        let share = ((spec.a_z - start.z).abs() / spec.a_z).min(1.0);
        let climb_duration = (spec.climb_time * share).max(MIN_CLIMB.min(spec.climb_time));
        let climb = Quintic::new(start.z, start.zd, spec.a_z, climb_duration);
        let mut tr = Self { spec, start, climb, climb_duration, ramp, t_grasp: 0.0 };
        // x at the end of the ramp, then cruise at v_h: solve x^d(t_grasp) = x_o.
        let (t_cruise, x_cruise) = tr.cruise_start();
        tr.t_grasp = t_cruise + (spec.x_o - x_cruise) / spec.v_h;
        tr
    }

    /// Where and when the reference starts.
    pub fn start(&self) -> Start {
        self.start
    }

    /// The shape parameters.
    pub fn spec(&self) -> &TrajectorySpec {
        &self.spec
    }
    /// When hook 2 is planned to be at the object (bottom of the dip), s.
    pub fn grasp_time(&self) -> f64 {
        self.t_grasp
    }
    /// Start and end of the swoop window, s.
    pub fn swoop_window(&self) -> (f64, f64) {
        (self.t_grasp - 0.5 * self.spec.t_g, self.t_grasp + 0.5 * self.spec.t_g)
    }
    /// Where the cruise at v_h begins: (time s, x^d m), after the speed ramp; from there
    /// x^d(t) = x + v_h (t − time).
    pub fn cruise_start(&self) -> (f64, f64) {
        let s = &self.start;
        (s.t + self.ramp, s.x + self.ramp * 0.5 * (s.xd + self.spec.v_h))
    }
    /// Earliest time the swoop may begin: after the climb and the speed ramp.
    pub fn earliest_swoop(&self) -> f64 {
        self.start.t + self.climb_duration.max(self.ramp)
    }

    /// How long the climb to A_z lasts, s: `climb_time` from the ground, its share of what is
    /// left to climb from the start's z in the air.
    pub fn climb_duration(&self) -> f64 {
        self.climb_duration
    }
    /// A = A_z − (l_p + z_o): depth of the dip, m.
    pub fn dip_depth(&self) -> f64 {
        self.spec.a_z - (self.spec.l_p + self.spec.z_o)
    }

    /// The largest |z̈^d| of the dip, m/s²: A (π/t_g)² for `paper` (a cosine), 4 A (π/t_g)² for
    /// `smooth` (sin⁴'s second derivative peaks at 4 ω²).
    pub fn peak_dip_accel(&self) -> f64 {
        let w = std::f64::consts::PI / self.spec.t_g;
        self.dip_shape() * self.dip_depth().abs() * w * w
    }

    /// The shortest dip whose |z̈^d| stays within `max_accel`, s.
    pub fn shortest_dip(&self, max_accel: f64) -> f64 {
        std::f64::consts::PI * (self.dip_shape() * self.dip_depth().abs() / max_accel).sqrt()
    }

    fn dip_shape(&self) -> f64 {
        match self.spec.kind {
            TrajectoryKind::Paper => 1.0,
            TrajectoryKind::Smooth => 4.0,
        }
    }

    /// The phase at time t.
    pub fn phase(&self, t: f64) -> Phase {
        let (t1, t2) = self.swoop_window();
        if t < t1 {
            Phase::Reach
        } else if t < t2 {
            Phase::Swoop
        } else {
            Phase::Stabilise
        }
    }

    fn x(&self, t: f64) -> Jet {
        let s = &self.start;
        let dt = (t - s.t).max(0.0);
        if self.ramp > 0.0 && dt < self.ramp {
            let (st, ds, int) = smoothstep(dt / self.ramp);
            let dv = self.spec.v_h - s.xd;
            return Jet {
                v: s.x + s.xd * dt + dv * self.ramp * int,
                d1: s.xd + dv * st,
                d2: dv * ds / self.ramp,
                d3: 0.0,
            };
        }
        let x_after = s.x + self.ramp * 0.5 * (s.xd + self.spec.v_h);
        Jet { v: x_after + self.spec.v_h * (dt - self.ramp), d1: self.spec.v_h, ..Jet::default() }
    }

    /// z^d in the swoop window, and the window weight w ∈ [0, 1] of the U-shape offset.
    fn dip(&self, t: f64) -> (Jet, Jet) {
        let (a, tg, az) = (self.dip_depth(), self.spec.t_g, self.spec.a_z);
        let (t1, _) = self.swoop_window();
        match self.spec.kind {
            TrajectoryKind::Paper => {
                let w = std::f64::consts::PI / tg;
                let (s, c) = (w * (t - (self.t_grasp - tg))).sin_cos();
                let z = Jet { v: az + a * c, d1: -a * w * s, d2: -a * w * w * c, d3: a * w.powi(3) * s };
                (z, Jet { v: 1.0, ..Jet::default() })
            }
            TrajectoryKind::Smooth => {
                let w = std::f64::consts::PI / tg;
                let (s, c) = (w * (t - t1)).sin_cos();
                let f = Jet {
                    v: s.powi(4),
                    d1: 4.0 * s.powi(3) * c * w,
                    d2: (12.0 * s * s * c * c - 4.0 * s.powi(4)) * w * w,
                    d3: (24.0 * s * c.powi(3) - 40.0 * s.powi(3) * c) * w.powi(3),
                };
                let z = Jet { v: az - a * f.v, d1: -a * f.d1, d2: -a * f.d2, d3: -a * f.d3 };
                (z, f)
            }
        }
    }

    /// The reference at time t.
    pub fn at(&self, t: f64) -> Reference {
        let phase = self.phase(t);
        let x = self.x(t);
        let mut q = Q5::zeros();
        let mut qd = Q5::zeros();
        let mut qdd = Q5::zeros();
        (q[0], qd[0], qdd[0]) = (x.v, x.d1, x.d2);
        let z = match phase {
            Phase::Reach => self.climb.eval(t - self.start.t),
            Phase::Swoop => self.dip(t).0,
            // A trajectory's phase is one of its own three.
            _ => Jet { v: self.spec.a_z, ..Jet::default() },
        };
        (q[1], qd[1], qdd[1]) = (z.v, z.d1, z.d2);
        if phase == Phase::Swoop {
            let (z, wj) = self.dip(t);
            // Θ_2^d = atan(−ż^d) (ERRATA §10: the printed form, not the path tangent).
            let th2 = atan_jet(Jet { v: -z.d1, d1: -z.d2, d2: -z.d3, d3: 0.0 });
            // Θ_1,3^d = Θ_2^d ± (π − 2 atan(2A/l_l)), weighted by the window (1 for `paper`).
            let offset = std::f64::consts::PI - 2.0 * (2.0 * self.dip_depth() / self.spec.l_l).atan();
            for (k, sign) in [(2usize, 1.0), (3, 0.0), (4, -1.0)] {
                q[k] = th2.v + sign * offset * wj.v;
                qd[k] = th2.d1 + sign * offset * wj.d1;
                qdd[k] = th2.d2 + sign * offset * wj.d2;
            }
        }
        Reference { q, qd, qdd, phase }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(kind: TrajectoryKind) -> TrajectorySpec {
        TrajectorySpec {
            kind,
            x_o: 12.5,
            z_o: 0.5,
            v_h: 0.25,
            a_z: 7.0,
            t_g: 40.0,
            climb_time: 20.0,
            ramp_time: 10.0,
            l_p: 0.5,
            l_l: 1.0,
        }
    }

    #[test]
    fn paper_reading_iv_reproduces_the_errata_table() {
        let tr = Trajectory::new(spec(TrajectoryKind::Paper), Start::default());
        assert_eq!(tr.swoop_window(), (30.0, 70.0));
        for (t, z) in [(30.0, 7.0), (50.0, 1.0), (69.999999, 7.0)] {
            assert!((tr.at(t).q[1] - z).abs() < 1e-5, "z({t})");
        }
        assert!((tr.at(50.0).q[0] - 12.5).abs() < 1e-12);
        // Θ^d just inside the window: (0.607, 0.440, 0.274) rad (ERRATA §10), and 0 outside.
        let r = tr.at(30.0);
        for (k, want) in [(2, 0.607), (3, 0.440), (4, 0.274)] {
            assert!((r.q[k] - want).abs() < 1e-3, "Θ{} = {}", k - 1, r.q[k]);
        }
        assert_eq!(tr.at(29.999).q[3], 0.0);
        assert_eq!(tr.phase(29.999), Phase::Reach);
        assert_eq!(tr.phase(70.0), Phase::Stabilise);
    }

    /// Central differences of the reference agree with its analytic rates.
    fn check_rates(tr: &Trajectory, t0: f64, t1: f64) {
        let h = 1e-4;
        let mut t = t0;
        while t < t1 {
            let (a, b, r) = (tr.at(t - h), tr.at(t + h), tr.at(t));
            for k in 0..5 {
                let qd = (b.q[k] - a.q[k]) / (2.0 * h);
                let qdd = (b.qd[k] - a.qd[k]) / (2.0 * h);
                assert!((qd - r.qd[k]).abs() < 1e-6, "q̇{k} at {t}: {qd} vs {}", r.qd[k]);
                assert!((qdd - r.qdd[k]).abs() < 1e-6, "q̈{k} at {t}: {qdd} vs {}", r.qdd[k]);
            }
            t += 0.37;
        }
    }

    #[test]
    fn rates_are_the_derivatives_of_the_reference() {
        let paper = Trajectory::new(spec(TrajectoryKind::Paper), Start::default());
        check_rates(&paper, 0.5, 29.5);
        check_rates(&paper, 30.5, 69.5);
        let smooth = Trajectory::new(spec(TrajectoryKind::Smooth), Start::default());
        check_rates(&smooth, 0.5, 99.5);
    }

    #[test]
    fn smooth_has_no_jumps_and_still_grasps_at_the_object() {
        let tr = Trajectory::new(spec(TrajectoryKind::Smooth), Start::default());
        assert!((tr.at(tr.grasp_time()).q[0] - 12.5).abs() < 1e-12);
        assert!((tr.at(tr.grasp_time()).q[1] - 1.0).abs() < 1e-12);
        let (t1, t2) = tr.swoop_window();
        for edge in [t1, t2] {
            let (a, b) = (tr.at(edge - 1e-9), tr.at(edge + 1e-9));
            assert!((a.q - b.q).amax() < 1e-6 && (a.qd - b.qd).amax() < 1e-6, "jump at {edge}");
        }
        // Starts from rest: no velocity jump at t = 0 either.
        assert_eq!(tr.at(0.0).qd, Q5::zeros());
    }
}
