//! What the loop sends out: the snapshot it publishes (an `ArcSwap`: a reader never blocks the
//! writer, and a `watch` tells the streams that wait for it) and its notices (a broadcast: a slow listener lags, the loop never waits), with the
//! buffer a step's events are gathered in (allocated once), and the [`Ticker`] a stream paces
//! itself by, which sends each step's state as the step ends.

use std::sync::Arc;
use std::time::{Duration, Instant};

use arc_swap::ArcSwap;
use mluas_protocol::Event;
use mluas_protocol::streams::BusEvent;
use tokio::sync::{broadcast, watch};

use crate::snapshot::Snapshot;

/// The loop's outbox.
pub(super) struct Outbox {
    notices: broadcast::Sender<BusEvent>,
    published: Arc<ArcSwap<Snapshot>>,
    told: watch::Sender<()>,
    events: Vec<Event>,
    last_publish: Instant,
}

impl Outbox {
    /// The outbox with `first` published at `now`.
    pub(super) fn new(
        notices: broadcast::Sender<BusEvent>,
        told: watch::Sender<()>,
        first: Snapshot,
        now: Instant,
    ) -> Self {
        Self {
            notices,
            told,
            published: Arc::new(ArcSwap::from_pointee(first)),
            events: Vec::with_capacity(16),
            last_publish: now,
        }
    }

    /// Where the snapshots are published.
    pub(super) fn published(&self) -> Arc<ArcSwap<Snapshot>> {
        self.published.clone()
    }

    /// Sends a notice (no listener: dropped).
    pub(super) fn notify(&self, notice: BusEvent) {
        let _ = self.notices.send(notice);
    }

    /// The empty event buffer, to gather a step's events in; give it back with [`Outbox::restore`].
    pub(super) fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// The event buffer back, emptied (its capacity kept).
    pub(super) fn restore(&mut self, mut events: Vec<Event>) {
        events.clear();
        self.events = events;
    }

    /// Publishes `snap` at `now`.
    pub(super) fn publish(&mut self, snap: Snapshot, now: Instant) {
        self.published.store(Arc::new(snap));
        // Wakes whoever waits for it; no one waiting: a counter bumped.
        self.told.send_replace(());
        self.last_publish = now;
    }

    /// Whether the last snapshot published is of step `steps` of run `run`.
    pub(super) fn holds(&self, run: u64, steps: u64) -> bool {
        let s = self.published.load();
        (s.run, s.steps) == (run, steps)
    }

    /// When the last snapshot was published.
    pub(super) fn last_publish(&self) -> Instant {
        self.last_publish
    }
}

/// A stream's clock: every period, the moment the loop next publishes a snapshot (at most a period
/// later: paused or held, at the period). A stream that sends at each tick so sends a step's state
/// as the step ends, not up to a period later; the same state, as it would have at the tick.
pub struct Ticker {
    interval: tokio::time::Interval,
    published: watch::Receiver<()>,
    period: Duration,
}

impl Ticker {
    /// Every `period`, told by `published`.
    pub(super) fn new(published: watch::Receiver<()>, period: Duration) -> Self {
        let mut interval = tokio::time::interval(period);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        Self { interval, published, period }
    }

    /// Waits for the next tick, then for the next snapshot published (at most a period).
    pub async fn tick(&mut self) {
        self.interval.tick().await;
        self.published.mark_unchanged();
        let _ = tokio::time::timeout(self.period, self.published.changed()).await;
    }
}
