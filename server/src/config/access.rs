//! Who may change the simulation: one access model for HTTP, MAVLink and Zenoh, chosen with one
//! setting, `[access] mode` (`--protected`).
//!
//! | interface | read (state, telemetry, events) | change (missions, commands, pace, parameters, plans, signing, rates, lockstep) |
//! |---|---|---|
//! | HTTP, open | anyone who can connect | anyone, unless `http.api_token` is set: then the bearer token |
//! | HTTP, protected | anyone who can connect | the bearer token (required) |
//! | MAVLink, open | anyone | anyone, unless a signing key is set: then signed frames only (unsigned ones dropped) |
//! | MAVLink, protected | anyone; unsigned requests answered if `access.mavlink_unsigned_reads` (default), else dropped | frames signed with the configured key (required); an unsigned change is refused (COMMAND_ACK DENIED and the like, a STATUSTEXT saying signing is required) and counted |
//! | Foxglove, open | anyone who can connect | anyone, unless `http.api_token` is set: then a client that has set `/access/token` to it |
//! | Foxglove, protected | anyone who can connect | a client that has set the parameter `/access/token` to the bearer token (required) |
//! | Zenoh, open | anyone who can connect | anyone |
//! | Zenoh, protected | who Zenoh's authentication admits and its access control allows | the same: user/password on every session, the ACL on key expressions (required in the server's Zenoh configuration when it accepts connections, in the router's when it only connects to one) |
//!
//! In both modes the lockstep link binds each run to the first controller that answers it
//! (`controller` in its command); another is refused and counted. UDP lockstep has no
//! authentication: a protected server turns it off (and says so at start).
//!
//! **Exposure.** An open server with any listener on an address other than loopback refuses to
//! start, naming the listener, unless `access.expose_open = true`, with which it starts and logs a
//! warning per exposed listener.

use std::net::{IpAddr, SocketAddr};

use serde::{Deserialize, Serialize};

use super::Config;

/// Open or protected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccessMode {
    /// Each door as configured (the default: every listener on loopback).
    #[default]
    Open,
    /// Every door closed: a token, a signing key and Zenoh authentication required.
    Protected,
}

/// `[access]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AccessConfig {
    /// Open or protected.
    pub mode: AccessMode,
    /// Protected: answer unsigned MAVLink requests that change nothing (parameter and mission
    /// downloads, message requests, TIMESYNC; and a ground station's registration as a peer, so it
    /// gets the telemetry).
    pub mavlink_unsigned_reads: bool,
    /// Open: start even with listeners beyond loopback (with a warning for each).
    pub expose_open: bool,
}

impl Default for AccessConfig {
    fn default() -> Self {
        Self { mode: AccessMode::Open, mavlink_unsigned_reads: true, expose_open: false }
    }
}

impl AccessConfig {
    /// Whether every door must be closed.
    pub fn protected(&self) -> bool {
        self.mode == AccessMode::Protected
    }
}

fn loopback(ip: IpAddr) -> bool {
    ip.is_loopback()
}

/// The address of a Zenoh endpoint such as `tcp/127.0.0.1:7447` (`None`: not an IP endpoint).
fn zenoh_endpoint_ip(endpoint: &str) -> Option<IpAddr> {
    let locator = endpoint.split('#').next()?.split('?').next()?;
    let (_, addr) = locator.split_once('/')?;
    addr.parse::<SocketAddr>().ok().map(|a| a.ip()).or_else(|| addr.rsplit_once(':')?.0.parse().ok())
}

/// Every listener of `cfg` that is not on loopback: (setting, address).
pub fn exposed(cfg: &Config) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    if !loopback(cfg.http.listen.ip()) {
        out.push(("http.listen", cfg.http.listen.to_string()));
    }
    if cfg.mavlink.enabled {
        if !loopback(cfg.mavlink.udp_listen.ip()) {
            out.push(("mavlink.udp_listen", cfg.mavlink.udp_listen.to_string()));
        }
        for a in cfg.mavlink.tcp_listen.iter().filter(|a| !loopback(a.ip())) {
            out.push(("mavlink.tcp_listen", a.to_string()));
        }
    }
    if cfg.lockstep.udp && !loopback(cfg.lockstep.udp_listen.ip()) {
        out.push(("lockstep.udp_listen", cfg.lockstep.udp_listen.to_string()));
    }
    if let Some(a) = cfg.foxglove.listen.filter(|a| !loopback(a.ip())) {
        out.push(("foxglove.listen", a.to_string()));
    }
    if cfg.zenoh.enabled {
        for e in &cfg.zenoh.listen {
            if zenoh_endpoint_ip(e).is_none_or(|ip| !loopback(ip)) {
                out.push(("zenoh.listen", e.clone()));
            }
        }
    }
    out
}

