//! The loop's wall-time accounting: how long it has been running (not paused, not ended) and the
//! real-time factor, sim seconds per wall second, over the last second and over all running time.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use mluas_protocol::state::LoopStats;

use super::lockstep::{Offer, Owner};
use super::pacing::Pacing;

/// How often the last-second real-time factor is re-measured.
pub const RTF_EVERY: Duration = Duration::from_millis(100);
/// (running wall time, sim time) readings [`RTF_EVERY`] apart, kept in a ring: each new reading
/// replaces the one taken `WINDOW` readings (one second) before, and the factor is measured
/// between the two.
const WINDOW: usize = 10;

/// Running wall time and the real-time factor.
pub struct Meter {
    running_since: Option<Instant>,
    wall_running: f64,
    last_reading: Instant,
    window: [(f64, f64); WINDOW],
    newest: usize,
    /// Sim s per wall s over the last second (as of the last reading).
    pub real_time_factor: f64,
}

impl Meter {
    /// A meter at `now`, running or not.
    pub fn new(running: bool, now: Instant) -> Self {
        Self {
            running_since: running.then_some(now),
            wall_running: 0.0,
            last_reading: now,
            window: [(0.0, 0.0); WINDOW],
            newest: 0,
            real_time_factor: 0.0,
        }
    }

    /// Whether the clock is running.
    pub fn is_running(&self) -> bool {
        self.running_since.is_some()
    }

    /// Starts (`true`) or stops the running clock at `now`.
    pub fn set_running(&mut self, running: bool, now: Instant) {
        if let Some(since) = self.running_since.take() {
            self.wall_running += (now - since).as_secs_f64();
        }
        if running {
            self.running_since = Some(now);
        }
    }

    /// Wall time spent running up to `now`, s.
    pub fn wall_running(&self, now: Instant) -> f64 {
        self.wall_running + self.running_since.map_or(0.0, |s| (now - s).as_secs_f64())
    }

    /// Takes a reading of `sim_time` (advanced while running, s) if one is due at `now`; true if
    /// it did (the last-second factor was re-measured).
    pub fn read(&mut self, sim_time: f64, now: Instant) -> bool {
        if now - self.last_reading < RTF_EVERY {
            return false;
        }
        self.last_reading = now;
        let wall = self.wall_running(now);
        let oldest = self.window[(self.newest + 1) % WINDOW];
        self.newest = (self.newest + 1) % WINDOW;
        self.window[self.newest] = (wall, sim_time);
        let (dw, ds) = (wall - oldest.0, sim_time - oldest.1);
        self.real_time_factor = if dw > 0.0 { ds / dw } else { 0.0 };
        true
    }

    /// Sim s per wall s over all running time up to `now`.
    pub fn real_time_factor_total(&self, sim_time: f64, now: Instant) -> f64 {
        let wall = self.wall_running(now);
        if wall > 0.0 { sim_time / wall } else { 0.0 }
    }
}

/// The loop's figures: the running clock and real-time factor, and what it has counted.
pub(super) struct Metering {
    meter: Meter,
    /// The counters, and the figures of the last reading.
    stats: LoopStats,
    /// Commands refused because the queue was full (counted by the services).
    dropped: Arc<AtomicU64>,
    /// Lockstep answers refused as another controller's (counted where they arrive).
    owner: Arc<Owner>,
}

impl Metering {
    /// Figures from `now`, the clock running or not.
    pub(super) fn new(running: bool, now: Instant, dropped: Arc<AtomicU64>, owner: Arc<Owner>) -> Self {
        Self { meter: Meter::new(running, now), stats: LoopStats::default(), dropped, owner }
    }

    /// Starts or stops the running clock at `now`; whether it was running.
    pub(super) fn set_running(&mut self, running: bool, now: Instant) -> bool {
        let was = self.meter.is_running();
        self.meter.set_running(running, now);
        was
    }

    /// Counts a physics step of `dt`.
    pub(super) fn stepped(&mut self, dt: f64) {
        self.stats.steps += 1;
        self.stats.sim_time += dt;
    }

    /// Counts a command applied.
    pub(super) fn command(&mut self) {
        self.stats.commands += 1;
    }

    /// Counts the lockstep failsafe entered.
    pub(super) fn failsafe(&mut self) {
        self.stats.failsafes += 1;
    }

    /// Counts a lockstep answer refused as stale (a foreign one is counted by its [`Owner`]).
    pub(super) fn offered(&mut self, offer: Offer) {
        if offer == Offer::Stale {
            self.stats.stale_controls += 1;
        }
    }

    /// The figures at `now` (re-measuring the last second's when due).
    pub(super) fn stats(&mut self, pacing: &Pacing, now: Instant) -> LoopStats {
        let s = &mut self.stats;
        if self.meter.read(s.sim_time, now) {
            s.lateness = pacing.lateness();
            s.real_time_factor = self.meter.real_time_factor;
        }
        s.wall_time = self.meter.wall_running(now);
        s.real_time_factor_total = self.meter.real_time_factor_total(s.sim_time, now);
        (s.overruns, s.resyncs) = pacing.counts();
        s.commands_dropped = self.dropped.load(Ordering::Relaxed);
        s.foreign_controls = self.owner.foreign();
        *s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_factor_is_sim_time_over_running_wall_time_in_the_last_second() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut m = Meter::new(true, t0);
        // 2 s at real time: the window holds the last second.
        for k in 1..=20 {
            assert!(m.read(k as f64 * 0.1, at(100 * k)));
        }
        assert!((m.real_time_factor - 1.0).abs() < 1e-9);
        assert!(!m.read(2.0, at(2050)), "no reading before RTF_EVERY has passed");
        // Paused for 5 s: running wall time stops, so the factor stays true when it resumes.
        m.set_running(false, at(2000));
        m.set_running(true, at(7000));
        assert!((m.wall_running(at(7000)) - 2.0).abs() < 1e-9);
        for k in 1..=10 {
            assert!(m.read(2.0 + k as f64 * 0.2, at(7000 + 100 * k)), "twice real time now");
        }
        assert!((m.real_time_factor - 2.0).abs() < 1e-9, "{}", m.real_time_factor);
        assert!((m.real_time_factor_total(4.0, at(8000)) - 4.0 / 3.0).abs() < 1e-9);
    }
}
