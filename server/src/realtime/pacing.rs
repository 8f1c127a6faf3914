//! Pacing: how sim time is paced against wall time ([`Pace`], validated where it is made), the
//! absolute-deadline clock that paces the steps ([`Pacer`]), and the tick-lateness histogram.
//!
//! Step n after an anchor starts at `anchor + n·dt/time_scale`. Sleeping to an absolute deadline
//! (not for a period) means sim time never drifts from wall time; a tick that starts more than one
//! period late is an overrun, and a loop more than [`RESYNC_PERIODS`] periods behind (a suspended
//! process, say) re-anchors instead of racing to catch up.

use std::time::{Duration, Instant};

use mluas_protocol::state::{Clock, ClockKind, Lateness};

use super::refusal::Refusal;
use crate::config::{ServeConfig, TIME_SCALE_RANGE};

/// A loop this many periods behind re-anchors its clock.
pub const RESYNC_PERIODS: f64 = 100.0;

/// How the loop paces sim time against wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// `time_scale` sim seconds per wall second (1 = real time), in
    /// [`crate::config::TIME_SCALE_RANGE`].
    Scaled(f64),
    /// As fast as possible.
    FreeRunning,
}

impl Pace {
    /// `time_scale` sim seconds per wall second: the one check of a time scale, wherever it comes
    /// from (the config file, HTTP, a MAVLink parameter). The refusal names `time_scale`.
    pub fn scaled(time_scale: f64) -> Result<Self, Refusal> {
        TIME_SCALE_RANGE
            .check(time_scale)
            .map(Pace::Scaled)
            .map_err(|rule| Refusal::invalid("time_scale", rule))
    }

    /// The pace `[serve]` asks for.
    pub fn of(serve: &ServeConfig) -> Result<Self, Refusal> {
        if serve.free_running {
            return Ok(Pace::FreeRunning);
        }
        Self::scaled(serve.time_scale).map_err(|r| r.renamed("serve.time_scale"))
    }

    /// The wire form.
    pub fn clock(self) -> Clock {
        match self {
            Pace::Scaled(1.0) => Clock { kind: ClockKind::RealTime, time_scale: 1.0 },
            Pace::Scaled(s) => Clock { kind: ClockKind::Scaled, time_scale: s },
            Pace::FreeRunning => Clock { kind: ClockKind::FreeRunning, time_scale: 0.0 },
        }
    }

    /// The wall period of a sim step of `dt`, s (`None`: free-running).
    pub fn period(self, dt: f64) -> Option<f64> {
        match self {
            Pace::Scaled(s) => Some(dt / s),
            Pace::FreeRunning => None,
        }
    }
}

/// The pacing clock: an anchor and the ticks since it.
#[derive(Debug, Clone, Copy)]
pub struct Pacer {
    /// The pace.
    pub pace: Pace,
    anchor: Instant,
    ticks: u64,
}

impl Pacer {
    /// A clock anchored at `now`.
    pub fn new(pace: Pace, now: Instant) -> Self {
        Self { pace, anchor: now, ticks: 0 }
    }

    /// Restarts the deadlines from `now`.
    pub fn reanchor(&mut self, now: Instant) {
        self.anchor = now;
        self.ticks = 0;
    }

    /// Changes the pace, from `now`.
    pub fn set_pace(&mut self, pace: Pace, now: Instant) {
        self.pace = pace;
        self.reanchor(now);
    }

    /// When the next tick is due, for a step of `dt` (`None`: free-running, always due).
    pub fn deadline(&self, dt: f64) -> Option<Instant> {
        let period = self.pace.period(dt)?;
        Some(self.anchor + Duration::from_secs_f64(self.ticks as f64 * period))
    }

    /// Counts a tick taken.
    pub fn tick(&mut self) {
        self.ticks += 1;
    }
}

/// The loop's pacing: the clock, how late its ticks start, and what it did about it.
pub(super) struct Pacing {
    pacer: Pacer,
    histogram: Histogram,
    overruns: u64,
    resyncs: u64,
}

impl Pacing {
    /// Paced at `pace` from `now`.
    pub(super) fn new(pace: Pace, now: Instant) -> Self {
        Self { pacer: Pacer::new(pace, now), histogram: Histogram::default(), overruns: 0, resyncs: 0 }
    }

