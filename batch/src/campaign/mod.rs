//! `mluas-server campaign`: a Monte-Carlo campaign ([`mluas_sim::campaign`]) run headless on every
//! core, its rows recorded as they finish, resumable, shardable and mergeable, with a report.
//!
//! - `campaign.toml`: the campaign's keys (`samples`, `seed`, `duration`, `sampling`,
//!   `[[parameters]]`) and `base`, the scenario: a file name (relative to the campaign file; the
//!   same TOML as `run --config`) or a `[base]` table.
//! - `DIR/rows.jsonl` records each run as it finishes; a campaign started again on the same `DIR`
//!   skips the samples recorded there (resume), and a stop (the caller's flag: Ctrl-C on the
//!   command line) stops taking new samples and keeps what finished. `results.csv`, `results.parquet` and `report.md` are written at the end.
//! - `--shard K/N` runs the samples i with i mod N = K − 1; `campaign merge` joins the shards'
//!   records into one.

pub mod figures;
pub mod report;
pub mod rows;

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use anyhow::Context;
use mluas_sim::campaign::{Campaign, CampaignSpec};
use mluas_sim::run::run;
use mluas_sim::scenario::ScenarioConfig;
use serde_json::Value;

use rows::Row;

/// A shard: the K-th of N (1 ≤ K ≤ N).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K, from 1.
    pub k: u64,
    /// N.
    pub n: u64,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let rule = || format!("a shard is K/N with 1 ≤ K ≤ N (got {s:?})");
        let (k, n) = s.split_once('/').ok_or_else(rule)?;
        let (k, n): (u64, u64) =
            (k.trim().parse().map_err(|_| rule())?, n.trim().parse().map_err(|_| rule())?);
        if k == 0 || k > n {
            return Err(rule());
        }
        Ok(Self { k, n })
    }
}

impl Shard {
    /// Whether sample `i` is this shard's.
    pub fn holds(self, i: u64) -> bool {
        i % self.n == self.k - 1
    }
}

/// A campaign's `base`: a configuration file (relative paths already joined to the campaign
/// file's folder), or the text of a `[base]` table.
#[derive(Debug, Clone, Copy)]
pub enum Base<'a> {
    /// `base = "FILE"`.
    File(&'a Path),
    /// `[base]`, as a TOML document.
    Table(&'a str),
}

/// How a configuration (file or text) becomes the scenario it holds: the command line's own
/// configuration loader (`run --config` reads the same files).
pub type ScenarioLoader = fn(Base<'_>) -> anyhow::Result<ScenarioConfig>;

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// The campaign file.
    pub config: PathBuf,
    /// Where its record and results go.
    pub out: PathBuf,
    /// Worker threads.
    pub jobs: usize,
    /// Only this shard's samples.
    pub shard: Option<Shard>,
    /// Only this sample.
    pub only: Option<u64>,
    /// How `base` is read.
    pub scenarios: ScenarioLoader,
    /// Set to stop taking samples (what finished is kept).
    pub stop: Arc<AtomicBool>,
}

/// Reads a campaign file: its spec and its base scenario (read by `scenarios`).
pub fn load(path: &Path, scenarios: ScenarioLoader) -> anyhow::Result<Campaign> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut table: toml::Table =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.message()))?;
    let base = match table.remove("base") {
        None => ScenarioConfig::default(),
        Some(toml::Value::String(file)) => {
            let file = path.parent().unwrap_or(Path::new(".")).join(file);
            scenarios(Base::File(&file)).with_context(|| format!("base = {}", file.display()))?
        }
        Some(toml::Value::Table(t)) => scenarios(Base::Table(&toml::to_string(&t)?)).context("[base]")?,
        Some(other) => anyhow::bail!("base: must be a file name or a table (got {other})"),
    };
    let spec: CampaignSpec = table
        .try_into()
        .map_err(|e: toml::de::Error| anyhow::anyhow!("{}: {}", path.display(), e.message()))?;
    Ok(Campaign::new(spec, &base)?)
}

