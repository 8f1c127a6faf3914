//! The configuration file: one TOML document for everything, every key optional (the defaults are
//! the paper scenario served on 127.0.0.1:8080). Unknown keys are errors.
//!
//! - The scenario at the top level: keys `dt`, `control_period`, `controller`, `capture_radius` and
//!   the tables `[plant]`, `[aismc]`, `[pd]`, `[allocation]`, `[attitude]`, `[mission]`, `[timing]`,
//!   `[limits]`, `[noise]` (used by `run`, `compare` and `serve`).
//! - `[serve]`: the real-time loop of `serve` ([`ServeConfig`]).
//! - `[http]`: the HTTP API ([`HttpConfig`]).
//! - `[zenoh]`: the Zenoh session, its streams and the lockstep link ([`ZenohConfig`]).
//! - `[mavlink]`: the ground-station interface ([`MavlinkConfig`]).
//! - `[access]`: who may change the simulation ([`AccessConfig`], [`crate::access`]).
//!
//! Secrets (the API token, the signing passphrase, the Zenoh password) may be given as files
//! (`*_file`: a secrets file's first line, as Docker and Kubernetes mount them), read at start.
//!
//! Every value is checked once, here, by the same checks the interfaces use at run time (the time
//! scale by [`Pace::scaled`], a run's length by [`RunLength`], the control source by
//! [`check_control_source`], the scenario by [`ScenarioConfig::validate`]).
//!
//! Flags and `MLUAS_*` environment variables override the file (see `mluas-server serve --help`);
//! `serve --print-config` prints the result.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use mluas_sim::scenario::{RunLength, ScenarioConfig};

use crate::access::AccessConfig;
use crate::mavlink::world::Home;
use crate::realtime::{Pace, check_control_source};

/// The real-time loop of `serve`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServeConfig {
    /// Shortest run, s: a run completes at max(start + duration, swoop end + 20 s).
    pub duration: f64,
    /// Sim seconds per wall second, in [0.01, 1000] (1 = real time).
    pub time_scale: f64,
    /// Step as fast as possible (overrides `time_scale`).
    pub free_running: bool,
    /// Start paused at t = 0.
    pub paused: bool,
    /// Capacity of the command queue; a command sent when it is full is refused with 503.
    pub command_queue: usize,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self { duration: 100.0, time_scale: 1.0, free_running: false, paused: false, command_queue: 64 }
    }
}

impl ServeConfig {
    /// The pacing asked for.
    pub fn pace(&self) -> anyhow::Result<Pace> {
        if self.free_running {
            return Ok(Pace::FreeRunning);
        }
        Pace::scaled(self.time_scale).map_err(|r| anyhow::anyhow!("{}", r.renamed("serve.time_scale")))
    }

    /// When each served run completes: at least `duration` after its start and at least
    /// [`mluas_sim::scenario::SETTLE_HOLD`] after its swoop.
    pub fn length(&self) -> anyhow::Result<RunLength> {
        RunLength::settling(self.duration).map_err(|e| anyhow::anyhow!("{}", e.within("serve")))
    }
}

/// The HTTP API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Listen address (port 0: any free port).
    pub listen: SocketAddr,
    /// Bearer token required on every mutating endpoint when set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub api_token: Option<String>,
    /// A file holding the token (a secrets file: its first line), read at start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub api_token_file: Option<PathBuf>,
    /// Largest request body, bytes.
    pub body_limit: usize,
    /// Highest state rate a `GET /api/v1/events` client may ask for, Hz.
    pub max_event_rate: f64,
    /// Most `GET /api/v1/events` streams open at once (one more is refused with 503).
    pub max_event_streams: usize,
    /// Most connections served at once (one more is answered 503 and closed).
    pub max_connections: usize,
    /// Longest a client may take to send a request's headers, and longest a kept-alive
    /// connection may sit idle, s.
    pub header_read_timeout: f64,
}

impl Default for HttpConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 8080)),
            api_token: None,
            api_token_file: None,
            body_limit: 16 * 1024,
            max_event_rate: 100.0,
            max_event_streams: 64,
            max_connections: 256,
            header_read_timeout: 10.0,
        }
    }
}

