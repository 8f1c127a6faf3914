//! The headless commands: `run` (one scenario to its end, its files and figures), `compare` (AISMC
//! and PD on the same scenario) and `inspect` (the model at one state), and the scenario options
//! they share with `serve`.

use std::io::Read;
use std::path::{Path, PathBuf};

use clap::ValueEnum;
use mluas_batch::plots::{Series, draw_all};
use mluas_batch::run::{RunRecording, Timed, run, write_summary, write_timeseries};
use mluas_server::config::Config;
use mluas_sim::allocation::AllocationKind;
use mluas_sim::control::ControllerKind;
use mluas_sim::scenario::ScenarioConfig;
use mluas_sim::trajectory::TrajectoryKind;

/// Scenario options shared by `run`, `compare` and `serve`.
#[derive(clap::Args)]
pub struct Overrides {
    /// TOML configuration file (defaults: the paper scenario).
    #[arg(long, value_name = "FILE", env = "MLUAS_CONFIG")]
    pub config: Option<PathBuf>,
    /// Thrust allocation: `exact` (ERRATA §8) or `paper` (the printed matrix).
    #[arg(long, env = "MLUAS_ALLOCATION")]
    pub allocation: Option<Alloc>,
    /// Reference: `paper` (eq 18, ERRATA §10 reading iv) or `smooth` (no jumps).
    #[arg(long, env = "MLUAS_TRAJECTORY")]
    pub trajectory: Option<Traj>,
}

/// Options shared by `run` and `compare`.
#[derive(clap::Args)]
pub struct Scenario {
    #[command(flatten)]
    pub overrides: Overrides,
    /// Simulated duration, s.
    #[arg(long, default_value_t = 100.0)]
    pub duration: f64,
    /// Logging period of timeseries.csv, s.
    #[arg(long, default_value_t = 0.01)]
    pub log_period: f64,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Skip the PNG figures.
    #[arg(long)]
    pub no_plots: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Ctrl {
    Aismc,
    Pd,
    /// An external controller over Zenoh, in lockstep (`serve` only).
    External,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Alloc {
    Exact,
    Paper,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Traj {
    Paper,
    Smooth,
}

/// `inspect`: the model at the state in `path` (`-`: standard input), as JSON.
pub fn inspect(path: &Path) -> anyhow::Result<String> {
    let mut text = String::new();
    if path.as_os_str() == "-" {
        std::io::stdin().read_to_string(&mut text)?;
    } else {
        text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    }
    let report = mluas_sim::inspect::inspect_json(&text).map_err(|e| anyhow::anyhow!("inspect: {e}"))?;
    Ok(serde_json::to_string(&report)?)
}

/// The configuration file with the scenario overrides applied.
/// The configuration file of `o` with its overrides, not yet checked (its command checks it once).
pub fn load_config(o: &Overrides) -> anyhow::Result<Config> {
    let mut cfg = mluas_server::config::read(o.config.as_deref())?;
    if let Some(a) = o.allocation {
        cfg.scenario.allocation.kind = match a {
            Alloc::Exact => AllocationKind::Exact,
            Alloc::Paper => AllocationKind::Paper,
        };
    }
    if let Some(t) = o.trajectory {
        cfg.scenario.mission.trajectory = match t {
            Traj::Paper => TrajectoryKind::Paper,
            Traj::Smooth => TrajectoryKind::Smooth,
        };
    }
    Ok(cfg)
}

/// The controller `c` names.
pub fn controller_kind(c: Ctrl) -> ControllerKind {
    match c {
        Ctrl::Aismc => ControllerKind::Aismc,
        Ctrl::Pd => ControllerKind::Pd,
        Ctrl::External => ControllerKind::External,
    }
}

fn scenario_config(s: &Scenario) -> anyhow::Result<ScenarioConfig> {
    let cfg = load_config(&s.overrides)?;
    cfg.validate()?;
    Ok(cfg.scenario)
}

fn execute(
    cfg: ScenarioConfig,
    s: &Scenario,
    dir: &Path,
    recording: Option<&mut RunRecording>,
) -> anyhow::Result<Timed> {
    std::fs::create_dir_all(dir)?;
    let out = run(cfg, s.duration, s.log_period, recording)?;
    write_timeseries(&dir.join("timeseries.csv"), &out.output.samples)?;
    write_summary(&dir.join("summary.json"), &out)?;
    let sm = &out.output.summary;
    println!(
        "{}: {} at t = {:.3} s, {} picks, {} misses, {} steps in {:.3} s → {}",
        sm.controller,
        sm.exit_status.as_ref().map_or("running", |e| e.name()),
        sm.sim_time_s,
        sm.picks.len(),
        sm.misses.len(),
        sm.steps,
        out.wall_time_s,
        dir.display()
    );
    Ok(out)
}

fn marks(cfg: &ScenarioConfig) -> anyhow::Result<Vec<f64>> {
    let tr = mluas_sim::mission::plan(&cfg.mission, &cfg.plant, &cfg.timing, Default::default())?;
    let (t1, t2) = tr.swoop_window();
    Ok(vec![t1, t2])
}

/// `run`: one scenario to its end, its files and figures, and its recording if asked for
/// (`record`: the file, and its 3-D topics' rate in Hz).
pub fn run_one(s: &Scenario, controller: Option<Ctrl>, record: Option<(&Path, f64)>) -> anyhow::Result<()> {
    let mut cfg = scenario_config(s)?;
    if let Some(c) = controller {
        cfg.controller = controller_kind(c);
    }
    // The recording may go into the run's own directory.
    std::fs::create_dir_all(&s.out)?;
    let mut recording =
        record.map(|(path, rate)| RunRecording::start(path, &cfg, s.duration, rate)).transpose()?;
    let out = execute(cfg.clone(), s, &s.out, recording.as_mut())?;
    if let (Some(recording), Some((path, _))) = (recording, record) {
        let done = recording.finish()?;
        println!("recorded {} samples in {:.3} s → {}", done.samples, done.busy_s, path.display());
    }
    if !s.no_plots {
        let label = out.output.summary.controller.to_uppercase();
        draw_all(&s.out, &[Series { label: &label, samples: &out.output.samples }], &marks(&cfg)?)?;
    }
    Ok(())
}

/// `compare`: AISMC and PD on the same scenario, drawn together, with a table.
pub fn compare(s: &Scenario) -> anyhow::Result<()> {
    let base = scenario_config(s)?;
    let mut outputs = Vec::new();
    for kind in [ControllerKind::Aismc, ControllerKind::Pd] {
        let cfg = ScenarioConfig { controller: kind, ..base.clone() };
        outputs.push(execute(cfg, s, &s.out.join(kind.name()), None)?);
    }
    if !s.no_plots {
        let series: Vec<Series> = [("AISMC", &outputs[0]), ("PD", &outputs[1])]
            .into_iter()
            .map(|(label, o)| Series { label, samples: &o.output.samples })
            .collect();
        draw_all(&s.out, &series, &marks(&base)?)?;
    }
    let runs: Vec<_> = outputs.iter().map(|o| &o.output).collect();
    std::fs::write(s.out.join("comparison.md"), mluas_batch::run::comparison_table(&runs))?;
    Ok(())
}
