//! PD with model feed-forward, the paper's comparison (§V):
//! u = −K_P e − K_V ė + M(q^d) q̈^d + C(q^d, q̇^d) q̇^d + G(q^d), with the reduced model of eq (9).
//! Without an integral term it sags under the payloads' weight, which it does not model.

use serde::{Deserialize, Serialize};

use std::task::Poll;

use super::{ControlInput, Controller, Observation};
use crate::dynamics::{Q5, reduced};
use crate::params::PlantParams;
use crate::trajectory::Reference;

/// PD gains over [x, z, Θ1, Θ2, Θ3].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PdConfig {
    /// K_P. Default: ω² m_ii with ω = 3 rad/s and m_ii the nominal M(0) diagonal
    /// (2.78 kg, 2.78 kg, 0.6575, 0.6825, 0.6575 kg m²).
    pub kp: [f64; 5],
    /// K_V. Default: 2 ζ ω m_ii with ζ = 1.
    pub kv: [f64; 5],
}

impl Default for PdConfig {
    fn default() -> Self {
        Self { kp: [25.02, 25.02, 5.92, 6.14, 5.92], kv: [16.68, 16.68, 3.945, 4.095, 3.945] }
    }
}

/// The PD controller (stateless).
#[derive(Debug, Clone)]
pub struct Pd {
    cfg: PdConfig,
    params: PlantParams,
}

impl Pd {
    /// A PD controller using the nominal model of `params`.
    pub fn new(cfg: PdConfig, params: PlantParams) -> Self {
        Self { cfg, params }
    }
}

impl Controller for Pd {
    fn poll(&mut self, input: &ControlInput) -> Poll<Q5> {
        Poll::Ready(self.control(&input.obs, &input.reference))
    }
}

impl Pd {
    /// The generalized control: PD on the error around the nominal model's feedforward.
    pub fn control(&self, obs: &Observation, r: &Reference) -> Q5 {
        let (m, bias) = reduced(&self.params, &r.q, &r.qd);
        let e = obs.q - r.q;
        let ed = obs.qd - r.qd;
        -Q5::from(self.cfg.kp).component_mul(&e) - Q5::from(self.cfg.kv).component_mul(&ed) + m * r.qdd + bias
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Phase;

    #[test]
    fn on_the_reference_pd_is_its_feedforward_and_an_error_is_pushed_back() {
        let p = PlantParams::default();
        let pd = Pd::new(PdConfig::default(), p);
        let mut q = Q5::zeros();
        q[1] = 7.0;
        let r = Reference { q, qd: Q5::zeros(), qdd: Q5::zeros(), phase: Phase::Stabilise };
        let (m, bias) = reduced(&p, &r.q, &r.qd);
        let on = pd.control(&Observation { q, qd: Q5::zeros() }, &r);
        assert!((on - (m * r.qdd + bias)).amax() < 1e-12, "hover feedforward");
        let mut low = q;
        low[1] -= 0.1;
        let pushed = pd.control(&Observation { q: low, qd: Q5::zeros() }, &r);
        assert!(pushed[1] > on[1], "below the reference: more lift");
    }
}
