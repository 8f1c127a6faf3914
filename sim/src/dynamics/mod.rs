//! Equations of motion of the full 8-DOF chain from the Lagrangian of eqs (1)–(4), and the reduced
//! 5-DOF model of eq (9) that the controllers use.
//!
//! The full model is `M(q) q̈ + b(q, q̇) = Q`, with `b = C(q,q̇)q̇ + G(q)` and `Q` the generalized forces
//! (thrust, ERRATA §8, payload–link friction, ERRATA §5, and the air's drag on every body). It is assembled in closed form from
//! mass-weighted sums of the body coefficients of [`crate::geometry`]:
//! m_tot = Σ m_b, A_k = Σ m_b a_bk, B_kl = Σ m_b a_bk a_bl, P_kj = m_pj l_pj a_{p_j,k}, so that
//!
//! - M[ξ,ξ] = m_tot I, M[ξ,Θ_k] = A_k d′(Θ_k), M[ξ,β_j] = m_pj l_pj e′(β_j),
//! - M[Θ_k,Θ_l] = B_kl cos(Θ_k − Θ_l) + I_l δ_kl (link inertia multiplies Θ̇: ERRATA §2),
//! - M[Θ_k,β_j] = P_kj sin(Θ_k − β_j), M[β_j,β_j] = m_pj l_pj².
//!
//! An empty hook (m_pj = 0) would make row β_j zero. Its β_j is then not a degree of freedom: the row
//! becomes the identity with zero bias and force, so β̈_j = 0 and the hook hangs plumb (β_j = 0) until
//! it acquires an object ([`crate::plant`]). The printed eqs (5)–(8) equal this model once the
//! errata are applied; `server/tests/paper_equations.rs` shows which printed terms differ.
//! M is assembled and solved by blocks, the pendulums eliminated first ([`blocks`]).

mod blocks;

use nalgebra::{SMatrix, SVector};

use crate::geometry::{
    BODIES, BODY_COEFFICIENTS, BodyKind, FIRST_PAYLOAD, IBETA, ITHETA, IX, IZ, NQ, Point, Q, Trig, payload,
    rotor,
};
use crate::params::PlantParams;

/// 8×8 mass matrix.
pub type Mass = SMatrix<f64, NQ, NQ>;
/// Reduced coordinates q = [x, z, Θ1, Θ2, Θ3] of eq (9).
pub type Q5 = SVector<f64, 5>;
/// 5×5 reduced mass matrix of eq (9).
pub type Mass5 = SMatrix<f64, 5, 5>;

/// The inertial constants of the chain for a given load on each hook. Cheap to rebuild (no heap);
/// rebuilt whenever a hook acquires or releases an object.
#[derive(Debug, Clone, Copy)]
pub struct ChainModel {
    /// l_l, m.
    pub l_l: f64,
    /// l_pj, m.
    pub l_p: [f64; 3],
    /// γ_j, N m s/rad.
    pub gamma: [f64; 3],
    /// g, m/s².
    pub g: f64,
    /// Mass on each hook, kg (0 = empty hook).
    pub loads: [f64; 3],
    /// Mass of each body, kg, in the order of [`BODIES`].
    pub body_mass: [f64; 10],
    i_l: f64,
    m_tot: f64,
    a: [f64; 3],
    b: [[f64; 3]; 3],
    p: [[f64; 3]; 3],
    lp: [f64; 3],
    jp: [f64; 3],
    rotor_a: [[f64; 3]; 4],
    /// a_{p_j,k} l_l: hook j's coefficient on d(Θ_k), m.
    hook_arm: [[f64; 3]; 3],
    /// ½ ρ (C_d A)_b of each body, kg/m, in the order of [`BODIES`] (0 for an empty hook).
    drag: [f64; 10],
    /// Whether every `drag` is zero (the air then does nothing).
    drag_free: bool,
}

