//! What a replay's clients share: the tape, its playhead and the one way to change it
//! ([`Deck::change`]), whoever asks (Foxglove's playback controls or the dashboard's API), so that
//! every client sees the same moment.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use foxglove::websocket::{PlaybackState, PlaybackStatus};
use foxglove::{PartialMetadata, RawChannel, WebSocketServerHandle};
use mluas_record::Moments;
use mluas_record::moment::Playing;
use mluas_record::playback::Status;
use mluas_record::{Playhead, Tape};

/// After a seek, what shows the new moment is sent this much later, once the seek's playback state
/// (which makes Foxglove clear what it shows) has gone out: the SDK sends its control and data
/// queues in no set order.
pub(super) const AFTER_SEEK: Duration = Duration::from_millis(50);

/// The playhead and the player's news, under one lock.
pub(super) struct Head {
    pub(super) playhead: Playhead,
    /// The next message to send.
    pub(super) next: usize,
    /// Send what shows the playhead's moment once the wall clock reaches this, ns.
    pub(super) relatch_at: Option<u64>,
    /// The end has been told to the clients.
    pub(super) told_end: bool,
    /// Something changed since the player last looked.
    pub(super) changed: bool,
    /// Seeks so far (the dashboard starts its plots afresh at each).
    pub(super) seeks: u64,
}

/// A change asked for: each part optional, applied in this order.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Change {
    /// A new speed, × real time (one that is not finite and > 0 keeps the one in force).
    pub(super) speed: Option<f64>,
    /// Play (from the start once ended) or pause.
    pub(super) playing: Option<bool>,
    /// Move to this log time, ns (clamped to the recording).
    pub(super) seek: Option<u64>,
}

impl Change {
    /// Pause where it is.
    pub(super) fn pause() -> Self {
        Self { playing: Some(false), ..Self::default() }
    }

    /// Play on (an ended replay from the start).
    pub(super) fn play() -> Self {
        Self { playing: Some(true), ..Self::default() }
    }
}

/// What the player, the SDK's listener and the HTTP routes share.
pub(super) struct Deck {
    pub(super) tape: Tape,
    /// The dashboard's view of the tape (none if it is not an mluas recording).
    pub(super) moments: Option<Moments>,
    pub(super) channels: Vec<Arc<RawChannel>>,
    pub(super) head: Mutex<Head>,
    pub(super) wake: Condvar,
    pub(super) epoch: Instant,
    pub(super) stop: AtomicBool,
    pub(super) server: Mutex<Option<WebSocketServerHandle>>,
}

impl Deck {
    pub(super) fn now(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    pub(super) fn head(&self) -> MutexGuard<'_, Head> {
        self.head.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Sends message `k` to every Foxglove client, or to `sink` only.
    pub(super) fn send(&self, k: usize, sink: Option<foxglove::SinkId>) {
        let m = &self.tape.messages[k];
        let meta = PartialMetadata::with_log_time(m.log_time);
        self.channels[m.track].log_with_meta_to_sink(&m.data, meta, sink);
    }

    pub(super) fn with_server(&self, f: impl FnOnce(&WebSocketServerHandle)) {
        if let Some(s) = self.server.lock().ok().as_ref().and_then(|s| s.as_ref()) {
            f(s);
        }
    }

    /// Applies `c` now and wakes the player; the playback state after it.
    pub(super) fn change(&self, c: Change) -> PlaybackState {
        let now = self.now();
        let mut head = self.head();
        if let Some(speed) = c.speed {
            head.playhead.set_speed(speed, now);
        }
        match c.playing {
            Some(true) => {
                let speed = head.playhead.speed();
                head.playhead.play(speed, now);
            }
            Some(false) => head.playhead.pause(now),
            None => {}
        }
        if let Some(t) = c.seek {
            let at = head.playhead.seek(t, now);
            head.next = self.tape.index_at(at);
            head.relatch_at = Some(now.saturating_add(AFTER_SEEK.as_nanos() as u64));
            head.seeks += 1;
        }
        head.told_end = head.playhead.status(now) == Status::Ended;
        head.changed = true;
        self.wake.notify_one();
        Self::state(&head, now, c.seek.is_some())
    }

    /// Back to the first message, playing or paused as it was.
    pub(super) fn to_start(&self) -> Change {
        Change { seek: Some(self.tape.span().0), ..Change::default() }
    }

    /// Where the playhead is now: its log time (ns), the index of the first message after it,
    /// how it plays, and the seeks so far.
    pub(super) fn position(&self) -> (u64, usize, Playing, u64) {
        let now = self.now();
        let head = self.head();
        let t = head.playhead.time(now);
        let playing = Playing { status: head.playhead.status(now), speed: head.playhead.speed() };
        (t, self.tape.index_at(t.saturating_add(1)), playing, head.seeks)
    }

    /// The playback state Foxglove is told.
    pub(super) fn state(head: &Head, now: u64, did_seek: bool) -> PlaybackState {
        let status = match head.playhead.status(now) {
            Status::Playing => PlaybackStatus::Playing,
            Status::Paused => PlaybackStatus::Paused,
            Status::Ended => PlaybackStatus::Ended,
        };
        #[allow(clippy::cast_possible_truncation)] // a speed in (0, 1000]
        let playback_speed = head.playhead.speed() as f32;
        PlaybackState {
            status,
            current_time: head.playhead.time(now),
            playback_speed,
            did_seek,
            request_id: None,
        }
    }
}
