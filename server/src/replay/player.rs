//! The player thread, which sends each message to Foxglove when the playhead reaches its log time
//! (after a seek, and to a client that subscribes, what shows that moment first: each channel's
//! last message before it, and the swoop drawn with the last mission, [`Tape::latched`]); and
//! Foxglove's play, pause, speed and seek requests, applied to the deck.
//!
//! [`Tape::latched`]: mluas_record::Tape::latched

use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use foxglove::websocket::{
    ChannelView, Client, PlaybackCommand, PlaybackControlRequest, PlaybackState, ServerListener,
};
use mluas_record::playback::Status;

use super::deck::{AFTER_SEEK, Change, Deck};

/// The longest the player sleeps while playing; the server's time is sent about this often.
const TICK: Duration = Duration::from_millis(50);

/// The shortest the player sleeps while playing: at a high speed, what falls due in this long is
/// sent together.
const BATCH: Duration = Duration::from_millis(1);

/// The topic whose last message anchors what a seek sends again (with what was drawn with it).
const ANCHOR: &str = "/mission";

/// Foxglove's play, pause, speed and seek; and a new subscriber's first view.
pub(super) struct Controls(pub(super) std::sync::Arc<Deck>);

impl ServerListener for Controls {
    fn on_playback_control_request(&self, request: PlaybackControlRequest) -> Option<PlaybackState> {
        Some(self.0.change(Change {
            speed: Some(f64::from(request.playback_speed)),
            playing: Some(request.playback_command == PlaybackCommand::Play),
            seek: request.seek_time,
        }))
    }

    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let deck = &self.0;
        let Some(track) = deck.channels.iter().position(|c| c.id() == channel.id()) else { return };
        let next = deck.head().next;
        for k in deck.tape.latched(next, ANCHOR) {
            if deck.tape.messages[k].track == track {
                deck.send(k, client.sink_id());
            }
        }
    }
}

/// The player thread: [`play`], started again if it panics (logged), until the replay stops.
pub(super) fn player(deck: &Deck) {
    while std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| play(deck))).is_err() {
        tracing::error!("replay: the player panicked; it starts again where it was");
    }
}

/// Sends what is due, tells the time, sleeps until the next message is due or
/// something changes.
fn play(deck: &Deck) {
    let mut told: Option<u64> = None; // when the time was last sent, wall ns
    while !deck.stop.load(Relaxed) {
        let now = deck.now();
        let mut head = deck.head();
        let news = std::mem::replace(&mut head.changed, false);
        let t = head.playhead.time(now);
        let relatch = head.relatch_at.filter(|&at| now >= at).map(|_| deck.tape.latched(head.next, ANCHOR));
        if relatch.is_some() {
            head.relatch_at = None;
        }
        let due = head.next..deck.tape.index_at(t.saturating_add(1)).max(head.next);
        head.next = due.end;
        let status = head.playhead.status(now);
        let ended =
            status == Status::Ended && !std::mem::replace(&mut head.told_end, status == Status::Ended);
        let state = ended.then(|| Deck::state(&head, now, false));
        let wait = match (status, deck.tape.messages.get(head.next)) {
            (Status::Playing, Some(m)) => {
                let ahead = m.log_time.saturating_sub(t) as f64 / head.playhead.speed();
                Duration::from_nanos(ahead as u64).clamp(BATCH, TICK)
            }
            _ if head.relatch_at.is_some() => AFTER_SEEK,
            _ => TICK * 4,
        };
        drop(head);
        for k in relatch.into_iter().flatten().chain(due) {
            deck.send(k, None);
        }
        // The time goes on the SDK's control queue, which closes a client it fills: at most once a
        // TICK, and at once after a change.
        let tell =
            news || state.is_some() || told.is_none_or(|w| now.saturating_sub(w) >= TICK.as_nanos() as u64);
        deck.with_server(|s| {
            if tell {
                s.broadcast_time(t);
                told = Some(now);
            }
            if let Some(st) = state {
                s.broadcast_playback_state(st);
            }
        });
        let head = deck.head();
        if !head.changed && !deck.stop.load(Relaxed) {
            let _ = deck.wake.wait_timeout(head, wait);
        }
    }
}
