//! Chain controllers behind one small interface (like RotorPy's): given a control tick's input
//! (the chain's observed state and the reference), answer the generalized control
//! u = [u_x, u_z, u_Θ1, u_Θ2, u_Θ3] of eq (9), or "not yet". Allocation to MAV thrusts and
//! attitudes happens downstream ([`crate::allocation`]).
//!
//! Control is a poll ([`Controller::poll`]), so a controller elsewhere is just another
//! controller, as ArduPilot SITL's JSON backend is just another `Aircraft`: the built-in ones
//! ([`Aismc`], [`Pd`]) answer at once; one that asks a process over the wire answers
//! [`Poll::Pending`] until its answer is in, and the simulation holds the tick (stepping nothing)
//! and asks again with the same input.

pub mod aismc;
pub mod pd;

use std::task::Poll;

use crate::dynamics::Q5;
use crate::params::PlantParams;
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

/// The input of one control tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput {
    /// Sim time of the tick, s.
    pub t: f64,
    /// The control period, s.
    pub period: f64,
    /// What the controller observes.
    pub obs: Observation,
    /// The reference at `t`.
    pub reference: Reference,
}

/// A chain controller.
pub trait Controller: Send {
    /// The generalized control u for the control tick of `input` (held for `input.period`), or
    /// [`Poll::Pending`]: not yet. The simulation then steps nothing and polls again with the same
    /// input until the answer is ready; a withdrawn tick (the plan changed) is polled with a new
    /// input.
    fn poll(&mut self, input: &ControlInput) -> Poll<Q5>;
    /// Adaptive gains H = diag(η), if the controller has any.
    fn adaptive_gains(&self) -> Option<Q5> {
        None
    }
    /// The sliding variable σ, if the controller has one.
    fn sliding_surface(&self) -> Option<Q5> {
        None
    }
}

/// The built-in controller of `kind` for the plant `params`; `None` for
/// [`ControllerKind::External`], which is flown by a controller outside the simulation (the
/// server's lockstep link) and handed to it ready-made.
pub fn built_in(
    kind: ControllerKind,
    aismc: AismcConfig,
    pd: PdConfig,
    params: PlantParams,
) -> Option<Box<dyn Controller>> {
    match kind {
        ControllerKind::Aismc => Some(Box::new(Aismc::new(aismc, params))),
        ControllerKind::Pd => Some(Box::new(Pd::new(pd, params))),
        ControllerKind::External => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Q5;
    use crate::mission::{Mission, Timing, plan};
    use crate::trajectory::Start;

    #[test]
    fn the_built_in_controllers_answer_at_once_and_external_is_not_built_in() {
        let p = PlantParams::default();
        assert!(built_in(ControllerKind::External, AismcConfig::default(), PdConfig::default(), p).is_none());
        let tr = plan(&Mission::default(), &p, &Timing::default(), Start::default()).unwrap();
        let input = ControlInput {
            t: 0.0,
            period: 1e-3,
            obs: Observation { q: Q5::zeros(), qd: Q5::zeros() },
            reference: tr.at(0.0),
        };
        for kind in [ControllerKind::Aismc, ControllerKind::Pd] {
            let mut c = built_in(kind, AismcConfig::default(), PdConfig::default(), p).unwrap();
            assert!(matches!(c.poll(&input), Poll::Ready(u) if u.iter().all(|v| v.is_finite())), "{kind:?}");
        }
    }
}
