//! The loop's notices on the `events` key: published with blocking congestion control (a slow
//! subscriber slows this task, never the loop), the last 16 cached for late joiners.

use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig};

use super::{Ctx, json};
use crate::realtime::{Heard, Listener};

/// Every notice of the loop on the `events` key: published with blocking congestion control (a
/// slow subscriber slows this task, never the loop); notices this task misses by falling 1024
/// behind the loop are counted (`mluas_notices_missed_total{listener="zenoh"}`).
pub(super) async fn run(c: Ctx) {
    let publisher = c
        .session
        .declare_publisher(c.keys.events())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .cache(CacheConfig::default().max_samples(16))
        .publisher_detection()
        .await;
    let publisher = match publisher {
        Ok(p) => p,
        Err(e) => return tracing::error!(error = %e, "zenoh events publisher"),
    };
    let mut notices = c.handle.notices(&c.shutdown, Listener::Zenoh);
    while let Some(heard) = notices.next().await {
        match heard {
            Heard::Notice(n) => {
                if let Err(e) = publisher.put(json(&n)).await {
                    c.stats.put_failed("event", &e);
                }
            }
            Heard::Lagged(k) => tracing::warn!(missed = k, "zenoh events fell behind"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realtime::Command;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_notice_of_the_loop_reaches_an_events_subscriber() {
        let (c, _thread) = super::super::tests::rig(None).await;
        let sub = c.session.declare_subscriber(c.keys.events()).await.unwrap();
        tokio::spawn(run(c.clone()));
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
        c.handle.request(Command::Reset).await.unwrap(); // a new run: its mission is announced
        let sample =
            tokio::time::timeout(std::time::Duration::from_secs(5), sub.recv_async()).await.unwrap().unwrap();
        let v: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        assert_eq!((v["type"].as_str(), v["mission"]["run"].as_u64()), (Some("mission"), Some(2)), "{v}");
        c.shutdown.cancel();
    }
}
