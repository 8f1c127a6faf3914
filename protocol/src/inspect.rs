//! Input and output of `mluas-server inspect`: the model evaluated at one state.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// One state at which to evaluate the model. All three payloads are attached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InspectRequest {
    /// q = [x, z, Θ1, Θ2, Θ3, β1, β2, β3]: m and rad (angles clockwise-positive, z up).
    pub q: [f64; 8],
    /// q̇: the eight rates, m/s and rad/s.
    pub qdot: [f64; 8],
    /// f_1..f_4: MAV thrusts, N.
    pub thrust: [f64; 4],
    /// θ_1..θ_4: MAV attitudes, rad (thrust along [sin θ_i, cos θ_i]).
    pub rotor_attitude: [f64; 4],
    /// Overrides of Table I by name: m_r, I_r, m_l, I_l, l_l, g, m_p1..3, l_p1..3, gamma1..3.
    #[serde(default)]
    pub params: BTreeMap<String, f64>,
}

/// Kinetic, potential (g Σ m z, zero at z = 0) and total energy, J.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Energy {
    /// ½ q̇ᵀ M q̇ (the rotor spin, which `inspect` is not given, is not included).
    pub kinetic: f64,
    /// g Σ m_b z_b over rotors, links and payloads.
    pub potential: f64,
    /// kinetic + potential.
    pub total: f64,
}

/// Positions of the bodies, each [x, z] in m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Positions {
    /// MAVs 1–4.
    pub rotors: [[f64; 2]; 4],
    /// Link centres 1–3.
    pub links: [[f64; 2]; 3],
    /// Payloads 1–3.
    pub payloads: [[f64; 2]; 3],
}

/// The reduced model of eq (9): q = [x, z, Θ1, Θ2, Θ3].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reduced {
    /// M(q), 5×5, rows as arrays.
    pub mass_matrix: Vec<Vec<f64>>,
    /// C(q,q̇)q̇ + G(q), 5.
    pub bias: Vec<f64>,
}

/// The full model evaluated at the requested state: M q̈ + bias = thrust_force + friction_force.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InspectReport {
    /// M(q), 8×8, rows as arrays.
    pub mass_matrix: Vec<Vec<f64>>,
    /// C(q,q̇)q̇ + G(q), 8.
    pub bias: Vec<f64>,
    /// Σ J_riᵀ F_i: generalized thrust force, 8.
    pub thrust_force: Vec<f64>,
    /// Generalized payload–link friction force, 8.
    pub friction_force: Vec<f64>,
    /// q̈, 8.
    pub accel: Vec<f64>,
    /// Mechanical energy.
    pub energy: Energy,
    /// Body positions.
    pub positions: Positions,
    /// The reduced model of eq (9).
    pub reduced: Reduced,
}