impl ChainModel {
    /// The chain with `loads[j]` kg on hook j (0 for an empty hook).
    pub fn new(params: &PlantParams, loads: [f64; 3]) -> Self {
        let l = params.l_l;
        let mut body_mass = [0.0; 10];
        let mut drag = [0.0; 10];
        let (mut m_tot, mut a, mut b, mut p) = (0.0, [0.0; 3], [[0.0; 3]; 3], [[0.0; 3]; 3]);
        let (mut lp, mut jp) = ([0.0; 3], [0.0; 3]);
        for (n, body) in BODIES.iter().enumerate() {
            let m = match body.kind {
                BodyKind::Rotor(_) => params.m_r,
                BodyKind::Link(_) => params.m_l,
                BodyKind::Payload(j) => loads[j],
            };
            body_mass[n] = m;
            let cda = match body.kind {
                BodyKind::Rotor(_) => params.cda_mav,
                BodyKind::Link(_) => params.cda_link,
                BodyKind::Payload(j) if loads[j] > 0.0 => params.cda_payload,
                BodyKind::Payload(_) => 0.0,
            };
            drag[n] = 0.5 * params.rho * cda;
            m_tot += m;
            for k in 0..3 {
                a[k] += m * body.a[k] * l;
                for (kk, bkk) in b[k].iter_mut().enumerate() {
                    *bkk += m * body.a[k] * body.a[kk] * l * l;
                }
            }
            if let Some(j) = body.hook() {
                lp[j] = m * params.l_p[j];
                jp[j] = m * params.l_p[j] * params.l_p[j];
                for (k, pk) in p.iter_mut().enumerate() {
                    pk[j] = m * params.l_p[j] * body.a[k] * l;
                }
            }
        }
        let rotor_a = core::array::from_fn(|i| rotor(i).a.map(|c| c * l));
        let hook_arm = core::array::from_fn(|j| payload(j).a.map(|c| c * l));
        Self {
            l_l: l,
            l_p: params.l_p,
            gamma: params.gamma,
            g: params.g,
            loads,
            body_mass,
            i_l: params.i_l,
            m_tot,
            a,
            b,
            p,
            lp,
            jp,
            rotor_a,
            hook_arm,
            drag_free: drag.iter().all(|&d| d == 0.0),
            drag,
        }
    }

    /// Whether hook j carries an object (and so β_j is a degree of freedom).
    pub fn loaded(&self, j: usize) -> bool {
        self.loads[j] > 0.0
    }

    /// Total mass μ = 4m_r + 3m_l + Σ m_pj, kg (eq 5).
    pub fn total_mass(&self) -> f64 {
        self.m_tot
    }

    /// M(q) and b(q, q̇) = C(q,q̇)q̇ + G(q), so that M q̈ + b = Q.
    pub fn mass_and_bias(&self, q: &Q, qd: &Q) -> (Mass, Q) {
        let t = Trig::new(q, &[0.0; 4]);
        (self.blocks(&t).assemble(self), self.bias(&t, qd))
    }

    /// b(q, q̇) = C(q,q̇)q̇ + G(q).
    #[inline(always)]
    fn bias(&self, t: &Trig, qd: &Q) -> Q {
        let mut bias = Q::zeros();
        let (td, bd) = (|k: usize| qd[ITHETA + k], |j: usize| qd[IBETA + j]);
        bias[IZ] = self.g * self.m_tot;
        for k in 0..3 {
            let (ik, ak) = (ITHETA + k, self.a[k]);
            // centripetal −A_k d(Θ_k) Θ̇_k²; gravity −g A_k cos Θ_k.
            let w2 = td(k) * td(k);
            bias[IX] -= ak * t.ct[k] * w2;
            bias[IZ] += ak * t.st[k] * w2;
            bias[ik] -= self.g * ak * t.ct[k];
            for l in 0..3 {
                // −B_kl sin(Θ_l − Θ_k) Θ̇_l² = B_kl sin(Θ_k − Θ_l) Θ̇_l²
                bias[ik] += self.b[k][l] * t.s_tt(k, l) * td(l) * td(l);
            }
        }
        for j in 0..3 {
            if !self.loaded(j) {
                continue;
            }
            let ij = IBETA + j;
            let v2 = bd(j) * bd(j);
            // centripetal −m l e(β_j) β̇_j²; gravity g m l sin β_j.
            bias[IX] += self.lp[j] * t.sb[j] * v2;
            bias[IZ] += self.lp[j] * t.cb[j] * v2;
            bias[ij] += self.g * self.lp[j] * t.sb[j];
            for k in 0..3 {
                let ik = ITHETA + k;
                bias[ik] -= self.p[k][j] * t.c_tb(k, j) * v2;
                bias[ij] += self.p[k][j] * t.c_tb(k, j) * td(k) * td(k);
            }
        }
        bias
    }

