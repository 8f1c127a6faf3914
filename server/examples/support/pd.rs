//! The paper's PD law with model feed-forward (§V), as the example lockstep controllers answer with
//! it: u = −K_P e − K_V ė + M(q^d) q̈^d + C q̇^d + G(q^d), in the server's order of operations, so
//! that with these gains an external run equals the built-in `pd` one.

use mluas_protocol::streams::ControlRequest;

/// K_P, the built-in `pd` controller's default gains.
const KP: [f64; 5] = [25.02, 25.02, 5.92, 6.14, 5.92];
/// K_V, the same.
const KV: [f64; 5] = [16.68, 16.68, 3.945, 4.095, 3.945];

/// u for request `r`, from the reduced model at the reference (`model_ref`).
pub fn pd(r: &ControlRequest) -> [f64; 5] {
    core::array::from_fn(|i| {
        let ff = (0..5).fold(0.0, |acc, j| acc + r.model_ref.mass[i][j] * r.qdd_ref[j]);
        -KP[i] * (r.q[i] - r.q_ref[i]) - KV[i] * (r.qd[i] - r.qd_ref[i]) + ff + r.model_ref.bias[i]
    })
}
