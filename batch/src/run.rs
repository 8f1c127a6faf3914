//! Headless runs on the machine's clock and disk: [`mluas_sim::run::run`] timed, logged to
//! `timeseries.csv`, summarised in `summary.json`, recorded as MCAP on request and drawn by
//! [`crate::plots`].

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::time::Instant;

use mluas_protocol::events::Event;
use mluas_protocol::mission::MissionStart;
use mluas_record::{Item, Recording};

use mluas_sim::run::{CHANNELS, RunOutput, Summary};
use mluas_sim::scenario::{ConfigError, RunLength, ScenarioConfig};
use mluas_sim::simulation::{Sample, Simulation};
use serde::Serialize;

/// A headless run and how long its stepping took on the wall clock.
pub struct Timed {
    /// The run.
    pub output: RunOutput,
    /// Wall-clock time of the stepping, s (excluding files and plots; with a recording, handing
    /// it each sample, and waiting for it when it falls behind).
    pub wall_time_s: f64,
}

/// Runs `cfg` for `duration` seconds as fast as the machine allows, sampling every `log_period`,
/// each sample and event going to `recording` as it is taken, if there is one.
pub fn run(
    cfg: ScenarioConfig,
    duration: f64,
    log_period: f64,
    mut recording: Option<&mut RunRecording>,
) -> Result<Timed, ConfigError> {
    let started = Instant::now();
    let output = mluas_sim::run::run_observed(cfg, duration, log_period, |sample, events| {
        if let Some(r) = recording.as_deref_mut() {
            r.observe(sample, events);
        }
    })?;
    Ok(Timed { output, wall_time_s: started.elapsed().as_secs_f64() })
}

/// Items a headless run hands its recording at once (one wake-up of the writer, not one an item).
pub const RECORD_BATCH: usize = 128;

/// Batches queued for a headless run's recording at most (16,384 items, about 20 MB: the paper's
/// 100 s mission at 10 ms whole, so that the run never waits for its writer; 1.5 KB a sample and
/// the run's own copy in its output, which the CSV is written from). Past that the run waits for
/// its writer, so a headless recording loses nothing.
pub const RECORD_QUEUE: usize = 128;

/// A headless run's MCAP recording (`mluas_record`), written on a thread of its own while the run
/// steps (the two share the machine's cores, not one): every sample and event on every topic, the
/// mission, and the scenario (as TOML) and the run's settings as the file's metadata.
pub struct RunRecording {
    /// What is taken and not yet handed over (at most [`RECORD_BATCH`]).
    batch: Vec<Item>,
    tx: SyncSender<Vec<Item>>,
    writer: std::thread::JoinHandle<anyhow::Result<Recorded>>,
}

/// What a headless recording wrote.
#[derive(Debug, Clone, Copy)]
pub struct Recorded {
    /// Samples written.
    pub samples: usize,
    /// Wall time the writer was busy, s.
    pub busy_s: f64,
}

impl RunRecording {
    /// Creates the file at `path` for a run of `cfg` for `duration` s, drawn in 3-D at `scene_rate`
    /// Hz of sim time ([`mluas_record::Setup::scene_rate`]), and starts its writer.
    pub fn start(path: &Path, cfg: &ScenarioConfig, duration: f64, scene_rate: f64) -> anyhow::Result<Self> {
        let sim = Simulation::new(cfg.clone(), RunLength::fixed(duration)?)?;
        let mission = mluas_sim::wire::active_mission(&sim, 1, MissionStart::NewRun);
        let mut settings = BTreeMap::from([
            ("mluas_version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ("duration_s".to_string(), duration.to_string()),
            ("scene_rate_hz".to_string(), scene_rate.to_string()),
            ("scenario_toml".to_string(), toml::to_string(cfg)?),
        ]);
        let setup = mluas_record::Setup::new(cfg).scene_rate(Some(scene_rate));
        let mut rec = Recording::create(path, setup, &BTreeMap::new())?;
        rec.channels.mission(0.0, &mission);
        let (tx, rx) = sync_channel::<Vec<Item>>(RECORD_QUEUE);
        let writer = std::thread::Builder::new().name("record".into()).spawn(move || {
            let mut out = Recorded { samples: 0, busy_s: 0.0 };
            for batch in rx {
                let started = Instant::now();
                for item in &batch {
                    rec.channels.log(item);
                    out.samples += usize::from(matches!(item, Item::Sample { .. }));
                }
                out.busy_s += started.elapsed().as_secs_f64();
            }
            let started = Instant::now();
            settings.insert("samples".to_string(), out.samples.to_string());
            rec.metadata("mluas.run", settings)?;
            rec.close()?;
            out.busy_s += started.elapsed().as_secs_f64();
            Ok(out)
        })?;
        Ok(Self { batch: Vec::with_capacity(RECORD_BATCH), tx, writer })
    }

    /// Takes one sample, after the events since the one before; hands over a full batch (waiting
    /// while the queue is full).
    fn observe(&mut self, sample: &Sample, events: &[Event]) {
        self.batch.extend(events.iter().map(|e| Item::Event { run: 1, event: e.clone() }));
        self.batch.push(Item::Sample { run: 1, sample: Box::new(*sample), wall_clock: 0.0 });
        if self.batch.len() >= RECORD_BATCH {
            self.hand_over();
        }
    }

    fn hand_over(&mut self) {
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(RECORD_BATCH));
        // The writer stops early only on an error, which `finish` reports.
        let _ = self.tx.send(batch);
    }

