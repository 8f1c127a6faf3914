//! A simulated tracker of the target (hook 2's object), standing in headless runs and campaigns
//! for the one a ground station runs (`[tracker]`; off by default). Every `period` it measures the
//! object's true position and velocity, adds Gaussian noise, and delivers the fix `delay` later,
//! to [`crate::simulation::Simulation::update_target`] like any live estimate:
//!
//! - `timestamp = "measured"`: the fix carries the time it was measured, so the planner
//!   extrapolates it over the delay (a compensated latency: only the noise and a change of
//!   motion within the delay remain);
//! - `timestamp = "arrival"`: stamped when it arrives, so an estimate `delay` old is believed
//!   current (an uncompensated latency: along its motion the target is v·delay from where the
//!   plan thinks).
//!
//! Measurements are taken at t₀ + k·period from the mission's start t₀; the noise is drawn from a
//! generator seeded by `seed`, so the same config and seed give the same fixes.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::geometry::Point;
use mluas_protocol::mission::{MAX_TARGET_AGE, TargetEstimate};
use mluas_protocol::state::Vec2;

/// Shortest period between fixes, s.
pub const MIN_PERIOD: f64 = 0.01;
/// A fix counts as arrived this close before its time, s (times are sums of steps, not exact).
const EPSILON: f64 = 1e-9;

/// Which time a fix carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Timestamp {
    /// When it was measured (the latency is compensated).
    #[default]
    Measured,
    /// When it arrived (the latency is not: the fix is believed current).
    Arrival,
}

/// The tracker (`[tracker]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Time between fixes, s: 0 (no tracker, the default) or in [0.01, 60].
    pub period: f64,
    /// Age of a fix when it arrives, s: [0, 60].
    pub delay: f64,
    /// Which time a fix carries.
    pub timestamp: Timestamp,
    /// Standard deviation of the position's noise, m (x and z).
    pub position_std: f64,
    /// Standard deviation of the velocity's noise, m/s (x and z).
    pub velocity_std: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl TrackerConfig {
    /// Whether there is a tracker.
    pub fn is_active(&self) -> bool {
        self.period > 0.0
    }

    /// Checks every field: the field (below `tracker`) and the rule.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, rule: &str, v: f64| Err((format!("tracker.{f}"), format!("{rule} (got {v})")));
        if !(self.period == 0.0 || (MIN_PERIOD..=MAX_TARGET_AGE).contains(&self.period)) {
            return bad(
                "period",
                &format!("must be 0 (no tracker) or in [{MIN_PERIOD}, {MAX_TARGET_AGE}] s"),
                self.period,
            );
        }
        if !(0.0..=MAX_TARGET_AGE).contains(&self.delay) {
            return bad("delay", &format!("must be in [0, {MAX_TARGET_AGE}] s"), self.delay);
        }
        for (f, v) in [("position_std", self.position_std), ("velocity_std", self.velocity_std)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(f, "must be a finite, non-negative number", v);
            }
        }
        if self.seed > crate::wind::MAX_SEED {
            return Err(("tracker.seed".into(), format!("must be at most 2^53 − 1 (got {})", self.seed)));
        }
        Ok(())
    }
}

/// The tracker at work: its next measurement and its noise.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    /// The mission's start, s, and the number of the next fix: it is measured at
    /// `start + next · period`.
    start: f64,
    next: u64,
    rng: ChaCha8Rng,
    noise: [Normal<f64>; 2],
}

impl Tracker {
    /// A tracker of a valid `cfg` whose first measurement is at `start` (the mission's start), s.
    pub fn new(cfg: TrackerConfig, start: f64) -> Self {
        let normal = |s: f64| Normal::new(0.0, s).expect("validated standard deviation");
        Self {
            start,
            next: 0,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            noise: [normal(cfg.position_std), normal(cfg.velocity_std)],
            cfg,
        }
    }

    /// Measures from `start` on (a new mission), the noise's sequence going on.
    pub fn restart(&mut self, start: f64) {
        (self.start, self.next) = (start, 0);
    }

