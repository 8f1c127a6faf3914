//! What the injected data-link faults (`link_loss`, `link_latency`, `link_down`) do to frames: each
//! frame the vehicle sends or receives is passed, dropped or delayed, as a lossy, slow or dead
//! radio would. The telemetry task keeps the effects current from the published state; losses are
//! drawn from a seeded generator. Delayed downlink frames wait in a bounded queue
//! ([`MAX_DELAYED`]) that a task sends out when due; delayed uplink frames wait in their peer's
//! worker, in order.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use mluas_sim::faults::LinkEffects;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

use super::peers::Outbox;

/// Most downlink frames held back at once; more are dropped (and counted).
pub const MAX_DELAYED: usize = 8192;

/// What happens to one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    /// It goes through now.
    Pass,
    /// It is lost.
    Drop,
    /// It goes through this much later.
    Delay(Duration),
}

/// Where a held-back frame goes.
pub enum Target {
    /// To this UDP address.
    Udp(SocketAddr),
    /// Into this TCP client's queue.
    Tcp(Outbox),
}

struct Held {
    due: Instant,
    bytes: Arc<[u8]>,
    to: Target,
}

#[derive(Default)]
struct Inner {
    effects: LinkEffects,
    rng: Option<ChaCha8Rng>,
}

/// The link's impairment now, and the frames it holds back.
#[derive(Default)]
pub struct Impairment {
    inner: Mutex<Inner>,
    held: Mutex<VecDeque<Held>>,
}

impl Impairment {
    /// Sets the effects (from the state's active faults).
    pub fn set(&self, effects: LinkEffects) {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner).effects = effects;
    }

    /// The verdict on one frame, sent (`downlink`) or received.
    pub fn judge(&self, downlink: bool) -> Fate {
        let mut inner = self.inner.lock().unwrap_or_else(PoisonError::into_inner);
        let e = inner.effects;
        let k = usize::from(!downlink);
        let lost = e.down
            || (e.loss[k] > 0.0
                && inner
                    .rng
                    .get_or_insert_with(|| ChaCha8Rng::seed_from_u64(0))
                    .random_bool(e.loss[k].min(1.0)));
        if lost {
            Fate::Drop
        } else if e.latency[k] > 0.0 {
            Fate::Delay(Duration::from_secs_f64(e.latency[k]))
        } else {
            Fate::Pass
        }
    }

    /// Holds `bytes` for `to` until `delay` has passed; false when [`MAX_DELAYED`] frames are
    /// already held (the frame is lost).
    pub fn hold(&self, delay: Duration, bytes: Arc<[u8]>, to: Target) -> bool {
        let mut held = self.held.lock().unwrap_or_else(PoisonError::into_inner);
        if held.len() >= MAX_DELAYED {
            return false;
        }
        held.push_back(Held { due: Instant::now() + delay, bytes, to });
        true
    }

    /// Takes the held frames that are due (the queue is in due order: one latency at a time).
    fn due(&self, now: Instant) -> Vec<(Arc<[u8]>, Target)> {
        let mut held = self.held.lock().unwrap_or_else(PoisonError::into_inner);
        let mut out = Vec::new();
        while held.front().is_some_and(|h| h.due <= now) {
            let h = held.pop_front().expect("front exists");
            out.push((h.bytes, h.to));
        }
        out
    }
}

/// Sends held downlink frames when they are due, on the link's socket or into the client's queue.
pub async fn release(v: Arc<super::Vehicles>, shutdown: CancellationToken) {
    let impairment = &v.link.impairment;
    let mut tick = tokio::time::interval(Duration::from_millis(2));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = shutdown.cancelled() => return,
        }
        for (bytes, to) in impairment.due(Instant::now()) {
            match to {
                Target::Udp(addr) => {
                    let _ = v.link.socket.try_send_to(&bytes, addr);
                }
                Target::Tcp(outbox) => {
                    let _ = outbox.try_send(bytes);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_follow_the_effects_each_way() {
        let i = Impairment::default();
        assert_eq!(i.judge(true), Fate::Pass);
        i.set(LinkEffects { down: false, loss: [0.0, 0.0], latency: [0.5, 0.0] });
        assert_eq!(i.judge(true), Fate::Delay(Duration::from_millis(500)));
        assert_eq!(i.judge(false), Fate::Pass);
        i.set(LinkEffects { down: false, loss: [0.0, 0.3], latency: [0.0; 2] });
        let lost = (0..10_000).filter(|_| i.judge(false) == Fate::Drop).count();
        assert!((2700..3300).contains(&lost), "30 % loss: lost {lost} of 10 000");
        i.set(LinkEffects { down: true, ..LinkEffects::default() });
        assert_eq!((i.judge(true), i.judge(false)), (Fate::Drop, Fate::Drop));
        let bytes: Arc<[u8]> = Arc::from(&[1u8][..]);
        let to = || Target::Udp(SocketAddr::from(([127, 0, 0, 1], 9)));
        assert!((0..MAX_DELAYED).all(|_| i.hold(Duration::ZERO, bytes.clone(), to())));
        assert!(!i.hold(Duration::ZERO, bytes, to()), "the queue is bounded");
        assert_eq!(i.due(Instant::now()).len(), MAX_DELAYED);
    }
}
