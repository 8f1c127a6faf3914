//! The real-time loop: one OS thread (not a tokio worker) that owns the [`Simulation`], paces it
//! against absolute deadlines, applies commands at step boundaries, publishes a [`Snapshot`] after
//! each step and measures itself.
//!
//! Services never touch the simulation. They read the latest snapshot (an `ArcSwap`: a reader
//! never blocks the writer), subscribe to [`Notice`]s (a `broadcast` channel: a slow subscriber
//! lags and is told so, the loop never waits), and send [`Command`]s through a bounded queue with
//! `try_send`, so a full queue is refused at once instead of blocking anyone. Each command carries a
//! one-shot reply, sent when the loop has applied it.
//!
//! Pacing: step n after an anchor starts at `anchor + n·dt/time_scale`. Sleeping to an absolute
//! deadline (not for a period) means sim time never drifts from wall time; a tick that starts more
//! than one period late is an overrun, and a loop more than [`RESYNC_PERIODS`] periods behind
//! (a suspended process, say) re-anchors instead of racing to catch up.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use arc_swap::ArcSwap;
use mluas_protocol::api::SimStatus;
use mluas_protocol::mission::{ActiveMission, MissionStart};
use mluas_protocol::state::{Clock, ClockKind, Lateness, LoopStats, RunMode};
use mluas_protocol::streams::{ControlCommand, ControlRequest, ReducedModel};
use mluas_protocol::{ControllerKind, Event, MissionRequest};
use tokio::sync::{broadcast, oneshot};

use crate::sim::dynamics::{Q5, reduced};
use crate::sim::mission::plan;
use crate::sim::scenario::{ConfigError, ControlInput, ReplanError, ScenarioConfig, Simulation};
use crate::sim::trajectory::{Start, Trajectory};
use crate::snapshot::{Snapshot, active_mission};

/// A loop this many periods behind re-anchors its clock.
pub const RESYNC_PERIODS: f64 = 100.0;
/// Longest the loop sleeps or waits at once, so that a stop is seen quickly.
const MAX_WAIT: Duration = Duration::from_millis(20);
/// Paced at a period of at least this, the loop publishes a snapshot after every step, s.
const PUBLISH_EVERY_STEP_PERIOD: f64 = 100e-6;
/// Faster (and free-running), it publishes at most once per this interval of wall time.
const PUBLISH_INTERVAL: Duration = Duration::from_micros(1000);
/// A run completes no sooner than this long after its swoop ends, s.
pub const STABILISE_HOLD: f64 = 20.0;
/// Most steps one `step` command may ask for.
pub const MAX_STEPS_PER_COMMAND: u64 = 100_000;
/// Accepted range of `time_scale`.
pub const TIME_SCALE_RANGE: (f64, f64) = (0.01, 1000.0);

/// How the loop paces sim time against wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// `time_scale` sim seconds per wall second (1 = real time).
    Scaled(f64),
    /// As fast as possible.
    FreeRunning,
}

impl Pace {
    /// The wire form.
    pub fn clock(self) -> Clock {
        match self {
            Pace::Scaled(1.0) => Clock { kind: ClockKind::RealTime, time_scale: 1.0 },
            Pace::Scaled(s) => Clock { kind: ClockKind::Scaled, time_scale: s },
            Pace::FreeRunning => Clock { kind: ClockKind::FreeRunning, time_scale: 0.0 },
        }
    }
}

/// The loop's side of the lockstep link to an external controller.
#[derive(Debug, Clone)]
pub struct LockstepLink {
    /// Where the loop sends each control request (the Zenoh service publishes them).
    pub requests: tokio::sync::mpsc::UnboundedSender<ControlRequest>,
    /// How long the loop waits for a command before the failsafe.
    pub timeout: Duration,
}

/// A lockstep request waiting for its command.
#[derive(Debug, Clone, Copy)]
struct Awaiting {
    request: ControlRequest,
    since: Instant,
    sent: Instant,
}

/// The lockstep state on the loop thread.
struct Lockstep {
    requests: tokio::sync::mpsc::UnboundedSender<ControlRequest>,
    timeout: Duration,
    seq: u64,
    awaiting: Option<Awaiting>,
    answered: bool,
}

