//! The run lifecycle: the run's simulation, its number, mode and mission, and the controller that
//! flies it (built in, or the one external controller, which outlives runs). A run whose
//! controller has not answered a control tick is held ([`Lifecycle::held`]) until it does.

use std::time::Instant;

use mluas_protocol::Event;
use mluas_protocol::api::SimStatus;
use mluas_protocol::mission::{ActiveMission, MissionStart};
use mluas_protocol::state::{Clock, RunMode};
use mluas_protocol::streams::ControlCommand;
use mluas_sim::control::{Controller, built_in};
use mluas_sim::scenario::{ConfigError, RunLength, ScenarioConfig};
use mluas_sim::simulation::{Simulation, StepOutcome};

use super::lockstep::{ExternalController, Offer, Wait};
use super::refusal::Refusal;
use crate::config::check_control_source;
use mluas_sim::wire::active_mission;

/// The run and what flies it.
pub(super) struct Lifecycle {
    sim: Simulation,
    length: RunLength,
    /// The run's number (1, 2, …).
    number: u64,
    mission: ActiveMission,
    mode: RunMode,
    /// The controller for `external` runs, when the loop has a lockstep link.
    external: Option<ExternalController>,
    /// Whether the controller holds the current control tick (it answered "not yet").
    held: bool,
    /// Whether any tick of this run was held: the controller paces the steps, not the clock.
    paced_by_controller: bool,
}

impl Lifecycle {
    /// Run 1 of `cfg`, in `mode`.
    pub(super) fn new(
        cfg: ScenarioConfig,
        length: RunLength,
        mode: RunMode,
        external: Option<ExternalController>,
    ) -> Result<Self, ConfigError> {
        let controller = controller(external.as_ref(), &cfg, 1)?;
        let sim = Simulation::with_controller(cfg, length, controller)?;
        let mission = active_mission(&sim, 1, MissionStart::NewRun);
        Ok(Self { sim, length, number: 1, mission, mode, external, held: false, paced_by_controller: false })
    }

    /// A new run of `cfg` from the ground at t = 0 (its mode is the caller's to set).
    pub(super) fn start(&mut self, cfg: ScenarioConfig) -> Result<(), Refusal> {
        let controller = controller(self.external.as_ref(), &cfg, self.number + 1)?;
        self.sim = Simulation::with_controller(cfg, self.length, controller)?;
        self.number += 1;
        (self.held, self.paced_by_controller) = (false, false);
        self.record_mission(MissionStart::NewRun);
        Ok(())
    }

    /// One physics step, its events to `on_event`.
    pub(super) fn step(&mut self, on_event: &mut dyn FnMut(Event)) -> StepOutcome {
        let outcome = self.sim.step(on_event);
        self.held = outcome == StepOutcome::AwaitingControl;
        self.paced_by_controller |= self.held;
        outcome
    }

    /// What the held tick waits for at `now` (`None`: no tick is held). A run held for a
    /// controller that is not the external one cannot happen (the built-in ones always answer).
    pub(super) fn wait(&self, failsafe: bool, now: Instant) -> Option<Wait> {
        self.held.then(|| self.external.as_ref().map_or(Wait::Answered, |x| x.wait(failsafe, now)))
    }

    /// An external controller's answer (no external controller: stale).
    pub(super) fn offer(&self, cmd: &ControlCommand) -> Offer {
        self.external.as_ref().map_or(Offer::Stale, |x| x.offer(cmd))
    }

    /// How long the external controller is waited for, if there is one.
    pub(super) fn timeout(&self) -> Option<std::time::Duration> {
        self.external.as_ref().map(ExternalController::timeout)
    }

    /// A command was applied: the tick is asked again (a re-plan may have withdrawn it).
    pub(super) fn unhold(&mut self) {
        self.held = false;
    }

    /// The simulation's mission is the active one now.
    pub(super) fn record_mission(&mut self, start: MissionStart) {
        self.mission = active_mission(&self.sim, self.number, start);
    }

    /// The run's simulation.
    pub(super) fn sim(&self) -> &Simulation {
        &self.sim
    }
    /// The same, to change (commands).
    pub(super) fn sim_mut(&mut self) -> &mut Simulation {
        &mut self.sim
    }
    /// The run's number.
    pub(super) fn number(&self) -> u64 {
        self.number
    }
    /// The active mission.
    pub(super) fn mission(&self) -> ActiveMission {
        self.mission
    }
    /// The loop's mode.
    pub(super) fn mode(&self) -> RunMode {
        self.mode
    }
    /// Sets it (the caller starts and stops the clocks).
    pub(super) fn set_mode(&mut self, mode: RunMode) {
        self.mode = mode;
    }
    /// Whether this run's controller paces its steps (it has held a tick).
    pub(super) fn paced_by_controller(&self) -> bool {
        self.paced_by_controller
    }
    /// The status answered to commands.
    pub(super) fn status(&self, clock: Clock) -> SimStatus {
        SimStatus {
            mode: self.mode,
            clock,
            sim_time: self.sim.plant().time(),
            steps: self.sim.plant().steps(),
            run: self.number,
        }
    }
}

/// The controller of run `run` of `cfg`: its built-in one, or the external controller.
fn controller(
    external: Option<&ExternalController>,
    cfg: &ScenarioConfig,
    run: u64,
) -> Result<Box<dyn Controller>, ConfigError> {
    check_control_source(cfg.controller, external.is_some())?;
    let built = built_in(cfg.controller, cfg.aismc, cfg.pd, cfg.plant);
    Ok(built.or_else(|| external.map(|x| x.for_run(run, cfg.plant))).expect("checked: external has its link"))
}