    /// Solves M(q) x = b, `None` if M is not positive definite (never for valid parameters).
    pub fn solve(&self, q: &Q, b: &Q) -> Option<Q> {
        self.solve_blocks(&self.blocks(&Trig::new(q, &[0.0; 4])), b)
    }

    /// Q_thrust = Σ_i J_riᵀ F_i with F_i = f_i [sin θ_i, cos θ_i] at rotor i (ERRATA §8):
    /// Q_x = Σ f_i sin θ_i, Q_z = Σ f_i cos θ_i, Q_Θk = −Σ_i f_i a_ik cos(Θ_k − θ_i), Q_β = 0.
    pub fn thrust_force(&self, q: &Q, thrust: &[f64; 4], attitude: &[f64; 4]) -> Q {
        self.thrust_force_with(&Trig::new(q, attitude), thrust)
    }

    #[inline(always)]
    fn thrust_force_with(&self, t: &Trig, thrust: &[f64; 4]) -> Q {
        let mut f = Q::zeros();
        for (i, &f_i) in thrust.iter().enumerate() {
            let (s, c) = (t.sa[i], t.ca[i]);
            f[IX] += f_i * s;
            f[IZ] += f_i * c;
            for k in 0..3 {
                let a = self.rotor_a[i][k];
                if a != 0.0 {
                    // d′(Θ_k)·[s, c] = −cos(Θ_k − θ_i)
                    f[ITHETA + k] -= f_i * a * (t.ct[k] * c + t.st[k] * s);
                }
            }
        }
        f
    }

    /// Q_drag = Σ_b J_bᵀ F_b: the air's drag on every body b (MAVs, links, carried objects) as
    /// generalized forces, through the same Jacobians as the thrust. F_b = ½ ρ (C_d A)_b |v_rel| v_rel
    /// with v_rel = w − ṙ_b the air's velocity `air` relative to the body, at the body's centre (a
    /// link's rotation about its own centre is not damped). In still air Q_drag · q̇ = −Σ ½ ρ C_d A
    /// |ṙ_b|³ ≤ 0: the drag only dissipates.
    pub fn drag_force(&self, q: &Q, qd: &Q, air: &Point) -> Q {
        self.drag_force_with(&Trig::new(q, &[0.0; 4]), qd, air)
    }

