//! `[zenoh]`: the Zenoh session (mode, endpoints, credentials, a JSON5 file to start from) and its
//! telemetry rate; the session configuration they make, and what
//! protected access requires of it.

use std::path::PathBuf;

use mluas_sim::rule::Range;
use serde::{Deserialize, Serialize};

use super::within;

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
    pub config_file: Option<PathBuf>,
    /// Telemetry rate of every stream, Hz.
    pub telemetry_rate: f64,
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
            user: None,
            password_file: None,
            password: None,
        }
    }
}

impl ZenohConfig {
    /// Checks the table.
    pub fn validate(&self) -> anyhow::Result<()> {
        let chunk_ok = !self.chain.is_empty() && !self.chain.contains(['/', '*', '$', '?', '#', '@']);
        anyhow::ensure!(
            chunk_ok,
            "zenoh.chain: must be one key chunk: not empty, none of / * $ ? # @ (got {:?})",
            self.chain
        );
        anyhow::ensure!(
            ["peer", "client", "router"].contains(&self.mode.as_str()),
            "zenoh.mode: must be peer, client or router (got {:?})",
            self.mode
        );
        within("zenoh.telemetry_rate", self.telemetry_rate, Range::above(0.0, 1000.0, "Hz"))?;
        Ok(())
    }
}

/// The Zenoh session configuration for `cfg`.
pub fn session_config(cfg: &ZenohConfig) -> anyhow::Result<zenoh::Config> {
    let mut c = match &cfg.config_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("zenoh.config_file: {}: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    for (key, value) in [
        ("mode", to_json5(&cfg.mode)),
        ("listen/endpoints", to_json5(&cfg.listen)),
        ("connect/endpoints", to_json5(&cfg.connect)),
        ("scouting/multicast/enabled", to_json5(&cfg.multicast_scouting)),
        // The advanced publishers' caches (late joiners) need timestamps.
        ("timestamping/enabled", to_json5(&true)),
    ] {
        c.insert_json5(key, &value).map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))?;
    }
    // The session's credentials (Zenoh user/password authentication), when given here rather
    // than in the JSON5 file. (The error never repeats the value: it may be the password.)
    for (key, value) in
        [("transport/auth/usrpwd/user", &cfg.user), ("transport/auth/usrpwd/password", &cfg.password)]
    {
        if let Some(v) = value {
            c.insert_json5(key, &to_json5(v)).map_err(|e| anyhow::anyhow!("zenoh config {key}: {e}"))?;
        }
    }
    Ok(c)
}

/// The JSON of `key` in `c`, if it is set (not `null`).
fn setting(c: &zenoh::Config, key: &str) -> Option<serde_json::Value> {
    c.get_json(key)
        .ok()
        .and_then(|j| serde_json::from_str(&j).ok())
        .filter(|v: &serde_json::Value| !v.is_null())
}

/// Whether the Zenoh side of `cfg` is closed, as protected access requires: a session that accepts
/// connections (it listens) authenticates them against a user/password dictionary and applies an
/// access control list that denies by default; a session that connects out (to a router, which then
/// enforces these) has credentials to authenticate with.
pub fn check_protected(cfg: &ZenohConfig) -> anyhow::Result<()> {
    let c = session_config(cfg)?;
    if !cfg.listen.is_empty() {
        anyhow::ensure!(
            setting(&c, "transport/auth/usrpwd/dictionary_file").is_some(),
            "zenoh.config_file: protected access needs transport.auth.usrpwd.dictionary_file, so that only \
             sessions with a user and password connect (README, Access; docs/zenoh/protected.json5)"
        );
        anyhow::ensure!(
            setting(&c, "access_control/enabled") == Some(serde_json::Value::Bool(true))
                && setting(&c, "access_control/default_permission") == Some(serde_json::json!("deny")),
            "zenoh.config_file: protected access needs access_control enabled with default_permission \"deny\", \
             so that only the users it allows query `mission` or put `control/command`"
        );
    }
    if !cfg.connect.is_empty() {
        anyhow::ensure!(
            setting(&c, "transport/auth/usrpwd/user").is_some()
                && setting(&c, "transport/auth/usrpwd/password").is_some(),
            "zenoh.user: protected access needs this session's credentials to connect with (zenoh.user and \
             zenoh.password_file, or transport.auth.usrpwd in zenoh.config_file)"
        );
    }
    Ok(())
}

/// A value as a JSON5 literal (JSON is JSON5).
fn to_json5<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}
