//! The loop's state machine, with its clock injected: the run lifecycle (the run's simulation, its
//! number, mode and mission), when the next step is due, the step and what it publishes. No thread
//! and no sleeping here ([`super`] owns those), so the tests drive it with instants of their own.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use arc_swap::ArcSwap;
use mluas_protocol::Event;
use mluas_protocol::api::SimStatus;
use mluas_protocol::mission::{ActiveMission, MissionStart};
use mluas_protocol::state::{LoopStats, RunMode};
use mluas_protocol::streams::{BusEvent, ControlCommand};
use mluas_sim::control::ControllerKind;
use mluas_sim::dynamics::Q5;
use mluas_sim::scenario::{ConfigError, RunLength, ScenarioConfig};
use mluas_sim::simulation::{Simulation, StepOutcome};
use tokio::sync::broadcast;

use super::command::{Refusal, Reply};
use super::liveness::Liveness;
use super::lockstep::{Lockstep, Wait, check_control_source};
use super::meter::Meter;
use super::pacing::{Histogram, Pacer, RESYNC_PERIODS};
use super::{LoopConfig, Shared};
use crate::snapshot::{Snapshot, active_mission};

/// Paced at a period of at least this, the loop publishes a snapshot after every step, s.
const PUBLISH_EVERY_STEP_PERIOD: f64 = 100e-6;
/// Faster (and free-running), it publishes at most once per this interval of wall time.
const PUBLISH_INTERVAL: Duration = Duration::from_micros(1000);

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
    pub(super) sim: Simulation,
    length: RunLength,
    run: u64,
    pub(super) mission: ActiveMission,
    pub(super) mode: RunMode,
    pub(super) pacer: Pacer,
    lockstep: Option<Lockstep>,
    notices: broadcast::Sender<BusEvent>,
    published: Arc<ArcSwap<Snapshot>>,
    events: Vec<Event>,
    histogram: Histogram,
    pub(super) stats: LoopStats,
    meter: Meter,
    dropped: Arc<AtomicU64>,
    owner: Arc<super::lockstep::Owner>,
    liveness: Arc<Liveness>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    last_publish: Instant,
}

impl Core {
    /// The loop of `cfg` at `now`, its first snapshot published.
    pub fn new(cfg: LoopConfig, shared: Shared, now: Instant) -> Result<Self, ConfigError> {
        check_control_source(cfg.scenario.controller, cfg.lockstep.is_some())?;
        let sim = Simulation::new(cfg.scenario, cfg.length)?;
        let mission = active_mission(&sim, 1, MissionStart::NewRun);
        let mode = if cfg.start_paused { RunMode::Paused } else { RunMode::Running };
        let first = Snapshot::capture(&sim, 1, mode, cfg.pace.clock(), mission, LoopStats::default());
        Ok(Self {
            sim,
            length: cfg.length,
            run: 1,
            mission,
            mode,
            pacer: Pacer::new(cfg.pace, now),
            lockstep: cfg.lockstep.map(|link| Lockstep::new(link, shared.owner.clone())),
            owner: shared.owner,
            notices: shared.notices,
            published: Arc::new(ArcSwap::from_pointee(first)),
            events: Vec::with_capacity(16),
            histogram: Histogram::default(),
            stats: LoopStats::default(),
            meter: Meter::new(!cfg.start_paused, now),
            dropped: shared.dropped,
            liveness: shared.liveness,
            stop: shared.stop,
            last_publish: now,
        })
    }

    /// Where the snapshots are published.
    pub fn published(&self) -> Arc<ArcSwap<Snapshot>> {
        self.published.clone()
    }

    /// Whether the loop is meant to step (running, or held in the lockstep failsafe).
    pub fn is_stepping(&self) -> bool {
        matches!(self.mode, RunMode::Running | RunMode::Failsafe)
    }

