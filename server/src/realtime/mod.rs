//! The real-time loop: one OS thread (not a tokio worker) that owns the
//! [`Simulation`](mluas_sim::simulation::Simulation), paces it against absolute deadlines, applies
//! commands at step boundaries, publishes a [`Snapshot`] after each step and measures itself.
//!
//! **What this folder owns:** the simulation while serving, and the only thread that touches it.
//! **What it must not touch:** sockets, files or any service: services never touch the
//! simulation. They read the latest snapshot (an `ArcSwap`: a reader never blocks the writer),
//! hear [`BusEvent`]s ([`Handle::notices`]: a slow listener lags and is told so, the loop never
//! waits), and send [`Command`]s through a bounded queue with `try_send`, so a full queue is refused
//! at once instead of blocking anyone. An external controller's answers come through a one-slot
//! channel of their own.
//!
//! - [`core`]: the state machine, with the clock injected, composed of parts that own their state:
//!   [`lifecycle`] (the run, its mode and mission, the controller that flies it), [`pacing`]
//!   ([`Pace`], the absolute-deadline clock and the lateness histogram), [`meter`] (running wall
//!   time, the real-time factor and the counters) and [`outbox`] (the published snapshot, the
//!   notices, and the [`Ticker`] streams pace themselves by).
//! - [`command`]: the commands, one `apply` each; [`refusal`]: their replies and refusals.
//! - [`lockstep`]: the external controller (a controller in another process, answering each
//!   control tick over the wire), its numbering, owner binding and resend; [`transports`]: the
//!   sinks it hands each request to from this thread, in the encodings they want, and how an
//!   answer is read.
//! - [`priority`]: the thread's real-time scheduling while paced.
//! - here: [`spawn`], the [`Handle`] services hold, the thread and its stop ([`LoopThread`], which
//!   also stops the thread when dropped, so a test that panics leaves no 1 kHz thread behind).

mod command;
mod core;
mod lifecycle;
mod liveness;
mod lockstep;
mod meter;
mod outbox;
mod pacing;
mod priority;
mod refusal;
mod setting;
mod transports;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use arc_swap::ArcSwap;
use crossbeam_channel::{Receiver, Sender, TrySendError};
use mluas_protocol::streams::{BusEvent, ControlCommand};
use mluas_sim::scenario::{ConfigError, RunLength, ScenarioConfig};
use tokio::sync::{broadcast, oneshot, watch};
use tokio_util::sync::CancellationToken;

pub use command::{Command, FaultFilter, PathPlan};
pub use liveness::Reading as LoopReading;
pub use lockstep::LockstepLink;
pub use outbox::Ticker;
pub use pacing::Pace;
pub use refusal::{Refusal, RefusalKind, Reply};
pub use setting::Setting;
pub use transports::{Attached, Encodings, Payloads, RequestSink, Transports, read_answer};

use self::core::{Core, Next, PUBLISH_INTERVAL};
use self::liveness::{FinishGuard, Liveness};
use crate::snapshot::Snapshot;

/// Longest the loop waits at once, so that a stop is seen quickly.
const MAX_WAIT: Duration = Duration::from_millis(20);
/// Notices a listener may fall behind by before it lags (and is told how many it missed).
pub const NOTICE_CAPACITY: usize = 1024;

/// What the loop needs to start.
#[derive(Debug, Clone)]
pub struct LoopConfig {
    /// The scenario of the first run (and what `reset` returns to, with the active mission).
    pub scenario: ScenarioConfig,
    /// When each run completes.
    pub length: RunLength,
    /// Pacing at start.
    pub pace: Pace,
    /// Start paused at t = 0.
    pub start_paused: bool,
    /// Capacity of the command queue.
    pub queue: usize,
    /// The link to external controllers, when Zenoh is on.
    pub lockstep: Option<LockstepLink>,
}

/// Why a request could not be served.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// The command queue (or the control slot) is full.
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
    commands: Sender<Command>,
    controls: Sender<ControlCommand>,
    snapshot: Arc<ArcSwap<Snapshot>>,
    notices: broadcast::Sender<BusEvent>,
    dropped: Arc<AtomicU64>,
    liveness: Arc<Liveness>,
    owner: Arc<lockstep::Owner>,
    missed: Arc<[AtomicU64; Listener::ALL.len()]>,
    published: watch::Receiver<()>,
}

