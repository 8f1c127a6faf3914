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
    &BODIES[7 + j]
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

/// Every body's position at `q`, in the order of [`BODIES`], each exactly as
/// [`Body::position`] gives it, with the six directions d(Θ_k), e(β_j) evaluated once.
pub fn positions(q: &Q, l_l: f64, l_p: &[f64; 3]) -> [Point; 10] {
    let d: [Point; 3] = core::array::from_fn(|k| link_dir(q[ITHETA + k]));
    let e: [Point; 3] = core::array::from_fn(|j| pendulum_dir(q[IBETA + j]));
    core::array::from_fn(|n| {
        let body = &BODIES[n];
        let mut r = Point::new(q[IX], q[IZ]);
        for (a, dk) in body.a.iter().zip(&d) {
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
