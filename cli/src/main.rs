//! The `mluas-server` binary: subcommands over the library.

use std::io::Read;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use mluas_server::config::Config;
use mluas_server::plots::{Series, draw_all};
use mluas_server::run::{Timed, run, write_summary, write_timeseries};
use mluas_sim::allocation::AllocationKind;
use mluas_sim::control::ControllerKind;
use mluas_sim::scenario::ScenarioConfig;
use mluas_sim::trajectory::TrajectoryKind;

/// Co-simulation server for the ML-UAS flying kinematic chain.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Scenario options shared by `run`, `compare` and `serve`.
#[derive(clap::Args)]
struct Overrides {
    /// TOML configuration file (defaults: the paper scenario).
    #[arg(long, value_name = "FILE", env = "MLUAS_CONFIG")]
    config: Option<PathBuf>,
    /// Thrust allocation: `exact` (ERRATA §8) or `paper` (the printed matrix).
    #[arg(long, env = "MLUAS_ALLOCATION")]
    allocation: Option<Alloc>,
    /// Reference: `paper` (eq 18, ERRATA §10 reading iv) or `smooth` (no jumps).
    #[arg(long, env = "MLUAS_TRAJECTORY")]
    trajectory: Option<Traj>,
}

/// Options shared by `run` and `compare`.
#[derive(clap::Args)]
struct Scenario {
    #[command(flatten)]
    overrides: Overrides,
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
    /// An external controller over Zenoh, in lockstep (`serve` only).
    External,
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

/// `campaign --config FILE --out DIR`, or `campaign merge` / `campaign report`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct CampaignArgs {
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
    shard: Option<mluas_server::campaign::Shard>,
    /// Run only sample I (and print its `run` config).
    #[arg(long, value_name = "I")]
    only: Option<u64>,
}

