//! `[foxglove]`: the live Foxglove view (`crate::foxglove_view`): where its WebSocket listens, how
//! many samples a second it sends, and its bounds.

use std::net::SocketAddr;

use mluas_sim::rule::Range;
use serde::{Deserialize, Serialize};

use super::within;

/// The live Foxglove view (`[foxglove]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FoxgloveConfig {
    /// Serve the Foxglove WebSocket protocol on this address (none: no live view).
    pub listen: Option<SocketAddr>,
    /// Samples sent per second of wall time, Hz (each the latest step's, on every topic).
    pub rate: f64,
    /// Clients connected at most; one more is refused (its connection closed at once).
    pub max_clients: usize,
    /// Messages queued per client at most; past that its oldest are dropped (a slow client loses
    /// messages, never slows the loop or the other clients).
    pub backlog: usize,
    /// A connection that has not finished its WebSocket handshake after this long is closed, s.
    pub handshake_timeout: f64,
}

impl Default for FoxgloveConfig {
    fn default() -> Self {
        Self { listen: None, rate: 50.0, max_clients: 16, backlog: 1024, handshake_timeout: 10.0 }
    }
}

impl FoxgloveConfig {
    /// Checks the table.
    pub fn validate(&self) -> anyhow::Result<()> {
        within("foxglove.rate", self.rate, Range::closed(1.0, 1000.0, "Hz"))?;
        within("foxglove.handshake_timeout", self.handshake_timeout, Range::closed(0.1, 600.0, "s"))?;
        anyhow::ensure!(
            (1..=256).contains(&self.max_clients),
            "foxglove.max_clients: must be in [1, 256] (got {})",
            self.max_clients
        );
        anyhow::ensure!(
            (16..=65_536).contains(&self.backlog),
            "foxglove.backlog: must be in [16, 65536] messages (got {})",
            self.backlog
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_bound_is_refused_naming_its_field() {
        assert!(FoxgloveConfig::default().validate().is_ok());
        let bad = [
            (FoxgloveConfig { rate: 0.0, ..Default::default() }, "foxglove.rate"),
            (FoxgloveConfig { rate: f64::NAN, ..Default::default() }, "foxglove.rate"),
            (FoxgloveConfig { max_clients: 0, ..Default::default() }, "foxglove.max_clients"),
            (FoxgloveConfig { max_clients: 257, ..Default::default() }, "foxglove.max_clients"),
            (FoxgloveConfig { backlog: 15, ..Default::default() }, "foxglove.backlog"),
            (
                FoxgloveConfig { handshake_timeout: f64::INFINITY, ..Default::default() },
                "foxglove.handshake_timeout",
            ),
        ];
        for (cfg, field) in bad {
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{e}");
        }
    }
}
