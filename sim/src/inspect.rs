//! The model at one state (the `inspect` command, and `mluas.inspect` in Python): evaluates the
//! full and reduced models at a state given as JSON, so a researcher can check them against their
//! own derivation.

use mluas_protocol::inspect::{Energy, InspectReport, InspectRequest, Positions, Reduced};
use nalgebra::{Dim, Matrix, RawStorage};

use crate::dynamics::{ChainModel, Q5, reduced};
use crate::geometry::{Q, link, payload, rotor};
use crate::params::{ParamError, PlantParams};

/// Why a request could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The input is not valid JSON of the expected shape.
    #[error("invalid input: {0}")]
    Json(#[from] serde_json::Error),
    /// A number is NaN or infinite.
    #[error("{field}[{index}]: must be a finite number (got {value})")]
    NonFinite {
        /// The input field.
        field: &'static str,
        /// Index in the field's array.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A parameter override is unknown or out of range.
    #[error("params.{0}")]
    Param(#[from] ParamError),
    /// The mass matrix could not be factorized.
    #[error("mass matrix is not positive definite at this state")]
    Singular,
}

/// Parses one JSON request and evaluates it.
pub fn inspect_json(text: &str) -> Result<InspectReport, InspectError> {
    inspect(&serde_json::from_str(text)?)
}

/// Evaluates the model at the requested state, all three payloads attached.
pub fn inspect(req: &InspectRequest) -> Result<InspectReport, InspectError> {
    let fields: [(&'static str, &[f64]); 4] = [
        ("q", &req.q),
        ("qdot", &req.qdot),
        ("thrust", &req.thrust),
        ("rotor_attitude", &req.rotor_attitude),
    ];
    for (field, values) in fields {
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(InspectError::NonFinite { field, index, value });
        }
    }
    let mut params = PlantParams::default();
    for (name, &value) in &req.params {
        params.set(name, value)?;
    }
    let model = ChainModel::new(&params, params.m_p);
    let (q, qd) = (Q::from(req.q), Q::from(req.qdot));
    let (m, bias) = model.mass_and_bias(&q, &qd);
    let thrust = model.thrust_force(&q, &req.thrust, &req.rotor_attitude);
    let friction = model.friction_force(&qd);
    let accel = model.accel(&q, &qd, &(thrust + friction)).ok_or(InspectError::Singular)?;
    let (kinetic, potential) = (model.kinetic_energy(&q, &qd), model.potential_energy(&q));
    let at = |p: nalgebra::Vector2<f64>| [p.x, p.y];
    let (l, lp) = (params.l_l, &params.l_p);
    let q5 = Q5::from_fn(|i, _| q[i]);
    let qd5 = Q5::from_fn(|i, _| qd[i]);
    let (m5, b5) = reduced(&params, &q5, &qd5);
    Ok(InspectReport {
        mass_matrix: rows(&m),
        bias: bias.iter().copied().collect(),
        thrust_force: thrust.iter().copied().collect(),
        friction_force: friction.iter().copied().collect(),
        accel: accel.iter().copied().collect(),
        energy: Energy { kinetic, potential, total: kinetic + potential },
        positions: Positions {
            rotors: core::array::from_fn(|i| at(rotor(i).position(&q, l, lp))),
            links: core::array::from_fn(|j| at(link(j).position(&q, l, lp))),
            payloads: core::array::from_fn(|j| at(payload(j).position(&q, l, lp))),
        },
        reduced: Reduced { mass_matrix: rows(&m5), bias: b5.iter().copied().collect() },
    })
}

fn rows<R: Dim, C: Dim, S: RawStorage<f64, R, C>>(m: &Matrix<f64, R, C, S>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}
