//! A tracker's estimates on `target/estimates`, taken as the `target` queryable takes one (a put
//! has no reply: a refusal's problem is put on `target/refused` and counted). The newest 8 wait;
//! older ones are dropped, as a newer estimate supersedes them.

use zenoh::bytes::Encoding;

use super::queryables::{Topic, answer};
use super::{Ctx, json};

/// Estimates a tracker puts on `target/estimates`, taken as the `target` queryable takes one (a
/// put has no reply: a refusal's problem is put on `target/refused` and counted). The newest 8
/// wait; older ones are dropped, as a newer estimate supersedes them.
pub(super) async fn run(c: Ctx) {
    let subscriber = c
        .session
        .declare_subscriber(c.keys.target_estimates())
        .with(zenoh::handlers::RingChannel::new(8))
        .await;
    let refused =
        c.session.declare_publisher(c.keys.target_refused()).encoding(Encoding::APPLICATION_JSON).await;
    let (subscriber, refused) = match (subscriber, refused) {
        (Ok(s), Ok(p)) => (s, p),
        (Err(e), _) | (_, Err(e)) => return tracing::error!(error = %e, "zenoh target subscriber"),
    };
    loop {
        let sample = tokio::select! {
            s = subscriber.recv_async() => s,
            () = c.shutdown.cancelled() => return,
        };
        let Ok(sample) = sample else { return };
        let payload = sample.payload().to_bytes();
        if let Err(e) = answer(&c.handle, Topic::Target, Some(&payload)).await {
            c.stats.rejected();
            tracing::debug!(problem = %e.0.detail, "zenoh target estimate refused");
            if let Err(e) = refused.put(json(&e.0)).await {
                c.stats.put_failed("target/refused", &e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;
    use std::time::Duration;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_refused_estimate_comes_back_on_target_refused_and_is_counted() {
        let (c, _thread) = super::super::tests::rig(None).await;
        let refused = c.session.declare_subscriber(c.keys.target_refused()).await.unwrap();
        tokio::spawn(run(c.clone()));
        tokio::time::sleep(Duration::from_millis(200)).await;
        let bad = br#"{"position": {"x": 1.0, "z": -3.0}}"#;
        c.session.put(c.keys.target_estimates(), bad.to_vec()).await.unwrap();
        let sample =
            tokio::time::timeout(Duration::from_secs(5), refused.recv_async()).await.unwrap().unwrap();
        let problem: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        assert_eq!(problem["field"], "position.z", "{problem}");
        assert_eq!(c.stats.rejected.load(Ordering::Relaxed), 1);
        assert!(c.handle.snapshot().target.is_none(), "nothing changed");
        c.shutdown.cancel();
    }
}
