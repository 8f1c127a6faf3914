//! `serve --record FILE.mcap` (`[record]`): what the server serves, recorded as MCAP on the topics
//! of `mluas_record` (the same a headless `run --record` writes).
//!
//! A supervised task takes the loop's latest snapshot at `record.rate` (by the loop's
//! [`Ticker`](crate::realtime::Ticker), so a sample goes as its step ends) and hears its notices
//! (events, missions), and the MAVLink link gives it every frame it sends and receives
//! ([`Recorder::frame`]); it queues them for a writer thread of its own (at most [`QUEUE`]; past that
//! they are dropped and counted), never blocking the loop or a tokio worker. The writer finishes a
//! chunk and flushes the file at least every [`FLUSH_EVERY`], so a SIGKILL loses at most the last
//! second (the file then lacks its summary; MCAP readers recover it by scanning); a clean stop
//! writes the summary. Once the file passes `record.max_bytes` it is closed and the recording stops.
//! A file already there when the server starts is shifted to `x.mcap.1` ([`crate::rotation`]).
//! Log times are sim time, each new run continuing 1 ms after the last message of the one before.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};
use mluas_record::{Item, Recording, Setup};
use tokio_util::sync::CancellationToken;

use crate::config::RecordConfig;
use crate::follow::{Followed, follow};
use crate::realtime::{Handle, Listener};
use crate::writer::WriterThread;

/// Items queued for the writer at most.
pub const QUEUE: usize = 4096;
/// The longest a message waits before it is in the file.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// What the recording has done, for `/metrics`.
#[derive(Debug, Default)]
pub struct RecordStats {
    /// Samples written.
    pub samples: AtomicU64,
    /// MAVLink frames written (sent and received).
    pub frames: AtomicU64,
    /// MAVLink frames left out: the dialect cannot decode them, or their topic would pass
    /// `mluas_record::tlog::MAX_TOPICS`.
    pub frames_skipped: AtomicU64,
    /// Items dropped: the writer's queue was full, or the recording had stopped.
    pub dropped: AtomicU64,
    /// Bytes in the file as of its last flush.
    pub bytes: AtomicU64,
    /// Whether the recording is still being written.
    pub open: AtomicBool,
}

/// The recording: its writer thread and the queue into it.
pub struct Recorder {
    writer: WriterThread<Item>,
    /// What it has done.
    pub stats: Arc<RecordStats>,
    period: Duration,
}

impl Recorder {
    /// Creates the file of `cfg` (one already there shifted to `path.1`, and so on: nothing a
    /// last run recorded is lost) and starts its writer.
    pub fn create(cfg: &RecordConfig, path: &Path, setup: Setup) -> anyhow::Result<Arc<Self>> {
        crate::rotation::keep_existing(path);
        let rec = Recording::create(path, setup, &Default::default())
            .map_err(|e| anyhow::anyhow!("record.path: {e}"))?;
        let stats = Arc::new(RecordStats::default());
        stats.open.store(true, Relaxed);
        let mut writer = Writer {
            rec: Some(rec),
            path: path.to_path_buf(),
            max_bytes: cfg.max_bytes,
            stats: stats.clone(),
        };
        let writer = WriterThread::spawn("record", QUEUE, move |rx| writer.run(&rx))?;
        Ok(Arc::new(Self { writer, stats, period: Duration::from_secs_f64(1.0 / cfg.rate) }))
    }

    fn send(&self, item: Item) {
        if !self.writer.send(item) {
            self.stats.dropped.fetch_add(1, Relaxed);
        }
    }

    /// Records one MAVLink frame sent or received, as the tlog has it (queued; never waits).
    pub fn frame(&self, bytes: &[u8]) {
        self.send(Item::Frame(bytes.to_vec()));
    }

    /// Writes out everything queued, the summary, and closes the file (later items are dropped).
    pub fn close(&self) {
        self.writer.close();
    }
}

