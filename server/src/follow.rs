//! What a recording or a live view hears of the loop, as [`Item`]s in the order they happened:
//! the mission being flown first, then the latest sample at the follower's own rate (by the loop's
//! [`Ticker`](crate::realtime::Ticker), so a sample goes as its step ends; a step already given is
//! not given again), and every event and mission as the loop announces it.

use std::time::Duration;

use mluas_protocol::streams::BusEvent;
use mluas_record::Item;
use tokio_util::sync::CancellationToken;

use crate::realtime::{Handle, Heard, Listener};

/// What a follower is given.
pub enum Followed {
    /// Something to log.
    Item(Item),
    /// Notices missed: the follower fell this many behind the loop's announcements.
    Lagged(u64),
}

/// Follows the loop of `handle` as `listener` until `shutdown`, a sample every `period`, giving
/// each item to `on`.
pub async fn follow(
    handle: &Handle,
    shutdown: &CancellationToken,
    listener: Listener,
    period: Duration,
    mut on: impl FnMut(Followed),
) {
    let mut notices = handle.notices(shutdown, listener);
    on(Followed::Item(Item::Mission(Box::new(handle.snapshot().mission))));
    let mut ticker = handle.ticker(period);
    let mut last = (0, u64::MAX);
    loop {
        tokio::select! {
            () = ticker.tick() => {
                let snap = handle.snapshot();
                if (snap.run, snap.steps) != last {
                    last = (snap.run, snap.steps);
                    let (run, wall_clock) = (snap.run, snap.wall_clock);
                    on(Followed::Item(Item::Sample { run, sample: Box::new(snap.sample), wall_clock }));
                }
            }
            heard = notices.next() => match heard {
                Some(Heard::Notice(BusEvent::Run { run, event })) => on(Followed::Item(Item::Event { run, event })),
                Some(Heard::Notice(BusEvent::Mission { mission })) => on(Followed::Item(Item::Mission(mission))),
                Some(Heard::Notice(BusEvent::Failsafe { .. })) => {}
                Some(Heard::Lagged(k)) => on(Followed::Lagged(k)),
                None => return,
            },
        }
    }
}
