//! The printed equations of motion (5)–(8) of the paper, transcribed term by term, compared with the
//! model derived from the Lagrangian. Each equation is written once with a switch between the
//! printed text and the ERRATA correction, so a reader sees exactly which printed terms are wrong:
//! the corrected forms agree to machine precision, the printed forms miss by exactly the term the
//! erratum names.

mod common;

use common::Rng;
use mluas_sim::dynamics::ChainModel;
use mluas_sim::geometry::{IBETA, ITHETA, IX, IZ, Q};
use mluas_sim::params::PlantParams;

/// Which text to transcribe.
#[derive(Clone, Copy, PartialEq)]
enum Text {
    Printed,
    Errata,
}

/// The paper's constants μ, α_k, R_k, E_k, η_k, ι_k (eqs 5–8).
struct Constants {
    mu: f64,
    alpha: [f64; 3],
    r: [f64; 3],
    e: [f64; 3],
    eta: [f64; 3],
    iota: [f64; 3],
}

fn constants(p: &PlantParams) -> Constants {
    let (l, mr, ml, mp) = (p.l_l, p.m_r, p.m_l, p.m_p);
    Constants {
        mu: 4.0 * mr + 3.0 * ml + mp.iter().sum::<f64>(),
        alpha: [
            l * (mr + ml / 2.0 + mp[0] / 2.0),
            l / 2.0 * (mp[0] - mp[2]),
            l * (mr + ml / 2.0 + mp[2] / 2.0),
        ],
        r: core::array::from_fn(|k| {
            let k = (k + 1) as f64;
            k * k - 3.0 * k + 1.0
        }),
        e: [-1.0, 0.0, 1.0],
        eta: core::array::from_fn(|j| mp[j] * p.l_p[j] * l / 2.0),
        iota: [
            l * l * (mr + ml / 4.0 + mp[0] / 4.0) + p.i_l,
            l * l * (mr + ml / 2.0 + mp[0] / 4.0 + mp[2] / 4.0) + p.i_l,
            l * l * (mr + ml / 4.0 + mp[2] / 4.0) + p.i_l,
        ],
    }
}

/// Left-hand sides of eqs (5), (6), (7) j=1..3 and (8) j=1..3, in the order of q.
fn printed_lhs(p: &PlantParams, text: Text, q: &Q, qd: &Q, qdd: &Q) -> Q {
    let c = constants(p);
    let (s, co) = (f64::sin, f64::cos);
    let th = |k: usize| q[ITHETA + k];
    let thd = |k: usize| qd[ITHETA + k];
    let thdd = |k: usize| qdd[ITHETA + k];
    let be = |k: usize| q[IBETA + k];
    let bed = |k: usize| qd[IBETA + k];
    let bedd = |k: usize| qdd[IBETA + k];
    let (xdd, zdd, g, l) = (qdd[IX], qdd[IZ], p.g, p.l_l);
    let mpl = |k: usize| p.m_p[k] * p.l_p[k];
    let mut out = Q::zeros();

    // Eq (5), (6). Printed: "− m_pk l_pk(...)" in x and "+ m_pk l_pk(...)" in z; ERRATA §3 flips both.
    let (sx, sz) = if text == Text::Printed { (-1.0, 1.0) } else { (1.0, -1.0) };
    out[IX] = c.mu * xdd
        - (0..3)
            .map(|k| {
                c.r[k] * c.alpha[k] * (s(th(k)) * thdd(k) + co(th(k)) * thd(k).powi(2))
                    + sx * mpl(k) * (co(be(k)) * bedd(k) - s(be(k)) * bed(k).powi(2))
            })
            .sum::<f64>();
    out[IZ] = c.mu * (zdd + g)
        - (0..3)
            .map(|k| {
                c.r[k] * c.alpha[k] * (co(th(k)) * thdd(k) - s(th(k)) * thd(k).powi(2))
                    + sz * mpl(k) * (s(be(k)) * bedd(k) + co(be(k)) * bed(k).powi(2))
            })
            .sum::<f64>();

    // Eq (7). Printed: the inner sum runs over k = 1..3; ERRATA §4 drops k = 2.
    for j in 0..3 {
        let (ej, th2) = (c.e[j], th(1));
        let mut v = c.iota[j] * thdd(j) - c.r[j] * c.alpha[j] * (s(th(j)) * xdd + co(th(j)) * (zdd + g))
            + ej * ej * l * c.alpha[j] / 2.0 * (co(th(j) - th2) * thdd(1) + s(th(j) - th2) * thd(1).powi(2))
            + ej * c.eta[j] * (s(th(j) - be(j)) * bedd(j) - co(th(j) - be(j)) * bed(j).powi(2));
        for k in 0..3 {
            if k == 1 && text == Text::Errata {
                continue;
            }
            v += (1.0 - ej * ej)
                * (c.e[k] * c.eta[k] * (s(th2 - be(k)) * bedd(k) - co(th2 - be(k)) * bed(k).powi(2))
                    + l * c.alpha[k] / 2.0 * (co(th(k) - th2) * thdd(k) - s(th(k) - th2) * thd(k).powi(2)));
        }
        out[ITHETA + j] = v;
    }

    // Eq (8). Printed: "S(Θ_j − β_j) Θ̈_j²"; ERRATA §5 reads Θ̈_j.
    for j in 0..3 {
        let (b, th2) = (be(j), th(1));
        let thdd_j = if text == Text::Printed { thdd(j).powi(2) } else { thdd(j) };
        out[IBETA + j] = mpl(j) * p.l_p[j] * bedd(j) - mpl(j) * (co(b) * xdd - s(b) * (zdd + g))
            + c.e[j]
                * c.eta[j]
                * (s(th2 - b) * thdd(1)
                    + co(th2 - b) * thd(1).powi(2)
                    + s(th(j) - b) * thdd_j
                    + co(th(j) - b) * thd(j).powi(2));
    }
    out
}