/// The Zenoh session (`[zenoh]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// Open a Zenoh session at all.
    pub enabled: bool,
    /// Name of this chain: the `{chain}` chunk of every key (several servers share one network).
    pub chain: String,
    /// Session mode: `peer` (default: embedded, no router needed), `client` or `router`.
    pub mode: String,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Endpoints to connect to (routers, other peers).
    pub connect: Vec<String>,
    /// Multicast scouting (off: explicit endpoints only).
    pub multicast_scouting: bool,
    /// A Zenoh JSON5 configuration file to start from (the fields above are applied over it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config_file: Option<std::path::PathBuf>,
    /// Telemetry rate of every stream, Hz.
    pub telemetry_rate: f64,
    /// Lockstep: how long to wait for the external controller before the failsafe, s.
    pub lockstep_timeout: f64,
    /// The user this session authenticates as (Zenoh user/password authentication), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub user: Option<String>,
    /// A file holding that user's password (a secrets file: its first line), read at start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub password_file: Option<PathBuf>,
    /// The password, as read from `password_file` (never written out).
    #[serde(skip)]
    pub password: Option<String>,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            chain: "default".into(),
            mode: "peer".into(),
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: Vec::new(),
            multicast_scouting: false,
            config_file: None,
            telemetry_rate: 100.0,
            lockstep_timeout: 1.0,
            user: None,
            password_file: None,
            password: None,
        }
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Config {
    /// The scenario (top-level keys and tables).
    pub scenario: ScenarioConfig,
    /// `[serve]`.
    pub serve: ServeConfig,
    /// `[http]`.
    pub http: HttpConfig,
    /// `[zenoh]`.
    pub zenoh: ZenohConfig,
    /// `[mavlink]`.
    pub mavlink: MavlinkConfig,
    /// `[access]`: who may change the simulation.
    pub access: AccessConfig,
}

/// The MAVLink interface (`[mavlink]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    /// Serve MAVLink at all.
    pub enabled: bool,
    /// System id of MAV 1 (MAVs 1–4 are `system_id_base` .. `system_id_base + 3`).
    pub system_id_base: u8,
    /// The autopilot the vehicles declare themselves as, with its mode encoding
    /// (`"px4"` | `"ardupilot"`, see `mavlink::flavour`).
    pub flavour: crate::mavlink::flavour::Flavour,
    /// Local UDP address: ground stations and scripts may send here.
    pub udp_listen: SocketAddr,
    /// Where every frame is sent (QGroundControl and MAVProxy listen on 14550).
    pub outputs: Vec<SocketAddr>,
    /// Local TCP addresses for stream clients (`[]`: none).
    pub tcp_listen: Vec<SocketAddr>,
    /// MAVLink 2 signing passphrase (its SHA-256 is the key); none: signing off until a ground
    /// station sends SETUP_SIGNING.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub signing_passphrase: Option<String>,
    /// A file holding the passphrase (a secrets file: its first line), read at start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub signing_passphrase_file: Option<PathBuf>,
    /// Where the sim's origin is in the world, and its heading.
    pub home: Home,
    /// Write every frame sent and received to this telemetry log (`.tlog`, as MAVProxy and
    /// QGroundControl write them: each frame after its 8-byte big-endian Unix time in µs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tlog: Option<std::path::PathBuf>,
    /// The telemetry log is rotated before it passes this size (three old logs are kept), bytes.
    pub tlog_max_bytes: u64,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            system_id_base: 1,
            flavour: crate::mavlink::flavour::Flavour::default(),
            udp_listen: SocketAddr::from(([127, 0, 0, 1], 14560)),
            outputs: vec![SocketAddr::from(([127, 0, 0, 1], 14550))],
            tcp_listen: vec![SocketAddr::from(([127, 0, 0, 1], 5760))],
            signing_passphrase: None,
            signing_passphrase_file: None,
            home: Home::default(),
            tlog: None,
            tlog_max_bytes: 256 << 20,
        }
    }
}

/// The top-level tables that belong to services rather than to the scenario.
const SERVICE_TABLES: [&str; 5] = ["serve", "http", "zenoh", "mavlink", "access"];

/// The first line of the secrets file `path` (for `field`): not empty.
fn read_secret(field: &str, path: &Path) -> anyhow::Result<String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("{field}: cannot read {}: {e}", path.display()))?;
    let secret = text.lines().next().unwrap_or("").trim_end_matches('\r').to_string();
    anyhow::ensure!(!secret.is_empty(), "{field}: {} holds no secret on its first line", path.display());
    Ok(secret)
}

/// `value`, or the secret in `file` (not both).
fn secret(field: &str, value: &mut Option<String>, file: Option<&Path>) -> anyhow::Result<()> {
    if let Some(path) = file {
        anyhow::ensure!(value.is_none(), "{field}: give the secret or its file, not both");
        *value = Some(read_secret(field, path)?);
    }
    Ok(())
}