/// The lockstep request for `input`: the observation, the reference and the reduced model at both.
fn control_request(seq: u64, run: u64, cfg: &ScenarioConfig, input: &ControlInput) -> ControlRequest {
    let model = |q: &Q5, qd: &Q5| {
        let (m, bias) = reduced(&cfg.plant, q, qd);
        ReducedModel {
            mass: core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)])),
            bias: bias.into(),
        }
    };
    let r = &input.reference;
    ControlRequest {
        seq,
        run,
        sim_time: input.t,
        dt: input.period,
        q: input.obs.q.into(),
        qd: input.obs.qd.into(),
        q_ref: r.q.into(),
        qd_ref: r.qd.into(),
        qdd_ref: r.qdd.into(),
        model: model(&input.obs.q, &input.obs.qd),
        model_ref: model(&r.q, &r.qd),
    }
}

/// What the loop needs to start.
#[derive(Debug, Clone)]
pub struct LoopConfig {
    /// The scenario of the first run (and what `reset` returns to, with the active mission).
    pub scenario: ScenarioConfig,
    /// Shortest run, s: a run completes at `max(start + duration, swoop end + STABILISE_HOLD)`.
    pub duration: f64,
    /// Pacing at start.
    pub pace: Pace,
    /// Start paused at t = 0.
    pub start_paused: bool,
    /// Capacity of the command queue.
    pub queue: usize,
    /// The link to external controllers, when Zenoh is on.
    pub lockstep: Option<LockstepLink>,
}

/// A command refused by the loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// A field is invalid (HTTP 422).
    #[error("{field}: {rule}")]
    Invalid {
        /// The field, as spelled on the wire.
        field: String,
        /// The rule it broke.
        rule: String,
    },
    /// The command is not valid in the loop's current mode (HTTP 409).
    #[error("{rule}")]
    Conflict {
        /// The field that asked for it, if one did.
        field: Option<String>,
        /// Why not now.
        rule: String,
    },
}

fn conflict(rule: impl Into<String>) -> Refusal {
    Refusal::Conflict { field: None, rule: rule.into() }
}

/// The loop's one-shot answer to a command.
pub type Reply<T> = oneshot::Sender<Result<T, Refusal>>;

/// A command, applied at the next step boundary.
#[derive(Debug)]
pub enum Command {
    /// Hold at a step boundary.
    Pause(Reply<SimStatus>),
    /// Continue stepping.
    Resume(Reply<SimStatus>),
    /// Take this many steps while paused.
    Step(u64, Reply<SimStatus>),
    /// Restart the active mission from the ground at t = 0 (a new run).
    Reset(Reply<SimStatus>),
    /// Change the pacing.
    SetPace(Pace, Reply<SimStatus>),
    /// Fly a mission: a new run if the run has ended or not begun, else a re-plan in flight.
    Mission(MissionRequest, Reply<ActiveMission>),
    /// Lockstep: an external controller's answer.
    Control(ControlCommand),
}

/// Something the services should hear about: the wire type, so every service forwards it as is.
pub use mluas_protocol::streams::BusEvent as Notice;

/// Why a request could not be served.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// The command queue is full.
    #[error("the command queue is full")]
    QueueFull,
    /// The loop has stopped.
    #[error("the simulation loop has stopped")]
    Stopped,
    /// The loop refused the command.
    #[error(transparent)]
    Refused(#[from] Refusal),
}

/// The services' side of the loop: cheap to clone.
#[derive(Clone)]
pub struct Handle {
    commands: SyncSender<Command>,
    snapshot: Arc<ArcSwap<Snapshot>>,
    notices: broadcast::Sender<Notice>,
    dropped: Arc<AtomicU64>,
}

impl Handle {
    /// The latest snapshot.
    pub fn snapshot(&self) -> Arc<Snapshot> {
        self.snapshot.load_full()
    }

    /// Hands an external controller's command to the loop (no answer; a full queue drops it).
    pub fn send_control(&self, cmd: ControlCommand) -> Result<(), RequestError> {
        self.commands.try_send(Command::Control(cmd)).map_err(|e| match e {
            TrySendError::Full(_) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                RequestError::QueueFull
            }
            TrySendError::Disconnected(_) => RequestError::Stopped,
        })
    }

    /// Notices from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Notice> {
        self.notices.subscribe()
    }

    /// Sends the command `make` builds around a reply, and waits for the loop's answer.
    pub async fn request<T>(&self, make: impl FnOnce(Reply<T>) -> Command) -> Result<T, RequestError> {
        let (tx, rx) = oneshot::channel();
        match self.commands.try_send(make(tx)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                return Err(RequestError::QueueFull);
            }
            Err(TrySendError::Disconnected(_)) => return Err(RequestError::Stopped),
        }
        Ok(rx.await.map_err(|_| RequestError::Stopped)??)
    }
}