    /// The pace.
    pub(super) fn pace(&self) -> Pace {
        self.pacer.pace
    }

    /// Changes the pace, from `now`.
    pub(super) fn set_pace(&mut self, pace: Pace, now: Instant) {
        self.pacer.set_pace(pace, now);
    }

    /// Restarts the deadlines from `now`.
    pub(super) fn reanchor(&mut self, now: Instant) {
        self.pacer.reanchor(now);
    }

    /// When the next step of `dt` is due (`None`: free-running).
    pub(super) fn deadline(&self, dt: f64) -> Option<Instant> {
        self.pacer.deadline(dt)
    }

    /// A step of `dt` was taken at `now`: its lateness recorded (a tick over a period late is an
    /// overrun; over [`RESYNC_PERIODS`], the clock re-anchors), and the tick counted. When the
    /// controller paces the steps (`by_controller`), a late step is its delay: the clock
    /// re-anchors without catching up.
    pub(super) fn stepped(&mut self, dt: f64, now: Instant, by_controller: bool) {
        if let (Some(deadline), Some(period)) = (self.pacer.deadline(dt), self.pacer.pace.period(dt)) {
            let late = now.saturating_duration_since(deadline).as_secs_f64();
            if by_controller && late > period {
                self.pacer.reanchor(now);
            } else {
                self.histogram.record(late * 1e6);
                if late > period {
                    self.overruns += 1;
                }
                if late > RESYNC_PERIODS * period {
                    self.resyncs += 1;
                    self.pacer.reanchor(now);
                }
            }
        }
        self.pacer.tick();
    }

    /// Tick lateness so far.
    pub(super) fn lateness(&self) -> Lateness {
        self.histogram.lateness()
    }

    /// (overruns, resyncs) so far.
    pub(super) fn counts(&self) -> (u64, u64) {
        (self.overruns, self.resyncs)
    }
}

/// Tick lateness histogram: 1 µs buckets below 10 ms, 1 ms buckets from 10 ms to 1 s, one
/// overflow bucket. Fixed size, allocated once.
pub struct Histogram {
    buckets: Box<[u64; Histogram::BUCKETS]>,
    count: u64,
    max_us: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self { buckets: Box::new([0; Self::BUCKETS]), count: 0, max_us: 0.0 }
    }
}

impl Histogram {
    const FINE: usize = 10_000;
    const COARSE: usize = 990;
    const BUCKETS: usize = Self::FINE + Self::COARSE + 1;

    fn bucket(us: f64) -> usize {
        let us = us.max(0.0) as usize;
        if us < Self::FINE { us } else { (Self::FINE + (us - Self::FINE) / 1000).min(Self::BUCKETS - 1) }
    }

    /// The upper edge of bucket `i`, µs.
    fn edge(i: usize) -> f64 {
        if i < Self::FINE { (i + 1) as f64 } else { (Self::FINE + (i - Self::FINE + 1) * 1000) as f64 }
    }

    /// Records one tick `us` microseconds late.
    pub fn record(&mut self, us: f64) {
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

    /// The wire summary.
    pub fn lateness(&self) -> Lateness {
        Lateness { p50_us: self.quantile(0.5), p99_us: self.quantile(0.99), max_us: self.max_us }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateness_quantiles_come_from_the_right_buckets() {
        let mut h = Histogram::default();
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

    #[test]
    fn a_time_scale_is_checked_once_for_everyone() {
        assert_eq!(Pace::scaled(10.0), Ok(Pace::Scaled(10.0)));
        for bad in [0.0, 0.009, 1000.5, f64::NAN, f64::INFINITY, -1.0] {
            let e = Pace::scaled(bad).unwrap_err();
            assert!(e.is_invalid() && e.field.as_deref() == Some("time_scale"), "{bad}: {e}");
        }
        let t0 = Instant::now();
        let mut p = Pacer::new(Pace::Scaled(2.0), t0);
        assert_eq!(p.deadline(1e-3), Some(t0));
        p.tick();
        assert_eq!(p.deadline(1e-3), Some(t0 + Duration::from_micros(500)), "dt / scale later");
        p.set_pace(Pace::FreeRunning, t0);
        assert_eq!(p.deadline(1e-3), None);
    }
}