    #[inline(always)]
    fn drag_force_with(&self, t: &Trig, qd: &Q, air: &Point) -> Q {
        const N: usize = BODIES.len();
        let mut f = Q::zeros();
        if self.drag_free {
            return f;
        }
        // ṙ_b = ξ̇ + Σ_k a_bk w_k + l_p β̇ e′(β), with w_k = l_l Θ̇_k d′(Θ_k) shared by every body.
        // Laid out body by body in arrays so that the ten norms vectorize; a body without drag
        // (an empty hook) gets a zero force.
        let w: [Point; 3] = core::array::from_fn(|k| self.l_l * qd[ITHETA + k] * t.link_dir_rate(k));
        let swing: [Point; 3] =
            core::array::from_fn(|j| self.l_p[j] * qd[IBETA + j] * t.pendulum_dir_rate(j));
        let (mut rx, mut rz) = ([0.0f64; N], [0.0f64; N]);
        for n in 0..N {
            let a = &BODY_COEFFICIENTS[n];
            rx[n] = air.x - (qd[IX] + a[0] * w[0].x + a[1] * w[1].x + a[2] * w[2].x);
            rz[n] = air.y - (qd[IZ] + a[0] * w[0].y + a[1] * w[1].y + a[2] * w[2].y);
        }
        for (j, sw) in swing.iter().enumerate() {
            rx[FIRST_PAYLOAD + j] -= sw.x;
            rz[FIRST_PAYLOAD + j] -= sw.y;
        }
        let (mut fx, mut fz) = ([0.0f64; N], [0.0f64; N]);
        for n in 0..N {
            let k = self.drag[n] * (rx[n] * rx[n] + rz[n] * rz[n]).sqrt();
            fx[n] = k * rx[n];
            fz[n] = k * rz[n];
        }
        // Q_ξ = Σ_b F_b; Q_Θk = l_l d′(Θ_k) · Σ_b a_bk F_b; Q_βj = l_p e′(β_j) · F_pj.
        f[IX] = fx.iter().sum();
        f[IZ] = fz.iter().sum();
        for k in 0..3 {
            let (mut gx, mut gz) = (0.0, 0.0);
            for n in 0..N {
                gx += BODY_COEFFICIENTS[n][k] * fx[n];
                gz += BODY_COEFFICIENTS[n][k] * fz[n];
            }
            f[ITHETA + k] = self.l_l * t.link_dir_rate(k).dot(&Point::new(gx, gz));
        }
        for j in 0..3 {
            let force = Point::new(fx[FIRST_PAYLOAD + j], fz[FIRST_PAYLOAD + j]);
            f[IBETA + j] = self.l_p[j] * t.pendulum_dir_rate(j).dot(&force);
        }
        f
    }

    /// q̈ under thrusts `thrust` at MAV attitudes `attitude`, friction and the drag of the air
    /// moving at `air`: the plant's right-hand side, with the trigonometry shared between M, b and Q.
    pub fn accel_under_thrust(
        &self,
        q: &Q,
        qd: &Q,
        thrust: &[f64; 4],
        attitude: &[f64; 4],
        air: &Point,
    ) -> Option<Q> {
        self.accel_with(&Trig::new(q, attitude), qd, thrust, air)
    }

    /// [`Self::accel_under_thrust`] with the sines and cosines `t` of the state's angles (the
    /// coordinates themselves enter only through them).
    pub fn accel_with(&self, t: &Trig, qd: &Q, thrust: &[f64; 4], air: &Point) -> Option<Q> {
        let force =
            self.thrust_force_with(t, thrust) + self.friction_force(qd) + self.drag_force_with(t, qd, air);
        self.solve_blocks(&self.blocks(t), &(force - self.bias(t, qd)))
    }

    /// Payload–link friction from the Rayleigh function ½ Σ γ_j (β̇_j − Θ̇_j)² (ERRATA §5):
    /// +γ_j(β̇_j − Θ̇_j) on Θ_j and −γ_j(β̇_j − Θ̇_j) on β_j, for loaded hooks only.
    pub fn friction_force(&self, qd: &Q) -> Q {
        let mut f = Q::zeros();
        for j in 0..3 {
            if self.loaded(j) {
                let tau = self.gamma[j] * (qd[IBETA + j] - qd[ITHETA + j]);
                f[ITHETA + j] += tau;
                f[IBETA + j] -= tau;
            }
        }
        f
    }

    /// q̈ = M⁻¹ (Q − b). `None` only if M is not positive definite (never for valid parameters).
    pub fn accel(&self, q: &Q, qd: &Q, force: &Q) -> Option<Q> {
        let t = Trig::new(q, &[0.0; 4]);
        self.solve_blocks(&self.blocks(&t), &(force - self.bias(&t, qd)))
    }

    /// Kinetic energy of the chain ½ q̇ᵀ M q̇, J (rotor spin ½ I_r θ̇_i² excluded).
    pub fn kinetic_energy(&self, q: &Q, qd: &Q) -> f64 {
        let (m, _) = self.mass_and_bias(q, qd);
        let mut qd = *qd;
        for j in 0..3 {
            if !self.loaded(j) {
                qd[IBETA + j] = 0.0;
            }
        }
        0.5 * qd.dot(&(m * qd))
    }