/// The loop's thread; stopping it returns the final snapshot.
pub struct LoopThread {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<()>,
    snapshot: Arc<ArcSwap<Snapshot>>,
}

impl LoopThread {
    /// Asks the loop to stop, waits for it, and returns its last snapshot.
    pub fn stop(self) -> Arc<Snapshot> {
        self.stop.store(true, Ordering::Release);
        if self.thread.join().is_err() {
            tracing::error!("the simulation loop panicked");
        }
        self.snapshot.load_full()
    }
}

/// Starts the loop on its own thread.
pub fn spawn(cfg: LoopConfig) -> Result<(Handle, LoopThread), ConfigError> {
    let (tx, rx) = sync_channel(cfg.queue.max(1));
    let (notices, _) = broadcast::channel(1024);
    let dropped = Arc::new(AtomicU64::new(0));
    let core = Core::new(cfg, rx, notices.clone(), dropped.clone())?;
    let snapshot = core.published.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let thread = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("mluas-sim".into())
            .spawn(move || {
                set_timer_slack();
                core.run(&stop)
            })
            .expect("spawn the simulation thread")
    };
    let handle = Handle { commands: tx, snapshot: snapshot.clone(), notices, dropped };
    Ok((handle, LoopThread { stop, thread, snapshot }))
}

/// Tick lateness histogram: 1 µs buckets below 10 ms, 1 ms buckets from 10 ms to 1 s, one
/// overflow bucket. Fixed size, allocated once.
struct Histogram {
    buckets: Box<[u64; Histogram::BUCKETS]>,
    count: u64,
    max_us: f64,
}

impl Histogram {
    const FINE: usize = 10_000;
    const COARSE: usize = 990;
    const BUCKETS: usize = Self::FINE + Self::COARSE + 1;

    fn new() -> Self {
        Self { buckets: Box::new([0; Self::BUCKETS]), count: 0, max_us: 0.0 }
    }

    fn bucket(us: f64) -> usize {
        let us = us.max(0.0) as usize;
        if us < Self::FINE { us } else { (Self::FINE + (us - Self::FINE) / 1000).min(Self::BUCKETS - 1) }
    }

    /// The upper edge of bucket `i`, µs.
    fn edge(i: usize) -> f64 {
        if i < Self::FINE { (i + 1) as f64 } else { (Self::FINE + (i - Self::FINE + 1) * 1000) as f64 }
    }

    fn record(&mut self, us: f64) {
        self.buckets[Self::bucket(us)] += 1;
        self.count += 1;
        self.max_us = self.max_us.max(us);
    }

    /// The q-quantile, µs (the upper edge of its bucket, at most the largest value seen).
    fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count as f64) * q).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Self::edge(i).min(self.max_us);
            }
        }
        self.max_us
    }

    fn lateness(&self) -> Lateness {
        Lateness { p50_us: self.quantile(0.5), p99_us: self.quantile(0.99), max_us: self.max_us }
    }
}

/// The pacing clock: an anchor and the ticks since it.
struct Pacer {
    pace: Pace,
    anchor: Instant,
    ticks: u64,
}

impl Pacer {
    fn period(&self, dt: f64) -> Option<f64> {
        match self.pace {
            Pace::Scaled(s) => Some(dt / s),
            Pace::FreeRunning => None,
        }
    }

    fn reanchor(&mut self, now: Instant) {
        self.anchor = now;
        self.ticks = 0;
    }

    fn deadline(&self, period: f64) -> Instant {
        self.anchor + Duration::from_secs_f64(self.ticks as f64 * period)
    }
}

/// The loop's own state: everything on the simulation thread.
struct Core {
    duration: f64,
    sim: Simulation,
    run: u64,
    mission: ActiveMission,
    mode: RunMode,
    pacer: Pacer,
    lockstep: Option<Lockstep>,
    commands: Receiver<Command>,
    notices: broadcast::Sender<Notice>,
    published: Arc<ArcSwap<Snapshot>>,
    events: Vec<Event>,
    histogram: Histogram,
    stats: LoopStats,
    dropped: Arc<AtomicU64>,
    running_since: Option<Instant>,
    wall_running: f64,
    last_publish: Instant,
    last_stats: Instant,
    window: [(f64, f64); 11],
    window_at: usize,
}

