//! The `mluas-server` binary: subcommands over the library.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use mluas_server::plots::{Series, draw_all};
use mluas_server::run::{RunOutput, run, write_summary, write_timeseries};
use mluas_server::sim::allocation::AllocationKind;
use mluas_server::sim::control::ControllerKind;
use mluas_server::sim::scenario::ScenarioConfig;
use mluas_server::sim::trajectory::TrajectoryKind;

/// Co-simulation server for the ML-UAS flying kinematic chain.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Options shared by `run` and `compare`.
#[derive(clap::Args)]
struct Scenario {
    /// TOML configuration file (defaults: the paper scenario).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Thrust allocation: `exact` (ERRATA §8) or `paper` (the printed matrix).
    #[arg(long)]
    allocation: Option<Alloc>,
    /// Reference: `paper` (eq 18, ERRATA §10 reading iv) or `smooth` (no jumps).
    #[arg(long)]
    trajectory: Option<Traj>,
    /// Simulated duration, s.
    #[arg(long, default_value_t = 100.0)]
    duration: f64,
    /// Logging period of timeseries.csv, s.
    #[arg(long, default_value_t = 0.01)]
    log_period: f64,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Skip the PNG figures.
    #[arg(long)]
    no_plots: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Ctrl {
    Aismc,
    Pd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Alloc {
    Exact,
    Paper,
}

#[derive(Clone, Copy, ValueEnum)]
enum Traj {
    Paper,
    Smooth,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate the model at one state: reads a JSON object, prints a JSON object.
    Inspect {
        /// File with the state, or `-` for standard input.
        #[arg(long, value_name = "FILE")]
        state: PathBuf,
    },
    /// Run the scenario headless as fast as possible; write timeseries.csv, summary.json and figures.
    Run {
        #[command(flatten)]
        scenario: Scenario,
        /// Chain controller.
        #[arg(long)]
        controller: Option<Ctrl>,
    },
    /// Run AISMC and PD on the same scenario and draw them on the same axes, with a table.
    Compare {
        #[command(flatten)]
        scenario: Scenario,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect { state } => inspect(&state).map(|json| println!("{json}")),
        Command::Run { scenario, controller } => run_one(&scenario, controller),
        Command::Compare { scenario } => compare(&scenario),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mluas-server: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn inspect(path: &Path) -> anyhow::Result<String> {
    let mut text = String::new();
    if path.as_os_str() == "-" {
        std::io::stdin().read_to_string(&mut text)?;
    } else {
        text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    }
    let report = mluas_server::inspect::inspect_json(&text).map_err(|e| anyhow::anyhow!("inspect: {e}"))?;
    Ok(serde_json::to_string(&report)?)
}

fn scenario_config(s: &Scenario) -> anyhow::Result<ScenarioConfig> {
    let mut cfg = mluas_server::config::load(s.config.as_deref())?;
    if let Some(a) = s.allocation {
        cfg.allocation.kind = match a {
            Alloc::Exact => AllocationKind::Exact,
            Alloc::Paper => AllocationKind::Paper,
        };
    }
    if let Some(t) = s.trajectory {
        cfg.mission.trajectory = match t {
            Traj::Paper => TrajectoryKind::Paper,
            Traj::Smooth => TrajectoryKind::Smooth,
        };
    }
    Ok(cfg)
}

fn execute(cfg: ScenarioConfig, s: &Scenario, dir: &Path) -> anyhow::Result<RunOutput> {
    std::fs::create_dir_all(dir)?;
    let out = run(cfg, s.duration, s.log_period)?;
    write_timeseries(&dir.join("timeseries.csv"), &out.samples)?;
    write_summary(&dir.join("summary.json"), &out.summary)?;
    let sm = &out.summary;
    println!(
        "{}: {} at t = {:.3} s, {} picks, {} misses, {} steps in {:.3} s → {}",
        sm.controller,
        sm.exit_status.name(),
        sm.sim_time_s,
        sm.picks.len(),
        sm.misses.len(),
        sm.steps,
        sm.wall_time_s,
        dir.display()
    );
    Ok(out)
}

fn marks(cfg: &ScenarioConfig) -> anyhow::Result<Vec<f64>> {
    let tr = cfg.mission.plan(&cfg.plant, &cfg.timing, Default::default())?;
    let (t1, t2) = tr.swoop_window();
    Ok(vec![t1, t2])
}

fn run_one(s: &Scenario, controller: Option<Ctrl>) -> anyhow::Result<()> {
    let mut cfg = scenario_config(s)?;
    if let Some(c) = controller {
        cfg.controller = match c {
            Ctrl::Aismc => ControllerKind::Aismc,
            Ctrl::Pd => ControllerKind::Pd,
        };
    }
    let out = execute(cfg, s, &s.out)?;
    if !s.no_plots {
        let label = out.summary.controller.to_uppercase();
        draw_all(&s.out, &[Series { label: &label, samples: &out.samples }], &marks(&cfg)?)?;
    }
    Ok(())
}

fn compare(s: &Scenario) -> anyhow::Result<()> {
    let base = scenario_config(s)?;
    let mut outputs = Vec::new();
    for kind in [ControllerKind::Aismc, ControllerKind::Pd] {
        let cfg = ScenarioConfig { controller: kind, ..base };
        outputs.push(execute(cfg, s, &s.out.join(kind.name()))?);
    }
    if !s.no_plots {
        let series: Vec<Series> = [("AISMC", &outputs[0]), ("PD", &outputs[1])]
            .into_iter()
            .map(|(label, o)| Series { label, samples: &o.samples })
            .collect();
        draw_all(&s.out, &series, &marks(&base)?)?;
    }
    std::fs::write(s.out.join("comparison.md"), mluas_server::run::comparison_table(&outputs))?;
    Ok(())
}
