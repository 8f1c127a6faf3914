//! Helpers shared by the integration tests: a tiny deterministic PRNG, random states, and the
//! hooks a run picked.
#![allow(dead_code)]

use mluas_sim::geometry::Q;
use mluas_sim::simulation::Event;

/// The hooks (1–3) of every pick among `events`, sorted.
pub fn picked_hooks(events: &[Event]) -> Vec<usize> {
    let mut hooks: Vec<usize> = events
        .iter()
        .filter_map(|e| if let Event::Pick { hook, .. } = e { Some(*hook) } else { None })
        .collect();
    hooks.sort_unstable();
    hooks
}

/// SplitMix64: deterministic, dependency-free, good enough to sample test states.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// A random configuration: x, z in ±5 m / 2..8 m, angles in ±1.2 rad.
    pub fn q(&mut self) -> Q {
        Q::from_fn(|i, _| match i {
            0 => self.uniform(-5.0, 5.0),
            1 => self.uniform(2.0, 8.0),
            _ => self.uniform(-1.2, 1.2),
        })
    }
    /// Random rates in ±1.
    pub fn qd(&mut self) -> Q {
        Q::from_fn(|_, _| self.uniform(-1.0, 1.0))
    }
}

/// Largest absolute entry of a difference.
pub fn max_abs<'a>(a: impl IntoIterator<Item = &'a f64>, b: impl IntoIterator<Item = &'a f64>) -> f64 {
    a.into_iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}
