//! The lockstep transport over Zenoh: the loop's requests published from its own thread (a
//! [`RequestSink`]: real-time priority, express, dropped rather than waited for when congested,
//! since the failsafe re-sends), the controllers' answers read and handed to the loop's control
//! slot.

use std::sync::Arc;

use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

use super::{Ctx, ZenohStats};
use crate::realtime::{RequestSink, Transports, read_answer};

/// The publisher of the requests, as the loop's thread uses it.
struct Requests {
    publisher: Publisher<'static>,
    stats: Arc<ZenohStats>,
}

impl RequestSink for Requests {
    fn send(&self, payload: &[u8]) {
        if let Err(e) = self.publisher.put(payload.to_vec()).wait() {
            self.stats.put_failed("lockstep request", &e);
        }
    }
}

/// The lockstep link: the publisher attached to the loop's transports while this task runs, the
/// controllers' answers put into the loop's control slot.
pub(super) async fn run(c: Ctx, transports: Arc<Transports>) {
    let publisher = c
        .session
        .declare_publisher(c.keys.control_request())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .express(true)
        .await;
    let (handle, stats) = (c.handle.clone(), c.stats.clone());
    let commands = c
        .session
        .declare_subscriber(c.keys.control_command())
        .callback(move |sample| match read_answer(&sample.payload().to_bytes()) {
            Ok(cmd) => {
                handle.send_control(cmd);
            }
            Err(e) => {
                stats.rejected();
                tracing::debug!(problem = %e.0.detail, "lockstep command dropped");
            }
        })
        .await;
    let (publisher, _commands) = match (publisher, commands) {
        (Ok(p), Ok(s)) => (p, s),
        (Err(e), _) | (_, Err(e)) => return tracing::error!(error = %e, "zenoh lockstep link"),
    };
    let _attached = transports.attach(Requests { publisher, stats: c.stats.clone() });
    c.shutdown.cancelled().await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realtime::LockstepLink;
    use mluas_protocol::streams::ControlRequest;
    use std::time::Duration;

    #[test]
    fn an_answer_is_read_strictly_and_a_long_name_is_refused() {
        let ok = read_answer(br#"{"seq": 3, "u": [0, 1, 2, 3, 4], "controller": "pilot"}"#).unwrap();
        assert_eq!((ok.seq, ok.controller.as_deref()), (3, Some("pilot")));
        let long = format!(r#"{{"seq": 3, "u": [0, 1, 2, 3, 4], "controller": "{}"}}"#, "x".repeat(65));
        assert_eq!(read_answer(long.as_bytes()).unwrap_err().0.field.as_deref(), Some("controller"));
        assert!(read_answer(br#"{"seq": 3, "u": [0, 1]}"#).is_err(), "five components");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_loops_request_is_published_and_the_answer_steps_the_run() {
        let transports = Arc::new(Transports::default());
        let link = LockstepLink { transports: transports.clone(), timeout: Duration::from_secs(5) };
        let (c, _thread) = super::super::tests::rig(Some(link)).await;
        let requests = c.session.declare_subscriber(c.keys.control_request()).await.unwrap();
        tokio::spawn(run(c.clone(), transports));
        tokio::time::sleep(Duration::from_millis(200)).await;
        c.handle.request(crate::realtime::Command::Resume).await.unwrap();
        let sample =
            tokio::time::timeout(Duration::from_secs(5), requests.recv_async()).await.unwrap().unwrap();
        let req: ControlRequest = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        assert_eq!((req.seq, req.run), (1, 1));
        let answer = serde_json::json!({"seq": req.seq, "u": [0.0, 30.0, 0.0, 0.0, 0.0]});
        c.session.put(c.keys.control_command(), answer.to_string()).await.unwrap();
        let next =
            tokio::time::timeout(Duration::from_secs(5), requests.recv_async()).await.unwrap().unwrap();
        let req: ControlRequest = serde_json::from_slice(&next.payload().to_bytes()).unwrap();
        assert_eq!(req.seq, 2, "answered: the run stepped and asks for the next tick");
        c.shutdown.cancel();
    }
}
