//! `[record]`: an MCAP recording of what the server serves (`crate::recording`): where, how many
//! samples a second, and how large the file may grow.

use std::path::PathBuf;

use mluas_sim::rule::Range;
use serde::{Deserialize, Serialize};

use super::within;

/// The recording (`[record]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Record to this MCAP file (one already there is kept as `FILE.1`, as the tlog's are; none:
    /// no recording).
    pub path: Option<PathBuf>,
    /// Samples recorded per second of wall time, Hz (each the latest step's).
    pub rate: f64,
    /// The 3-D topics (`/tf`, `/mavs/poses`, `/scene`) at most this often, Hz of sim time (the
    /// first sample of each 1/rate s; at `rate` or more, every sample). The other topics have
    /// every sample.
    pub scene_rate: f64,
    /// The file's bound, bytes: once past it, the recording is closed (with its summary) and
    /// stops, and a warning says so.
    pub max_bytes: u64,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self { path: None, rate: 100.0, scene_rate: mluas_record::SCENE_RATE, max_bytes: 1 << 30 }
    }
}

impl RecordConfig {
    /// Checks the table.
    pub fn validate(&self) -> anyhow::Result<()> {
        within("record.rate", self.rate, Range::closed(1.0, 1000.0, "Hz"))?;
        within("record.scene_rate", self.scene_rate, Range::closed(1.0, 1000.0, "Hz"))?;
        anyhow::ensure!(
            (1 << 20..=1 << 40).contains(&self.max_bytes),
            "record.max_bytes: must be in [1 MiB, 1 TiB] (got {})",
            self.max_bytes
        );
        Ok(())
    }
}
