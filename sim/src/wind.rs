//! The air the chain flies in: a mean wind, Dryden turbulence and discrete "1 − cosine" gusts,
//! as one velocity field in the vertical plane of the chain (x along the chain's heading, z up).
//! Deterministic per seed, no allocation per step.
//!
//! **Mean wind.** Horizontal speed `mean_speed` blowing *towards* `direction` (deg from the sim's
//! +x, in the horizontal plane: only its x component, speed · cos(direction), acts on a planar
//! chain) and a vertical `vertical` (m/s, up positive).
//!
//! **Turbulence** (MIL-F-8785C §3.7, MIL-HDBK-1797 low altitude, h < 1000 ft): the Dryden spectra of
//! the longitudinal u_g and vertical w_g components, one-sided in ω (rad/s), with V the speed the
//! chain moves through the frozen field:
//! - Φ_u(ω) = σ_u² (2 L_u / (π V)) / (1 + (L_u ω / V)²)
//! - Φ_w(ω) = σ_w² (L_w / (π V)) (1 + 3 (L_w ω / V)²) / (1 + (L_w ω / V)²)²
//! - with h in feet: L_w = h, L_u = h / (0.177 + 0.000823 h)^1.2, σ_w = 0.1 W₂₀,
//!   σ_u = σ_w / (0.177 + 0.000823 h)^0.4, W₂₀ the wind speed at 20 ft (light 15 kt, moderate 30 kt,
//!   severe 45 kt). h is floored at 10 ft (the handbook's lowest), and V at [`MIN_AIRSPEED`] (the
//!   chain cruises at 0.25 m/s: the field's scales over V would otherwise be hours).
//!
//! The shaping filters are the spectra's factors: u_g is the Ornstein–Uhlenbeck process of time
//! constant T_u = L_u / V (stepped exactly); w_g = σ_w √T_w ((1 − √3) b + √3 a) with a and b two
//! first-order lags of T_w = L_w / V in cascade on unit white noise (stepped by Euler–Maruyama;
//! dt / T_w ≤ 10⁻³ at 1 kHz). The chain is 3 m long and L ≥ 10 ft: every body sees the same
//! turbulence.
//!
//! **Gusts** (the "1 − cosine" discrete gust of CS-25.341 / MIL-F-8785C): from `start` over
//! `duration` s, v(t) = (A/2)(1 − cos(2π (t − start) / duration)) along the gust's direction (x and
//! z amplitudes), zero outside.

pub use mluas_protocol::disturbance::{Gust, Intensity, WindConfig};
use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::rule::Range;

/// Feet per metre.
const FT_PER_M: f64 = 1.0 / 0.3048;
/// m/s per knot.
const MS_PER_KT: f64 = 1852.0 / 3600.0;
/// The lowest speed through the frozen turbulence field, m/s.
pub const MIN_AIRSPEED: f64 = 1.0;
/// The largest seed, 2⁵³ − 1.
pub const MAX_SEED: u64 = (1 << 53) - 1;
/// Most gusts a wind may have.
pub const MAX_GUSTS: usize = 8;

/// W₂₀ of a Dryden intensity, m/s: light 15 kt, moderate 30 kt, severe 45 kt.
pub fn w20(intensity: Intensity) -> f64 {
    MS_PER_KT
        * match intensity {
            Intensity::None => 0.0,
            Intensity::Light => 15.0,
            Intensity::Moderate => 30.0,
            Intensity::Severe => 45.0,
        }
}

/// A gust's velocity at `t`, m/s: (A/2)(1 − cos(2π (t − start)/duration)) in its window, zero
/// outside.
pub fn gust_velocity(g: &Gust, t: f64) -> Vector2<f64> {
    let s = (t - g.start) / g.duration;
    if !(0.0..=1.0).contains(&s) {
        return Vector2::zeros();
    }
    let k = 0.5 * (1.0 - (2.0 * std::f64::consts::PI * s).cos());
    Vector2::new(g.amplitude_x, g.amplitude_z) * k
}

/// A wind setting that breaks a rule: the field and the rule.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("wind.{field}: {rule}")]
pub struct WindError {
    /// The field, under `wind`.
    pub field: String,
    /// The rule it broke.
    pub rule: String,
}

fn bad(field: impl Into<String>, rule: &str) -> WindError {
    WindError { field: field.into(), rule: rule.into() }
}