/// A campaign stopped before its end: what finished is recorded, and the same command resumes.
#[derive(Debug, thiserror::Error)]
#[error("interrupted: the runs that finished are recorded; run the same command again to resume")]
pub struct Interrupted;

/// Runs the campaign of `o`, skipping the samples already recorded in its directory. The rows
/// done, and whether it was interrupted.
pub fn execute(o: &Options) -> anyhow::Result<(usize, bool)> {
    let campaign = load(&o.config, o.scenarios)?;
    std::fs::create_dir_all(&o.out)?;
    std::fs::write(o.out.join("campaign.json"), serde_json::to_string_pretty(campaign.spec())? + "\n")?;
    let done = rows::read(&o.out)?;
    let todo: Vec<u64> = match o.only {
        Some(i) if i >= campaign.len() => {
            anyhow::bail!("--only {i}: the campaign has {} samples", campaign.len())
        }
        Some(i) => vec![i],
        None => (0..campaign.len())
            .filter(|&i| o.shard.is_none_or(|s| s.holds(i)) && !done.contains_key(&i))
            .collect(),
    };
    let mut recorder = rows::Recorder::open(&o.out)?;
    let progress = Progress::new(todo.len() as u64, done.len());
    let next = AtomicU64::new(0);
    let (tx, rx) = mpsc::channel::<Row>();
    let campaign = Arc::new(campaign);
    let mut finished = 0;
    std::thread::scope(|scope| -> anyhow::Result<()> {
        for _ in 0..o.jobs.max(1) {
            let (tx, todo, next, campaign, stop) = (tx.clone(), &todo, &next, campaign.clone(), &o.stop);
            scope.spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    let k = next.fetch_add(1, Ordering::SeqCst) as usize;
                    let Some(&i) = todo.get(k) else { break };
                    if tx.send(run_sample(&campaign, i)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for row in rx {
            recorder.append(&row)?;
            finished += 1;
            progress.tick(finished as u64);
        }
        Ok(())
    })?;
    progress.finish();
    write_results(&o.out, &serde_json::to_value(campaign.spec())?)?;
    Ok((finished, o.stop.load(Ordering::SeqCst)))
}

/// Runs sample `i` to its row.
pub fn run_sample(campaign: &Campaign, i: u64) -> Row {
    let paths = campaign.spec().parameters.iter().map(mluas_sim::campaign::Parameter::column);
    let named = |values: Vec<Value>| paths.clone().zip(values).collect::<BTreeMap<_, _>>();
    match campaign.sample(i) {
        Ok(sample) => {
            let controller = sample.scenario.controller.name();
            let started = Instant::now();
            match run(sample.scenario, campaign.spec().duration, campaign.spec().duration) {
                Ok(out) => Row::of(
                    i,
                    sample.seed,
                    named(sample.values),
                    &out.summary,
                    started.elapsed().as_secs_f64(),
                ),
                Err(e) => Row::invalid(i, sample.seed, named(sample.values), controller, e.to_string()),
            }
        }
        Err((values, e)) => Row::invalid(i, 0, named(values), "", e.to_string()),
    }
}

/// Runs sample `i` again, logging every `log_period` seconds, and records it as MCAP at `path`
/// (the same scenario and seed as its row: the same run).
pub fn record_sample(campaign: &Campaign, i: u64, log_period: f64, path: &Path) -> anyhow::Result<usize> {
    let sample = campaign.sample(i).map_err(|(_, e)| anyhow::anyhow!("sample {i}: {e}"))?;
    let duration = campaign.spec().duration;
    let mut recording =
        crate::run::RunRecording::start(path, &sample.scenario, duration, mluas_record::SCENE_RATE)?;
    crate::run::run(sample.scenario.clone(), duration, log_period, Some(&mut recording))?;
    Ok(recording.finish()?.samples)
}

/// Writes `results.csv`, `results.parquet`, the figures and `report.md` from the record in `dir`
/// of the campaign `spec` (as recorded).
pub fn write_results(dir: &Path, spec: &Value) -> anyhow::Result<()> {
    let paths = &parameter_paths(spec);
    let rows = rows::read(dir)?;
    let rows: Vec<&Row> = rows.values().collect();
    rows::write_csv(&dir.join("results.csv"), paths, &rows)?;
    rows::write_parquet(&dir.join("results.parquet"), paths, &rows)?;
    let figures = figures::draw(dir, paths, &parameter_units(spec), &rows)?;
    std::fs::write(dir.join("report.md"), report::markdown(paths, &rows, &figures))?;
    Ok(())
}

/// Joins the records of `shards` into `out`: every index once (a sample recorded twice must be
/// the same run), then its results.
pub fn merge(shards: &[PathBuf], out: &Path) -> anyhow::Result<usize> {
    let mut all: BTreeMap<u64, Row> = BTreeMap::new();
    let mut spec: Option<Value> = None;
    for dir in shards {
        let this = recorded_spec(dir)?;
        if spec.as_ref().is_some_and(|s| *s != this) {
            anyhow::bail!("{}: a different campaign from the first shard's", dir.display());
        }
        spec = Some(this);
        for (i, row) in rows::read(dir)? {
            if let Some(before) = all.get(&i) {
                anyhow::ensure!(before.same_run(&row), "sample {i} differs between shards");
            }
            all.insert(i, row);
        }
    }
    let spec = spec.context("no shard given")?;
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("campaign.json"), serde_json::to_string_pretty(&spec)? + "\n")?;
    let mut recorder = rows::Recorder::open(out)?;
    let existing = rows::read(out)?;
    for row in all.values().filter(|r| !existing.contains_key(&r.index)) {
        recorder.append(row)?;
    }
    write_results(out, &spec)?;
    Ok(all.len())
}

/// The campaign recorded in `dir` (`campaign.json`), as written when it ran.
pub fn recorded_spec(dir: &Path) -> anyhow::Result<Value> {
    let text = std::fs::read_to_string(dir.join("campaign.json"))
        .with_context(|| format!("{}: not a campaign directory (no campaign.json)", dir.display()))?;
    Ok(serde_json::from_str(&text)?)
}

/// The varied parameters' names (their columns) of a recorded campaign, in order.
pub fn parameter_paths(spec: &Value) -> Vec<String> {
    serde_json::from_value::<CampaignSpec>(spec.clone())
        .map(|s| s.parameters.iter().map(mluas_sim::campaign::Parameter::column).collect())
        .unwrap_or_default()
}

/// Each column of a recorded campaign `spec` with its unit, where its field has one.
pub fn parameter_units(spec: &Value) -> BTreeMap<String, &'static str> {
    serde_json::from_value::<CampaignSpec>(spec.clone())
        .map(|s| s.parameters.iter().filter_map(|p| Some((p.column(), p.unit()?))).collect())
        .unwrap_or_default()
}

/// Progress: a bar on a terminal (done/total, rate, ETA), plain lines every 10 s or 10 % otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: u64,
    started: Instant,
    last: std::sync::Mutex<(Instant, u64)>,
}

impl Progress {
    fn new(total: u64, already: usize) -> Self {
        if already > 0 {
            eprintln!("resuming: {already} samples already recorded, {total} to run");
        }
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {per_sec}, ETA {eta}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Self { bar, total, started: Instant::now(), last: std::sync::Mutex::new((Instant::now(), 0)) }
    }

    fn tick(&self, done: u64) {
        if let Some(bar) = &self.bar {
            bar.set_position(done);
            return;
        }
        let mut last = self.last.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let step = (self.total / 10).max(1);
        if done == self.total || done >= last.1 + step || last.0.elapsed() > Duration::from_secs(10) {
            let rate = done as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
            let eta = (self.total - done) as f64 / rate.max(1e-9);
            eprintln!("{done}/{} runs, {rate:.1} runs/s, ETA {eta:.0} s", self.total);
            *last = (Instant::now(), done);
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}
