//! `[lockstep]`: how long the loop waits for an external controller before its failsafe, and the
//! UDP lockstep transport (`crate::lockstep_udp`): on or off, and its address; how long a
//! free-running loop busy-waits for an answer. The Zenoh transport is on with the Zenoh session.

use std::net::SocketAddr;

use mluas_sim::rule::Range;
use serde::{Deserialize, Serialize};

use super::within;

/// The lockstep link (`[lockstep]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LockstepConfig {
    /// How long to wait for the external controller's answer before the failsafe, s.
    pub timeout: f64,
    /// Serve lockstep over UDP too (one datagram each way per control tick). Open access only: a
    /// protected server turns it off, since UDP lockstep has no authentication.
    pub udp: bool,
    /// Where the UDP lockstep transport listens.
    pub udp_listen: SocketAddr,
    /// While a lockstep run free-runs, how long the loop busy-waits for each answer before it
    /// sleeps, s (0: it sleeps at once). Spinning saves the wake-up of a sleeping thread on every
    /// exchange (about a third of a fast controller's), at the cost of a core while it spins; a
    /// paced run never spins.
    pub spin: f64,
}

/// The UDP lockstep port by default: ArduPilot's JSON SITL interface's.
pub const UDP_PORT: u16 = 9002;

impl Default for LockstepConfig {
    fn default() -> Self {
        Self {
            timeout: 1.0,
            udp: true,
            udp_listen: SocketAddr::from(([127, 0, 0, 1], UDP_PORT)),
            spin: 50e-6,
        }
    }
}

impl LockstepConfig {
    /// Checks the table.
    pub fn validate(&self) -> anyhow::Result<()> {
        within("lockstep.timeout", self.timeout, Range::closed(0.01, 3600.0, "s"))?;
        within("lockstep.spin", self.spin, Range::closed(0.0, 0.01, "s"))
    }
}