/// Checks every value of `c`: finite, speeds within ±50 m/s, the altitude in [0, 300] m, gusts
/// with a positive, finite duration, at most [`MAX_GUSTS`] of them.
pub fn validate(c: &WindConfig) -> Result<(), WindError> {
    let speed = |field: &str, v: f64| {
        if v.is_finite() && v.abs() <= 50.0 {
            Ok(())
        } else {
            Err(bad(field, "must be finite, within ±50 m/s"))
        }
    };
    speed("mean_speed", c.mean_speed)?;
    speed("vertical", c.vertical)?;
    if !(c.direction.is_finite() && c.direction.abs() <= 36_000.0) {
        return Err(bad("direction", "must be finite, within ±36 000 deg"));
    }
    if c.seed > MAX_SEED {
        return Err(bad("seed", "must be at most 2^53 − 1 (a JavaScript client carries it exactly)"));
    }
    Range::closed(0.0, 300.0, "m")
        .check(c.turbulence_altitude)
        .map_err(|r| bad("turbulence_altitude", &r))?;
    if c.gusts.len() > MAX_GUSTS {
        return Err(bad("gusts", &format!("at most {MAX_GUSTS}")));
    }
    for (k, g) in c.gusts.iter().enumerate() {
        Range::closed(0.0, 1e6, "s").check(g.start).map_err(|r| bad(format!("gusts[{k}].start"), &r))?;
        Range::above(0.0, 3600.0, "s")
            .check(g.duration)
            .map_err(|r| bad(format!("gusts[{k}].duration"), &r))?;
        speed(&format!("gusts[{k}].amplitude_x"), g.amplitude_x)?;
        speed(&format!("gusts[{k}].amplitude_z"), g.amplitude_z)?;
    }
    Ok(())
}

/// The Dryden scales at altitude `h_m` (m) for W₂₀ `w20` (m/s): (L_u, L_w) in m, (σ_u, σ_w) in m/s.
pub fn dryden_scales(h_m: f64, w20: f64) -> ([f64; 2], [f64; 2]) {
    let h = (h_m * FT_PER_M).max(10.0);
    let k = 0.177 + 0.000823 * h;
    let (l_u, l_w) = (h / k.powf(1.2), h);
    let sigma_w = 0.1 * w20;
    ([l_u / FT_PER_M, l_w / FT_PER_M], [sigma_w / k.powf(0.4), sigma_w])
}

/// Dryden's one-sided PSDs at ω (rad/s) for speed `v`: (Φ_u, Φ_w), (m/s)² per rad/s.
pub fn dryden_psd(l: [f64; 2], sigma: [f64; 2], v: f64, omega: f64) -> (f64, f64) {
    let pi = std::f64::consts::PI;
    let (xu, xw) = (l[0] * omega / v, l[1] * omega / v);
    let phi_u = sigma[0].powi(2) * 2.0 * l[0] / (pi * v) / (1.0 + xu * xu);
    let phi_w = sigma[1].powi(2) * l[1] / (pi * v) * (1.0 + 3.0 * xw * xw) / (1.0 + xw * xw).powi(2);
    (phi_u, phi_w)
}

/// The wind field in time: the mean, the turbulence filters' state and the gusts.
#[derive(Debug, Clone)]
pub struct Wind {
    config: WindConfig,
    scales: ([f64; 2], [f64; 2]),
    /// The mean wind (x, z), m/s, computed once.
    mean: Vector2<f64>,
    u: f64,
    a: f64,
    b: f64,
    rng: ChaCha8Rng,
}

impl Wind {
    /// The wind of `config` (validated first).
    pub fn new(config: WindConfig) -> Result<Self, WindError> {
        validate(&config)?;
        let scales = dryden_scales(config.turbulence_altitude, w20(config.turbulence));
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mean = Vector2::new(config.mean_speed * config.direction.to_radians().cos(), config.vertical);
        Ok(Self { config, scales, mean, u: 0.0, a: 0.0, b: 0.0, rng })
    }

    /// The setting.
    pub fn config(&self) -> &WindConfig {
        &self.config
    }

    /// Whether there is any air movement at all.
    pub fn is_calm(&self) -> bool {
        let c = &self.config;
        c.mean_speed == 0.0 && c.vertical == 0.0 && c.turbulence == Intensity::None && c.gusts.is_empty()
    }

    /// The mean wind, m/s in (x, z).
    pub fn mean(&self) -> Vector2<f64> {
        self.mean
    }