impl Config {
    /// Reads the secrets that are given as files (token, signing passphrase, Zenoh password); then
    /// checks the access model (returning the warnings to log at start).
    pub fn resolve_secrets(&mut self) -> anyhow::Result<Vec<String>> {
        secret("http.api_token_file", &mut self.http.api_token, self.http.api_token_file.as_deref())?;
        let m = &mut self.mavlink;
        secret(
            "mavlink.signing_passphrase_file",
            &mut m.signing_passphrase,
            m.signing_passphrase_file.as_deref(),
        )?;
        let z = &mut self.zenoh;
        secret("zenoh.password_file", &mut z.password, z.password_file.as_deref())?;
        anyhow::ensure!(z.password.is_none() || z.user.is_some(), "zenoh.user: a password needs its user");
        self.validate()?;
        crate::access::check(self)
    }

    /// Checks what the scenario does not check itself.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.scenario.validate()?;
        let s = &self.serve;
        Pace::scaled(s.time_scale).map_err(|r| anyhow::anyhow!("{}", r.renamed("serve.time_scale")))?;
        s.length()?;
        anyhow::ensure!(
            (1..=65_536).contains(&s.command_queue),
            "serve.command_queue: must be in [1, 65536] (got {})",
            s.command_queue
        );
        let h = &self.http;
        anyhow::ensure!(
            (64..=16 << 20).contains(&h.body_limit),
            "http.body_limit: must be in [64, 16 MiB] bytes (got {})",
            h.body_limit
        );
        anyhow::ensure!(
            h.max_event_rate.is_finite() && h.max_event_rate > 0.0 && h.max_event_rate <= 1000.0,
            "http.max_event_rate: must be in (0, 1000] Hz (got {})",
            h.max_event_rate
        );
        anyhow::ensure!(
            (1..=4096).contains(&h.max_event_streams),
            "http.max_event_streams: must be in [1, 4096] (got {})",
            h.max_event_streams
        );
        anyhow::ensure!(
            (1..=65_536).contains(&h.max_connections) && h.max_event_streams < h.max_connections,
            "http.max_connections: must be in [1, 65536] and above http.max_event_streams (got {})",
            h.max_connections
        );
        anyhow::ensure!(
            h.header_read_timeout.is_finite() && (0.1..=3600.0).contains(&h.header_read_timeout),
            "http.header_read_timeout: must be in [0.1, 3600] s (got {})",
            h.header_read_timeout
        );
        if let Some(t) = &h.api_token {
            anyhow::ensure!(!t.trim().is_empty(), "http.api_token: must not be empty when set");
        }
        let z = &self.zenoh;
        let chunk_ok = !z.chain.is_empty() && !z.chain.contains(['/', '*', '$', '?', '#', '@']);
        anyhow::ensure!(
            chunk_ok,
            "zenoh.chain: must be one key chunk: not empty, none of / * $ ? # @ (got {:?})",
            z.chain
        );
        anyhow::ensure!(
            ["peer", "client", "router"].contains(&z.mode.as_str()),
            "zenoh.mode: must be peer, client or router (got {:?})",
            z.mode
        );
        anyhow::ensure!(
            z.telemetry_rate.is_finite() && z.telemetry_rate > 0.0 && z.telemetry_rate <= 1000.0,
            "zenoh.telemetry_rate: must be in (0, 1000] Hz (got {})",
            z.telemetry_rate
        );
        anyhow::ensure!(
            z.lockstep_timeout.is_finite() && z.lockstep_timeout >= 0.01 && z.lockstep_timeout <= 3600.0,
            "zenoh.lockstep_timeout: must be in [0.01, 3600] s (got {})",
            z.lockstep_timeout
        );
        let home = &self.mavlink.home;
        for (name, v, lo, hi) in [
            ("mavlink.home.lat", home.lat, -85.0, 85.0),
            ("mavlink.home.lon", home.lon, -180.0, 180.0),
            ("mavlink.home.alt", home.alt, -500.0, 9000.0),
            ("mavlink.home.heading", home.heading, -360.0, 360.0),
        ] {
            anyhow::ensure!(
                v.is_finite() && (lo..=hi).contains(&v),
                "{name}: must be in [{lo}, {hi}] (got {v})"
            );
        }
        let m = &self.mavlink;
        anyhow::ensure!(
            (1 << 16..=1 << 40).contains(&m.tlog_max_bytes),
            "mavlink.tlog_max_bytes: must be in [64 KiB, 1 TiB] (got {})",
            m.tlog_max_bytes
        );
        if let Some(p) = &m.signing_passphrase {
            anyhow::ensure!(
                !p.is_empty(),
                "mavlink.signing_passphrase: must not be empty (its SHA-256 would be a key everyone knows)"
            );
        }
        let base = self.mavlink.system_id_base;
        anyhow::ensure!(
            (1..=251).contains(&base),
            "mavlink.system_id_base: must be in [1, 251] so that the four ids avoid 0 and 252–255 (got {base})"
        );
        check_control_source(self.scenario.controller, z.enabled)?;
        Ok(())
    }

    /// The effective configuration as TOML, with the API token and signing passphrase redacted.
    pub fn to_toml(&self) -> anyhow::Result<String> {
        let mut table = toml::Table::try_from(self.scenario.clone())?;
        table.insert("serve".into(), toml::Value::try_from(self.serve)?);
        let mut http = self.http.clone();
        if http.api_token.is_some() {
            http.api_token = Some("<redacted>".into());
        }
        table.insert("http".into(), toml::Value::try_from(http)?);
        table.insert("zenoh".into(), toml::Value::try_from(self.zenoh.clone())?);
        let mut mavlink = self.mavlink.clone();
        if mavlink.signing_passphrase.is_some() {
            mavlink.signing_passphrase = Some("<redacted>".into());
        }
        table.insert("mavlink".into(), toml::Value::try_from(mavlink)?);
        table.insert("access".into(), toml::Value::try_from(self.access)?);
        Ok(toml::to_string(&table)?)
    }
}

