//! How lockstep requests leave and answers arrive: each transport (Zenoh, `crate::streams`; UDP,
//! `crate::lockstep_udp`) attaches a [`RequestSink`] to the link's [`Transports`] for as long as it
//! runs. The loop's thread writes each request once in each encoding some sink wants
//! ([`Encodings`]: JSON, and the binary layout of [`mluas_protocol::binary`]) and hands the bytes
//! to every sink itself, with no task between; a sink never blocks (what it cannot send now it
//! drops, and the failsafe re-sends). Every transport reads the answers it hears with
//! [`read_answer`], in either encoding.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use arc_swap::ArcSwap;
use mluas_protocol::binary;
use mluas_protocol::streams::{ControlCommand, ControlRequest, MAX_CONTROLLER_NAME};

use crate::problem::{ApiError, parse_json};

/// The encodings of a request a transport's controllers read now.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Encodings {
    /// The [`ControlRequest`]'s JSON.
    pub json: bool,
    /// Its binary layout ([`mluas_protocol::binary`]).
    pub binary: bool,
}

impl std::ops::BitOr for Encodings {
    type Output = Self;
    fn bitor(self, o: Self) -> Self {
        Self { json: self.json || o.json, binary: self.binary || o.binary }
    }
}

/// One request in the encodings the sinks wanted when it was written (an encoding no sink wanted
/// is empty).
#[derive(Debug, Clone, Copy)]
pub struct Payloads<'a> {
    /// Its JSON.
    pub json: &'a [u8],
    /// Its binary layout.
    pub binary: &'a [u8],
}

/// One transport's way to send a request: called on the loop's thread. It must not block: a
/// request it cannot send at once is dropped (and counted by the transport), and the failsafe
/// re-sends it a timeout later.
pub trait RequestSink: Send + Sync {
    /// The encodings its controllers read now (asked just before each [`RequestSink::send`]).
    fn wants(&self) -> Encodings;
    /// Sends one request to this transport's controllers, each in its encoding (an empty payload,
    /// one that was not wanted when the request was written, is not sent: the failsafe re-sends).
    fn send(&self, request: &Payloads<'_>);
}

/// The transports attached now (each for as long as its [`Attached`] guard lives).
#[derive(Default)]
pub struct Transports {
    sinks: ArcSwap<Vec<(u64, Arc<dyn RequestSink>)>>,
    next: AtomicU64,
}

impl Transports {
    /// How many transports are attached now.
    pub fn count(&self) -> usize {
        self.sinks.load().len()
    }

    /// Attaches `sink` until the guard is dropped (a transport's task holds it: a restarted task
    /// attaches afresh, a stopped one is gone).
    pub fn attach(self: &Arc<Self>, sink: impl RequestSink + 'static) -> Attached {
        let sink: Arc<dyn RequestSink> = Arc::new(sink);
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        self.sinks.rcu(|v| {
            let mut v = Vec::clone(v);
            v.push((id, sink.clone()));
            v
        });
        Attached { transports: self.clone(), id }
    }

    /// Writes `request` in each encoding some sink wants, into `buffers`, and hands it to every
    /// sink attached.
    pub(super) fn send(&self, request: &ControlRequest, buffers: &mut Buffers) {
        let sinks = self.sinks.load();
        let want = sinks.iter().fold(Encodings::default(), |w, (_, sink)| w | sink.wants());
        buffers.json.clear();
        buffers.binary.clear();
        if want.json {
            // Serialising plain numbers and strings into a Vec cannot fail.
            let _ = serde_json::to_writer(&mut buffers.json, request);
        }
        if want.binary {
            binary::write_request(request, &mut buffers.binary);
        }
        let payloads = Payloads { json: &buffers.json, binary: &buffers.binary };
        for (_, sink) in sinks.iter() {
            sink.send(&payloads);
        }
    }
}

/// Where the requests are written (allocated once, reused).
#[derive(Default)]
pub(super) struct Buffers {
    json: Vec<u8>,
    binary: Vec<u8>,
}

/// A transport's attachment: dropping it detaches the transport.
pub struct Attached {
    transports: Arc<Transports>,
    id: u64,
}

impl Drop for Attached {
    fn drop(&mut self) {
        self.transports.sinks.rcu(|v| v.iter().filter(|(id, _)| *id != self.id).cloned().collect::<Vec<_>>());
    }
}

/// An answer's payload, as any transport hears it: a [`ControlCommand`] in its binary layout (it
/// begins with [`binary::MAGIC`]) or its JSON, read strictly, with a controller name of at most
/// [`MAX_CONTROLLER_NAME`] bytes.
pub fn read_answer(payload: &[u8]) -> Result<ControlCommand, ApiError> {
    let cmd: ControlCommand = if binary::is_binary(payload) {
        binary::read_command(payload).map_err(|e| ApiError::invalid(e.field, e.rule))?
    } else {
        parse_json(payload)?
    };
    if cmd.controller.as_ref().is_some_and(|c| c.len() > MAX_CONTROLLER_NAME) {
        return Err(ApiError::invalid("controller", format!("must be at most {MAX_CONTROLLER_NAME} bytes")));
    }
    Ok(cmd)
}

/// A transport of the tests' own: each request, read back from both encodings (which must agree),
/// into a channel.
#[cfg(test)]
struct ChannelSink(std::sync::Mutex<std::sync::mpsc::Sender<ControlRequest>>);

#[cfg(test)]
impl RequestSink for ChannelSink {
    fn wants(&self) -> Encodings {
        Encodings { json: true, binary: true }
    }
    fn send(&self, request: &Payloads<'_>) {
        let r: ControlRequest = serde_json::from_slice(request.json).expect("a request's JSON");
        assert_eq!(
            binary::read_request(request.binary).as_ref(),
            Ok(&r),
            "the binary request is the JSON one"
        );
        let _ = self.0.lock().unwrap().send(r);
    }
}

/// A link whose requests arrive, read back, on the receiver.
#[cfg(test)]
pub(crate) fn channel_link(
    timeout: std::time::Duration,
) -> (super::LockstepLink, std::sync::mpsc::Receiver<ControlRequest>) {
    let (tx, rx) = std::sync::mpsc::channel();
    let transports = Arc::new(Transports::default());
    transports
        .sinks
        .store(Arc::new(vec![(0, Arc::new(ChannelSink(std::sync::Mutex::new(tx))) as Arc<dyn RequestSink>)]));
    (super::LockstepLink { transports, timeout, spin: std::time::Duration::ZERO }, rx)
}