    /// Whether the turbulence is on (and [`Wind::step`] does anything).
    pub fn is_turbulent(&self) -> bool {
        self.config.turbulence != Intensity::None
    }

    /// Advances the turbulence by `dt` s for a chain moving at `airspeed` m/s through the air.
    pub fn step(&mut self, dt: f64, airspeed: f64) {
        if !self.is_turbulent() {
            return;
        }
        let v = airspeed.abs().max(MIN_AIRSPEED);
        let ([l_u, l_w], [s_u, s_w]) = self.scales;
        let (n1, n2): (f64, f64) =
            (StandardNormal.sample(&mut self.rng), StandardNormal.sample(&mut self.rng));
        // u_g: Ornstein–Uhlenbeck, exact.
        let phi = (-dt * v / l_u).exp();
        self.u = phi * self.u + s_u * (1.0 - phi * phi).sqrt() * n1;
        // w_g: two lags of T_w on white noise of intensity σ_w² T_w (Euler–Maruyama).
        let t_w = l_w / v;
        let q = s_w * s_w * t_w;
        let a = self.a + dt / t_w * (-self.a) + (q * dt).sqrt() / t_w * n2;
        self.b += dt / t_w * (self.a - self.b);
        self.a = a;
    }

    /// The turbulence now, m/s in (x, z).
    pub fn turbulence(&self) -> Vector2<f64> {
        let s3 = 3f64.sqrt();
        Vector2::new(self.u, (1.0 - s3) * self.b + s3 * self.a)
    }

