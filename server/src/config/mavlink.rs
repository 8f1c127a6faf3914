//! `[mavlink]`: the ground-station interface's endpoints, identity, flavour, home, signing and log.

use std::net::SocketAddr;
use std::path::PathBuf;

use mluas_sim::rule::Range;
use serde::{Deserialize, Serialize};

use super::within;

/// The autopilot the vehicles declare themselves as (`mavlink.flavour`); what each means on the
/// wire is `mavlink::flavour`'s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Flavour {
    /// PX4: what MAVSDK and QGroundControl's PX4 plugin expect.
    #[default]
    Px4,
    /// ArduPilot (ArduCopter mode numbers).
    Ardupilot,
}

/// Where the sim's origin is in the world (`mavlink.home`); the geodesy is `mavlink::world`'s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Home {
    /// Latitude of the origin, deg.
    pub lat: f64,
    /// Longitude of the origin, deg.
    pub lon: f64,
    /// Altitude of the ground at the origin (AMSL), m.
    pub alt: f64,
    /// Direction of the sim's +x, deg clockwise from north.
    pub heading: f64,
}

impl Default for Home {
    fn default() -> Self {
        // PX4 SITL's default home (Zürich), flying north.
        Self { lat: 47.397742, lon: 8.545594, alt: 488.0, heading: 0.0 }
    }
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
    pub flavour: Flavour,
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
    pub tlog: Option<PathBuf>,
    /// The telemetry log is rotated before it passes this size (three old logs are kept), bytes.
    pub tlog_max_bytes: u64,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            system_id_base: 1,
            flavour: Flavour::default(),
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

impl MavlinkConfig {
    /// Checks the table.
    pub fn validate(&self) -> anyhow::Result<()> {
        let home = &self.home;
        within("mavlink.home.lat", home.lat, Range::closed(-85.0, 85.0, "deg"))?;
        within("mavlink.home.lon", home.lon, Range::closed(-180.0, 180.0, "deg"))?;
        within("mavlink.home.alt", home.alt, Range::closed(-500.0, 9000.0, "m"))?;
        within("mavlink.home.heading", home.heading, Range::closed(-360.0, 360.0, "deg"))?;
        anyhow::ensure!(
            (1 << 16..=1 << 40).contains(&self.tlog_max_bytes),
            "mavlink.tlog_max_bytes: must be in [64 KiB, 1 TiB] (got {})",
            self.tlog_max_bytes
        );
        if let Some(p) = &self.signing_passphrase {
            anyhow::ensure!(
                !p.is_empty(),
                "mavlink.signing_passphrase: must not be empty (its SHA-256 would be a key everyone knows)"
            );
        }
        let base = self.system_id_base;
        anyhow::ensure!(
            (1..=251).contains(&base),
            "mavlink.system_id_base: must be in [1, 251] so that the four ids avoid 0 and 252–255 (got {base})"
        );
        Ok(())
    }
}
