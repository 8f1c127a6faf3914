//! The lockstep transport over Zenoh: the loop's requests published from its own thread (a
//! [`RequestSink`]: real-time priority, express, dropped rather than waited for when congested,
//! since the failsafe re-sends), as JSON on `control/request` and in the binary layout on
//! `control/request/binary`, each only while someone subscribes to it; the controllers' answers,
//! in either encoding, read and handed to the loop's control slot.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::matching::MatchingListener;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

use super::{Ctx, ZenohStats};
use crate::realtime::{Encodings, Payloads, RequestSink, Transports, read_answer};

/// One encoding's publisher, and whether anyone subscribes to it now (told by Zenoh).
struct Channel {
    publisher: Publisher<'static>,
    matching: Arc<AtomicBool>,
    _listener: MatchingListener<()>,
}

impl Channel {
    async fn declare(c: &Ctx, key: String, encoding: Encoding) -> zenoh::Result<Self> {
        let publisher = c
            .session
            .declare_publisher(key)
            .encoding(encoding)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .await?;
        let matching = Arc::new(AtomicBool::new(publisher.matching_status().await?.matching()));
        let told = matching.clone();
        let _listener = publisher
            .matching_listener()
            .callback(move |m| told.store(m.matching(), Ordering::Relaxed))
            .await?;
        Ok(Self { publisher, matching, _listener })
    }

    fn wanted(&self) -> bool {
        self.matching.load(Ordering::Relaxed)
    }

    fn put(&self, payload: &[u8], stats: &ZenohStats) {
        if payload.is_empty() || !self.wanted() {
            return;
        }
        if let Err(e) = self.publisher.put(payload.to_vec()).wait() {
            stats.put_failed("lockstep request", &e);
        }
    }
}

/// The publishers of the requests, as the loop's thread uses them.
struct Requests {
    json: Channel,
    binary: Channel,
    stats: Arc<ZenohStats>,
}

impl RequestSink for Requests {
    fn wants(&self) -> Encodings {
        Encodings { json: self.json.wanted(), binary: self.binary.wanted() }
    }

    fn send(&self, request: &Payloads<'_>) {
        self.json.put(request.json, &self.stats);
        self.binary.put(request.binary, &self.stats);
    }
}

/// The lockstep link: the publisher attached to the loop's transports while this task runs, the
/// controllers' answers put into the loop's control slot.
pub(super) async fn run(c: Ctx, transports: Arc<Transports>) {
    let json = Channel::declare(&c, c.keys.control_request(), Encoding::APPLICATION_JSON).await;
    let binary =
        Channel::declare(&c, c.keys.control_request_binary(), Encoding::APPLICATION_OCTET_STREAM).await;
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
    let (json, binary, _commands) = match (json, binary, commands) {
        (Ok(j), Ok(b), Ok(s)) => (j, b, s),
        (Err(e), _, _) | (_, Err(e), _) | (_, _, Err(e)) => {
            return tracing::error!(error = %e, "zenoh lockstep link");
        }
    };
    let _attached = transports.attach(Requests { json, binary, stats: c.stats.clone() });
    c.shutdown.cancelled().await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realtime::LockstepLink;
    use mluas_protocol::streams::{ControlCommand, ControlRequest};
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
    async fn the_loops_request_is_published_in_each_encoding_subscribed_and_either_answer_steps_the_run() {
        use mluas_protocol::binary;
        let transports = Arc::new(Transports::default());
        let link = LockstepLink {
            transports: transports.clone(),
            timeout: Duration::from_secs(5),
            spin: Duration::ZERO,
        };
        let (c, _thread) = super::super::tests::rig(Some(link)).await;
        let requests = c.session.declare_subscriber(c.keys.control_request()).await.unwrap();
        let binary_requests = c.session.declare_subscriber(c.keys.control_request_binary()).await.unwrap();
        tokio::spawn(run(c.clone(), transports));
        tokio::time::sleep(Duration::from_millis(200)).await;
        c.handle.request(crate::realtime::Command::Resume).await.unwrap();
        let next = async || {
            let json =
                tokio::time::timeout(Duration::from_secs(5), requests.recv_async()).await.unwrap().unwrap();
            let bin = tokio::time::timeout(Duration::from_secs(5), binary_requests.recv_async())
                .await
                .unwrap()
                .unwrap();
            let req: ControlRequest = serde_json::from_slice(&json.payload().to_bytes()).unwrap();
            assert_eq!(
                binary::read_request(&bin.payload().to_bytes()).as_ref(),
                Ok(&req),
                "the same request"
            );
            req
        };
        let req = next().await;
        assert_eq!((req.seq, req.run), (1, 1));
        let answer = serde_json::json!({"seq": req.seq, "u": [0.0, 30.0, 0.0, 0.0, 0.0]});
        c.session.put(c.keys.control_command(), answer.to_string()).await.unwrap();
        let req = next().await;
        assert_eq!(req.seq, 2, "answered: the run stepped and asks for the next tick");
        let mut answer = Vec::new();
        binary::write_command(
            &ControlCommand { seq: req.seq, u: [0.0, 30.0, 0.0, 0.0, 0.0], controller: None },
            &mut answer,
        );
        c.session.put(c.keys.control_command(), answer).await.unwrap();
        assert_eq!(next().await.seq, 3, "a binary answer steps it too");
        c.shutdown.cancel();
    }

    #[test]
    fn a_binary_answer_is_read_with_its_field_named_when_malformed() {
        use mluas_protocol::binary;
        let mut b = Vec::new();
        binary::write_command(
            &ControlCommand { seq: 4, u: [1.0; 5], controller: Some("x".repeat(65)) },
            &mut b,
        );
        assert_eq!(read_answer(&b).unwrap_err().0.field.as_deref(), Some("controller"), "too long a name");
        b.truncate(binary::COMMAND_LEN - 1);
        assert_eq!(read_answer(&b).unwrap_err().0.field.as_deref(), Some("length"));
    }
}
