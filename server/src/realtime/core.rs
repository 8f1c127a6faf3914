//! The loop's state machine, with its clock injected: it composes the parts that own their state
//! (the run [`Lifecycle`], the [`Pacing`], the [`Metering`] and the [`Outbox`]) and says, at each
//! instant, whether to step or how long to wait. No thread and no sleeping here ([`super`] owns
//! those), so the tests drive it with instants of their own.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use arc_swap::ArcSwap;
use mluas_protocol::Event;
use mluas_protocol::api::SimStatus;
use mluas_protocol::mission::{ActiveMission, MissionStart};
use mluas_protocol::state::{LoopStats, RunMode};
use mluas_protocol::streams::{BusEvent, ControlCommand};
use mluas_sim::scenario::{ConfigError, ScenarioConfig};
use mluas_sim::simulation::{Simulation, StepOutcome};

use super::lifecycle::Lifecycle;
use super::liveness::Liveness;
use super::lockstep::{ExternalController, Offer, Wait};
use super::meter::Metering;
use super::outbox::Outbox;
use super::pacing::{Pace, Pacing};
use super::refusal::{Refusal, Reply};
use super::{LoopConfig, Shared};
use crate::snapshot::{LoopState, Snapshot};

/// Paced at a period of at least this, the loop publishes a snapshot after every step, s.
const PUBLISH_EVERY_STEP_PERIOD: f64 = 100e-6;
/// Faster (and free-running), it publishes at most once per this interval of wall time, and what
/// it has not yet published once it has waited this long ([`Core::publish_pending`]).
pub(super) const PUBLISH_INTERVAL: Duration = Duration::from_micros(1000);
/// How long a held run waits at most when no controller could answer (not reached: refused).
const NO_CONTROLLER_WAIT: Duration = Duration::from_secs(1);

/// What the loop should do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// Take a step now.
    Step,
    /// Wait for a command or a control answer, until this instant (`None`: no deadline).
    Wait(Option<Instant>),
}

/// The loop's own state: everything on the simulation thread.
pub struct Core {
    run: Lifecycle,
    pacing: Pacing,
    metering: Metering,
    outbox: Outbox,
    liveness: Arc<Liveness>,
    stop: Arc<AtomicBool>,
    /// How long a free-running lockstep run busy-waits for an answer.
    spin: Duration,
}

impl Core {
    /// The loop of `cfg` at `now`, its first snapshot published.
    pub fn new(cfg: LoopConfig, shared: Shared, now: Instant) -> Result<Self, ConfigError> {
        let spin = cfg.lockstep.as_ref().map_or(Duration::ZERO, |link| link.spin);
        let external = cfg.lockstep.map(|link| ExternalController::new(link, shared.owner.clone()));
        let mode = if cfg.start_paused { RunMode::Paused } else { RunMode::Running };
        let run = Lifecycle::new(cfg.scenario, cfg.length, mode, external)?;
        let state = LoopState {
            run: 1,
            mode,
            clock: cfg.pace.clock(),
            mission: run.mission(),
            stats: LoopStats::default(),
            paced_by_controller: false,
        };
        let first = Snapshot::capture(run.sim(), state);
        Ok(Self {
            run,
            pacing: Pacing::new(cfg.pace, now),
            metering: Metering::new(!cfg.start_paused, now, shared.dropped, shared.owner),
            outbox: Outbox::new(shared.notices, shared.published, first, now),
            liveness: shared.liveness,
            stop: shared.stop,
            spin,
        })
    }

    /// How long to busy-wait for input before sleeping: the lockstep spin while an external
    /// controller flies a free-running run, else none.
    pub fn spin(&self) -> Duration {
        if self.pacing.pace() == Pace::FreeRunning && self.run.paced_by_controller() {
            self.spin
        } else {
            Duration::ZERO
        }
    }

    /// Where the snapshots are published.
    pub fn published(&self) -> Arc<ArcSwap<Snapshot>> {
        self.outbox.published()
    }

    /// Whether the loop is meant to step (running, or held in the lockstep failsafe).
    pub fn is_stepping(&self) -> bool {
        matches!(self.run.mode(), RunMode::Running | RunMode::Failsafe)
    }

