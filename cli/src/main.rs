//! The `mluas-server` command: `serve` the co-simulation in real time ([`mluas_server`]), or `run`,
//! `compare`, `inspect` and `campaign` headless ([`mluas_batch`]).
//!
//! Exit codes: 0 done; 1 the server ran and its simulation loop died; 2 it could not start (a bad
//! configuration, a port taken) or a headless command failed; 130 a campaign stopped by Ctrl-C
//! (what finished is kept).

mod campaign;
mod replay;
mod scenario;
mod serve;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use campaign::CampaignArgs;
use scenario::{Ctrl, Scenario};
use serve::{ACCESS, Serve};

/// Co-simulation server for the ML-UAS flying kinematic chain.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate the model at one state: reads a JSON object, prints a JSON object.
    Inspect {
        /// File with the state, or `-` for standard input.
        #[arg(long, value_name = "FILE")]
        state: PathBuf,
    },
    /// Run the scenario headless as fast as possible; write timeseries.csv, summary.json and figures
    /// (and an MCAP recording with --record).
    Run {
        #[command(flatten)]
        scenario: Scenario,
        /// Chain controller.
        #[arg(long)]
        controller: Option<Ctrl>,
        /// Also record the run as MCAP (Foxglove, PlotJuggler, Rerun): every sample on every topic,
        /// the 3-D ones at --record-scene-rate.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// How often the recording draws the chain in 3-D (/tf, /mavs/poses, /scene), Hz of sim
        /// time, 1 to 1000: the first sample of each 1/rate s (at 1/--log-period or more, every
        /// sample).
        #[arg(long, value_name = "HZ", default_value_t = mluas_record::SCENE_RATE, value_parser = scene_rate)]
        record_scene_rate: f64,
    },
    /// Run AISMC and PD on the same scenario and draw them on the same axes, with a table.
    Compare {
        #[command(flatten)]
        scenario: Scenario,
    },
    /// Run a Monte-Carlo campaign on every core (resumable; `merge` joins shards, `report` writes
    /// the report again).
    Campaign(CampaignArgs),
    /// Convert a MAVLink telemetry log (this server's, a PX4 or ArduPilot ground station's) to
    /// MCAP: each message as JSON with its schema on /mavlink/{system id}/{MESSAGE}.
    Convert {
        /// The tlog: records of a big-endian u64 Unix time in µs and one MAVLink frame.
        #[arg(value_name = "FILE.tlog")]
        tlog: PathBuf,
        /// The MCAP file to write (one there is replaced).
        #[arg(value_name = "FILE.mcap")]
        mcap: PathBuf,
    },
    /// Replay a recording to the dashboard on 127.0.0.1:8080 and Foxglove on 127.0.0.1:8765: play, pause, speed, seek.
    Replay(replay::Replay),
    /// Serve the simulation in real time: HTTP API on 127.0.0.1:8080 by default.
    #[command(long_about = ACCESS)]
    Serve(Box<Serve>),
}

/// `convert`: the tlog as MCAP, and one line saying what was found.
/// `--record-scene-rate`: a number of Hz in [1, 1000], as `record.scene_rate`.
fn scene_rate(v: &str) -> Result<f64, String> {
    let hz: f64 = v.parse().map_err(|e| format!("{e}"))?;
    mluas_sim::rule::Range::closed(1.0, 1000.0, "Hz").check(hz)
}

fn convert(tlog: &std::path::Path, mcap: &std::path::Path) -> anyhow::Result<()> {
    let c = mluas_record::convert_tlog(tlog, mcap)?;
    println!(
        "converted {} messages on {} topics ({} frames undecoded, {} bytes skipped) → {}",
        c.messages,
        c.topics,
        c.undecoded,
        c.skipped,
        mcap.display()
    );
    Ok(())
}

/// Who may change the simulation: the statement `serve --help` prints (README, Access).
fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect { state } => scenario::inspect(&state).map(|json| println!("{json}")),
        Command::Run { scenario, controller, record, record_scene_rate } => {
            scenario::run_one(&scenario, controller, record.as_deref().map(|p| (p, record_scene_rate)))
        }
        Command::Compare { scenario } => scenario::compare(&scenario),
        Command::Serve(args) => serve::serve(&args),
        Command::Campaign(c) => campaign::campaign(c),
        Command::Convert { tlog, mcap } => convert(&tlog, &mcap),
        Command::Replay(r) => replay::replay(&r),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mluas-server: {e:#}");
            // 1: the server ran and its simulation loop died (serve::LoopDied); 2: it could not
            // start (a bad configuration, a port taken).
            // 130: a campaign stopped by Ctrl-C (what finished is kept).
            ExitCode::from(if e.is::<mluas_server::serve::LoopDied>() {
                1
            } else if e.is::<mluas_batch::campaign::Interrupted>() {
                130
            } else {
                2
            })
        }
    }
}