    /// What to do at `now`: step, or wait for input until a deadline (the next tick's, or the
    /// lockstep timeout's). Enters the lockstep failsafe when the controller has been silent.
    pub fn next(&mut self, now: Instant) -> Next {
        if !self.is_stepping() {
            return Next::Wait(None);
        }
        if let Some((seq, input)) = self.sim.lockstep_request() {
            let failsafe = self.mode == RunMode::Failsafe;
            let wait = match self.lockstep.as_mut() {
                Some(link) => link.wait(seq, &input, self.run, self.sim.config(), failsafe, now),
                // Refused at start and on every new run; kept safe here: hold as for a silent controller.
                None => Wait::Silent(now + Duration::from_secs(1)),
            };
            return match wait {
                Wait::Silent(_) if !failsafe => {
                    let timeout = self.lockstep.as_ref().map_or(Duration::ZERO, Lockstep::timeout);
                    self.set_failsafe(true, &format!("no command for request {seq} within {timeout:?}"), now);
                    self.next(now) // in the failsafe now: the request goes out again at once
                }
                Wait::Until(t) | Wait::Silent(t) => Next::Wait(Some(t)),
            };
        }
        match self.pacer.deadline(self.sim.config().dt) {
            Some(deadline) if deadline > now => Next::Wait(Some(deadline)),
            _ => Next::Step,
        }
    }

    /// The tick that [`Core::next`] said was due at `now`: its lateness measured, one step taken.
    pub fn step(&mut self, now: Instant) {
        let dt = self.sim.config().dt;
        let lockstep = self.sim.config().controller == ControllerKind::External;
        if let (Some(deadline), Some(period)) = (self.pacer.deadline(dt), self.pacer.pace.period(dt)) {
            let late = now.saturating_duration_since(deadline).as_secs_f64();
            if lockstep && late > period {
                // The external controller sets the pace: no catching up on its delays.
                self.pacer.reanchor(now);
            } else {
                self.histogram.record(late * 1e6);
                if late > period {
                    self.stats.overruns += 1;
                }
                if late > RESYNC_PERIODS * period {
                    self.stats.resyncs += 1;
                    self.pacer.reanchor(now);
                }
            }
        }
        if !self.step_once(now) {
            return;
        }
        self.pacer.tick();
        let every_step = self.pacer.pace.period(dt).is_some_and(|p| p >= PUBLISH_EVERY_STEP_PERIOD);
        if every_step || !self.is_stepping() || now - self.last_publish >= PUBLISH_INTERVAL {
            self.publish(now);
        }
    }

    /// One physics step, with its events sent out; false if none was taken (an answer is missing).
    pub(super) fn step_once(&mut self, now: Instant) -> bool {
        let mut events = std::mem::take(&mut self.events);
        let outcome = self.sim.step(&mut |e| events.push(e));
        if outcome == StepOutcome::AwaitingControl {
            self.events = events;
            return false;
        }
        self.stats.steps += 1;
        self.stats.sim_time += self.sim.config().dt;
        self.liveness.stepped(now);
        let mut replanned = false;
        for event in events.drain(..) {
            replanned |= matches!(event, Event::InterceptReplanned { .. } | Event::InterceptAborted { .. });
            let _ = self.notices.send(BusEvent::Run { run: self.run, event });
        }
        if replanned {
            self.announce_mission(MissionStart::Replanned);
        }
        self.events = events;
        if outcome == StepOutcome::Ended {
            self.set_mode(RunMode::Ended, now);
        }
        true
    }

    /// An external controller's answer.
    pub fn on_control(&mut self, cmd: &ControlCommand, now: Instant) {
        let controller = cmd.controller.as_deref();
        if self.lockstep.as_ref().is_some_and(|l| !l.may_answer(controller)) {
            self.owner.refuse();
            self.stats.foreign_controls = self.owner.foreign();
            return;
        }
        if self.sim.answer(cmd.seq, Q5::from(cmd.u)).is_err() {
            self.stats.stale_controls += 1;
            return;
        }
        if let Some(l) = self.lockstep.as_mut() {
            l.answered_by(controller);
        }
        if self.mode == RunMode::Failsafe {
            self.set_failsafe(false, "the external controller answered again", now);
        }
    }

