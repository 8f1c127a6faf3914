//! Kinematics of the chain, eqs (1)–(3): where each of the ten bodies is, how fast it moves and its
//! Jacobian with respect to the generalized coordinates.
//!
//! Conventions (ERRATA, top): z up; link j points along d(Θ_j) = [cos Θ_j, −sin Θ_j], so Θ is
//! clockwise-positive; pendulum j points along e(β_j) = −[sin β_j, cos β_j], β measured clockwise
//! from the downward vertical. ξ = (x, z) is the centre of link 2.
//!
//! Every body position has the same form
//! `r_b = ξ + Σ_k a_bk d(Θ_k) + l_pj e(β_j)` (the last term for payloads only), with constant
//! coefficients a_bk. Eq (1)'s index formulas (Q_k, D_k, V_k, E_k; ERRATA §1) reduce to the table in
//! [`BODIES`]. This one representation serves positions, velocities, Jacobians and the mass-weighted
//! sums the dynamics precomputes.

use nalgebra::{SMatrix, SVector, Vector2};

/// Number of generalized coordinates q = [x, z, Θ1, Θ2, Θ3, β1, β2, β3].
pub const NQ: usize = 8;
/// Index of x in q.
pub const IX: usize = 0;
/// Index of z in q.
pub const IZ: usize = 1;
/// Index of Θ1 in q (Θ_j at `ITHETA + j`).
pub const ITHETA: usize = 2;
/// Index of β1 in q (β_j at `IBETA + j`).
pub const IBETA: usize = 5;

/// Generalized coordinates or rates.
pub type Q = SVector<f64, NQ>;
/// A point in the vertical plane, (x, z) in m.
pub type Point = Vector2<f64>;

/// What a body is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyKind {
    /// MAV i (0-based), at a joint or an end of the chain.
    Rotor(usize),
    /// Centre of link j (0-based).
    Link(usize),
    /// Payload hanging from the centre of link j (0-based) on pendulum j.
    Payload(usize),
}

/// A body of the chain: its kind and its coefficients on d(Θ_1..3), in units of l_l.
#[derive(Debug, Clone, Copy)]
pub struct Body {
    /// Which body this is.
    pub kind: BodyKind,
    /// a_bk / l_l: coefficient of d(Θ_k) in the body's position (eqs 1–2).
    pub a: [f64; 3],
}

/// The ten bodies: rotors 1–4 (eq 1), link centres 1–3 (eq 2), payloads 1–3 (eq 3).
pub const BODIES: [Body; 10] = [
    body(BodyKind::Rotor(0), [-1.0, -0.5, 0.0]),
    body(BodyKind::Rotor(1), [0.0, -0.5, 0.0]),
    body(BodyKind::Rotor(2), [0.0, 0.5, 0.0]),
    body(BodyKind::Rotor(3), [0.0, 0.5, 1.0]),
    body(BodyKind::Link(0), [-0.5, -0.5, 0.0]),
    body(BodyKind::Link(1), [0.0, 0.0, 0.0]),
    body(BodyKind::Link(2), [0.0, 0.5, 0.5]),
    body(BodyKind::Payload(0), [-0.5, -0.5, 0.0]),
    body(BodyKind::Payload(1), [0.0, 0.0, 0.0]),
    body(BodyKind::Payload(2), [0.0, 0.5, 0.5]),
];

/// Index in [`BODIES`] of payload 1 (payload j at `FIRST_PAYLOAD + j`).
pub const FIRST_PAYLOAD: usize = 7;

/// The coefficients a_bk / l_l of [`BODIES`], body by body.
pub const BODY_COEFFICIENTS: [[f64; 3]; 10] = {
    let mut a = [[0.0; 3]; 10];
    let mut n = 0;
    while n < BODIES.len() {
        a[n] = BODIES[n].a;
        n += 1;
    }
    a
};

const fn body(kind: BodyKind, a: [f64; 3]) -> Body {
    Body { kind, a }
}