#[derive(Subcommand)]
enum CampaignCommand {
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

fn campaign(c: CampaignArgs) -> anyhow::Result<()> {
    use mluas_server::campaign as cmp;
    match c.then {
        Some(CampaignCommand::Merge { shards, out }) => {
            let n = cmp::merge(&shards, &out)?;
            println!("{n} runs merged into {}", out.display());
        }
        Some(CampaignCommand::Report { dir }) => {
            cmp::write_results(&dir, &cmp::parameter_paths(&cmp::recorded_spec(&dir)?))?;
            println!("{}", std::fs::read_to_string(dir.join("report.md"))?);
        }
        None => {
            let (Some(config), Some(out)) = (c.config, c.out) else {
                anyhow::bail!("--config and --out are required")
            };
            let jobs = c.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
            let o = cmp::Options { config, out, jobs, shard: c.shard, only: c.only };
            if let Some(i) = o.only {
                let campaign = cmp::load(&o.config)?;
                if let Ok(s) = campaign.sample(i) {
                    eprintln!(
                        "sample {i} as a `run` config (seed {}):\n{}",
                        s.seed,
                        toml::to_string(&s.scenario)?
                    );
                }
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
        }
    }
    Ok(())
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
    /// Run a Monte-Carlo campaign on every core (resumable; `merge` joins shards, `report` writes
    /// the report again).
    Campaign(CampaignArgs),
    /// Serve the simulation in real time: HTTP API on 127.0.0.1:8080 by default.
    #[command(long_about = ACCESS)]
    Serve(Box<Serve>),
}

/// Who may change the simulation: the statement `serve --help` prints (README, Access).
const ACCESS: &str = "Serve the simulation in real time: HTTP API on 127.0.0.1:8080, MAVLink on UDP 14560 \
(out to 14550) and TCP 5760, Zenoh on 7447, every listener on loopback by default.

Who may change the simulation (missions, commands, pace, parameters, plans, signing, rates, lockstep):
  open (default)  HTTP: anyone, or with --api-token the bearer token. MAVLink: anyone, or with a
                  signing key only signed frames. Zenoh: anyone who can connect.
  --protected     every door closed: HTTP the bearer token (required); MAVLink frames signed with the
                  configured key (required), unsigned changes refused with DENIED and a STATUSTEXT,
                  unsigned reads answered (access.mavlink_unsigned_reads); Zenoh only sessions its
                  user/password authentication admits, as its access control list allows (required
                  in the Zenoh configuration).
Reads (state, telemetry, events) stay open in both modes. A run is bound to the first external
controller that answers it. An open server with a listener beyond loopback refuses to start unless
--expose-open (then it warns for each exposed listener).";

/// Options of `serve`; each overrides the configuration file, and each has an `MLUAS_*`
/// environment variable (a flag wins over the variable).
#[derive(clap::Args)]
struct Serve {
    #[command(flatten)]
    overrides: Overrides,
    /// Chain controller.
    #[arg(long, env = "MLUAS_CONTROLLER")]
    controller: Option<Ctrl>,
    /// HTTP listen address (port 0: any free port).
    #[arg(long, value_name = "ADDR", env = "MLUAS_HTTP_LISTEN")]
    http_listen: Option<SocketAddr>,
    /// Bearer token required on mutating endpoints.
    #[arg(long, value_name = "TOKEN", env = "MLUAS_API_TOKEN", hide_env_values = true)]
    api_token: Option<String>,
    /// A file whose first line is the bearer token (a secrets file).
    #[arg(long, value_name = "FILE", env = "MLUAS_API_TOKEN_FILE")]
    api_token_file: Option<PathBuf>,
    /// Protected access: every interface's door closed (see above).
    #[arg(long, env = "MLUAS_PROTECTED")]
    protected: bool,
    /// Open access: start even with listeners beyond loopback (a warning for each).
    #[arg(long, env = "MLUAS_EXPOSE_OPEN")]
    expose_open: bool,
    /// Sim seconds per wall second (1 = real time).
    #[arg(long, value_name = "X", env = "MLUAS_TIME_SCALE")]
    time_scale: Option<f64>,
    /// Step as fast as possible.
    #[arg(long, env = "MLUAS_FREE_RUNNING")]
    free_running: bool,
    /// Start paused at t = 0.
    #[arg(long, env = "MLUAS_PAUSED")]
    paused: bool,
    /// Shortest run, s.
    #[arg(long, value_name = "S", env = "MLUAS_DURATION")]
    duration: Option<f64>,
    /// Chain name: the `{chain}` chunk of every Zenoh key.
    #[arg(long, value_name = "NAME", env = "MLUAS_CHAIN")]
    chain: Option<String>,
    /// Zenoh endpoints to listen on (comma-separated), e.g. `tcp/127.0.0.1:7447`.
    #[arg(long, value_name = "ENDPOINTS", env = "MLUAS_ZENOH_LISTEN", value_delimiter = ',')]
    zenoh_listen: Option<Vec<String>>,
    /// Zenoh endpoints to connect to (routers, peers), comma-separated.
    #[arg(long, value_name = "ENDPOINTS", env = "MLUAS_ZENOH_CONNECT", value_delimiter = ',')]
    zenoh_connect: Option<Vec<String>>,
    /// Zenoh session mode: peer, client or router.
    #[arg(long, value_name = "MODE", env = "MLUAS_ZENOH_MODE")]
    zenoh_mode: Option<String>,
    /// A Zenoh JSON5 configuration file to start from.
    #[arg(long, value_name = "FILE", env = "MLUAS_ZENOH_CONFIG")]
    zenoh_config: Option<PathBuf>,
    /// No Zenoh session.
    #[arg(long, env = "MLUAS_NO_ZENOH")]
    no_zenoh: bool,
    /// MAVLink UDP address to listen on (ground stations may send here).
    #[arg(long, value_name = "ADDR", env = "MLUAS_MAVLINK_LISTEN")]
    mavlink_listen: Option<SocketAddr>,
    /// Where every MAVLink frame is sent (comma-separated; QGroundControl listens on 127.0.0.1:14550).
    #[arg(long, value_name = "ADDRS", env = "MLUAS_MAVLINK_OUTPUT", value_delimiter = ',')]
    mavlink_output: Option<Vec<SocketAddr>>,
    /// MAVLink TCP addresses to listen on (comma-separated; ArduPilot SITL's is 127.0.0.1:5760).
    #[arg(long, value_name = "ADDRS", env = "MLUAS_MAVLINK_TCP_LISTEN", value_delimiter = ',')]
    mavlink_tcp_listen: Option<Vec<SocketAddr>>,
    /// No MAVLink TCP listener.
    #[arg(long, env = "MLUAS_NO_MAVLINK_TCP")]
    no_mavlink_tcp: bool,
    /// MAVLink 2 signing passphrase (the key is its SHA-256, as in QGroundControl and MAVProxy).
    #[arg(long, value_name = "PASSPHRASE", env = "MLUAS_MAVLINK_SIGNING_PASSPHRASE", hide_env_values = true)]
    mavlink_signing_passphrase: Option<String>,
    /// A file whose first line is the signing passphrase (a secrets file).
    #[arg(long, value_name = "FILE", env = "MLUAS_MAVLINK_SIGNING_PASSPHRASE_FILE")]
    mavlink_signing_passphrase_file: Option<PathBuf>,
    /// The Zenoh user this server authenticates as (to a router or peer that requires it).
    #[arg(long, value_name = "USER", env = "MLUAS_ZENOH_USER")]
    zenoh_user: Option<String>,
    /// A file whose first line is that user's Zenoh password (a secrets file).
    #[arg(long, value_name = "FILE", env = "MLUAS_ZENOH_PASSWORD_FILE")]
    zenoh_password_file: Option<PathBuf>,
    /// System id of MAV 1 (MAVs 1–4 get this and the next three).
    #[arg(long, value_name = "ID", env = "MLUAS_SYSTEM_ID_BASE")]
    system_id_base: Option<u8>,
    /// The autopilot the four vehicles declare themselves as, with its mode numbers: px4 (the
    /// default: MAVSDK, QGroundControl) or ardupilot (ArduCopter modes) [config: mavlink.flavour]
    #[arg(long, value_enum, value_name = "FLAVOUR", env = "MLUAS_MAVLINK_FLAVOUR")]
    mavlink_flavour: Option<mluas_server::mavlink::flavour::Flavour>,
    /// Write every MAVLink frame sent and received to this `.tlog`.
    #[arg(long, value_name = "FILE", env = "MLUAS_MAVLINK_TLOG")]
    mavlink_tlog: Option<PathBuf>,
    /// No MAVLink.
    #[arg(long, env = "MLUAS_NO_MAVLINK")]
    no_mavlink: bool,
    /// Print the effective configuration (TOML) and exit.
    #[arg(long)]
    print_config: bool,
    /// Check the configuration, read its secrets files and check its access model, then exit
    /// (status 0: `serve` would start with it, ports permitting; 2: it would not, and why).
    #[arg(long)]
    check_config: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect { state } => inspect(&state).map(|json| println!("{json}")),
        Command::Run { scenario, controller } => run_one(&scenario, controller),
        Command::Compare { scenario } => compare(&scenario),
        Command::Serve(serve) => serve_command(&serve),
        Command::Campaign(c) => campaign(c),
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
            } else if e.is::<mluas_server::campaign::Interrupted>() {
                130
            } else {
                2
            })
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

/// The configuration file with the scenario overrides applied.
fn load_config(o: &Overrides) -> anyhow::Result<Config> {
    let mut cfg = mluas_server::config::load(o.config.as_deref())?;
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

fn controller_kind(c: Ctrl) -> ControllerKind {
    match c {
        Ctrl::Aismc => ControllerKind::Aismc,
        Ctrl::Pd => ControllerKind::Pd,
        Ctrl::External => ControllerKind::External,
    }
}

fn scenario_config(s: &Scenario) -> anyhow::Result<ScenarioConfig> {
    Ok(load_config(&s.overrides)?.scenario)
}

fn serve_command(s: &Serve) -> anyhow::Result<()> {
    let mut cfg = load_config(&s.overrides)?;
    if let Some(c) = s.controller {
        cfg.scenario.controller = controller_kind(c);
    }
    if let Some(addr) = s.http_listen {
        cfg.http.listen = addr;
    }
    if let Some(t) = &s.api_token {
        cfg.http.api_token = Some(t.clone());
    }
    if let Some(f) = &s.api_token_file {
        cfg.http.api_token_file = Some(f.clone());
    }
    if s.protected {
        cfg.access.mode = mluas_server::access::AccessMode::Protected;
    }
    cfg.access.expose_open |= s.expose_open;
    if let Some(x) = s.time_scale {
        cfg.serve.time_scale = x;
    }
    cfg.serve.free_running |= s.free_running;
    cfg.serve.paused |= s.paused;
    if let Some(d) = s.duration {
        cfg.serve.duration = d;
    }
    let z = &mut cfg.zenoh;
    if let Some(c) = &s.chain {
        z.chain.clone_from(c);
    }
    if let Some(l) = &s.zenoh_listen {
        z.listen.clone_from(l);
    }
    if let Some(c) = &s.zenoh_connect {
        z.connect.clone_from(c);
    }
    if let Some(m) = &s.zenoh_mode {
        z.mode.clone_from(m);
    }
    if let Some(f) = &s.zenoh_config {
        z.config_file = Some(f.clone());
    }
    if let Some(u) = &s.zenoh_user {
        z.user = Some(u.clone());
    }
    if let Some(f) = &s.zenoh_password_file {
        z.password_file = Some(f.clone());
    }
    z.enabled &= !s.no_zenoh;
    let m = &mut cfg.mavlink;
    if let Some(a) = s.mavlink_listen {
        m.udp_listen = a;
    }
    if let Some(o) = &s.mavlink_output {
        m.outputs.clone_from(o);
    }
    if let Some(t) = &s.mavlink_tcp_listen {
        m.tcp_listen.clone_from(t);
    }
    if s.no_mavlink_tcp {
        m.tcp_listen.clear();
    }
    if let Some(p) = &s.mavlink_signing_passphrase {
        m.signing_passphrase = Some(p.clone());
    }
    if let Some(f) = &s.mavlink_signing_passphrase_file {
        m.signing_passphrase_file = Some(f.clone());
    }
    if let Some(f) = s.mavlink_flavour {
        m.flavour = f;
    }
    if let Some(b) = s.system_id_base {
        m.system_id_base = b;
    }
    if let Some(t) = &s.mavlink_tlog {
        m.tlog = Some(t.clone());
    }
    m.enabled &= !s.no_mavlink;
    cfg.validate()?;
    if s.print_config {
        print!("{}", cfg.to_toml()?);
        return Ok(());
    }
    if s.check_config {
        for warning in cfg.resolve_secrets()? {
            eprintln!("mluas-server: warning: {warning}");
        }
        println!("configuration ok: access {}", if cfg.access.protected() { "protected" } else { "open" });
        return Ok(());
    }
    // Zenoh logs its whole configuration, the session's password with it, at debug on this
    // target: it is held at info whatever MLUAS_LOG asks, so secrets never reach the log.
    let filter = tracing_subscriber::EnvFilter::try_from_env("MLUAS_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"))
        .add_directive("zenoh::api::session=info".parse()?);
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr).init();
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    runtime.block_on(mluas_server::serve::run_until_signal(cfg))
}

