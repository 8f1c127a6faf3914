//! The machine's floor for a real-time loop: a thread that sleeps to absolute 1 ms deadlines and
//! does nothing else, measured exactly as the server measures its ticks (lateness after the
//! deadline, overruns past one period, CPU of the process). Compare with `benchmarks/realtime.py`:
//! what the server adds is the difference.
//!
//! `cargo run --release --example pacing_baseline -- [seconds]`

use std::time::{Duration, Instant};

fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let tick = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(10.0);
    #[cfg(target_os = "linux")]
    // SAFETY: PR_SET_TIMERSLACK takes one integer and affects only this thread (as the server does).
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    let period = Duration::from_millis(1);
    let n = (seconds * 1000.0) as u64;
    let mut late_us = Vec::with_capacity(n as usize);
    let (cpu0, t0) = (cpu_seconds(), Instant::now());
    let mut overruns = 0;
    for k in 1..=n {
        let deadline = t0 + period * k as u32;
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
        let late = Instant::now().saturating_duration_since(deadline);
        overruns += u64::from(late > period);
        late_us.push(late.as_secs_f64() * 1e6);
    }
    let wall = t0.elapsed().as_secs_f64();
    late_us.sort_by(f64::total_cmp);
    let q = |p: f64| late_us[((late_us.len() as f64 * p) as usize).min(late_us.len() - 1)];
    println!(
        "baseline 1 kHz sleeper, {seconds} s: lateness p50 {:.0} us, p99 {:.0} us, max {:.0} us; overruns {overruns} of {n}; CPU {:.1} % of a core",
        q(0.5),
        q(0.99),
        late_us[late_us.len() - 1],
        100.0 * (cpu_seconds() - cpu0) / wall
    );
}
