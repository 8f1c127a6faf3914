//! The loop's liveness, as the services see it: when its thread last woke, when it last stepped,
//! and whether the thread has ended (by a stop or a panic). Written by the loop's thread with
//! relaxed atomic stores, read by health without locking.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Longest the loop's thread sleeps between wake-ups, so a heartbeat older than this means a
/// stalled or dead loop.
pub const HEARTBEAT_LIMIT: Duration = Duration::from_secs(1);

/// The loop's liveness.
#[derive(Debug)]
pub struct Liveness {
    origin: Instant,
    /// µs after `origin` of the last wake-up.
    heartbeat: AtomicU64,
    /// µs after `origin` of the last step, plus one (0: none yet).
    stepped: AtomicU64,
    finished: AtomicBool,
}

/// A reading of [`Liveness`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Since the loop's thread last woke.
    pub heartbeat_age: Duration,
    /// Since the last step, if there was one.
    pub last_step_age: Option<Duration>,
    /// The thread has ended.
    pub finished: bool,
}

impl Reading {
    /// The thread runs and woke recently.
    pub fn alive(&self) -> bool {
        !self.finished && self.heartbeat_age <= HEARTBEAT_LIMIT
    }
}

impl Default for Liveness {
    fn default() -> Self {
        Self {
            origin: Instant::now(),
            heartbeat: AtomicU64::new(0),
            stepped: AtomicU64::new(0),
            finished: AtomicBool::new(false),
        }
    }
}

impl Liveness {
    fn micros(&self, t: Instant) -> u64 {
        u64::try_from(t.saturating_duration_since(self.origin).as_micros()).unwrap_or(u64::MAX)
    }

    /// The thread woke at `now`.
    pub fn beat(&self, now: Instant) {
        self.heartbeat.store(self.micros(now), Ordering::Relaxed);
    }

    /// A step was taken at `now`.
    pub fn stepped(&self, now: Instant) {
        self.stepped.store(self.micros(now).saturating_add(1), Ordering::Relaxed);
    }

    /// The thread has ended.
    pub fn finish(&self) {
        self.finished.store(true, Ordering::Release);
    }

    /// The state at `now`.
    pub fn read(&self, now: Instant) -> Reading {
        let at = self.micros(now);
        let age = |us: u64| Duration::from_micros(at.saturating_sub(us));
        let stepped = self.stepped.load(Ordering::Relaxed);
        Reading {
            heartbeat_age: age(self.heartbeat.load(Ordering::Relaxed)),
            last_step_age: (stepped > 0).then(|| age(stepped - 1)),
            finished: self.finished.load(Ordering::Acquire),
        }
    }
}

/// Marks the loop finished when dropped: at the thread's end, whether it returned or panicked.
pub struct FinishGuard<'a>(pub &'a Liveness);

impl Drop for FinishGuard<'_> {
    fn drop(&mut self) {
        self.0.finish();
    }
}