    /// What to do at `now`: step, or wait for input until a deadline (the next tick's, or, while
    /// the controller holds the tick, its timeout's). Enters the lockstep failsafe when the
    /// controller has been silent for the timeout.
    pub fn next(&mut self, now: Instant) -> Next {
        if !self.is_stepping() {
            return Next::Wait(None);
        }
        let failsafe = self.run.mode() == RunMode::Failsafe;
        match self.run.wait(failsafe, now) {
            None | Some(Wait::Answered) => {}
            Some(Wait::Silent(_)) if !failsafe => {
                let reason = format!("no command within {:?}", self.timeout());
                self.set_failsafe(true, &reason, now);
                return self.next(now); // in the failsafe now: the request goes out again at once
            }
            Some(Wait::Until(t) | Wait::Silent(t)) => return Next::Wait(Some(t)),
        }
        match self.pacing.deadline(self.sim().config().dt) {
            Some(deadline) if deadline > now => Next::Wait(Some(deadline)),
            _ => Next::Step,
        }
    }

    /// The tick that [`Core::next`] said was due at `now`: one step taken, its lateness measured,
    /// the state published (every step when paced slowly enough, else at most every
    /// [`PUBLISH_INTERVAL`]).
    pub fn step(&mut self, now: Instant) {
        if !self.step_once(now) {
            return;
        }
        let dt = self.sim().config().dt;
        self.pacing.stepped(dt, now, self.run.paced_by_controller());
        let every_step = self.pacing.pace().period(dt).is_some_and(|p| p >= PUBLISH_EVERY_STEP_PERIOD);
        if every_step || !self.is_stepping() || now - self.outbox.last_publish() >= PUBLISH_INTERVAL {
            self.publish(now);
        }
    }

    /// One physics step, with its events sent out; false if none was taken (the controller holds
    /// the tick).
    pub(super) fn step_once(&mut self, now: Instant) -> bool {
        let mut events = self.outbox.take_events();
        let was_paced = self.run.paced_by_controller();
        let outcome = self.run.step(&mut |e| events.push(e));
        if outcome == StepOutcome::AwaitingControl {
            self.outbox.restore(events);
            // The request goes out now: its timeout counts from here.
            let _ = self.run.wait(self.run.mode() == RunMode::Failsafe, now);
            if !was_paced {
                self.publish(now); // the services see who paces the run from its first held tick
            }
            return false;
        }
        self.metering.stepped(self.sim().config().dt);
        self.liveness.stepped(now);
        let replanned = events
            .iter()
            .any(|e| matches!(e, Event::InterceptReplanned { .. } | Event::InterceptAborted { .. }));
        let run = self.run.number();
        for event in events.drain(..) {
            self.outbox.notify(BusEvent::Run { run, event });
        }
        self.outbox.restore(events);
        if replanned {
            self.announce_mission(MissionStart::Replanned);
        }
        if outcome == StepOutcome::Ended {
            self.set_mode(RunMode::Ended, now);
        }
        true
    }

    /// An external controller's answer at `now` (a taken one ends the failsafe).
    pub fn on_control(&mut self, cmd: &ControlCommand, now: Instant) {
        let offer = self.run.offer(cmd);
        self.metering.offered(offer);
        if offer == Offer::Taken && self.run.mode() == RunMode::Failsafe {
            self.set_failsafe(false, "the external controller answered again", now);
        }
    }

    /// Sets the mode at `now`, starting or stopping the running clock (the deadlines re-anchor
    /// when it starts).
    pub(super) fn set_mode(&mut self, mode: RunMode, now: Instant) {
        let running = matches!(mode, RunMode::Running | RunMode::Failsafe);
        let was_running = self.metering.set_running(running, now);
        if running && !was_running {
            self.pacing.reanchor(now);
        }
        self.run.set_mode(mode);
    }

    fn set_failsafe(&mut self, active: bool, reason: &str, now: Instant) {
        if active == (self.run.mode() == RunMode::Failsafe) {
            return;
        }
        if active {
            self.metering.failsafe();
            self.run.set_mode(RunMode::Failsafe);
        } else {
            self.run.set_mode(RunMode::Running);
            self.pacing.reanchor(now);
        }
        let notice = BusEvent::Failsafe {
            run: self.run.number(),
            active,
            sim_time: self.sim().plant().time(),
            reason: reason.into(),
        };
        self.outbox.notify(notice);
        self.publish(now);
    }