/// Who listens to the loop's notices, so that what each misses is counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Listener {
    /// `GET /api/v1/events` streams (each also tells its client with a `lagged` event).
    Sse,
    /// MAVLink STATUSTEXT and MISSION_ITEM_REACHED.
    Mavlink,
    /// The Zenoh `events` key.
    Zenoh,
    /// The log.
    Logger,
    /// The history a late client reads (`GET /api/v1/history`).
    History,
    /// The MCAP recording (`serve --record`).
    Recorder,
    /// The live Foxglove view (`serve --foxglove`).
    Foxglove,
}

impl Listener {
    /// Every listener, in counter order.
    pub const ALL: [Listener; 7] = [
        Listener::Sse,
        Listener::Mavlink,
        Listener::Zenoh,
        Listener::Logger,
        Listener::History,
        Listener::Recorder,
        Listener::Foxglove,
    ];

    /// Its name in `/metrics`.
    pub fn name(self) -> &'static str {
        match self {
            Listener::Sse => "sse",
            Listener::Mavlink => "mavlink",
            Listener::Zenoh => "zenoh",
            Listener::Logger => "logger",
            Listener::History => "history",
            Listener::Recorder => "recorder",
            Listener::Foxglove => "foxglove",
        }
    }
}

/// What the loop shares with the services, besides its channels.
pub(crate) struct Shared {
    /// The loop's notices.
    pub notices: broadcast::Sender<BusEvent>,
    /// Commands refused because the queue was full.
    pub dropped: Arc<AtomicU64>,
    /// When the loop's thread last woke and stepped.
    pub liveness: Arc<Liveness>,
    /// The controller the run is bound to (lockstep).
    pub owner: Arc<lockstep::Owner>,
    /// Set to stop the loop.
    pub stop: Arc<AtomicBool>,
    /// Told each time a snapshot is published.
    pub published: watch::Sender<()>,
}

impl Handle {
    /// The loop's liveness now.
    pub fn liveness(&self) -> LoopReading {
        self.liveness.read(Instant::now())
    }

    /// The latest snapshot.
    pub fn snapshot(&self) -> Arc<Snapshot> {
        self.snapshot.load_full()
    }

    /// A stream's clock: every `period`, the moment the loop next publishes a snapshot
    /// ([`Ticker`]).
    pub fn ticker(&self, period: Duration) -> Ticker {
        Ticker::new(self.published.clone(), period)
    }

    /// Hands an external controller's answer to the loop's one-slot control channel (no reply; a
    /// full slot drops it, counted with the commands dropped). An answer from a controller other
    /// than the run's owner is refused here and counted (`foreign_controls`); returns whether the
    /// answer went to the loop.
    pub fn send_control(&self, cmd: ControlCommand) -> bool {
        if !self.owner.admits(cmd.controller.as_deref()) {
            self.owner.refuse();
            return false;
        }
        self.controls.try_send(cmd).map_err(|e| self.refused(&e)).is_ok()
    }

    /// The notices from now on, until `shutdown`, for `listener` (what it misses is counted).
    pub fn notices(&self, shutdown: &CancellationToken, listener: Listener) -> Notices {
        Notices {
            rx: self.notices.subscribe(),
            shutdown: shutdown.clone(),
            missed: self.missed.clone(),
            listener,
        }
    }

    /// Notices each listener has missed by falling behind, by [`Listener::ALL`].
    pub fn notices_missed(&self) -> [(Listener, u64); Listener::ALL.len()] {
        std::array::from_fn(|k| (Listener::ALL[k], self.missed[k].load(Ordering::Relaxed)))
    }

    /// Sends the command `make` builds around a reply, and waits for the loop's answer.
    pub async fn request<T>(&self, make: impl FnOnce(Reply<T>) -> Command) -> Result<T, RequestError> {
        let (tx, rx) = oneshot::channel();
        self.commands.try_send(make(tx)).map_err(|e| self.refused(&e))?;
        Ok(rx.await.map_err(|_| RequestError::Stopped)??)
    }

