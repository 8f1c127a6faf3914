//! The lockstep transport over Zenoh: the external controller's requests published (blocking,
//! real-time priority, express), its answers read and handed to the loop's control slot.

use std::sync::Arc;

use mluas_protocol::streams::{ControlCommand, ControlRequest, MAX_CONTROLLER_NAME};
use tokio::sync::mpsc::Receiver;
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};

use super::{Ctx, json};
use crate::problem::{ApiError, parse_json};

/// An answer's payload as a command: its JSON, and a controller name of at most
/// [`MAX_CONTROLLER_NAME`] bytes.
fn command(payload: &[u8]) -> Result<ControlCommand, ApiError> {
    let cmd: ControlCommand = parse_json(payload)?;
    if cmd.controller.as_ref().is_some_and(|c| c.len() > MAX_CONTROLLER_NAME) {
        return Err(ApiError::invalid("controller", format!("must be at most {MAX_CONTROLLER_NAME} bytes")));
    }
    Ok(cmd)
}

/// The lockstep link: the loop's requests published, the controllers' answers put into the loop's
/// control slot.
pub(super) async fn run(c: Ctx, requests: Arc<tokio::sync::Mutex<Receiver<ControlRequest>>>) {
    let publisher = c
        .session
        .declare_publisher(c.keys.control_request())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .await;
    let (handle, stats) = (c.handle.clone(), c.stats.clone());
    let commands = c
        .session
        .declare_subscriber(c.keys.control_command())
        .callback(move |sample| match command(&sample.payload().to_bytes()) {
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
    let mut requests = requests.lock().await;
    loop {
        let req = tokio::select! {
            r = requests.recv() => r,
            () = c.shutdown.cancelled() => return,
        };
        let Some(req) = req else { return c.shutdown.cancelled().await };
        if let Err(e) = publisher.put(json(&req)).await {
            c.stats.put_failed("lockstep request", &e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realtime::LockstepLink;
    use std::time::Duration;

    #[test]
    fn an_answer_is_read_strictly_and_a_long_name_is_refused() {
        let ok = command(br#"{"seq": 3, "u": [0, 1, 2, 3, 4], "controller": "pilot"}"#).unwrap();
        assert_eq!((ok.seq, ok.controller.as_deref()), (3, Some("pilot")));
        let long = format!(r#"{{"seq": 3, "u": [0, 1, 2, 3, 4], "controller": "{}"}}"#, "x".repeat(65));
        assert_eq!(command(long.as_bytes()).unwrap_err().0.field.as_deref(), Some("controller"));
        assert!(command(br#"{"seq": 3, "u": [0, 1]}"#).is_err(), "five components");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_loops_request_is_published_and_the_answer_steps_the_run() {
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let link = LockstepLink { requests: tx, timeout: Duration::from_secs(5) };
        let (c, _thread) = super::super::tests::rig(Some(link)).await;
        let requests = c.session.declare_subscriber(c.keys.control_request()).await.unwrap();
        tokio::spawn(run(c.clone(), Arc::new(tokio::sync::Mutex::new(rx))));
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
