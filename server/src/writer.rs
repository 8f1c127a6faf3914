//! A thread that writes a file, fed by a bounded queue: the telemetry log and the MCAP recording
//! each run on one, so that neither the loop nor a tokio worker ever waits for a disk. A full
//! queue refuses an item at once (the caller counts it); closing writes out what is queued and
//! joins the thread.

use std::sync::{Mutex, PoisonError};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender};

/// The queue into a writer thread, and the thread.
pub struct WriterThread<T> {
    tx: Mutex<Option<Sender<T>>>,
    thread: Mutex<Option<JoinHandle<()>>>,
    name: &'static str,
}

impl<T: Send + 'static> WriterThread<T> {
    /// Starts thread `name` running `run` on a queue of at most `capacity` items; `run` returns
    /// once the queue is closed and empty.
    pub fn spawn(
        name: &'static str,
        capacity: usize,
        run: impl FnOnce(Receiver<T>) + Send + 'static,
    ) -> anyhow::Result<Self> {
        let (tx, rx) = crossbeam_channel::bounded(capacity);
        let thread = std::thread::Builder::new()
            .name(format!("mluas-{name}"))
            .spawn(move || run(rx))
            .map_err(|e| anyhow::anyhow!("{name}: cannot start its writer: {e}"))?;
        Ok(Self { tx: Mutex::new(Some(tx)), thread: Mutex::new(Some(thread)), name })
    }

    /// Queues `item`; false if the queue is full or closed (never waits).
    pub fn send(&self, item: T) -> bool {
        let guard = self.tx.lock().unwrap_or_else(PoisonError::into_inner);
        guard.as_ref().is_some_and(|tx| tx.try_send(item).is_ok())
    }

    /// Closes the queue, and waits for the thread to write out what is queued and end.
    pub fn close(&self) {
        self.tx.lock().unwrap_or_else(PoisonError::into_inner).take();
        if let Some(t) = self.thread.lock().unwrap_or_else(PoisonError::into_inner).take()
            && t.join().is_err()
        {
            tracing::warn!("{}: the writer panicked", self.name);
        }
    }
}

impl<T> Drop for WriterThread<T> {
    fn drop(&mut self) {
        self.tx.get_mut().unwrap_or_else(PoisonError::into_inner).take();
        if let Some(t) = self.thread.get_mut().unwrap_or_else(PoisonError::into_inner).take() {
            let _ = t.join();
        }
    }
}