    fn refused<T>(&self, e: &TrySendError<T>) -> RequestError {
        match e {
            TrySendError::Full(_) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                RequestError::QueueFull
            }
            TrySendError::Disconnected(_) => RequestError::Stopped,
        }
    }
}

/// What a listener hears.
#[derive(Debug, Clone, PartialEq)]
pub enum Heard {
    /// A notice.
    Notice(BusEvent),
    /// The listener fell behind and missed this many notices.
    Lagged(u64),
}

/// The loop's notices, as one listener hears them (see [`Handle::notices`]).
pub struct Notices {
    rx: broadcast::Receiver<BusEvent>,
    shutdown: CancellationToken,
    missed: Arc<[AtomicU64; Listener::ALL.len()]>,
    listener: Listener,
}

impl Notices {
    /// The next notice, or the count of those missed; `None` once the server shuts down.
    pub async fn next(&mut self) -> Option<Heard> {
        tokio::select! {
            n = self.rx.recv() => match n {
                Ok(n) => Some(Heard::Notice(n)),
                Err(broadcast::error::RecvError::Lagged(k)) => {
                    self.missed[self.listener as usize].fetch_add(k, Ordering::Relaxed);
                    Some(Heard::Lagged(k))
                }
                Err(broadcast::error::RecvError::Closed) => None,
            },
            () = self.shutdown.cancelled() => None,
        }
    }

    /// The same, as a stream.
    pub fn into_stream(self) -> impl futures_util::Stream<Item = Heard> + Send {
        futures_util::stream::unfold(self, |mut n| async move { n.next().await.map(|h| (h, n)) })
    }
}

/// The loop's thread; stopping it returns the final snapshot, and dropping it stops it too.
pub struct LoopThread {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    snapshot: Arc<ArcSwap<Snapshot>>,
}

impl LoopThread {
    /// Asks the loop to stop without waiting for it (the services keep running; health then
    /// reports the loop stopped).
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
    }

    /// Asks the loop to stop, waits for it, and returns its last snapshot.
    pub fn stop(mut self) -> Arc<Snapshot> {
        self.join();
        self.snapshot.load_full()
    }

    fn join(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take()
            && thread.join().is_err()
        {
            tracing::error!("the simulation loop panicked");
        }
    }
}

impl Drop for LoopThread {
    fn drop(&mut self) {
        self.join();
    }
}

/// An input of the loop.
enum Input {
    Command(Command),
    Control(ControlCommand),
}

/// The loop's two input channels: the command queue and the control slot.
struct Inputs {
    commands: Receiver<Command>,
    controls: Receiver<ControlCommand>,
}

impl Inputs {
    /// An input that has arrived, without waiting.
    fn try_recv(&self) -> Option<Input> {
        self.controls
            .try_recv()
            .map(Input::Control)
            .or_else(|_| self.commands.try_recv().map(Input::Command))
            .ok()
    }