/// When a run that flies `tr` completes, s.
fn end_time(tr: &Trajectory, duration: f64) -> f64 {
    let start = tr.start().t;
    (start + duration).max(tr.swoop_window().1 + STABILISE_HOLD)
}

fn new_run(cfg: ScenarioConfig, duration: f64) -> Result<Simulation, ConfigError> {
    let tr = plan(&cfg.mission, &cfg.plant, &cfg.timing, Start::default())?;
    Simulation::new(cfg, end_time(&tr, duration))
}

impl Core {
    fn new(
        cfg: LoopConfig,
        commands: Receiver<Command>,
        notices: broadcast::Sender<Notice>,
        dropped: Arc<AtomicU64>,
    ) -> Result<Self, ConfigError> {
        if !(cfg.duration.is_finite() && cfg.duration > 0.0) {
            return Err(ConfigError::Field {
                field: "serve.duration".into(),
                rule: format!("must be positive (got {})", cfg.duration),
            });
        }
        if cfg.scenario.controller == ControllerKind::External && cfg.lockstep.is_none() {
            return Err(ConfigError::Field {
                field: "controller".into(),
                rule: "`external` needs the Zenoh session (enable [zenoh])".into(),
            });
        }
        let sim = new_run(cfg.scenario, cfg.duration)?;
        let now = Instant::now();
        let mission = active_mission(&sim, 1, MissionStart::NewRun);
        let mode = if cfg.start_paused { RunMode::Paused } else { RunMode::Running };
        let first = Snapshot::capture(&sim, 1, mode, cfg.pace.clock(), mission, LoopStats::default());
        Ok(Self {
            duration: cfg.duration,
            sim,
            run: 1,
            mission,
            mode,
            pacer: Pacer { pace: cfg.pace, anchor: now, ticks: 0 },
            lockstep: cfg.lockstep.map(|l| Lockstep {
                requests: l.requests,
                timeout: l.timeout,
                seq: 0,
                awaiting: None,
                answered: false,
            }),
            commands,
            notices,
            published: Arc::new(ArcSwap::from_pointee(first)),
            events: Vec::with_capacity(16),
            histogram: Histogram::new(),
            stats: LoopStats::default(),
            dropped,
            running_since: (!cfg.start_paused).then_some(now),
            wall_running: 0.0,
            last_publish: now,
            last_stats: now,
            window: [(0.0, 0.0); 11],
            window_at: 0,
        })
    }