    /// Potential energy g Σ m_b z_b, J (zero at z = 0).
    pub fn potential_energy(&self, q: &Q) -> f64 {
        BODIES
            .iter()
            .zip(self.body_mass)
            .map(|(b, m)| m * self.g * b.position(q, self.l_l, &self.l_p).y)
            .sum()
    }
}

/// The reduced model of eq (9) as printed, with α_c = α = l_l(m_r + m_l/2) (ERRATA §6) and the
/// "l_j" of Cq̇ row 3 read as l_l (ERRATA §11): returns M(q) and C(q,q̇)q̇ + G(q) for
/// q = [x, z, Θ1, Θ2, Θ3]. It equals the full model with massless payloads (tested).
pub fn reduced(params: &PlantParams, q: &Q5, qd: &Q5) -> (Mass5, Q5) {
    let (l, mr, ml, il, g) = (params.l_l, params.m_r, params.m_l, params.i_l, params.g);
    let alpha = l * (mr + 0.5 * ml);
    let (s1, c1) = q[2].sin_cos();
    let (s3, c3) = q[4].sin_cos();
    let (s12, c12) = (q[2] - q[3]).sin_cos();
    let (s23, c23) = (q[3] - q[4]).sin_cos();
    let m11 = 4.0 * mr + 3.0 * ml;
    let m33 = l * l * (mr + 0.25 * ml) + il;
    let m44 = l * l * (mr + 0.5 * ml) + il;
    let m34 = 0.5 * l * alpha * c12;
    let m45 = 0.5 * l * alpha * c23;
    #[rustfmt::skip]
    let m = Mass5::new(
        m11, 0.0, alpha * s1, 0.0, -alpha * s3,
        0.0, m11, alpha * c1, 0.0, -alpha * c3,
        alpha * s1, alpha * c1, m33, m34, 0.0,
        0.0, 0.0, m34, m44, m45,
        -alpha * s3, -alpha * c3, 0.0, m45, m33,
    );
    let (w1, w2, w3) = (qd[2] * qd[2], qd[3] * qd[3], qd[4] * qd[4]);
    let cqd = Q5::new(
        alpha * (c1 * w1 - c3 * w3),
        -alpha * (s1 * w1 - s3 * w3),
        0.5 * l * alpha * s12 * w2,
        -0.5 * l * alpha * (s12 * w1 - s23 * w3),
        -0.5 * l * alpha * s23 * w2,
    );
    let grav = Q5::new(0.0, m11 * g, alpha * g * c1, 0.0, -alpha * g * c3);
    (m, cqd + grav)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lifting_the_chain_raises_its_potential_energy_by_m_g_h_and_rest_has_no_kinetic() {
        let p = PlantParams::default();
        let model = ChainModel::new(&p, [0.3, 0.0, 0.4]);
        let q = Q::zeros();
        let mut up = q;
        up[IZ] += 2.0;
        let dv = model.potential_energy(&up) - model.potential_energy(&q);
        assert!((dv - model.total_mass() * p.g * 2.0).abs() < 1e-9, "{dv}");
        assert_eq!(model.kinetic_energy(&q, &Q::zeros()), 0.0);
        let mut moving = Q::zeros();
        moving[IX] = 1.0;
        let t = model.kinetic_energy(&q, &moving);
        assert!((t - 0.5 * model.total_mass()).abs() < 1e-9, "translation: ½ m v²: {t}");
    }

    #[test]
    fn the_reduced_model_is_symmetric_and_positive() {
        let p = PlantParams::default();
        let q = Q5::new(1.0, 5.0, 0.1, -0.2, 0.3);
        let (m, bias) = reduced(&p, &q, &Q5::zeros());
        assert!((m - m.transpose()).amax() < 1e-12);
        assert!(m.cholesky().is_some());
        assert!(bias[1] > 0.0, "gravity on z");
    }
}