/// The rotor bodies, in order 1–4.
pub fn rotor(i: usize) -> &'static Body {
    &BODIES[i]
}
/// The link-centre bodies, in order 1–3.
pub fn link(j: usize) -> &'static Body {
    &BODIES[4 + j]
}
/// The payload bodies, in order 1–3.
pub fn payload(j: usize) -> &'static Body {
    &BODIES[FIRST_PAYLOAD + j]
}

/// d(Θ) = [cos Θ, −sin Θ]: the unit vector along a link.
#[inline]
pub fn link_dir(theta: f64) -> Point {
    Point::new(theta.cos(), -theta.sin())
}
/// ∂d/∂Θ = [−sin Θ, −cos Θ].
#[inline]
pub fn link_dir_rate(theta: f64) -> Point {
    Point::new(-theta.sin(), -theta.cos())
}
/// e(β) = −[sin β, cos β]: the unit vector from a link centre to its payload.
#[inline]
pub fn pendulum_dir(beta: f64) -> Point {
    Point::new(-beta.sin(), -beta.cos())
}
/// ∂e/∂β = [−cos β, sin β].
#[inline]
pub fn pendulum_dir_rate(beta: f64) -> Point {
    Point::new(-beta.cos(), beta.sin())
}

/// Sines and cosines of the ten angles one evaluation of the plant needs: the links' Θ_k, the
/// pendulums' β_j and the MAVs' attitudes θ_i. Computed once per state and shared by the positions,
/// the mass matrix, the bias, the Jacobians of thrust and drag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trig {
    /// sin Θ_k.
    pub st: [f64; 3],
    /// cos Θ_k.
    pub ct: [f64; 3],
    /// sin β_j.
    pub sb: [f64; 3],
    /// cos β_j.
    pub cb: [f64; 3],
    /// sin θ_i (MAV attitude).
    pub sa: [f64; 4],
    /// cos θ_i.
    pub ca: [f64; 4],
}

/// Largest angle step |δ| that [`Trig::advanced`] takes by the angle-sum formulas, rad. Below it the
/// series of sin δ (to δ⁷) and cos δ (to δ⁶) are exact to rounding (their first omitted terms,
/// δ⁹/9! and δ⁸/8!, are below 2e-18 of sin δ and 2e-17 of cos δ); above it the sines and
/// cosines are evaluated afresh.
pub const SMALL_ANGLE: f64 = 0.03;

/// (sin, cos) of θ + δ from (s, c) = (sin θ, cos θ), with `at` = θ + δ as the state holds it.
#[inline]
fn rotate(s: f64, c: f64, delta: f64, at: f64) -> (f64, f64) {
    if delta.abs() > SMALL_ANGLE || delta.is_nan() {
        return at.sin_cos();
    }
    // Horner forms of δ − δ³/3! + δ⁵/5! − δ⁷/7! and 1 − δ²/2! + δ⁴/4! − δ⁶/6!.
    let d2 = delta * delta;
    let sd = delta * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))));
    let cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)));
    (s * cd + c * sd, c * cd - s * sd)
}

impl Trig {
    /// The sines and cosines at coordinates `q` and MAV attitudes `attitude`.
    pub fn new(q: &Q, attitude: &[f64; 4]) -> Self {
        let mut t =
            Trig { st: [0.0; 3], ct: [0.0; 3], sb: [0.0; 3], cb: [0.0; 3], sa: [0.0; 4], ca: [0.0; 4] };
        for k in 0..3 {
            (t.st[k], t.ct[k]) = q[ITHETA + k].sin_cos();
            (t.sb[k], t.cb[k]) = q[IBETA + k].sin_cos();
        }
        for (i, theta) in attitude.iter().enumerate() {
            (t.sa[i], t.ca[i]) = theta.sin_cos();
        }
        t
    }