    fn run(mut self, stop: &AtomicBool) {
        self.set_mode(self.mode, Instant::now());
        self.pacer.reanchor(Instant::now());
        while !stop.load(Ordering::Acquire) {
            if !self.is_stepping() {
                match self.commands.recv_timeout(MAX_WAIT) {
                    Ok(cmd) => self.apply(cmd),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return,
                }
                continue;
            }
            let dt = self.sim.config().dt;
            let period = self.pacer.period(dt);
            let lockstep =
                self.sim.config().controller == ControllerKind::External && self.sim.is_control_tick();
            if lockstep && !self.lockstep_command() {
                continue; // still waiting, or a command changed the mode
            }
            if let Some(period) = period {
                let deadline = self.pacer.deadline(period);
                let now = Instant::now();
                if deadline > now {
                    std::thread::sleep((deadline - now).min(MAX_WAIT));
                    if Instant::now() < deadline {
                        continue; // woke early to look at the stop flag
                    }
                }
                let now = Instant::now();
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
            if self.drain_commands() && !self.is_stepping() {
                continue;
            }
            if lockstep && !self.lockstep.as_ref().is_some_and(|l| l.answered) {
                continue; // a command invalidated the answered request
            }
            self.step_once();
            if let Some(l) = self.lockstep.as_mut() {
                l.answered = false;
            }
            self.pacer.ticks += 1;
            let now = Instant::now();
            let every_step = period.is_some_and(|p| p >= PUBLISH_EVERY_STEP_PERIOD);
            if every_step || !self.is_stepping() || now - self.last_publish >= PUBLISH_INTERVAL {
                self.publish(now);
            }
        }
    }

    /// Whether the loop is meant to step (running, or held in the lockstep failsafe).
    fn is_stepping(&self) -> bool {
        matches!(self.mode, RunMode::Running | RunMode::Failsafe)
    }

    /// Lockstep: makes sure the request of this control tick is out, and waits (at most
    /// `MAX_WAIT`) for its command, applying other commands meanwhile. True once the command
    /// for this tick has been given to the simulation.
    fn lockstep_command(&mut self) -> bool {
        let Some(link) = self.lockstep.as_mut() else {
            // Refused at start and at mission time; kept safe here: hold like a silent controller.
            self.set_failsafe(true, "no Zenoh session for the external controller");
            std::thread::sleep(MAX_WAIT);
            return false;
        };
        if link.answered {
            return true;
        }
        let now = Instant::now();
        let awaiting = match link.awaiting {
            Some(a) => a,
            None => {
                link.seq += 1;
                let input = self.sim.control_input();
                let req = control_request(link.seq, self.run, self.sim.config(), &input);
                let a = Awaiting { request: req, since: now, sent: now };
                let _ = link.requests.send(req);
                link.awaiting = Some(a);
                a
            }
        };
        let timeout = link.timeout;
        let wait = (awaiting.since + timeout).saturating_duration_since(now).max(Duration::from_micros(200));
        match self.commands.recv_timeout(wait.min(MAX_WAIT)) {
            Ok(Command::Control(cmd)) => {
                if cmd.seq == awaiting.request.seq && cmd.u.iter().all(|v| v.is_finite()) {
                    self.sim.set_external_control(Q5::from(cmd.u));
                    if let Some(l) = self.lockstep.as_mut() {
                        l.awaiting = None;
                        l.answered = true;
                    }
                    if self.mode == RunMode::Failsafe {
                        self.set_failsafe(false, "the external controller answered again");
                    }
                    return true;
                }
                self.stats.stale_controls += 1;
                false
            }
            Ok(other) => {
                self.apply(other);
                false
            }
            Err(RecvTimeoutError::Timeout) => {
                let now = Instant::now();
                if now - awaiting.since >= timeout && self.mode == RunMode::Running {
                    let reason =
                        format!("no command for request {} within {timeout:?}", awaiting.request.seq);
                    self.set_failsafe(true, &reason);
                }
                if let Some(l) = self.lockstep.as_mut()
                    && self.mode == RunMode::Failsafe
                    && now - awaiting.sent >= timeout
                {
                    // Re-send the pending request so that a controller that reconnects gets it.
                    let _ = l.requests.send(awaiting.request);
                    l.awaiting = Some(Awaiting { sent: now, ..awaiting });
                }
                false
            }
            Err(RecvTimeoutError::Disconnected) => {
                std::thread::sleep(MAX_WAIT); // shutting down: the stop flag follows
                false
            }
        }
    }

    fn set_failsafe(&mut self, active: bool, reason: &str) {
        let now = Instant::now();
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
        let notice = Notice::Failsafe {
            run: self.run,
            active,
            sim_time: self.sim.plant().time(),
            reason: reason.into(),
        };
        let _ = self.notices.send(notice);
        self.publish(now);
    }

    /// Applies every queued command; true if there was one.
    fn drain_commands(&mut self) -> bool {
        let mut any = false;
        loop {
            match self.commands.try_recv() {
                Ok(cmd) => {
                    self.apply(cmd);
                    any = true;
                }
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return any,
            }
        }
    }

    /// One physics step, with its events sent out.
    fn step_once(&mut self) {
        let mut events = std::mem::take(&mut self.events);
        let ended = self.sim.step(&mut |e| events.push(e)).is_some();
        self.stats.steps += 1;
        self.stats.sim_time += self.sim.config().dt;
        for event in events.drain(..) {
            let _ = self.notices.send(Notice::Run { run: self.run, event });
        }
        self.events = events;
        if ended {
            self.set_mode(RunMode::Ended, Instant::now());
        }
    }

    fn set_mode(&mut self, mode: RunMode, now: Instant) {
        let was_running = self.running_since.is_some();
        if let Some(since) = self.running_since.take() {
            self.wall_running += (now - since).as_secs_f64();
        }
        if matches!(mode, RunMode::Running | RunMode::Failsafe) {
            self.running_since = Some(now);
            if !was_running {
                self.pacer.reanchor(now);
            }
        }
        self.mode = mode;
    }

    fn status(&self) -> SimStatus {
        SimStatus {
            mode: self.mode,
            clock: self.pacer.pace.clock(),
            sim_time: self.sim.plant().time(),
            steps: self.sim.plant().steps(),
            run: self.run,
        }
    }

    fn apply(&mut self, cmd: Command) {
        self.stats.commands += 1;
        let now = Instant::now();
        match cmd {
            Command::Pause(reply) => {
                let r = match self.mode {
                    RunMode::Running | RunMode::Failsafe => {
                        self.set_mode(RunMode::Paused, now);
                        Ok(self.status())
                    }
                    RunMode::Paused => Err(conflict("the simulation is already paused")),
                    RunMode::Ended => Err(conflict("the run has ended: send a mission or a reset")),
                };
                self.answer(reply, r);
            }
            Command::Resume(reply) => {
                let r = match self.mode {
                    RunMode::Paused => {
                        self.set_mode(RunMode::Running, now);
                        Ok(self.status())
                    }
                    RunMode::Running => Err(conflict("the simulation is already running")),
                    RunMode::Failsafe => Err(conflict(
                        "the simulation is running, held in the lockstep failsafe until the external controller answers",
                    )),
                    RunMode::Ended => Err(conflict("the run has ended: send a mission or a reset")),
                };
                self.answer(reply, r);
            }
            Command::Step(n, reply) => {
                let r = if self.mode != RunMode::Paused {
                    Err(conflict("single-stepping needs the simulation paused"))
                } else if self.sim.config().controller == ControllerKind::External {
                    Err(conflict(
                        "single-stepping is not available in lockstep: the external controller paces the steps",
                    ))
                } else if !(1..=MAX_STEPS_PER_COMMAND).contains(&n) {
                    Err(Refusal::Invalid {
                        field: "steps".into(),
                        rule: format!("must be in [1, {MAX_STEPS_PER_COMMAND}] (got {n})"),
                    })
                } else {
                    for _ in 0..n {
                        self.step_once();
                        if self.mode == RunMode::Ended {
                            break;
                        }
                    }
                    Ok(self.status())
                };
                self.answer(reply, r);
            }
            Command::Reset(reply) => {
                let cfg = *self.sim.config();
                let r = self.start_run(cfg, now).map(|()| self.status());
                self.answer(reply, r);
            }
            Command::SetPace(pace, reply) => {
                self.pacer.pace = pace;
                self.pacer.reanchor(now);
                let r = Ok(self.status());
                self.answer(reply, r);
            }
            Command::Control(_) => {
                // Not waiting for one (paused, ended, or answered already): stale.
                self.stats.stale_controls += 1;
            }
            Command::Mission(req, reply) => {
                let r = self.mission(req, now);
                self.answer(reply, r);
            }
        }
    }

    /// Publishes the state the command left, then answers it: whoever reads the state after the
    /// answer sees the command applied.
    fn answer<T>(&mut self, reply: Reply<T>, r: Result<T, Refusal>) {
        self.publish(Instant::now());
        let _ = reply.send(r);
    }

    /// A new run of `cfg` from the ground at t = 0: running unless the loop is paused.
    fn start_run(&mut self, cfg: ScenarioConfig, now: Instant) -> Result<(), Refusal> {
        if cfg.controller == ControllerKind::External && self.lockstep.is_none() {
            return Err(Refusal::Invalid {
                field: "controller".into(),
                rule: "`external` needs the Zenoh session (enable [zenoh])".into(),
            });
        }
        let sim = new_run(cfg, self.duration).map_err(refusal)?;
        self.sim = sim;
        self.forget_request();
        self.run += 1;
        self.mission = active_mission(&self.sim, self.run, MissionStart::NewRun);
        let _ = self.notices.send(Notice::Mission { mission: self.mission });
        if self.mode == RunMode::Failsafe {
            self.set_failsafe(false, "a new run started");
        }
        let mode = if self.mode == RunMode::Paused { RunMode::Paused } else { RunMode::Running };
        self.set_mode(mode, now);
        self.pacer.reanchor(now);
        Ok(())
    }

    fn mission(&mut self, req: MissionRequest, now: Instant) -> Result<ActiveMission, Refusal> {
        let current = *self.sim.config();
        let mut cfg = current;
        cfg.mission = req.apply(&current.mission);
        cfg.controller = req.controller.unwrap_or(current.controller);
        cfg.allocation.kind = req.allocation.unwrap_or(current.allocation.kind);
        let fresh = self.mode == RunMode::Ended || self.sim.plant().steps() == 0;
        if fresh {
            self.start_run(cfg, now)?;
            return Ok(self.mission);
        }
        for (field, changed) in [
            ("controller", cfg.controller != current.controller),
            ("allocation", cfg.allocation.kind != current.allocation.kind),
        ] {
            if changed {
                return Err(Refusal::Conflict {
                    field: Some(field.into()),
                    rule: format!(
                        "`{field}` can only change on a new run: pause, reset, then send the mission \
                         (or wait for the run to end)"
                    ),
                });
            }
        }
        self.sim.replan(cfg.mission).map_err(|e| match e {
            ReplanError::Mission(m) => Refusal::Invalid { field: m.field, rule: m.rule },
            other => conflict(other.to_string()),
        })?;
        self.sim.set_end_time(end_time(self.sim.trajectory(), self.duration));
        self.forget_request();
        self.mission = active_mission(&self.sim, self.run, MissionStart::Replanned);
        let _ = self.notices.send(Notice::Mission { mission: self.mission });
        Ok(self.mission)
    }

    /// Drops the pending lockstep request (its state is no longer the one the next tick uses).
    fn forget_request(&mut self) {
        if let Some(l) = self.lockstep.as_mut() {
            l.awaiting = None;
            l.answered = false;
        }
    }

    fn wall_running(&self, now: Instant) -> f64 {
        self.wall_running + self.running_since.map_or(0.0, |s| (now - s).as_secs_f64())
    }

    fn capture(&mut self, now: Instant) -> Snapshot {
        if now - self.last_stats >= Duration::from_millis(100) {
            self.last_stats = now;
            self.stats.lateness = self.histogram.lateness();
            let wall = self.wall_running(now);
            let oldest = self.window[(self.window_at + 1) % self.window.len()];
            self.window_at = (self.window_at + 1) % self.window.len();
            self.window[self.window_at] = (wall, self.stats.sim_time);
            let (dw, ds) = (wall - oldest.0, self.stats.sim_time - oldest.1);
            self.stats.real_time_factor = if dw > 0.0 { ds / dw } else { 0.0 };
        }
        self.stats.wall_time = self.wall_running(now);
        self.stats.real_time_factor_total =
            if self.stats.wall_time > 0.0 { self.stats.sim_time / self.stats.wall_time } else { 0.0 };
        self.stats.commands_dropped = self.dropped.load(Ordering::Relaxed);
        Snapshot::capture(&self.sim, self.run, self.mode, self.pacer.pace.clock(), self.mission, self.stats)
    }

    fn publish(&mut self, now: Instant) {
        let snap = self.capture(now);
        self.published.store(Arc::new(snap));
        self.last_publish = now;
    }
}

/// Asks Linux for the finest sleep granularity on this thread (the default timer slack of 50 µs
/// would add that much lateness to every tick). Best effort: elsewhere it does nothing.
fn set_timer_slack() {
    #[cfg(target_os = "linux")]
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument and only affects the calling thread.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

fn refusal(e: ConfigError) -> Refusal {
    match e {
        ConfigError::Mission(m) => Refusal::Invalid { field: m.field, rule: m.rule },
        ConfigError::Plant(p) => Refusal::Invalid { field: format!("plant.{}", p.field), rule: p.rule },
        ConfigError::Field { field, rule } => Refusal::Invalid { field, rule },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateness_quantiles_come_from_the_right_buckets() {
        let mut h = Histogram::new();
        for _ in 0..98 {
            h.record(12.3);
        }
        h.record(4_000.0);
        h.record(250_000.0);
        let l = h.lateness();
        assert_eq!(l.p50_us, 13.0);
        assert_eq!(l.p99_us, 4_001.0);
        assert_eq!(l.max_us, 250_000.0);
        assert_eq!(h.quantile(1.0), 250_000.0);
        h.record(5e6);
        assert_eq!(Histogram::bucket(5e6), Histogram::BUCKETS - 1);
        assert_eq!(Histogram::edge(Histogram::bucket(25_500.0)), 26_000.0);
    }
}