/// Reads and validates a configuration file; `None` gives the defaults.
pub fn load(path: Option<&Path>) -> anyhow::Result<Config> {
    match path {
        None => Ok(Config::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))?;
            parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
        }
    }
}

/// Parses and validates a configuration document.
pub fn parse(text: &str) -> anyhow::Result<Config> {
    // A document that is not TOML: the parser's whole message, which shows the line at fault.
    let mut table: toml::Table = toml::from_str(text).map_err(|e| anyhow::anyhow!("{e}"))?;
    fn service<T: serde::de::DeserializeOwned>(table: &mut toml::Table, name: &str) -> anyhow::Result<T> {
        let value = table.remove(name).unwrap_or_else(|| toml::Value::Table(Default::default()));
        value.try_into().map_err(|e: toml::de::Error| anyhow::anyhow!("[{name}]: {}", e.message()))
    }
    let [serve, http, zenoh, mavlink, access] = SERVICE_TABLES;
    let cfg = Config {
        serve: service(&mut table, serve)?,
        http: service(&mut table, http)?,
        zenoh: service(&mut table, zenoh)?,
        mavlink: service(&mut table, mavlink)?,
        access: service(&mut table, access)?,
        scenario: table.try_into().map_err(|e: toml::de::Error| anyhow::anyhow!("{}", e.message()))?,
    };
    cfg.validate()?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mluas_sim::control::ControllerKind;

    #[test]
    fn partial_files_override_defaults_and_errors_name_the_field() {
        let cfg = parse("controller = \"pd\"\n[mission]\ncruise_speed = 0.2\n[plant]\nm_r = 0.7\n").unwrap();
        let s = cfg.scenario;
        assert_eq!(s.controller, ControllerKind::Pd);
        assert_eq!(s.mission.cruise_speed, 0.2);
        assert_eq!(s.mission.altitude, 7.0);
        assert_eq!(s.plant.m_r, 0.7);
        let err = |text: &str| parse(text).unwrap_err().to_string();
        assert!(err("[plant]\nm_r = -1\n").contains("plant.m_r"));
        assert!(err("[aismc]\nlambda = [2, 2, 0, 2, 2]\n").contains("aismc.lambda[2]"));
        // What the numbers make together: at 0.5 m/s the swoop would begin before the climb ends.
        assert!(err("[mission]\ncruise_speed = 0.5\n").contains("mission.object.x: unreachable"));
        assert!(err("[mission]\nspeed = 1\n").contains("unknown field `speed`"));
        assert!(err("control_period = 0.0015\n").contains("control_period"));
        assert!(err("[serve]\ntime_scale = 0\n").contains("serve.time_scale"));
        assert!(err("[serve]\nspeed = 1\n").contains("[serve]: unknown field `speed`"));
        assert!(err("[http]\nlisten = \"nowhere\"\n").contains("[http]"));
    }

    #[test]
    fn the_printed_configuration_reads_back_to_the_same_one() {
        let mut cfg = parse("[serve]\ntime_scale = 10\n[http]\nlisten = \"127.0.0.1:9000\"\n").unwrap();
        assert_eq!(cfg.serve.time_scale, 10.0);
        assert_eq!(parse(&cfg.to_toml().unwrap()).unwrap(), cfg);
        cfg.http.api_token = Some("secret".into());
        let text = cfg.to_toml().unwrap();
        assert!(!text.contains("secret") && text.contains("<redacted>"), "{text}");
    }
}
