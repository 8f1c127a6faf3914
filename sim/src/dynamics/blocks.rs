//! M(q) by blocks, and M x = b solved by them: the three pendulums β_j couple to the chain
//! a = (x, z, Θ_1..3) but never to one another, so they are eliminated first (no fill) and a 5×5
//! LDLᵀ is left. An empty hook's row is the identity.

use super::{ChainModel, Mass, Mass5, Q5};
use crate::geometry::{IBETA, ITHETA, IX, IZ, Q, Trig};

impl ChainModel {
    /// M(q) by blocks (see [`MassBlocks`]).
    #[inline(always)]
    pub(super) fn blocks(&self, t: &Trig) -> MassBlocks {
        let mut a = Mass5::zeros();
        a[(IX, IX)] = self.m_tot;
        a[(IZ, IZ)] = self.m_tot;
        for k in 0..3 {
            let (ik, ak) = (ITHETA + k, self.a[k]);
            // M[ξ,Θ_k] = A_k d′(Θ_k)
            a[(IX, ik)] = -ak * t.st[k];
            a[(IZ, ik)] = -ak * t.ct[k];
            for l in k..3 {
                a[(ik, ITHETA + l)] = self.b[k][l] * t.c_tt(k, l);
            }
            a[(ik, ik)] += self.i_l;
        }
        let v = core::array::from_fn(|j| {
            if !self.loaded(j) {
                return Q5::zeros();
            }
            // M[ξ,β_j] = m l e′(β_j), M[Θ_k,β_j] = P_kj sin(Θ_k − β_j), divided by m l.
            Q5::new(
                -t.cb[j],
                t.sb[j],
                self.hook_arm[j][0] * t.s_tb(0, j),
                self.hook_arm[j][1] * t.s_tb(1, j),
                self.hook_arm[j][2] * t.s_tb(2, j),
            )
        });
        MassBlocks { a, v }
    }

    /// Solves M x = b with M given by `blocks`, `None` if M is not positive definite. The three
    /// β_j are eliminated first, which makes no fill (no pendulum couples to another): with
    /// M[a,β_j] = m_j l_pj v_j and M[β_j,β_j] = m_j l_pj², the Schur complement over a = (x, z, Θ) is
    /// S = A − Σ_j m_j v_j v_jᵀ, factored S = L D Lᵀ (no square roots), and then
    /// β̈_j = (b_βj / (m_j l_pj) − v_j · x_a) / l_pj. An empty hook's row is the identity.
    #[inline(always)]
    pub(super) fn solve_blocks(&self, blocks: &MassBlocks, b: &Q) -> Option<Q> {
        let mut s = blocks.a;
        let mut r = Q5::from_fn(|i, _| b[i]);
        for (j, v) in blocks.v.iter().enumerate() {
            if self.loaded(j) {
                for col in 0..5 {
                    for row in 0..=col {
                        s[(row, col)] -= self.loads[j] * v[row] * v[col];
                    }
                }
                r -= v * (b[IBETA + j] / self.l_p[j]);
            }
        }
        let xa = ldl_solve(&s, &r)?;
        let mut x = Q::zeros();
        x.fixed_rows_mut::<5>(0).copy_from(&xa);
        for (j, v) in blocks.v.iter().enumerate() {
            x[IBETA + j] = if self.loaded(j) {
                (b[IBETA + j] / self.lp[j] - v.dot(&xa)) / self.l_p[j]
            } else {
                b[IBETA + j]
            };
        }
        Some(x)
    }
}

/// The mass matrix by blocks: A over a = (x, z, Θ_1..3) and, for each hook j, the direction v_j
/// of its coupling, M[a,β_j] = m_j l_pj v_j, with M[β_j,β_j] = m_j l_pj² (zero for an empty hook).
pub(super) struct MassBlocks {
    /// Upper triangle of A (the lower is not set).
    a: Mass5,
    v: [Q5; 3],
}

impl MassBlocks {
    /// The whole 8×8 M.
    pub(super) fn assemble(&self, model: &ChainModel) -> Mass {
        let mut m = Mass::zeros();
        for c in 0..5 {
            for r in 0..=c {
                m[(r, c)] = self.a[(r, c)];
            }
        }
        for j in 0..3 {
            let ij = IBETA + j;
            if !model.loaded(j) {
                m[(ij, ij)] = 1.0;
                continue;
            }
            for r in 0..5 {
                m[(r, ij)] = model.lp[j] * self.v[j][r];
            }
            m[(ij, ij)] = model.jp[j];
        }
        m.fill_lower_triangle_with_upper_triangle();
        m
    }
}

/// Solves S x = r for a symmetric positive-definite 5×5 S given by its upper triangle, by
/// S = L D Lᵀ (no square roots); `None` if S is not positive definite. Written out for the fixed size.
#[inline(always)]
fn ldl_solve(s: &Mass5, r: &Q5) -> Option<Q5> {
    const N: usize = 5;
    // Unit lower factor L (row-major) and the reciprocals of the pivots D.
    let mut l = [[0.0f64; N]; N];
    let mut inv_d = [0.0f64; N];
    for i in 0..N {
        // w[k] = L[i][k]·D[k] for the row being factored.
        let mut w = [0.0f64; N];
        for j in 0..i {
            let mut v = s[(j, i)];
            for k in 0..j {
                v -= w[k] * l[j][k];
            }
            w[j] = v;
            l[i][j] = v * inv_d[j];
        }
        let mut d = s[(i, i)];
        for k in 0..i {
            d -= w[k] * l[i][k];
        }
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        inv_d[i] = 1.0 / d;
    }
    let mut y = [0.0f64; N];
    for i in 0..N {
        y[i] = r[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>();
    }
    let mut x = Q5::zeros();
    for i in (0..N).rev() {
        x[i] = y[i] * inv_d[i] - ((i + 1)..N).map(|k| l[k][i] * x[k]).sum::<f64>();
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PlantParams;

    /// The block solve agrees with nalgebra's general Cholesky on the assembled mass matrices,
    /// loaded and empty hooks alike.
    #[test]
    fn the_block_solve_is_a_cholesky_solve_of_the_mass_matrix() {
        let p = PlantParams::default();
        for (n, loads) in
            [[0.0; 3], [0.3, 0.0, 0.5], [0.3, 0.3, 0.3], [2.0, 0.01, 1.0]].into_iter().enumerate()
        {
            let model = ChainModel::new(&p, loads);
            for i in 0..20 {
                let x = (n * 20 + i) as f64;
                let q = Q::from_fn(|r, _| (0.7 * x + 1.3 * r as f64).sin() * if r < 2 { 5.0 } else { 1.4 });
                let qd = Q::from_fn(|r, _| (0.3 * x - 0.9 * r as f64).cos());
                let rhs = Q::from_fn(|r, _| (1.1 * x + 0.4 * r as f64).sin() * 20.0);
                let (m, _) = model.mass_and_bias(&q, &qd);
                let want = m.cholesky().expect("positive definite").solve(&rhs);
                let got = model.solve(&q, &rhs).expect("positive definite");
                assert!((got - want).amax() <= 1e-12 * want.amax().max(1.0), "{got} vs {want}");
            }
        }
        let mut s = Mass5::identity();
        s[(2, 2)] = 0.0;
        assert_eq!(ldl_solve(&s, &Q5::zeros()), None);
        s[(2, 2)] = f64::NAN;
        assert_eq!(ldl_solve(&s, &Q5::zeros()), None);
    }
}