    /// An input that arrives before `deadline`, looked for without sleeping (none: at once).
    fn spin_until(&self, deadline: Instant) -> Option<Input> {
        loop {
            if let Some(input) = self.try_recv() {
                return Some(input);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::hint::spin_loop();
        }
    }

    /// The next input, waiting at most until `deadline`.
    fn recv_deadline(&self, deadline: Instant) -> Option<Input> {
        let input = crossbeam_channel::select_biased! {
            recv(self.controls) -> c => c.map(Input::Control),
            recv(self.commands) -> c => c.map(Input::Command),
            default(deadline.saturating_duration_since(Instant::now())) => return None,
        };
        // Disconnected: every handle is gone (shutting down); wait out the deadline, don't spin.
        input.map_err(|_| std::thread::sleep(deadline.saturating_duration_since(Instant::now()))).ok()
    }
}

impl Core {
    fn on_input(&mut self, input: Input, now: Instant) {
        match input {
            Input::Command(c) => c.apply(self, now),
            Input::Control(c) => self.on_control(&c, now),
        }
    }
}

/// Starts the loop on its own thread.
pub fn spawn(cfg: LoopConfig) -> Result<(Handle, LoopThread), ConfigError> {
    let (commands, commands_rx) = crossbeam_channel::bounded(cfg.queue.max(1));
    let (controls, controls_rx) = crossbeam_channel::bounded(1);
    let (notices, _) = broadcast::channel(NOTICE_CAPACITY);
    let (published, published_rx) = watch::channel(());
    let shared = Shared {
        published,
        notices: notices.clone(),
        dropped: Arc::new(AtomicU64::new(0)),
        liveness: Arc::new(Liveness::default()),
        owner: Arc::default(),
        stop: Arc::new(AtomicBool::new(false)),
    };
    let (dropped, liveness, stop) = (shared.dropped.clone(), shared.liveness.clone(), shared.stop.clone());
    let owner = shared.owner.clone();
    let mut core = Core::new(cfg, shared, Instant::now())?;
    let snapshot = core.published();
    let inputs = Inputs { commands: commands_rx, controls: controls_rx };
    let thread = {
        let (stop, liveness) = (stop.clone(), liveness.clone());
        std::thread::Builder::new()
            .name("mluas-sim".into())
            .spawn(move || {
                let _finished = FinishGuard(&liveness);
                set_timer_slack();
                core.begin(Instant::now());
                run(&mut core, &inputs, &stop, &liveness);
            })
            .expect("spawn the simulation thread")
    };
    let missed = Arc::new(std::array::from_fn(|_| AtomicU64::new(0)));
    let handle = Handle {
        commands,
        controls,
        snapshot: snapshot.clone(),
        notices,
        dropped,
        liveness,
        owner,
        missed,
        published: published_rx,
    };
    Ok((handle, LoopThread { stop, thread: Some(thread), snapshot }))
}

/// The loop: every input that has arrived is applied (commands at step boundaries), then the core
/// steps or the thread waits for input until the core's next deadline, at most [`MAX_WAIT`] so
/// that the stop flag is seen (busy-waiting first for [`Core::spin`]: while an external controller
/// flies a free-running run, its answer is looked for without sleeping, for a while; what is not
/// yet published goes out once it has waited [`PUBLISH_INTERVAL`]).
fn run(core: &mut Core, inputs: &Inputs, stop: &AtomicBool, liveness: &Liveness) {
    let mut scheduling = priority::Scheduling::default();
    while !stop.load(Ordering::Acquire) {
        while let Some(input) = inputs.try_recv() {
            core.on_input(input, Instant::now());
        }
        scheduling.apply(core.pace() != Pace::FreeRunning);
        let now = Instant::now();
        liveness.beat(now);
        match core.next(now) {
            Next::Step => core.step(now),
            Next::Wait(until) => {
                let until = until.map_or(now + MAX_WAIT, |t| t.min(now + MAX_WAIT));
                let spun = (now + core.spin()).min(until);
                let input = inputs
                    .spin_until(spun)
                    .or_else(|| inputs.recv_deadline(until.min(Instant::now() + PUBLISH_INTERVAL)))
                    .or_else(|| {
                        core.publish_pending(Instant::now());
                        inputs.recv_deadline(until)
                    });
                if let Some(input) = input {
                    core.on_input(input, Instant::now());
                }
            }
        }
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

/// A real loop for the services' tests: the paper's scenario, paused at t = 0, paced at real time;
/// flown by the external controller on `lockstep` if given, else by the built-in one (keep the
/// thread: dropping it stops the loop).
#[cfg(test)]
pub(crate) fn paused_loop(lockstep: Option<LockstepLink>) -> (Handle, LoopThread) {
    let mut scenario = ScenarioConfig::default();
    if lockstep.is_some() {
        scenario.controller = mluas_sim::control::ControllerKind::External;
    }
    let cfg = LoopConfig {
        scenario,
        length: RunLength::settling(100.0).unwrap(),
        pace: Pace::Scaled(1.0),
        start_paused: true,
        queue: 8,
        lockstep,
    };
    spawn(cfg).unwrap()
}

#[cfg(test)]
mod tests;
