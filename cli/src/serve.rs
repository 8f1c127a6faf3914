//! `serve`: the flags and environment of the real-time server over its configuration file, then
//! the server until a signal ([`mluas_server::serve::run_until_signal`]).

use std::net::SocketAddr;
use std::path::PathBuf;

use mluas_server::config::Config;

use crate::scenario::{Ctrl, Overrides, controller_kind, load_config};

pub const ACCESS: &str =
    "Serve the simulation in real time: HTTP API on 127.0.0.1:8080, MAVLink on UDP 14560 \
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
pub struct Serve {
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
    mavlink_flavour: Option<mluas_server::config::Flavour>,
    /// Record what is served as MCAP (Foxglove, PlotJuggler, Rerun) to this file [config: record.path]
    #[arg(long, value_name = "FILE.mcap", env = "MLUAS_RECORD")]
    record: Option<PathBuf>,
    /// Serve the live view to Foxglove (its "Foxglove WebSocket" connection) on this address,
    /// e.g. 127.0.0.1:8765 [config: foxglove.listen]
    #[arg(long, value_name = "ADDR", env = "MLUAS_FOXGLOVE")]
    foxglove: Option<SocketAddr>,
    /// Write every MAVLink frame sent and received to this `.tlog`.
    #[arg(long, value_name = "FILE", env = "MLUAS_MAVLINK_TLOG")]
    mavlink_tlog: Option<PathBuf>,
    /// No MAVLink.
    #[arg(long, env = "MLUAS_NO_MAVLINK")]
    no_mavlink: bool,
    /// Where the UDP lockstep transport listens (an external controller's datagrams; ArduPilot's
    /// JSON SITL port, 127.0.0.1:9002, by default) [config: lockstep.udp_listen]
    #[arg(long, value_name = "ADDR", env = "MLUAS_LOCKSTEP_UDP_LISTEN")]
    lockstep_udp_listen: Option<SocketAddr>,
    /// No UDP lockstep transport (lockstep over Zenoh only) [config: lockstep.udp]
    #[arg(long, env = "MLUAS_NO_LOCKSTEP_UDP")]
    no_lockstep_udp: bool,
    /// How long lockstep waits for the external controller before its failsafe, s
    /// [config: lockstep.timeout]
    #[arg(long, value_name = "S", env = "MLUAS_LOCKSTEP_TIMEOUT")]
    lockstep_timeout: Option<f64>,
    /// Print the effective configuration (TOML) and exit.
    #[arg(long)]
    print_config: bool,
    /// Check the configuration, read its secrets files and check its access model, then exit
    /// (status 0: `serve` would start with it, ports permitting; 2: it would not, and why).
    #[arg(long)]
    check_config: bool,
}

/// `serve`: the configuration with the flags over it, checked once; then printed (`--print-config`),
/// checked with its secrets (`--check-config`), or served until a signal.
pub fn serve(s: &Serve) -> anyhow::Result<()> {
    let mut cfg = load_config(&s.overrides)?;
    s.apply_loop(&mut cfg);
    s.apply_zenoh(&mut cfg);
    s.apply_mavlink(&mut cfg);
    s.apply_lockstep(&mut cfg);
    if s.print_config {
        cfg.validate()?;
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
    // The server reads the secrets and checks every table once, as it starts.
    runtime()?.block_on(mluas_server::serve::run_until_signal(cfg))
}

/// The log on stderr (`MLUAS_LOG`, info by default) and the runtime a service runs on.
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    // Zenoh logs its whole configuration, the session's password with it, at debug on this
    // target: it is held at info whatever MLUAS_LOG asks, so secrets never reach the log.
    let filter = tracing_subscriber::EnvFilter::try_from_env("MLUAS_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"))
        .add_directive("zenoh::api::session=info".parse()?);
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr).init();
    Ok(tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?)
}

impl Serve {
    /// The scenario's controller, the loop's pace and length, HTTP and access.
    fn apply_loop(&self, cfg: &mut Config) {
        if let Some(c) = self.controller {
            cfg.scenario.controller = controller_kind(c);
        }
        if let Some(addr) = self.http_listen {
            cfg.http.listen = addr;
        }
        if let Some(t) = &self.api_token {
            cfg.http.api_token = Some(t.clone());
        }
        if let Some(f) = &self.api_token_file {
            cfg.http.api_token_file = Some(f.clone());
        }
        if self.protected {
            cfg.access.mode = mluas_server::config::AccessMode::Protected;
        }
        cfg.access.expose_open |= self.expose_open;
        if let Some(x) = self.time_scale {
            cfg.serve.time_scale = x;
        }
        cfg.serve.free_running |= self.free_running;
        cfg.serve.paused |= self.paused;
        if let Some(d) = self.duration {
            cfg.serve.duration = d;
        }
        if let Some(r) = &self.record {
            cfg.record.path = Some(r.clone());
        }
        if let Some(a) = self.foxglove {
            cfg.foxglove.listen = Some(a);
        }
    }

    /// `[zenoh]`.
    fn apply_zenoh(&self, cfg: &mut Config) {
        let z = &mut cfg.zenoh;
        if let Some(c) = &self.chain {
            z.chain.clone_from(c);
        }
        if let Some(l) = &self.zenoh_listen {
            z.listen.clone_from(l);
        }
        if let Some(c) = &self.zenoh_connect {
            z.connect.clone_from(c);
        }
        if let Some(m) = &self.zenoh_mode {
            z.mode.clone_from(m);
        }
        if let Some(f) = &self.zenoh_config {
            z.config_file = Some(f.clone());
        }
        if let Some(u) = &self.zenoh_user {
            z.user = Some(u.clone());
        }
        if let Some(f) = &self.zenoh_password_file {
            z.password_file = Some(f.clone());
        }
        z.enabled &= !self.no_zenoh;
    }

    /// `[lockstep]`.
    fn apply_lockstep(&self, cfg: &mut Config) {
        let l = &mut cfg.lockstep;
        if let Some(a) = self.lockstep_udp_listen {
            l.udp_listen = a;
        }
        if let Some(t) = self.lockstep_timeout {
            l.timeout = t;
        }
        l.udp &= !self.no_lockstep_udp;
    }

    /// `[mavlink]`.
    fn apply_mavlink(&self, cfg: &mut Config) {
        let m = &mut cfg.mavlink;
        if let Some(a) = self.mavlink_listen {
            m.udp_listen = a;
        }
        if let Some(o) = &self.mavlink_output {
            m.outputs.clone_from(o);
        }
        if let Some(t) = &self.mavlink_tcp_listen {
            m.tcp_listen.clone_from(t);
        }
        if self.no_mavlink_tcp {
            m.tcp_listen.clear();
        }
        if let Some(p) = &self.mavlink_signing_passphrase {
            m.signing_passphrase = Some(p.clone());
        }
        if let Some(f) = &self.mavlink_signing_passphrase_file {
            m.signing_passphrase_file = Some(f.clone());
        }
        if let Some(f) = self.mavlink_flavour {
            m.flavour = f;
        }
        if let Some(b) = self.system_id_base {
            m.system_id_base = b;
        }
        if let Some(t) = &self.mavlink_tlog {
            m.tlog = Some(t.clone());
        }
        m.enabled &= !self.no_mavlink;
    }
}