    /// The air's velocity at sim time `t`, m/s in (x, z): mean + turbulence + gusts.
    pub fn velocity(&self, t: f64) -> Vector2<f64> {
        self.config.gusts.iter().fold(self.mean + self.turbulence(), |v, g| v + gust_velocity(g, t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One-sided PSD estimates (per rad/s) of `x` sampled at `dt`, at the frequencies `bins` of
    /// segments of `m` samples (Hann-windowed periodograms, averaged over the segments).
    fn psd(x: &[f64], dt: f64, m: usize, bins: &[usize]) -> Vec<f64> {
        let pi = std::f64::consts::PI;
        let w: Vec<f64> = (0..m).map(|n| 0.5 - 0.5 * (2.0 * pi * n as f64 / m as f64).cos()).collect();
        let norm: f64 = w.iter().map(|v| v * v).sum::<f64>();
        let segments = x.len() / m;
        bins.iter()
            .map(|&k| {
                let mut sum = 0.0;
                for s in 0..segments {
                    let seg = &x[s * m..(s + 1) * m];
                    let mean = seg.iter().sum::<f64>() / m as f64;
                    let (mut re, mut im) = (0.0, 0.0);
                    for (n, (&v, &wn)) in seg.iter().zip(&w).enumerate() {
                        let ph = -2.0 * pi * (k * n) as f64 / m as f64;
                        re += (v - mean) * wn * ph.cos();
                        im += (v - mean) * wn * ph.sin();
                    }
                    sum += re * re + im * im;
                }
                // Two-sided per Hz: dt |X|² / Σw²; one-sided per rad/s: that / π.
                sum / segments as f64 * dt / norm / pi
            })
            .collect()
    }

    #[test]
    fn the_dryden_filters_have_the_dryden_spectra() {
        let cfg = WindConfig {
            turbulence: Intensity::Moderate,
            turbulence_altitude: 7.0,
            seed: 7,
            ..Default::default()
        };
        let mut wind = Wind::new(cfg).unwrap();
        let (dt, v) = (0.02, 4.0);
        let (l, sigma) = wind.scales;
        let n = 1 << 19;
        let (mut us, mut ws) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for _ in 0..n {
            wind.step(dt, v);
            let t = wind.turbulence();
            us.push(t.x);
            ws.push(t.y);
        }
        // 64 segments of 164 s; each figure the mean of 5 adjacent bins (Hann leakage is small
        // this far above the lowest bins; adjacent bins are correlated): over seeds 1, 2 and 7 the
        // ratios to the model spread 0.82–1.12 with no bias, so 20 % is about two standard errors.
        let m = 8192;
        let centres = [8usize, 16, 32, 64, 128, 256];
        let bins: Vec<usize> = centres.iter().flat_map(|&c| c - 2..=c + 2).collect();
        let (pu, pw) = (psd(&us, dt, m, &bins), psd(&ws, dt, m, &bins));
        for (k, &c) in centres.iter().enumerate() {
            let (mut got_u, mut got_w, mut want_u, mut want_w) = (0.0, 0.0, 0.0, 0.0);
            for j in 0..5 {
                let omega = 2.0 * std::f64::consts::PI * (c - 2 + j) as f64 / (m as f64 * dt);
                let (eu, ew) = dryden_psd(l, sigma, v, omega);
                (got_u, got_w, want_u, want_w) =
                    (got_u + pu[5 * k + j], got_w + pw[5 * k + j], want_u + eu, want_w + ew);
            }
            let omega = 2.0 * std::f64::consts::PI * c as f64 / (m as f64 * dt);
            assert!((got_u / want_u - 1.0).abs() < 0.2, "Φ_u at {omega:.3} rad/s: {got_u} vs {want_u}");
            assert!((got_w / want_w - 1.0).abs() < 0.2, "Φ_w at {omega:.3} rad/s: {got_w} vs {want_w}");
        }
        let var = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64;
        assert!((var(&us).sqrt() / sigma[0] - 1.0).abs() < 0.1, "σ_u {}", var(&us).sqrt());
        assert!((var(&ws).sqrt() / sigma[1] - 1.0).abs() < 0.1, "σ_w {}", var(&ws).sqrt());
    }

    #[test]
    fn the_handbooks_scales_at_low_altitude() {
        // h = 50 ft, moderate: L_w = 50 ft, L_u = 50/(0.177 + 0.04115)^1.2 ≈ 310 ft, σ_w = 3 kt.
        let ([l_u, l_w], [s_u, s_w]) = dryden_scales(50.0 / FT_PER_M, w20(Intensity::Moderate));
        assert!((l_w * FT_PER_M - 50.0).abs() < 1e-9);
        assert!((l_u * FT_PER_M - 310.7).abs() < 1.0, "{}", l_u * FT_PER_M);
        assert!((s_w / MS_PER_KT - 3.0).abs() < 1e-9);
        assert!((s_u / s_w - 1.0 / (0.177f64 + 0.000823 * 50.0).powf(0.4)).abs() < 1e-12);
    }

    #[test]
    fn a_gust_follows_one_minus_cosine_and_the_mean_wind_its_direction() {
        let g = Gust { start: 10.0, duration: 2.0, amplitude_x: 4.0, amplitude_z: -1.0 };
        assert_eq!(gust_velocity(&g, 9.99), Vector2::zeros());
        assert_eq!(gust_velocity(&g, 12.01), Vector2::zeros());
        assert!((gust_velocity(&g, 11.0) - Vector2::new(4.0, -1.0)).norm() < 1e-12, "the peak at mid-gust");
        let quarter = gust_velocity(&g, 10.5);
        assert!((quarter.x - 2.0).abs() < 1e-12 && (quarter.y + 0.5).abs() < 1e-12);
        let cfg = WindConfig {
            mean_speed: 5.0,
            direction: 60.0,
            vertical: 0.5,
            gusts: vec![g],
            ..Default::default()
        };
        let w = Wind::new(cfg).unwrap();
        assert!((w.velocity(0.0) - Vector2::new(2.5, 0.5)).norm() < 1e-12, "only the x component acts");
        assert!((w.velocity(11.0) - Vector2::new(6.5, -0.5)).norm() < 1e-12);
        assert!(!w.is_calm() && Wind::new(WindConfig::default()).unwrap().is_calm());
    }

    #[test]
    fn the_same_seed_gives_the_same_air_and_bad_settings_are_named() {
        let cfg = WindConfig { turbulence: Intensity::Severe, seed: 3, ..Default::default() };
        let (mut a, mut b) = (Wind::new(cfg.clone()).unwrap(), Wind::new(cfg).unwrap());
        for _ in 0..1000 {
            a.step(1e-3, 0.25);
            b.step(1e-3, 0.25);
        }
        assert_eq!(a.velocity(1.0), b.velocity(1.0));
        let bad_gust = Gust { start: 1.0, duration: 0.0, amplitude_x: 1.0, amplitude_z: 0.0 };
        let e = Wind::new(WindConfig { gusts: vec![bad_gust], ..Default::default() }).unwrap_err();
        assert_eq!(e.field, "gusts[0].duration");
        let e = Wind::new(WindConfig { mean_speed: f64::NAN, ..Default::default() }).unwrap_err();
        assert_eq!(e.to_string(), "wind.mean_speed: must be finite, within ±50 m/s");
    }
}