    /// The fix that has arrived by `now`, if one has (the latest if several have: a period
    /// shorter than a step delivers one fix a step), from `truth(t)`, the target's true position
    /// and velocity at `t`.
    pub fn poll(&mut self, now: f64, truth: impl Fn(f64) -> (Point, Point)) -> Option<TargetEstimate> {
        let c = self.cfg;
        let measured = |k: u64| self.start + k as f64 * c.period;
        if !c.is_active() || now + EPSILON < measured(self.next) + c.delay {
            return None;
        }
        // The latest fix that has arrived: k = ⌊(now − delay − start) / period⌋, at least `next`.
        let k = (((now - c.delay - self.start + EPSILON) / c.period).floor() as u64).max(self.next);
        let at = measured(k);
        self.next = k + 1;
        let (p, v) = truth(at);
        let mut draw = |k: usize| self.noise[k].sample(&mut self.rng);
        let position = Vec2 { x: p.x + draw(0), z: (p.y + draw(0)).max(0.0) };
        let velocity = Vec2 { x: v.x + draw(1), z: v.y + draw(1) };
        let t = match c.timestamp {
            Timestamp::Measured => at,
            Timestamp::Arrival => now,
        };
        Some(TargetEstimate { position, velocity, t: Some(t) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(t: f64) -> (Point, Point) {
        (Point::new(10.0 - 0.5 * t, 0.5), Point::new(-0.5, 0.0))
    }

    #[test]
    fn fixes_arrive_a_delay_after_each_period_stamped_as_configured() {
        let cfg = TrackerConfig { period: 1.0, delay: 0.3, ..TrackerConfig::default() };
        let mut k = Tracker::new(cfg, 2.0);
        assert_eq!(k.poll(2.2, truth), None, "not yet arrived");
        let e = k.poll(2.3, truth).unwrap();
        assert_eq!((e.t, e.position.x, e.velocity.x), (Some(2.0), 9.0, -0.5));
        assert_eq!(k.poll(3.0, truth), None, "the next is measured at 3 s");
        // Arrival stamping: measured at 3 s, believed current at 3.3 s.
        let mut k = Tracker::new(TrackerConfig { timestamp: Timestamp::Arrival, ..cfg }, 2.0);
        assert_eq!(k.poll(2.3, truth).unwrap().t, Some(2.3));
        // Late polling delivers the latest fix only, then keeps the schedule.
        let e = k.poll(5.5, truth).unwrap();
        assert_eq!(e.position.x, truth(5.0).0.x);
        assert_eq!(k.poll(6.2, truth), None);
        assert!(k.poll(6.3, truth).is_some());
    }

    #[test]
    fn noise_is_seeded_and_keeps_the_target_above_the_ground() {
        let cfg = TrackerConfig {
            period: 0.1,
            position_std: 1.0,
            velocity_std: 0.1,
            seed: 7,
            ..Default::default()
        };
        let fixes = |cfg| {
            let mut k = Tracker::new(cfg, 0.0);
            (0..100).filter_map(|i| k.poll(f64::from(i) * 0.1, truth)).collect::<Vec<_>>()
        };
        let a = fixes(cfg);
        assert_eq!(a.len(), 100);
        assert_eq!(a, fixes(cfg), "same seed, same fixes");
        assert_ne!(a, fixes(TrackerConfig { seed: 8, ..cfg }));
        assert!(a.iter().all(|e| e.position.z >= 0.0));
        let spread =
            (a.iter().map(|e| (e.position.x - truth(e.t.unwrap()).0.x).powi(2)).sum::<f64>() / 100.0).sqrt();
        assert!((0.7..1.3).contains(&spread), "σ ≈ 1 m, measured {spread}");
    }

    #[test]
    fn a_bad_field_is_named() {
        let bad = |c: TrackerConfig| c.validate().unwrap_err().0;
        assert_eq!(bad(TrackerConfig { period: 0.001, ..Default::default() }), "tracker.period");
        assert_eq!(bad(TrackerConfig { delay: f64::NAN, ..Default::default() }), "tracker.delay");
        assert_eq!(bad(TrackerConfig { position_std: -1.0, ..Default::default() }), "tracker.position_std");
        assert!(TrackerConfig::default().validate().is_ok());
    }
}
