//! `[http]`: the HTTP API's listener, token and bounds.

use std::net::SocketAddr;
use std::path::PathBuf;

use mluas_sim::rule::Range;
use serde::{Deserialize, Serialize};

use super::within;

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

impl HttpConfig {
    /// Checks the table.
    pub fn validate(&self) -> anyhow::Result<()> {
        within("http.body_limit", self.body_limit as f64, Range::closed(64.0, (16 << 20) as f64, "bytes"))?;
        within("http.max_event_rate", self.max_event_rate, Range::above(0.0, 1000.0, "Hz"))?;
        within("http.max_event_streams", self.max_event_streams as f64, Range::closed(1.0, 4096.0, ""))?;
        within("http.max_connections", self.max_connections as f64, Range::closed(1.0, 65_536.0, ""))?;
        anyhow::ensure!(
            self.max_event_streams < self.max_connections,
            "http.max_connections: must be above http.max_event_streams (got {} ≤ {})",
            self.max_connections,
            self.max_event_streams
        );
        within("http.header_read_timeout", self.header_read_timeout, Range::closed(0.1, 3600.0, "s"))?;
        if let Some(t) = &self.api_token {
            anyhow::ensure!(!t.trim().is_empty(), "http.api_token: must not be empty when set");
        }
        Ok(())
    }
}