    pub(super) fn set_mode(&mut self, mode: RunMode, now: Instant) {
        let was_running = self.meter.is_running();
        let running = matches!(mode, RunMode::Running | RunMode::Failsafe);
        self.meter.set_running(running, now);
        if running && !was_running {
            self.pacer.reanchor(now);
        }
        self.mode = mode;
    }

    fn set_failsafe(&mut self, active: bool, reason: &str, now: Instant) {
        if active == (self.mode == RunMode::Failsafe) {
            return;
        }
        if active {
            self.stats.failsafes += 1;
            self.mode = RunMode::Failsafe;
        } else {
            self.mode = RunMode::Running;
            self.pacer.reanchor(now);
        }
        let notice = BusEvent::Failsafe {
            run: self.run,
            active,
            sim_time: self.sim.plant().time(),
            reason: reason.into(),
        };
        let _ = self.notices.send(notice);
        self.publish(now);
    }

    pub(super) fn status(&self) -> SimStatus {
        SimStatus {
            mode: self.mode,
            clock: self.pacer.pace.clock(),
            sim_time: self.sim.plant().time(),
            steps: self.sim.plant().steps(),
            run: self.run,
        }
    }

    /// Publishes the state a command left, then answers it: whoever reads the state after the
    /// answer sees the command applied.
    pub(super) fn answer<T>(&mut self, reply: Reply<T>, r: Result<T, Refusal>, now: Instant) {
        self.publish(now);
        let _ = reply.send(r);
    }

    /// A new run of `cfg` from the ground at t = 0: running unless the loop is paused.
    pub(super) fn start_run(&mut self, cfg: ScenarioConfig, now: Instant) -> Result<(), Refusal> {
        check_control_source(cfg.controller, self.lockstep.is_some())?;
        let mut sim = Simulation::new(cfg, self.length)?;
        sim.number_requests_after(self.sim.last_request());
        self.sim = sim;
        self.run += 1;
        if let Some(l) = self.lockstep.as_mut() {
            l.new_run();
        }
        self.announce_mission(MissionStart::NewRun);
        if self.mode == RunMode::Failsafe {
            self.set_failsafe(false, "a new run started", now);
        }
        let mode = if self.mode == RunMode::Paused { RunMode::Paused } else { RunMode::Running };
        self.set_mode(mode, now);
        self.pacer.reanchor(now);
        Ok(())
    }

    /// The simulation's mission is the active one now: recorded (announced by the caller, or by
    /// the event that comes with it).
    pub(super) fn record_mission(&mut self, start: MissionStart) {
        self.mission = active_mission(&self.sim, self.run, start);
    }

    /// The simulation's mission is the active one now: recorded and announced.
    pub(super) fn announce_mission(&mut self, start: MissionStart) {
        self.mission = active_mission(&self.sim, self.run, start);
        let _ = self.notices.send(BusEvent::Mission { mission: Box::new(self.mission) });
    }

    fn capture(&mut self, now: Instant) -> Snapshot {
        if self.meter.read(self.stats.sim_time, now) {
            self.stats.lateness = self.histogram.lateness();
            self.stats.real_time_factor = self.meter.real_time_factor;
        }
        self.stats.wall_time = self.meter.wall_running(now);
        self.stats.real_time_factor_total = self.meter.real_time_factor_total(self.stats.sim_time, now);
        self.stats.commands_dropped = self.dropped.load(Ordering::Relaxed);
        self.stats.foreign_controls = self.owner.foreign();
        Snapshot::capture(&self.sim, self.run, self.mode, self.pacer.pace.clock(), self.mission, self.stats)
    }

    /// Whether the loop has been asked to stop (a long command checks it between chunks).
    pub(super) fn stopping(&self) -> bool {
        self.stop.load(std::sync::atomic::Ordering::Acquire)
    }

    /// Publishes the snapshot of `now`.
    pub(super) fn publish(&mut self, now: Instant) {
        let snap = self.capture(now);
        self.published.store(Arc::new(snap));
        self.last_publish = now;
    }
}
