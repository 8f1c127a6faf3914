//! An MCAP file (chunked, zstd-compressed, with its summary and indexes once closed) with every
//! topic of [`Channels`] on a context of its own.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

use foxglove::{Context, FoxgloveError, McapCompression, McapWriteOptions, McapWriter, McapWriterHandle};

use crate::channels::{Channels, Setup};

/// The MCAP profile: none of the standard ones (ros1, ros2) fits; the channels say their own
/// encodings.
const PROFILE: &str = "";

/// Why a recording could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// Why (in the message, not a source: a chain would say it twice).
        error: std::io::Error,
    },
    /// The MCAP writer refused.
    #[error("{path}: {error}")]
    Mcap {
        /// The file.
        path: String,
        /// Why (in the message, not a source: a chain would say it twice).
        error: FoxgloveError,
    },
}

/// An open recording: its file and its topics.
pub struct Recording {
    path: String,
    writer: McapWriterHandle<BufWriter<File>>,
    /// Every topic; what is logged on them goes into the file.
    pub channels: Channels,
    /// Kept alive as long as the recording: its channels and the file's sink hang off it.
    _ctx: Arc<Context>,
}

impl Recording {
    /// Creates (or replaces) the file at `path`, with `metadata` (name → key → value: the run's
    /// configuration, say) written at its start.
    pub fn create(
        path: &Path,
        setup: Setup,
        metadata: &BTreeMap<String, BTreeMap<String, String>>,
    ) -> Result<Self, RecordError> {
        let name = path.display().to_string();
        let mcap = |error| RecordError::Mcap { path: name.clone(), error };
        let file = File::create(path).map_err(|error| RecordError::Io { path: name.clone(), error })?;
        let ctx = Context::new();
        // zstd at level 1 on the writer's own thread: on this project's samples it is both smaller
        // and faster than the default level 3, and extra compression threads would compete with
        // the real-time loop for its core (docs/dev/benchmarks.md, Recording).
        let options = McapWriteOptions::new()
            .compression(Some(McapCompression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .profile(PROFILE);
        let writer =
            McapWriter::with_options(options).context(&ctx).create(BufWriter::new(file)).map_err(mcap)?;
        for (key, values) in metadata {
            writer.write_metadata(key, values.clone()).map_err(mcap)?;
        }
        let channels = Channels::new(&ctx, setup).map_err(mcap)?;
        Ok(Self { path: name, writer, channels, _ctx: ctx })
    }

    /// Writes a metadata record `name` (key → value) into the file.
    pub fn metadata(&self, name: &str, values: BTreeMap<String, String>) -> Result<(), RecordError> {
        self.writer
            .write_metadata(name, values)
            .map_err(|error| RecordError::Mcap { path: self.path.clone(), error })
    }

    /// Finishes the chunk being written and flushes the file: what was logged so far survives a
    /// crash (the file then lacks its summary; readers recover it by scanning).
    pub fn flush(&self) -> Result<(), RecordError> {
        self.writer.flush().map_err(|error| RecordError::Mcap { path: self.path.clone(), error })
    }

    /// Writes the summary and closes the file.
    pub fn close(self) -> Result<(), RecordError> {
        let path = self.path;
        self.writer.close().map(drop).map_err(|error| RecordError::Mcap { path, error })
    }
}