fn execute(cfg: ScenarioConfig, s: &Scenario, dir: &Path) -> anyhow::Result<Timed> {
    std::fs::create_dir_all(dir)?;
    let out = run(cfg, s.duration, s.log_period)?;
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

fn run_one(s: &Scenario, controller: Option<Ctrl>) -> anyhow::Result<()> {
    let mut cfg = scenario_config(s)?;
    if let Some(c) = controller {
        cfg.controller = controller_kind(c);
    }
    let out = execute(cfg.clone(), s, &s.out)?;
    if !s.no_plots {
        let label = out.output.summary.controller.to_uppercase();
        draw_all(&s.out, &[Series { label: &label, samples: &out.output.samples }], &marks(&cfg)?)?;
    }
    Ok(())
}

fn compare(s: &Scenario) -> anyhow::Result<()> {
    let base = scenario_config(s)?;
    let mut outputs = Vec::new();
    for kind in [ControllerKind::Aismc, ControllerKind::Pd] {
        let cfg = ScenarioConfig { controller: kind, ..base.clone() };
        outputs.push(execute(cfg, s, &s.out.join(kind.name()))?);
    }
    if !s.no_plots {
        let series: Vec<Series> = [("AISMC", &outputs[0]), ("PD", &outputs[1])]
            .into_iter()
            .map(|(label, o)| Series { label, samples: &o.output.samples })
            .collect();
        draw_all(&s.out, &series, &marks(&base)?)?;
    }
    let runs: Vec<_> = outputs.iter().map(|o| &o.output).collect();
    std::fs::write(s.out.join("comparison.md"), mluas_server::run::comparison_table(&runs))?;
    Ok(())
}
