//! Chain controllers behind one small interface (like RotorPy's): given a control tick's input
//! (the chain's observed state and the reference), answer the generalized control
//! u = [u_x, u_z, u_Θ1, u_Θ2, u_Θ3] of eq (9), or "not yet". Allocation to MAV thrusts and
//! attitudes happens downstream ([`crate::allocation`]).
//!
//! Control is a poll ([`Controller::poll`]), so a controller elsewhere is just another
//! controller, as ArduPilot SITL's JSON backend is just another `Aircraft`: the built-in ones
//! ([`Aismc`], [`Pd`]) answer at once; one that asks a process over the wire answers
//! [`Poll::Pending`] until its answer is in, and the simulation holds the tick (stepping nothing)
//! and asks again with the same input. A controller may also have the last word on the per-MAV
//! commands the allocation made of its u ([`Controller::actuate`]): a learned policy's corrections,
//! or commands of its own.

pub mod aismc;
pub mod pd;

use std::any::Any;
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

/// What each MAV is told to do until the next control tick: the allocation's output, after any
/// [`Controller::actuate`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MavCommand {
    /// f_i, N (the simulation keeps it within the allocation's `f_min`..`f_max`).
    pub thrust: [f64; 4],
    /// θ_i^d: the attitude set-point of each MAV's attitude loop, rad.
    pub attitude: [f64; 4],
}

/// A chain controller (`Any`: whoever built one can reach it again through
/// [`crate::simulation::Simulation::controller_mut`]).
pub trait Controller: Send + Any {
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
    /// The controller's last word on the tick's per-MAV commands, which the allocation made of
    /// the u it answered (`input` is the tick's): unchanged by default; a policy adds its
    /// corrections here, or writes its own commands. A thrust outside the limits is clamped (and
    /// counts as saturated); a command that is not finite ends the run as diverged.
    fn actuate(&mut self, _input: &ControlInput, _command: &mut MavCommand) {}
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

    /// A policy that commands MAV 1 directly and tilts MAV 4, on top of the AISMC.
    struct Override {
        inner: Aismc,
        thrust: f64,
        ticks: u32,
    }

    impl Controller for Override {
        fn poll(&mut self, input: &ControlInput) -> Poll<Q5> {
            self.inner.poll(input)
        }
        fn actuate(&mut self, _: &ControlInput, command: &mut MavCommand) {
            self.ticks += 1;
            command.thrust[0] = self.thrust;
            command.attitude[3] = 0.1;
        }
    }

    #[test]
    fn a_controller_has_the_last_word_on_each_mav_within_the_limits_and_is_reached_again() {
        use crate::scenario::{RunLength, ScenarioConfig};
        use crate::simulation::{ExitStatus, Simulation, StepOutcome};
        let cfg = ScenarioConfig::default();
        let inner = Aismc::new(cfg.aismc, cfg.plant);
        let c = Box::new(Override { inner, thrust: 99.0, ticks: 0 });
        let mut sim = Simulation::with_controller(cfg.clone(), RunLength::fixed(10.0).unwrap(), c).unwrap();
        assert!(sim.controller_mut::<Aismc>().is_none(), "another type");
        for _ in 0..3 {
            assert_eq!(sim.step(&mut |_| {}), StepOutcome::Stepped);
        }
        let s = sim.sample();
        let f_max = cfg.allocation.f_max;
        assert_eq!((s.allocation.thrust[0], s.allocation.demand[0]), (f_max, 99.0), "clamped, demand kept");
        assert!(s.allocation.saturated[0]);
        assert_eq!(s.attitude_setpoint[3], 0.1);
        assert_eq!(s.attitude_setpoint[1], s.allocation.attitude, "the others as allocated");
        assert_eq!(sim.controller_mut::<Override>().map(|c| c.ticks), Some(3));
        // A command that is not finite ends the run, never reaching the plant.
        sim.controller_mut::<Override>().unwrap().thrust = f64::NAN;
        assert_eq!(sim.step(&mut |_| {}), StepOutcome::Ended);
        assert!(
            matches!(sim.exit(), Some(ExitStatus::Diverged { reason, .. }) if reason.contains("MAV commands"))
        );
        assert_eq!(sim.plant().steps(), 3);
    }
}
