//! Headless runs: a scenario stepped as fast as the machine allows, logged to `timeseries.csv`,
//! summarised in `summary.json` and drawn by [`crate::plots`].

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use crate::sim::dynamics::Q5;
use crate::sim::geometry::IBETA;
use crate::sim::scenario::{ConfigError, Event, ExitStatus, Sample, ScenarioConfig, Simulation};
use crate::sim::trajectory::Phase;

/// The five tracked channels, as named in files.
pub const CHANNELS: [&str; 5] = ["x", "z", "theta1", "theta2", "theta3"];

/// Per-channel figures keyed x, z, theta1, theta2, theta3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct ChannelMap {
    /// x, m.
    pub x: f64,
    /// z, m.
    pub z: f64,
    /// Θ1, rad.
    pub theta1: f64,
    /// Θ2, rad.
    pub theta2: f64,
    /// Θ3, rad.
    pub theta3: f64,
}

impl From<Q5> for ChannelMap {
    fn from(v: Q5) -> Self {
        Self { x: v[0], z: v[1], theta1: v[2], theta2: v[3], theta3: v[4] }
    }
}

/// Tracking-error statistics over one phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseSummary {
    /// Phase name.
    pub name: &'static str,
    /// First time in the phase, s.
    pub t_start: f64,
    /// Last time in the phase, s.
    pub t_end: f64,
    /// RMS tracking error per channel.
    pub rms: ChannelMap,
    /// Largest |error| per channel.
    pub max: ChannelMap,
}

/// What `summary.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// How the run ended.
    pub exit_status: ExitStatus,
    /// Controller name.
    pub controller: &'static str,
    /// Allocation name.
    pub allocation: String,
    /// Trajectory variant.
    pub trajectory: String,
    /// Every pick, in order.
    pub picks: Vec<Event>,
    /// Every miss.
    pub misses: Vec<Event>,
    /// Error statistics per phase, in order.
    pub phases: Vec<PhaseSummary>,
    /// Largest |β_j| while hook j was loaded, rad.
    pub max_payload_swing: [f64; 3],
    /// Largest |e_z| after the first pick, m (0 if nothing was picked).
    pub max_z_error_after_first_pick: f64,
    /// Steps each MAV spent at a thrust limit.
    pub saturated_steps: [u64; 4],
    /// Control ticks with a singular allocation.
    pub singular_allocations: u64,
    /// Final adaptive gains (AISMC).
    pub final_gains: Option<ChannelMap>,
    /// Wall-clock time of the stepping, s (excluding files and plots).
    pub wall_time_s: f64,
    /// Physics steps taken.
    pub steps: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
}

/// A finished run: its summary, the logged samples and every event.
pub struct RunOutput {
    /// The summary.
    pub summary: Summary,
    /// Samples every `log_period`.
    pub samples: Vec<Sample>,
    /// Every event in order.
    pub events: Vec<Event>,
}

struct PhaseAcc {
    phase: Phase,
    t_start: f64,
    t_end: f64,
    sum_sq: Q5,
    max: Q5,
    n: u64,
}

impl PhaseAcc {
    fn finish(&self) -> PhaseSummary {
        let rms = (self.sum_sq / self.n.max(1) as f64).map(f64::sqrt);
        PhaseSummary {
            name: self.phase.name(),
            t_start: self.t_start,
            t_end: self.t_end,
            rms: rms.into(),
            max: self.max.into(),
        }
    }
}

/// Runs `cfg` for `duration` seconds, logging a sample every `log_period` seconds.
pub fn run(cfg: ScenarioConfig, duration: f64, log_period: f64) -> Result<RunOutput, ConfigError> {
    if cfg.controller == crate::sim::control::ControllerKind::External {
        return Err(ConfigError::Field {
            field: "controller".into(),
            rule: "`external` flies only under `serve` (lockstep over Zenoh)".into(),
        });
    }
    let mut sim = Simulation::new(cfg, duration)?;
    let log_every = ((log_period / cfg.dt).round() as u64).max(1);
    let mut samples = Vec::with_capacity((duration / log_period) as usize + 2);
    let mut events = Vec::new();
    let mut phases: Vec<PhaseAcc> = Vec::new();
    let mut swing = [0.0f64; 3];
    let mut first_pick = false;
    let mut max_ez_after_pick = 0.0f64;
    samples.push(sim.sample());
    let started = Instant::now();
    loop {
        let done = sim.step(&mut |e| {
            first_pick |= matches!(e, Event::Pick { .. });
            events.push(e);
        });
        let done = done.is_some();
        let s = sim.plant().state();
        let t = sim.plant().time();
        let error = sim.error();
        let phase = sim.trajectory().phase(t);
        if phases.last().is_none_or(|p| p.phase != phase) {
            phases.push(PhaseAcc {
                phase,
                t_start: t,
                t_end: t,
                sum_sq: Q5::zeros(),
                max: Q5::zeros(),
                n: 0,
            });
        }
        let acc = phases.last_mut().expect("pushed above");
        acc.t_end = t;
        acc.sum_sq += error.component_mul(&error);
        acc.max = acc.max.zip_map(&error, |m, e| m.max(e.abs()));
        acc.n += 1;
        for (j, w) in swing.iter_mut().enumerate() {
            if sim.plant().model().loaded(j) {
                *w = w.max(s.q[IBETA + j].abs());
            }
        }
        if first_pick {
            max_ez_after_pick = max_ez_after_pick.max(error[1].abs());
        }
        if done || sim.plant().steps().is_multiple_of(log_every) {
            samples.push(sim.sample());
        }
        if done {
            break;
        }
    }
    let wall_time_s = started.elapsed().as_secs_f64();
    let c = sim.config();
    let summary = Summary {
        exit_status: sim.exit().cloned().expect("the loop ends on an exit"),
        controller: c.controller.name(),
        allocation: format!("{:?}", c.allocation.kind).to_lowercase(),
        trajectory: format!("{:?}", c.mission.trajectory).to_lowercase(),
        picks: events.iter().filter(|e| matches!(e, Event::Pick { .. })).cloned().collect(),
        misses: events.iter().filter(|e| matches!(e, Event::Miss { .. })).cloned().collect(),
        phases: phases.iter().map(PhaseAcc::finish).collect(),
        max_payload_swing: swing,
        max_z_error_after_first_pick: max_ez_after_pick,
        saturated_steps: sim.saturated_steps(),
        singular_allocations: sim.singular_steps(),
        final_gains: sim.sample().gains.map(ChannelMap::from),
        wall_time_s,
        steps: sim.plant().steps(),
        sim_time_s: sim.plant().time(),
    };
    Ok(RunOutput { summary, samples, events })
}

