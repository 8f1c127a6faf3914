//! The telemetry log (`.tlog`, as MAVProxy and QGroundControl write them): every frame sent and
//! received, each after its 8-byte big-endian Unix time in µs.
//!
//! Written by a thread of its own (never on the tokio workers): records are queued (at most
//! [`QUEUE`]; past that they are dropped and counted), and written out in whole records at least
//! every [`FLUSH_EVERY`], so a SIGKILL loses at most the last second. A log that would pass
//! `mavlink.tlog_max_bytes` is rotated first: `x.tlog` becomes `x.tlog.1` (and so on, the oldest
//! of [`KEEP`](crate::rotation::KEEP) old files going), so the logs take at most (`KEEP` + 1) × the cap on disk. A log
//! already there when the server starts (a crashed or stopped server's) is rotated the same way,
//! never truncated: a restart loses nothing the last run wrote.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

/// Records queued for the writer at most.
pub const QUEUE: usize = 16_384;
/// The longest a record waits before it is written out.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);
/// Written out sooner once this much is buffered, bytes.
const BUFFER: usize = 64 * 1024;
use crate::rotation::{keep_existing, shift_old};
use crate::writer::WriterThread;

/// An open telemetry log.
pub struct Tlog {
    writer: WriterThread<Vec<u8>>,
    /// The last stamp given, µs: records are stamped and queued under this lock, so their times
    /// never go back (tlog readers expect them in order), even when several tasks log at once or
    /// the wall clock steps back.
    last: Mutex<u64>,
    /// Records dropped: the writer's queue was full.
    pub dropped: Arc<AtomicU64>,
}

impl Tlog {
    /// Creates the log at `path` (an earlier one there rotated to `path.1`), rotated at
    /// `max_bytes`, and starts its writer.
    pub fn create(path: &Path, max_bytes: u64) -> anyhow::Result<Self> {
        keep_existing(path);
        let file = std::fs::File::create(path)
            .map_err(|e| anyhow::anyhow!("mavlink.tlog: cannot create {}: {e}", path.display()))?;
        let mut writer = Writer { path: path.to_path_buf(), file, written: 0, max_bytes, buf: Vec::new() };
        let writer = WriterThread::spawn("tlog", QUEUE, move |rx| writer.run(&rx))?;
        Ok(Self { writer, last: Mutex::new(0), dropped: Arc::default() })
    }

    /// Appends one frame, stamped now, and never before the frame logged last (queued; never waits).
    pub fn write(&self, frame: &[u8]) {
        let mut record = vec![0; 8];
        record.extend_from_slice(frame);
        let mut last = self.last.lock().unwrap_or_else(PoisonError::into_inner);
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX));
        *last = now.max(*last);
        record[..8].copy_from_slice(&last.to_be_bytes());
        if !self.writer.send(record) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Writes out everything queued and stops the writer (later writes are dropped).
    pub fn close(&self) {
        self.writer.close();
    }
}

/// The writer thread's file.
struct Writer {
    path: PathBuf,
    file: std::fs::File,
    written: u64,
    max_bytes: u64,
    buf: Vec<u8>,
}

impl Writer {
    fn run(&mut self, rx: &Receiver<Vec<u8>>) {
        let mut due = Instant::now() + FLUSH_EVERY;
        loop {
            match rx.recv_timeout(due.saturating_duration_since(Instant::now())) {
                Ok(record) => {
                    if self.written + (self.buf.len() + record.len()) as u64 > self.max_bytes {
                        self.write_out();
                        self.rotate();
                    }
                    self.buf.extend_from_slice(&record);
                    if self.buf.len() >= BUFFER {
                        self.write_out();
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return self.write_out(),
            }
            if Instant::now() >= due {
                self.write_out();
                due = Instant::now() + FLUSH_EVERY;
            }
        }
    }

    /// Writes the whole records buffered, in one write.
    fn write_out(&mut self) {
        if self.buf.is_empty() {
            return;
        }
        match self.file.write_all(&self.buf) {
            Ok(()) => self.written += self.buf.len() as u64,
            Err(e) => tracing::warn!(error = %e, "mavlink tlog: write failed"),
        }
        self.buf.clear();
    }

    /// `x.tlog` → `x.tlog.1` → … → `x.tlog.KEEP` (dropped), and a new `x.tlog`.
    fn rotate(&mut self) {
        shift_old(&self.path);
        match std::fs::File::create(&self.path) {
            Ok(f) => {
                self.file = f;
                self.written = 0;
            }
            Err(e) => tracing::warn!(error = %e, "mavlink tlog: cannot start a new log after rotating"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::KEEP;

    /// An empty folder of this test's own, and the log's path in it.
    fn scratch(name: &str) -> (PathBuf, PathBuf) {
        let dir = std::env::temp_dir().join(format!("mluas-tlog-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.tlog");
        (dir, path)
    }

    #[test]
    fn records_are_written_whole_within_a_second_and_the_log_rotates_at_its_cap() {
        let (dir, path) = scratch("rotate");
        let log = Tlog::create(&path, 1000).unwrap();
        log.write(&[0xFD; 20]);
        std::thread::sleep(FLUSH_EVERY + Duration::from_millis(300));
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 28, "on disk within a second, whole");
        for _ in 0..100 {
            log.write(&[0xFD; 42]); // 50 bytes a record
        }
        log.close();
        let sizes: Vec<u64> = std::iter::once(path.clone())
            .chain((1..=KEEP).map(|k| PathBuf::from(format!("{}.{k}", path.display()))))
            .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
            .collect();
        assert!(sizes.iter().all(|&n| n <= 1000 && (n == 0 || n % 50 == 0 || n % 50 == 28)), "{sizes:?}");
        assert_eq!(sizes[0] % 50, 0, "the current log holds whole records");
        assert!(sizes[KEEP] > 0, "three old logs kept: {sizes:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn frames_logged_from_several_threads_at_once_are_in_time_order() {
        let (dir, path) = scratch("order");
        let log = Arc::new(Tlog::create(&path, 1 << 30).unwrap());
        let writers: Vec<_> = (0..4)
            .map(|_| {
                let log = log.clone();
                std::thread::spawn(move || (0..20_000).for_each(|_| log.write(&[0xFD; 12])))
            })
            .collect();
        writers.into_iter().for_each(|w| w.join().unwrap());
        log.close();
        let bytes = std::fs::read(&path).unwrap();
        let stamps: Vec<u64> =
            bytes.chunks(20).map(|r| u64::from_be_bytes(r[..8].try_into().unwrap())).collect();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(stamps.len(), 80_000 - log.dropped.load(Ordering::Relaxed) as usize);
        let back = stamps.windows(2).filter(|w| w[1] < w[0]).count();
        assert_eq!(back, 0, "{back} records stamped before the one ahead of them");
    }

    #[test]
    fn a_restarted_server_keeps_the_log_it_finds() {
        let (dir, path) = scratch("restart");
        std::fs::write(&path, [7u8; 50]).unwrap(); // the crashed server's log
        let log = Tlog::create(&path, 1 << 20).unwrap();
        log.write(&[0xFD; 12]);
        log.close();
        assert_eq!(std::fs::read(dir.join("x.tlog.1")).unwrap(), [7u8; 50], "kept whole, beside");
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 20, "the new log begins empty");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
