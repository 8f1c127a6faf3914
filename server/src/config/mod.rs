//! The configuration file: one TOML document for everything, every key optional (the defaults are
//! the paper scenario served on 127.0.0.1:8080). Unknown keys are errors. Configuration is data
//! with its own validation: each table checks itself, the services read it, and nothing here
//! reads a service.
//!
//! - The scenario at the top level: keys `dt`, `control_period`, `controller`, `capture_radius` and
//!   the tables `[plant]`, `[aismc]`, `[pd]`, `[allocation]`, `[attitude]`, `[mission]`, `[timing]`,
//!   `[limits]`, `[noise]` (used by `run`, `compare` and `serve`; checked by
//!   [`ScenarioConfig::validate`]).
//! - [`serve`]: `[serve]`, the real-time loop of `serve`.
//! - [`http`]: `[http]`, the HTTP API.
//! - [`zenoh`]: `[zenoh]`, the Zenoh session and its streams.
//! - [`lockstep`]: `[lockstep]`, the external controller's timeout and the UDP lockstep transport.
//! - [`mavlink`]: `[mavlink]`, the ground-station interface.
//! - [`access`]: `[access]`, who may change the simulation.
//! - [`record`]: `[record]`, an MCAP recording of what is served.
//! - [`foxglove`]: `[foxglove]`, the live Foxglove view.
//!
//! Secrets (the API token, the signing passphrase, the Zenoh password) may be given as files
//! (`*_file`: a secrets file's first line, as Docker and Kubernetes mount them), read at start.
//!
//! A file read with [`load`] or [`parse`] is checked whole; `serve` reads it with [`read`],
//! applies its flags and `MLUAS_*` environment variables, and checks it once as it starts
//! ([`Config::resolve_secrets`]). `serve --print-config` prints the result.

pub mod access;
pub mod foxglove;
pub mod http;
pub mod lockstep;
pub mod mavlink;
pub mod record;
pub mod serve;
pub mod zenoh;

use std::path::Path;

use mluas_sim::control::ControllerKind;
use mluas_sim::rule::Range;
use mluas_sim::scenario::{ConfigError, SERVICE_TABLES, ScenarioConfig};

pub use access::{AccessConfig, AccessMode};
pub use foxglove::FoxgloveConfig;
pub use http::HttpConfig;
pub use lockstep::LockstepConfig;
pub use mavlink::{Flavour, Home, MavlinkConfig};
pub use record::RecordConfig;
pub use serve::{ServeConfig, TIME_SCALE_RANGE};
pub use zenoh::{ZenohConfig, check_protected, session_config};

/// `field`'s value `v` lies in `range`, or the error naming both.
fn within(field: &str, v: f64, range: Range) -> anyhow::Result<()> {
    range.check(v).map(|_| ()).map_err(|rule| anyhow::anyhow!("{field}: {rule}"))
}

/// The one check that a control source can fly: `external` is flown over the lockstep link, which
/// needs a transport (the Zenoh session or UDP lockstep). The file, the loop's start and every new
/// run ask it.
pub fn check_control_source(kind: ControllerKind, transport: bool) -> Result<(), ConfigError> {
    if kind == ControllerKind::External && !transport {
        return Err(ConfigError::Field {
            field: "controller".into(),
            rule: "`external` needs a lockstep transport: the Zenoh session (`zenoh.enabled = true`, no \
                   --no-zenoh) or UDP lockstep (`lockstep.udp = true`, open access, no --no-lockstep-udp)"
                .into(),
        });
    }
    Ok(())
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
    /// `[lockstep]`.
    pub lockstep: LockstepConfig,
    /// `[access]`: who may change the simulation.
    pub access: AccessConfig,
    /// `[record]`: an MCAP recording.
    pub record: RecordConfig,
    /// `[foxglove]`: the live Foxglove view.
    pub foxglove: FoxgloveConfig,
}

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
        let mut notes = Vec::new();
        if self.access.protected() && self.lockstep.udp {
            self.lockstep.udp = false;
            notes.push(
                "lockstep.udp is off: access is protected and UDP lockstep has no authentication (fly in \
                 lockstep over Zenoh, as a user its access control lets publish control commands)"
                    .to_string(),
            );
        }
        self.validate()?;
        notes.extend(access::check(self)?);
        Ok(notes)
    }

    /// Checks every table: the scenario, then each service's.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.scenario.validate()?;
        self.serve.validate()?;
        self.http.validate()?;
        self.zenoh.validate()?;
        self.mavlink.validate()?;
        self.lockstep.validate()?;
        self.record.validate()?;
        self.foxglove.validate()?;
        check_control_source(self.scenario.controller, self.lockstep_transport())?;
        Ok(())
    }

    /// Whether any lockstep transport is on (the Zenoh session, UDP lockstep).
    pub fn lockstep_transport(&self) -> bool {
        self.zenoh.enabled || self.lockstep.udp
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
        table.insert("lockstep".into(), toml::Value::try_from(self.lockstep)?);
        table.insert("access".into(), toml::Value::try_from(self.access)?);
        table.insert("record".into(), toml::Value::try_from(self.record.clone())?);
        table.insert("foxglove".into(), toml::Value::try_from(self.foxglove)?);
        Ok(toml::to_string(&table)?)
    }
}

/// Reads and validates a configuration file; `None` gives the defaults.
pub fn load(path: Option<&Path>) -> anyhow::Result<Config> {
    let cfg = read(path)?;
    cfg.validate().map_err(|e| match path {
        Some(p) => anyhow::anyhow!("{}: {e}", p.display()),
        None => e,
    })?;
    Ok(cfg)
}

/// Reads a configuration file without checking it (the caller checks it once, after its own
/// overrides); `None` gives the defaults.
pub fn read(path: Option<&Path>) -> anyhow::Result<Config> {
    match path {
        None => Ok(Config::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))?;
            parse_unchecked(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
        }
    }
}

/// Parses and validates a configuration document.
pub fn parse(text: &str) -> anyhow::Result<Config> {
    let cfg = parse_unchecked(text)?;
    cfg.validate()?;
    Ok(cfg)
}

/// Parses a configuration document: every key known, every value of its type.
fn parse_unchecked(text: &str) -> anyhow::Result<Config> {
    // A document that is not TOML: the parser's whole message, which shows the line at fault.
    let mut table: toml::Table = toml::from_str(text).map_err(|e| anyhow::anyhow!("{e}"))?;
    fn service<T: serde::de::DeserializeOwned>(table: &mut toml::Table, name: &str) -> anyhow::Result<T> {
        let value = table.remove(name).unwrap_or_else(|| toml::Value::Table(Default::default()));
        value.try_into().map_err(|e: toml::de::Error| anyhow::anyhow!("[{name}]: {}", e.message()))
    }
    let [serve, http, zenoh, mavlink, lockstep, access, record, foxglove] = SERVICE_TABLES;
    let cfg = Config {
        serve: service(&mut table, serve)?,
        http: service(&mut table, http)?,
        zenoh: service(&mut table, zenoh)?,
        mavlink: service(&mut table, mavlink)?,
        lockstep: service(&mut table, lockstep)?,
        access: service(&mut table, access)?,
        record: service(&mut table, record)?,
        foxglove: service(&mut table, foxglove)?,
        scenario: table.try_into().map_err(|e: toml::de::Error| anyhow::anyhow!("{}", e.message()))?,
    };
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
