//! `[serve]`: the real-time loop of `serve`, and the one rule for a time scale.

use mluas_sim::rule::Range;
use mluas_sim::scenario::RunLength;
use serde::{Deserialize, Serialize};

/// Accepted range of `time_scale`: sim seconds per wall second.
pub const TIME_SCALE_RANGE: Range = Range::closed(0.01, 1000.0, "");

/// Most commands the loop's queue may hold.
const COMMAND_QUEUE_RANGE: Range = Range::closed(1.0, 65_536.0, "");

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
    /// Checks the table.
    pub fn validate(&self) -> anyhow::Result<()> {
        TIME_SCALE_RANGE
            .check(self.time_scale)
            .map_err(|rule| anyhow::anyhow!("serve.time_scale: {rule}"))?;
        self.length()?;
        COMMAND_QUEUE_RANGE
            .check_count(self.command_queue as u64)
            .map_err(|rule| anyhow::anyhow!("serve.command_queue: {rule}"))?;
        Ok(())
    }

    /// When each served run completes: at least `duration` after its start and at least
    /// [`mluas_sim::scenario::SETTLE_HOLD`] after its swoop.
    pub fn length(&self) -> anyhow::Result<RunLength> {
        RunLength::settling(self.duration).map_err(|e| anyhow::anyhow!("{}", e.within("serve")))
    }
}