/// Checks the access model of `cfg`: a protected server has every door closed; an open one
/// exposed beyond loopback only when asked. Returns the warnings to log at start.
pub fn check(cfg: &Config) -> anyhow::Result<Vec<String>> {
    let exposed = exposed(cfg);
    if !cfg.access.protected() {
        if let Some((field, addr)) = exposed.first().filter(|_| !cfg.access.expose_open) {
            anyhow::bail!(
                "{field}: {addr} is not loopback and access is open, so anyone who can reach it could change \
                 the simulation: serve protected (`--protected` with `--api-token-file` and the other secrets, see \
                 docs/guide/access.md) or, to serve openly on purpose, pass `--expose-open` \
                 (`[access] expose_open = true`)"
            );
        }
        return Ok(exposed
            .iter()
            .map(|(field, addr)| {
                format!("{field} {addr} is exposed beyond loopback with open access: anyone who can reach it can change the simulation")
            })
            .collect());
    }
    anyhow::ensure!(
        cfg.http.api_token.as_deref().is_some_and(|t| !t.trim().is_empty()),
        "http.api_token: protected access needs a token: `--api-token-file FILE` (docker/make-secrets.sh \
         writes one), `--api-token`, MLUAS_API_TOKEN or http.api_token_file"
    );
    if cfg.mavlink.enabled {
        anyhow::ensure!(
            cfg.mavlink.signing_passphrase.as_deref().is_some_and(|p| !p.is_empty()),
            "mavlink.signing_passphrase: protected access needs a signing key (`--mavlink-signing-passphrase`, \
             MLUAS_MAVLINK_SIGNING_PASSPHRASE, or mavlink.signing_passphrase_file)"
        );
    }
    if cfg.zenoh.enabled {
        super::zenoh::check_protected(&cfg.zenoh)?;
    }
    Ok(Vec::new())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_endpoints_are_read_for_their_address() {
        assert_eq!(zenoh_endpoint_ip("tcp/127.0.0.1:7447"), Some(IpAddr::from([127, 0, 0, 1])));
        assert_eq!(zenoh_endpoint_ip("tcp/0.0.0.0:7447"), Some(IpAddr::from([0, 0, 0, 0])));
        assert_eq!(zenoh_endpoint_ip("tcp/[::1]:7447#iface=lo"), Some("::1".parse().unwrap()));
        assert_eq!(zenoh_endpoint_ip("unixsock-stream/tmp/z.sock"), None);
    }

    #[test]
    fn an_open_server_beyond_loopback_refuses_unless_asked_and_protected_needs_every_key() {
        let mut cfg = Config::default();
        assert!(check(&cfg).unwrap().is_empty(), "the defaults: loopback, open");
        cfg.http.listen = "0.0.0.0:8080".parse().unwrap();
        let e = check(&cfg).unwrap_err().to_string();
        assert!(e.starts_with("http.listen: 0.0.0.0:8080 is not loopback"), "{e}");
        cfg.access.expose_open = true;
        assert_eq!(check(&cfg).unwrap().len(), 1, "one warning for the one exposed listener");
        cfg.access = AccessConfig { mode: AccessMode::Protected, ..AccessConfig::default() };
        cfg.zenoh.enabled = false;
        assert!(check(&cfg).unwrap_err().to_string().starts_with("http.api_token"));
        cfg.http.api_token = Some("s3cret".into());
        assert!(check(&cfg).unwrap_err().to_string().starts_with("mavlink.signing_passphrase"));
        cfg.mavlink.signing_passphrase = Some("swoop".into());
        assert!(check(&cfg).unwrap().is_empty());
    }
}