    /// Hands over the rest and waits for the writer to write it out, the metadata and the summary.
    pub fn finish(mut self) -> anyhow::Result<Recorded> {
        self.hand_over();
        drop(self.tx);
        self.writer.join().map_err(|_| anyhow::anyhow!("the recording's writer panicked"))?
    }
}

/// What `summary.json` holds: the run's summary and its wall time.
#[derive(Serialize)]
struct SummaryFile<'a> {
    #[serde(flatten)]
    summary: &'a Summary,
    /// Wall-clock time of the stepping, s (excluding files and plots).
    wall_time_s: f64,
}

/// The CSV header of `timeseries.csv`.
pub fn csv_header() -> String {
    let mut cols: Vec<String> = vec!["t".into(), "phase".into()];
    let q = ["x", "z", "theta1", "theta2", "theta3", "beta1", "beta2", "beta3"];
    cols.extend(q.iter().map(std::string::ToString::to_string));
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
    cols.extend((1..=4).map(|i| format!("f{i}_applied")));
    cols.extend(["wind_x", "wind_z", "faults_active"].map(String::from));
    cols.extend((1..=3).flat_map(|j| [format!("object{j}_x"), format!("object{j}_z")]));
    cols.extend(["target_x", "target_z", "intercept_x", "intercept_z", "grasp_time"].map(String::from));
    cols.extend(CHANNELS.iter().map(|s| format!("sigma_{s}")));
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
        write_optional(&mut w, s.gains.as_ref())?;
        for v in s.rho.iter().chain(s.u.iter()).chain(&s.loads).chain(&s.thrust).chain(s.air.iter()) {
            write!(w, ",{v}")?;
        }
        write!(w, ",{}", s.faults_active)?;
        for p in &s.objects {
            write!(w, ",{},{}", p.x, p.y)?;
        }
        match s.target {
            Some(p) => write!(w, ",{},{}", p.x, p.y)?,
            None => write!(w, ",,")?,
        }
        write!(w, ",{},{},{}", s.intercept.x, s.intercept.y, s.grasp_time)?;
        write_optional(&mut w, s.sigma.as_ref())?;
        writeln!(w)?;
    }
    w.flush()
}

/// Five columns of a vector only some controllers have (η, σ): empty without it.
fn write_optional(w: &mut impl Write, v: Option<&mluas_sim::dynamics::Q5>) -> std::io::Result<()> {
    match v {
        Some(v) => v.iter().try_for_each(|x| write!(w, ",{x}")),
        None => write!(w, ",,,,,"),
    }
}

/// Writes `summary.json`.
pub fn write_summary(path: &Path, run: &Timed) -> std::io::Result<()> {
    let file = SummaryFile { summary: &run.output.summary, wall_time_s: run.wall_time_s };
    std::fs::write(path, serde_json::to_string_pretty(&file)? + "\n")
}

/// A Markdown table of the per-phase errors of several runs, one row per run and phase.
pub fn comparison_table(runs: &[&RunOutput]) -> String {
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
                s.exit_status.as_ref().map_or("running", |e| e.name()),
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