/// The CSV header of `timeseries.csv`.
pub fn csv_header() -> String {
    let mut cols: Vec<String> = vec!["t".into(), "phase".into()];
    let q = ["x", "z", "theta1", "theta2", "theta3", "beta1", "beta2", "beta3"];
    cols.extend(q.iter().map(|s| s.to_string()));
    cols.extend(q.iter().map(|s| format!("{s}_dot")));
    cols.extend(CHANNELS.iter().map(|s| format!("{s}_ref")));
    cols.extend(CHANNELS.iter().map(|s| format!("{s}_dot_ref")));
    cols.extend(CHANNELS.iter().map(|s| format!("e_{s}")));
    cols.extend((1..=4).map(|i| format!("f{i}")));
    cols.extend((1..=4).map(|i| format!("f{i}_demand")));
    cols.extend((1..=4).map(|i| format!("att{i}")));
    cols.push("att_ref".into());
    cols.extend(CHANNELS.iter().map(|s| format!("eta_{s}")));
    cols.extend(CHANNELS.iter().map(|s| format!("rho_{s}")));
    cols.extend(CHANNELS.iter().map(|s| format!("u_{s}")));
    cols.extend((1..=3).map(|j| format!("load{j}")));
    cols.join(",")
}

/// Writes the samples as CSV (same input, same bytes).
pub fn write_timeseries(path: &Path, samples: &[Sample]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{}", csv_header())?;
    for s in samples {
        write!(w, "{},{}", s.t, s.phase.name())?;
        let st = &s.state;
        let r = &s.reference;
        let gains = s.gains.map(|g| g.iter().map(|v| v.to_string()).collect::<Vec<_>>());
        let columns =
            st.q.iter()
                .chain(st.qd.iter())
                .chain(r.q.iter())
                .chain(r.qd.iter())
                .chain(s.error.iter())
                .chain(&s.allocation.thrust)
                .chain(&s.allocation.demand)
                .chain(&st.attitude)
                .chain(std::iter::once(&s.allocation.attitude));
        for v in columns {
            write!(w, ",{v}")?;
        }
        match gains {
            Some(g) => write!(w, ",{}", g.join(","))?,
            None => write!(w, ",,,,,")?,
        }
        for v in s.rho.iter().chain(s.u.iter()).chain(&s.loads) {
            write!(w, ",{v}")?;
        }
        writeln!(w)?;
    }
    w.flush()
}

/// Writes `summary.json`.
pub fn write_summary(path: &Path, summary: &Summary) -> std::io::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(summary)? + "\n")
}

/// A Markdown table of the per-phase errors of several runs, one row per run and phase.
pub fn comparison_table(runs: &[RunOutput]) -> String {
    let mut md = String::from(
        "| controller | exit | phase | t (s) | RMS e_x (m) | RMS e_z (m) | RMS e_Θ1 | RMS e_Θ2 | RMS e_Θ3 | max e_x (m) | max e_z (m) | max e_Θ1 | max e_Θ2 | max e_Θ3 |\n",
    );
    md.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in runs {
        let s = &r.summary;
        for p in &s.phases {
            let (a, b) = (p.rms, p.max);
            md.push_str(&format!(
                "| {} | {} | {} | {:.1}–{:.1} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
                s.controller,
                s.exit_status.name(),
                p.name,
                p.t_start,
                p.t_end,
                a.x,
                a.z,
                a.theta1,
                a.theta2,
                a.theta3,
                b.x,
                b.z,
                b.theta1,
                b.theta2,
                b.theta3
            ));
        }
    }
    md
}
