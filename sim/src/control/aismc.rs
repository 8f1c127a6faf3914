//! Adaptive integral sliding-mode control, paper §III (eqs 11–16), with the options ERRATA §9 needs.
//!
//! - e = q − q^d, ε̇ = e, σ = ė + Λe + ε (eq 11);
//! - u_o = C(q,q̇)q̇ + G(q) + M(q)(q̈^d − Λė − e) from the reduced model of eq (9) (eq 12);
//! - u_w = −M(q) H T(σ) (eq 13), H = diag(η), T the switching function;
//! - Ḣ = A⁻¹ |σ| (eq 16), optionally frozen inside the boundary layer (a dead zone).
//!
//! As printed (`sign`, adaptation everywhere) the loop chatters and diverges on the exact plant
//! (ERRATA §9). The default is a boundary layer sat(σ/φ) with the dead zone, which keeps η bounded.

use serde::{Deserialize, Serialize};

use std::task::Poll;

use super::{ControlInput, Controller, Observation};
use crate::dynamics::{Q5, reduced};
use crate::params::PlantParams;
use crate::trajectory::Reference;

/// The switching function T(σ) of eq (13), per component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Switching {
    /// sign(σ), as printed.
    Sign,
    /// sat(σ/φ): linear inside the boundary layer |σ| < φ.
    #[default]
    Sat,
    /// tanh(σ/φ).
    Tanh,
}

/// AISMC gains and options. Arrays are over [x, z, Θ1, Θ2, Θ3].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AismcConfig {
    /// Λ = diag(λ), 1/s. With the integral weight fixed at 1 the surface polynomial is s² + λs + 1
    /// (ERRATA §9b): λ = 2 makes it critically damped at 1 rad/s.
    pub lambda: [f64; 5],
    /// η(0): initial adaptive gains, 1/s². Default above the payload disturbance the chain meets at
    /// the pick (Σm_p g/μ ≈ 2.6 m/s² in z), as the per-component bound of ERRATA §9a requires; with
    /// η0 = 1 the chain sags 0.5 m at the pick and drags payload 2 to the ground.
    pub eta0: [f64; 5],
    /// α: adaptation time constants, Ḣ = |σ|/α. Default 0.1 s: fast enough that the printed `sign`
    /// law shows the divergence of ERRATA §9 on the paper scenario (it survives with α = 1).
    pub alpha: [f64; 5],
    /// T(σ).
    pub switching: Switching,
    /// φ: boundary-layer widths for `sat` and `tanh`, and the dead-zone width.
    pub boundary_layer: [f64; 5],
    /// Freeze the adaptation while |σ_i| < φ_i (not in the paper; ERRATA §9).
    pub dead_zone: bool,
}

impl Default for AismcConfig {
    fn default() -> Self {
        Self {
            lambda: [2.0; 5],
            eta0: [2.0, 5.0, 4.0, 4.0, 4.0],
            alpha: [0.1; 5],
            switching: Switching::Sat,
            boundary_layer: [0.05; 5],
            dead_zone: true,
        }
    }
}

impl AismcConfig {
    /// The configuration as printed in the paper: `sign`, adaptation everywhere.
    pub fn printed() -> Self {
        Self { switching: Switching::Sign, dead_zone: false, ..Self::default() }
    }
}

/// The AISMC and its internal state (ε and H).
#[derive(Debug, Clone)]
pub struct Aismc {
    cfg: AismcConfig,
    params: PlantParams,
    epsilon: Q5,
    eta: Q5,
    sigma: Q5,
}

impl Aismc {
    /// A controller using the nominal (payload-free) model of `params`.
    pub fn new(cfg: AismcConfig, params: PlantParams) -> Self {
        Self { cfg, params, epsilon: Q5::zeros(), eta: Q5::from(cfg.eta0), sigma: Q5::zeros() }
    }
}

impl Controller for Aismc {
    fn poll(&mut self, input: &ControlInput) -> Poll<Q5> {
        Poll::Ready(self.control(&input.obs, &input.reference, input.period))
    }

    fn adaptive_gains(&self) -> Option<Q5> {
        Some(self.eta)
    }

    fn sliding_surface(&self) -> Option<Q5> {
        Some(self.sigma)
    }
}

impl Aismc {
    /// The generalized control for this control period of length `dt` seconds (eqs 10–17).
    pub fn control(&mut self, obs: &Observation, r: &Reference, dt: f64) -> Q5 {
        let c = &self.cfg;
        let e = obs.q - r.q;
        let ed = obs.qd - r.qd;
        let lambda = Q5::from(c.lambda);
        let sigma = ed + lambda.component_mul(&e) + self.epsilon;
        let (m, bias) = reduced(&self.params, &obs.q, &obs.qd);
        let u_o = bias + m * (r.qdd - lambda.component_mul(&ed) - e);
        let t = Q5::from_fn(|i, _| {
            let (s, phi) = (sigma[i], c.boundary_layer[i]);
            match c.switching {
                Switching::Sign => {
                    if s > 0.0 {
                        1.0
                    } else if s < 0.0 {
                        -1.0
                    } else {
                        0.0
                    }
                }
                Switching::Sat => (s / phi).clamp(-1.0, 1.0),
                Switching::Tanh => (s / phi).tanh(),
            }
        });
        let u_w = -(m * self.eta.component_mul(&t));
        // Integrate ε̇ = e and Ḣ = |σ|/α over this period (forward Euler, held like the output).
        self.epsilon += e * dt;
        for i in 0..5 {
            let frozen = c.dead_zone && sigma[i].abs() < c.boundary_layer[i];
            if !frozen {
                self.eta[i] += sigma[i].abs() / c.alpha[i] * dt;
            }
        }
        self.sigma = sigma;
        u_o + u_w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Phase;

    #[test]
    fn the_gains_adapt_only_while_off_the_surface_and_the_integral_builds() {
        let p = PlantParams::default();
        let mut c = Aismc::new(AismcConfig::default(), p);
        let mut q = Q5::zeros();
        q[1] = 7.0;
        let r = Reference { q, qd: Q5::zeros(), qdd: Q5::zeros(), phase: Phase::Stabilise };
        let eta0 = c.adaptive_gains().unwrap();
        c.control(&Observation { q, qd: Q5::zeros() }, &r, 1e-3);
        assert_eq!(c.sliding_surface(), Some(Q5::zeros()), "on the reference σ = 0");
        assert_eq!(c.adaptive_gains().unwrap(), eta0, "and H does not grow");
        let mut off = q;
        off[1] -= 0.2;
        c.control(&Observation { q: off, qd: Q5::zeros() }, &r, 1e-3);
        let sigma = c.sliding_surface().unwrap();
        assert!(sigma[1] < 0.0, "below: σ_z < 0");
        assert!(c.adaptive_gains().unwrap()[1] > eta0[1], "η_z grows with |σ_z|");
    }
}