    /// The same at angles advanced by h·rate: `q` and `attitude` are the advanced coordinates,
    /// `dq` and `dattitude` the rates. Small steps (|δ| ≤ [`SMALL_ANGLE`]) rotate these sines and
    /// cosines by the angle-sum formulas; larger ones are evaluated afresh. An RK4 stage is such a
    /// step from the step's start, so a step evaluates its sines and cosines once, not four times.
    #[inline]
    pub fn advanced(&self, q: &Q, attitude: &[f64; 4], h: f64, dq: &Q, dattitude: &[f64; 4]) -> Self {
        let mut t = *self;
        for k in 0..3 {
            let (it, ib) = (ITHETA + k, IBETA + k);
            (t.st[k], t.ct[k]) = rotate(self.st[k], self.ct[k], h * dq[it], q[it]);
            (t.sb[k], t.cb[k]) = rotate(self.sb[k], self.cb[k], h * dq[ib], q[ib]);
        }
        for i in 0..4 {
            (t.sa[i], t.ca[i]) = rotate(self.sa[i], self.ca[i], h * dattitude[i], attitude[i]);
        }
        t
    }

    /// d(Θ_k) = [cos Θ_k, −sin Θ_k].
    pub fn link_dir(&self, k: usize) -> Point {
        Point::new(self.ct[k], -self.st[k])
    }
    /// ∂d/∂Θ at Θ_k: [−sin Θ_k, −cos Θ_k].
    pub fn link_dir_rate(&self, k: usize) -> Point {
        Point::new(-self.st[k], -self.ct[k])
    }
    /// e(β_j) = −[sin β_j, cos β_j].
    pub fn pendulum_dir(&self, j: usize) -> Point {
        Point::new(-self.sb[j], -self.cb[j])
    }
    /// ∂e/∂β at β_j: [−cos β_j, sin β_j].
    pub fn pendulum_dir_rate(&self, j: usize) -> Point {
        Point::new(-self.cb[j], self.sb[j])
    }
    /// cos(Θ_k − Θ_l)
    pub fn c_tt(&self, k: usize, l: usize) -> f64 {
        self.ct[k] * self.ct[l] + self.st[k] * self.st[l]
    }
    /// sin(Θ_k − Θ_l)
    pub fn s_tt(&self, k: usize, l: usize) -> f64 {
        self.st[k] * self.ct[l] - self.ct[k] * self.st[l]
    }
    /// cos(Θ_k − β_j)
    pub fn c_tb(&self, k: usize, j: usize) -> f64 {
        self.ct[k] * self.cb[j] + self.st[k] * self.sb[j]
    }
    /// sin(Θ_k − β_j)
    pub fn s_tb(&self, k: usize, j: usize) -> f64 {
        self.st[k] * self.cb[j] - self.ct[k] * self.sb[j]
    }
}

/// Every body's position at `q`, in the order of [`BODIES`], each exactly as
/// [`Body::position`] gives it, with the six directions d(Θ_k), e(β_j) evaluated once.
pub fn positions(q: &Q, l_l: f64, l_p: &[f64; 3]) -> [Point; 10] {
    let d: [Point; 3] = core::array::from_fn(|k| link_dir(q[ITHETA + k]));
    let e: [Point; 3] = core::array::from_fn(|j| pendulum_dir(q[IBETA + j]));
    positions_along(q, &d, &e, l_l, l_p)
}

/// Every body's position at `q` from the sines and cosines `trig` of its angles.
pub fn positions_with(q: &Q, trig: &Trig, l_l: f64, l_p: &[f64; 3]) -> [Point; 10] {
    let d: [Point; 3] = core::array::from_fn(|k| trig.link_dir(k));
    let e: [Point; 3] = core::array::from_fn(|j| trig.pendulum_dir(j));
    positions_along(q, &d, &e, l_l, l_p)
}

fn positions_along(q: &Q, d: &[Point; 3], e: &[Point; 3], l_l: f64, l_p: &[f64; 3]) -> [Point; 10] {
    core::array::from_fn(|n| {
        let body = &BODIES[n];
        let mut r = Point::new(q[IX], q[IZ]);
        for (a, dk) in body.a.iter().zip(d) {
            r += a * l_l * dk;
        }
        if let Some(j) = body.hook() {
            r += l_p[j] * e[j];
        }
        r
    })
}