/// The supervised task: what the loop serves ([`follow`]) at the recording's rate, queued for the
/// writer.
pub async fn feed(rec: Arc<Recorder>, handle: Handle, shutdown: CancellationToken) {
    follow(&handle, &shutdown, Listener::Recorder, rec.period, |f| match f {
        Followed::Item(item) => rec.send(item),
        Followed::Lagged(k) => {
            rec.stats.dropped.fetch_add(k, Relaxed);
        }
    })
    .await;
}

/// The writer thread's recording.
struct Writer {
    rec: Option<Recording>,
    path: std::path::PathBuf,
    max_bytes: u64,
    stats: Arc<RecordStats>,
}

impl Writer {
    fn run(&mut self, rx: &Receiver<Item>) {
        let mut due = Instant::now() + FLUSH_EVERY;
        loop {
            match rx.recv_timeout(due.saturating_duration_since(Instant::now())) {
                Ok(item) => self.log(&item),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return self.close(),
            }
            if Instant::now() >= due {
                self.flush();
                due = Instant::now() + FLUSH_EVERY;
            }
        }
    }

    fn log(&mut self, item: &Item) {
        let Some(rec) = self.rec.as_mut() else {
            self.stats.dropped.fetch_add(1, Relaxed);
            return;
        };
        let counter = match item {
            Item::Frame(bytes) if rec.channels.frame(bytes) => Some(&self.stats.frames),
            Item::Frame(_) => Some(&self.stats.frames_skipped),
            _ => {
                rec.channels.log(item);
                matches!(item, Item::Sample { .. }).then_some(&self.stats.samples)
            }
        };
        if let Some(c) = counter {
            c.fetch_add(1, Relaxed);
        }
    }

    /// Finishes the chunk, flushes the file, and closes it once past its bound.
    fn flush(&mut self) {
        let Some(rec) = &self.rec else { return };
        if let Err(e) = rec.flush() {
            tracing::warn!(error = %e, "record: flush failed");
        }
        let bytes = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        self.stats.bytes.store(bytes, Relaxed);
        if bytes > self.max_bytes {
            tracing::warn!(
                bytes,
                max_bytes = self.max_bytes,
                "record: the file passed record.max_bytes; the recording stops"
            );
            self.close();
        }
    }

    fn close(&mut self) {
        if let Some(rec) = self.rec.take()
            && let Err(e) = rec.close()
        {
            tracing::warn!(error = %e, "record: closing failed");
        }
        self.stats.open.store(false, Relaxed);
    }
}

/// The recording's metric source.
#[derive(Debug)]
pub struct RecordCollector(pub Arc<RecordStats>);

impl prometheus_client::collector::Collector for RecordCollector {
    fn encode(&self, mut e: prometheus_client::encoding::DescriptorEncoder) -> std::fmt::Result {
        let s = &self.0;
        let counters = [
            ("record_samples", "Samples written to the MCAP recording", &s.samples),
            ("record_frames", "MAVLink frames (sent and received) written to the MCAP recording", &s.frames),
            (
                "record_frames_skipped",
                "MAVLink frames left out of the recording: not decodable, or past its topic bound",
                &s.frames_skipped,
            ),
            (
                "record_dropped",
                "Recording items dropped: its queue was full, its event stream lagged, or it had stopped",
                &s.dropped,
            ),
        ];
        for (name, help, value) in counters {
            crate::metrics::counter(&mut e, name, help, value.load(Relaxed))?;
        }
        crate::metrics::gauge(
            &mut e,
            "record_bytes",
            "Bytes in the MCAP recording as of its last flush",
            None,
            s.bytes.load(Relaxed) as f64,
        )?;
        crate::metrics::gauge(
            &mut e,
            "record_open",
            "1 while the MCAP recording is being written",
            None,
            f64::from(u8::from(s.open.load(Relaxed))),
        )
    }
}
