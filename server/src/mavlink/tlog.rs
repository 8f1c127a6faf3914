//! The telemetry log (`.tlog`, as MAVProxy and QGroundControl write them): every frame sent and
//! received, each after its 8-byte big-endian Unix time in µs.

use std::io::Write;
use std::path::Path;
use std::sync::{Mutex, PoisonError};

/// An open telemetry log.
pub struct Tlog {
    w: Mutex<std::io::BufWriter<std::fs::File>>,
}

impl Tlog {
    /// Creates (or truncates) the log at `path`.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path)
            .map_err(|e| anyhow::anyhow!("mavlink.tlog: cannot create {}: {e}", path.display()))?;
        Ok(Self { w: Mutex::new(std::io::BufWriter::new(file)) })
    }

    /// Appends one frame, stamped now.
    pub fn write(&self, frame: &[u8]) {
        let us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let mut w = self.w.lock().unwrap_or_else(PoisonError::into_inner);
        if w.write_all(&us.to_be_bytes()).and_then(|()| w.write_all(frame)).is_err() {
            tracing::warn!("mavlink tlog: write failed");
        }
    }

    /// Writes out what is buffered.
    pub fn flush(&self) {
        let mut w = self.w.lock().unwrap_or_else(PoisonError::into_inner);
        if let Err(e) = w.flush() {
            tracing::warn!(error = %e, "mavlink tlog: flush failed");
        }
    }
}