    /// How long the external controller is waited for before the failsafe.
    fn timeout(&self) -> Duration {
        self.run.timeout().unwrap_or(NO_CONTROLLER_WAIT)
    }

    /// Publishes the state a command left, then answers it: whoever reads the state after the
    /// answer sees the command applied. The tick is asked again (the command may have withdrawn it).
    pub(super) fn answer<T>(&mut self, reply: Reply<T>, r: Result<T, Refusal>, now: Instant) {
        self.run.unhold();
        self.publish(now);
        let _ = reply.send(r);
    }

    /// A new run of `cfg` from the ground at t = 0: running unless the loop is paused.
    pub(super) fn start_run(&mut self, cfg: ScenarioConfig, now: Instant) -> Result<(), Refusal> {
        self.run.start(cfg)?;
        self.outbox.notify(BusEvent::Mission { mission: Box::new(self.run.mission()) });
        if self.run.mode() == RunMode::Failsafe {
            self.set_failsafe(false, "a new run started", now);
        }
        let mode = if self.run.mode() == RunMode::Paused { RunMode::Paused } else { RunMode::Running };
        self.set_mode(mode, now);
        self.pacing.reanchor(now);
        Ok(())
    }

    /// The simulation's mission is the active one now: recorded (announced by the caller, or by
    /// the event that comes with it).
    pub(super) fn record_mission(&mut self, start: MissionStart) {
        self.run.record_mission(start);
    }

    /// The simulation's mission is the active one now: recorded and announced.
    pub(super) fn announce_mission(&mut self, start: MissionStart) {
        self.run.record_mission(start);
        self.outbox.notify(BusEvent::Mission { mission: Box::new(self.run.mission()) });
    }

    /// Counts a command applied.
    pub(super) fn count_command(&mut self) {
        self.metering.command();
    }

    /// The loop's thread starts at `now`: the clocks run from here.
    pub(super) fn begin(&mut self, now: Instant) {
        self.set_mode(self.run.mode(), now);
        self.pacing.reanchor(now);
    }

    /// The pace.
    pub(super) fn pace(&self) -> Pace {
        self.pacing.pace()
    }

    /// Changes the pacing from `now`.
    pub(super) fn set_pace(&mut self, pace: Pace, now: Instant) {
        self.pacing.set_pace(pace, now);
    }

    /// The run's simulation.
    pub(super) fn sim(&self) -> &Simulation {
        self.run.sim()
    }
    /// The same, to change.
    pub(super) fn sim_mut(&mut self) -> &mut Simulation {
        self.run.sim_mut()
    }
    /// The loop's mode.
    pub(super) fn mode(&self) -> RunMode {
        self.run.mode()
    }
    /// The active mission.
    pub(super) fn mission(&self) -> ActiveMission {
        self.run.mission()
    }
    /// The status answered to commands.
    pub(super) fn status(&self) -> SimStatus {
        self.run.status(self.pacing.pace().clock())
    }

    /// Whether the loop has been asked to stop (a long command checks it between chunks).
    pub(super) fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    /// The loop's figures at `now`.
    pub(super) fn stats(&mut self, now: Instant) -> LoopStats {
        self.metering.stats(&self.pacing, now)
    }

    /// Publishes the snapshot of `now` if a step taken is not in the last one. The loop calls this
    /// once it has waited [`PUBLISH_INTERVAL`] for input: a free-running run publishes at most that
    /// often while it steps, so without it a run held for its controller's answer (a controller
    /// that stopped) would show a state some steps old until the failsafe.
    pub(super) fn publish_pending(&mut self, now: Instant) {
        if !self.outbox.holds(self.run.number(), self.run.sim().plant().steps()) {
            self.publish(now);
        }
    }

    /// Publishes the snapshot of `now`.
    pub(super) fn publish(&mut self, now: Instant) {
        let stats = self.stats(now);
        let r = &self.run;
        let state = LoopState {
            run: r.number(),
            mode: r.mode(),
            clock: self.pacing.pace().clock(),
            mission: r.mission(),
            stats,
            paced_by_controller: r.paced_by_controller(),
        };
        self.outbox.publish(Snapshot::capture(r.sim(), state), now);
    }
}
