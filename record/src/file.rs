//! An MCAP file (chunked, zstd-compressed, with its summary and indexes once closed) with every
//! topic of [`Channels`] on a context of its own, and the headless run written into one.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

use foxglove::{Context, FoxgloveError, McapCompression, McapWriteOptions, McapWriter, McapWriterHandle};
use mluas_protocol::events::Event;
use mluas_protocol::mission::ActiveMission;
use mluas_sim::simulation::Sample;

use crate::channels::{Channels, Setup};

/// The MCAP profile: none of the standard ones (ros1, ros2) fits; the channels say their own
/// encodings.
const PROFILE: &str = "";

/// Why a recording could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP writer refused.
    #[error("{path}: {source}")]
    Mcap {
        /// The file.
        path: String,
        /// Why.
        source: FoxgloveError,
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
        let mcap = |source| RecordError::Mcap { path: name.clone(), source };
        let file = File::create(path).map_err(|source| RecordError::Io { path: name.clone(), source })?;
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

    /// Finishes the chunk being written and flushes the file: what was logged so far survives a
    /// crash (the file then lacks its summary; readers recover it by scanning).
    pub fn flush(&self) -> Result<(), RecordError> {
        self.writer.flush().map_err(|source| RecordError::Mcap { path: self.path.clone(), source })
    }

    /// Writes the summary and closes the file.
    pub fn close(self) -> Result<(), RecordError> {
        let path = self.path;
        self.writer.close().map(drop).map_err(|source| RecordError::Mcap { path, source })
    }
}

/// What a headless run leaves to record: its samples, events and mission.
pub struct RunRecord<'a> {
    /// Run number.
    pub run: u64,
    /// The mission flown.
    pub mission: &'a ActiveMission,
    /// Every sample, in time order.
    pub samples: &'a [Sample],
    /// Every event, in time order.
    pub events: &'a [Event],
}

/// Writes the headless run `r` into a new recording at `path`: the mission first, then each sample
/// with the events up to its time.
pub fn write_run(
    path: &Path,
    setup: Setup,
    metadata: &BTreeMap<String, BTreeMap<String, String>>,
    r: &RunRecord<'_>,
) -> Result<(), RecordError> {
    let mut rec = Recording::create(path, setup, metadata)?;
    rec.channels.mission(0.0, r.mission);
    let mut events = r.events.iter().peekable();
    for s in r.samples {
        while let Some(e) = events.next_if(|e| e.t() <= s.t) {
            rec.channels.event(r.run, e);
        }
        rec.channels.sample(r.run, s, 0.0);
    }
    for e in events {
        rec.channels.event(r.run, e);
    }
    rec.close()
}
