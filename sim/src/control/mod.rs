//! Chain controllers behind one small interface (like RotorPy's): given the chain's state and the
//! reference, return the generalized control u = [u_x, u_z, u_Θ1, u_Θ2, u_Θ3] of eq (9). Allocation
//! to MAV thrusts and attitudes happens downstream ([`crate::allocation`]).

pub mod aismc;
pub mod pd;

use crate::dynamics::Q5;
use crate::trajectory::Reference;

pub use aismc::{Aismc, AismcConfig, Switching};
pub use mluas_protocol::ControllerKind;
pub use pd::{Pd, PdConfig};

/// What a controller sees: the chain's reduced state (the payloads are unmeasured disturbances).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// q = [x, z, Θ1, Θ2, Θ3].
    pub q: Q5,
    /// q̇.
    pub qd: Q5,
}

/// A chain controller.
pub trait Controller: Send {
    /// The generalized control for this control period of length `dt` seconds.
    fn control(&mut self, obs: &Observation, reference: &Reference, dt: f64) -> Q5;
    /// Adaptive gains H = diag(η), if the controller has any.
    fn adaptive_gains(&self) -> Option<Q5> {
        None
    }
    /// The sliding variable σ, if the controller has one.
    fn sliding_surface(&self) -> Option<Q5> {
        None
    }
}
