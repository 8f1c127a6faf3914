//! `campaign`: a Monte-Carlo campaign on every core ([`mluas_batch::campaign`]), `campaign merge`
//! and `campaign report`. Ctrl-C stops taking new samples and keeps what finished (exit 130); a
//! second Ctrl-C ends the process at once.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Subcommand;
use mluas_batch::campaign::{self as cmp, Base};
use mluas_sim::scenario::ScenarioConfig;

/// `campaign --config FILE --out DIR`, or `campaign merge` / `campaign report`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct CampaignArgs {
    #[command(subcommand)]
    then: Option<CampaignCommand>,
    /// The campaign file (`samples`, `seed`, `duration`, `sampling`, `[[parameters]]`, `base`).
    #[arg(long, value_name = "FILE", required = true)]
    config: Option<PathBuf>,
    /// Where the record (`rows.jsonl`), the results and the report go; a directory with a record
    /// resumes.
    #[arg(long, value_name = "DIR", required = true)]
    out: Option<PathBuf>,
    /// Worker threads (default: every core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run only shard K of N: the samples i with i mod N = K − 1.
    #[arg(long, value_name = "K/N")]
    shard: Option<cmp::Shard>,
    /// Run only sample I (and print its `run` config).
    #[arg(long, value_name = "I")]
    only: Option<u64>,
    /// With --only: also record that sample as MCAP, every sample of it every 0.01 s (Foxglove,
    /// `replay`, PlotJuggler, Rerun).
    #[arg(long, value_name = "FILE.mcap", requires = "only")]
    record: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum CampaignCommand {
    /// Join the records of shards into one campaign, with its results.
    Merge {
        /// The shards' directories.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Where the merged campaign goes.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Write `results.csv`, `results.parquet` and `report.md` again from a campaign's record.
    Report {
        /// The campaign's directory.
        dir: PathBuf,
    },
}

/// How often a recorded sample is logged, s: as `run` logs by default.
const RECORD_PERIOD: f64 = 0.01;

/// Runs the campaign command `c`.
pub fn campaign(c: CampaignArgs) -> anyhow::Result<()> {
    match c.then {
        Some(CampaignCommand::Merge { shards, out }) => {
            let n = cmp::merge(&shards, &out)?;
            println!("{n} runs merged into {}", out.display());
        }
        Some(CampaignCommand::Report { dir }) => {
            cmp::write_results(&dir, &cmp::recorded_spec(&dir)?)?;
            println!("{}", std::fs::read_to_string(dir.join("report.md"))?);
        }
        None => {
            let (Some(config), Some(out)) = (c.config, c.out) else {
                anyhow::bail!("--config and --out are required")
            };
            let jobs = c.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            // A second Ctrl-C while stopping is the default: the process ends at once.
            let _ = ctrlc::set_handler(move || {
                if flag.swap(true, Ordering::SeqCst) {
                    std::process::exit(130);
                }
            });
            let o = cmp::Options { config, out, jobs, shard: c.shard, only: c.only, scenarios, stop };
            let only = o.only.map(|i| cmp::load(&o.config, o.scenarios).map(|c| (i, c))).transpose()?;
            if let Some((i, campaign)) = &only
                && let Ok(s) = campaign.sample(*i)
            {
                eprintln!(
                    "sample {i} as a `run` config (seed {}):\n{}",
                    s.seed,
                    toml::to_string(&s.scenario)?
                );
            }
            let started = std::time::Instant::now();
            let (n, interrupted) = cmp::execute(&o)?;
            let wall = started.elapsed().as_secs_f64();
            println!(
                "{n} runs in {wall:.1} s ({:.1} runs/s) on {jobs} threads{} → {}",
                n as f64 / wall.max(1e-9),
                if interrupted { ", interrupted (run the same command again to resume)" } else { "" },
                o.out.display()
            );
            if interrupted {
                return Err(cmp::Interrupted.into());
            }
            if let (Some((i, campaign)), Some(path)) = (&only, c.record.as_deref()) {
                let n = cmp::record_sample(campaign, *i, RECORD_PERIOD, path)?;
                println!("recorded sample {i}: {n} samples → {}", path.display());
            }
        }
    }
    Ok(())
}

/// A campaign's `base`, read as `run --config` reads a configuration (its scenario).
pub fn scenarios(base: Base<'_>) -> anyhow::Result<ScenarioConfig> {
    Ok(match base {
        Base::File(file) => mluas_server::config::load(Some(file))?.scenario,
        Base::Table(text) => mluas_server::config::parse(text)?.scenario,
    })
}