/// M q̈ + C q̇ + G from the derived model: what each printed left-hand side must equal.
fn derived_lhs(p: &PlantParams, q: &Q, qd: &Q, qdd: &Q) -> Q {
    let (m, bias) = ChainModel::new(p, p.m_p).mass_and_bias(q, qd);
    m * qdd + bias
}

fn states(n: usize) -> impl Iterator<Item = (Q, Q, Q)> {
    let mut rng = Rng(2019);
    (0..n).map(move |_| (rng.q(), rng.qd(), rng.qd() * 3.0))
}

#[test]
fn corrected_equations_5_to_8_match_the_derived_model() {
    let p = PlantParams::default();
    for (q, qd, qdd) in states(500) {
        let residual = printed_lhs(&p, Text::Errata, &q, &qd, &qdd) - derived_lhs(&p, &q, &qd, &qdd);
        assert!(residual.amax() < 1e-12, "residual {residual}");
    }
}

#[test]
fn printed_equations_5_and_6_have_the_payload_terms_with_the_wrong_sign() {
    let p = PlantParams::default();
    for (q, qd, qdd) in states(200) {
        let residual = printed_lhs(&p, Text::Printed, &q, &qd, &qdd) - derived_lhs(&p, &q, &qd, &qdd);
        // ERRATA §3: the residual is exactly 2·Σ m_pk l_pk(...) in each row.
        let (b, bd, bdd) = (|k| q[IBETA + k], |k| qd[IBETA + k], |k| qdd[IBETA + k]);
        let mpl = |k: usize| p.m_p[k] * p.l_p[k];
        let rx: f64 = (0..3).map(|k| 2.0 * mpl(k) * (b(k).cos() * bdd(k) - b(k).sin() * bd(k).powi(2))).sum();
        let rz: f64 =
            (0..3).map(|k| -2.0 * mpl(k) * (b(k).sin() * bdd(k) + b(k).cos() * bd(k).powi(2))).sum();
        assert!((residual[IX] - rx).abs() < 1e-12 && rx.abs() > 1e-6);
        assert!((residual[IZ] - rz).abs() < 1e-12 && rz.abs() > 1e-6);
    }
}

#[test]
fn printed_equation_7_has_a_spurious_term_in_link_2_only() {
    let p = PlantParams::default();
    let c = constants(&p);
    for (q, qd, qdd) in states(200) {
        let residual = printed_lhs(&p, Text::Printed, &q, &qd, &qdd) - derived_lhs(&p, &q, &qd, &qdd);
        // ERRATA §4: j = 1, 3 exact; j = 2 off by (l α_2 / 2) Θ̈_2 = (l²/4)(m_p1 − m_p3) Θ̈_2.
        assert!(residual[ITHETA].abs() < 1e-12 && residual[ITHETA + 2].abs() < 1e-12);
        let spurious = p.l_l * c.alpha[1] / 2.0 * qdd[ITHETA + 1];
        assert!((residual[ITHETA + 1] - spurious).abs() < 1e-12 && spurious.abs() > 1e-6);
    }
}

#[test]
fn printed_equation_8_squares_a_link_acceleration() {
    let p = PlantParams::default();
    let c = constants(&p);
    for (q, qd, qdd) in states(200) {
        let residual = printed_lhs(&p, Text::Printed, &q, &qd, &qdd) - derived_lhs(&p, &q, &qd, &qdd);
        // ERRATA §5: payloads 1 and 3 miss E_j η_j S(Θ_j − β_j)(Θ̈_j² − Θ̈_j); payload 2 is exact.
        for j in [0, 2] {
            let (t, b, a) = (q[ITHETA + j], q[IBETA + j], qdd[ITHETA + j]);
            let expected = c.e[j] * c.eta[j] * (t - b).sin() * (a * a - a);
            assert!((residual[IBETA + j] - expected).abs() < 1e-12);
        }
        assert!(residual[IBETA + 1].abs() < 1e-12);
    }
}