impl Body {
    /// The pendulum this body hangs on, if it is a payload.
    pub fn hook(&self) -> Option<usize> {
        match self.kind {
            BodyKind::Payload(j) => Some(j),
            _ => None,
        }
    }

    /// Position r_b(q), m (eqs 1–3). `l_l` is the link length and `l_p` the pendulum lengths.
    pub fn position(&self, q: &Q, l_l: f64, l_p: &[f64; 3]) -> Point {
        let mut r = Point::new(q[IX], q[IZ]);
        for k in 0..3 {
            r += self.a[k] * l_l * link_dir(q[ITHETA + k]);
        }
        if let Some(j) = self.hook() {
            r += l_p[j] * pendulum_dir(q[IBETA + j]);
        }
        r
    }

    /// Jacobian ∂r_b/∂q (2×8), so that the body's velocity is J q̇.
    pub fn jacobian(&self, q: &Q, l_l: f64, l_p: &[f64; 3]) -> SMatrix<f64, 2, NQ> {
        let mut j = SMatrix::<f64, 2, NQ>::zeros();
        j[(0, IX)] = 1.0;
        j[(1, IZ)] = 1.0;
        for k in 0..3 {
            j.set_column(ITHETA + k, &(self.a[k] * l_l * link_dir_rate(q[ITHETA + k])));
        }
        if let Some(h) = self.hook() {
            j.set_column(IBETA + h, &(l_p[h] * pendulum_dir_rate(q[IBETA + h])));
        }
        j
    }

    /// Velocity ṙ_b = J(q) q̇, m/s.
    pub fn velocity(&self, q: &Q, qd: &Q, l_l: f64, l_p: &[f64; 3]) -> Point {
        self.jacobian(q, l_l, l_p) * qd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_chain_lies_along_x_with_its_hooks_hanging_below_the_link_centres() {
        let (l_l, l_p) = (1.0, [0.5; 3]);
        let q = Q::zeros();
        let at = positions(&q, l_l, &l_p);
        // Rotors at the joints and ends, spaced by l_l; link centres between them; hooks l_p below.
        for i in 1..4 {
            assert!(((at[i] - at[i - 1]).norm() - l_l).abs() < 1e-12, "rotors {i}");
        }
        for j in 0..3 {
            let centre = (at[j] + at[j + 1]) / 2.0;
            assert!((at[4 + j] - centre).norm() < 1e-12, "link {j}");
            assert!((at[FIRST_PAYLOAD + j] - (centre - Point::new(0.0, l_p[j]))).norm() < 1e-12, "hook {j}");
        }
        assert_eq!(link_dir(0.0), Point::new(1.0, 0.0));
        assert!(
            (link_dir(std::f64::consts::FRAC_PI_2) - Point::new(0.0, -1.0)).norm() < 1e-12,
            "clockwise-positive"
        );
    }

    #[test]
    fn the_trigonometry_of_a_step_matches_sin_and_cos_and_advances_exactly() {
        let q = Q::from_fn(|r, _| 0.1 * r as f64 - 0.2);
        let t = Trig::new(&q, &[0.0; 4]);
        for k in 0..3 {
            assert!((t.link_dir(k) - link_dir(q[ITHETA + k])).norm() < 1e-15);
            assert!((t.pendulum_dir(k) - pendulum_dir(q[IBETA + k])).norm() < 1e-15);
        }
        let dq = Q::from_element(0.01);
        let next = t.advanced(&q, &[0.0; 4], 0.5, &dq, &[0.0; 4]);
        let moved = q + dq * 0.5;
        assert!((next.link_dir(1) - link_dir(moved[ITHETA + 1])).norm() < 1e-14, "rotated, not re-evaluated");
    }
}
