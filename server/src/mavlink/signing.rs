//! MAVLink 2 message signing, as QGroundControl and MAVProxy do it: the 32-byte secret key is
//! SHA-256 of a passphrase, and every frame carries link id, a 48-bit timestamp (10 µs units since
//! 2015-01-01) and the first 48 bits of SHA-256(key ‖ frame ‖ link id ‖ timestamp) (mavlink.io,
//! "Message signing"). The crate's `MAVLinkV2MessageRaw::calculate_signature` computes the
//! signature; this module keeps the timestamps and owns the policy:
//!
//! - **Off** (no key): nothing is signed, and every valid frame is [`Verdict::Unsigned`].
//! - **On**: every frame sent is signed, with a timestamp that never goes back: at least the
//!   current time (so after a restart no frame of ours can be replayed), at least one more than the
//!   last, at least the `initial_timestamp` of the SETUP_SIGNING that set the key. A received frame
//!   is [`Verdict::Signed`] when its signature is right and its timestamp is newer than the last of
//!   its stream (link id, system, component), not more than a minute older than now for a new
//!   stream, and not more than a minute in the future (a far-future timestamp is refused, not let
//!   advance the replay clock). What to do with an unsigned frame is the access model's call
//!   ([`super::super::access`]).
//!
//! The streams remembered are bounded ([`MAX_STREAMS`]; the one heard from longest ago is forgotten).

use std::collections::HashMap;
use std::sync::{Mutex, PoisonError};
use std::time::SystemTime;

use ::mavlink::consts::MAX_FRAME_SIZE;
use ::mavlink::consts::v2::{IFLAG_SIGNED, SIGNATURE_SIZE, SIGNATURE_VALUE_SIZE};
use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw};
use sha2::Digest;

use super::{Asker, Vehicles};

/// The link id we sign our frames with.
const LINK_ID: u8 = 0;
/// A minute, in signing-timestamp units (10 µs).
const MINUTE: u64 = 60 * 100_000;
/// Streams whose last timestamp is remembered.
pub const MAX_STREAMS: usize = 1024;

/// What signing says of a received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Correctly signed with our key, and new.
    Signed,
    /// MAVLink 1, or MAVLink 2 without a signature.
    Unsigned,
    /// Signed, but with another key, replayed, too old or from the future. (With signing off, a
    /// signed frame is not checked: [`Verdict::Unsigned`].)
    BadSignature,
}

struct State {
    key: [u8; 32],
    /// The next timestamp we sign with (at least).
    next: u64,
    /// The last timestamp of each stream (link id, system, component), and when it was heard.
    streams: HashMap<(u8, u32, u8), (u64, u64)>,
}

/// The signing state of the interface.
#[derive(Default)]
pub struct Signing {
    state: Mutex<Option<State>>,
}

/// The secret key of a passphrase: SHA-256 of its UTF-8 bytes (QGroundControl, MAVProxy).
pub fn key_from_passphrase(passphrase: &str) -> [u8; 32] {
    sha2::Sha256::digest(passphrase.as_bytes()).into()
}

/// Now, in signing-timestamp units: 10 µs since 2015-01-01 00:00 UTC.
fn now() -> u64 {
    let us = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_micros());
    u64::try_from(us.saturating_sub(1_420_070_400_000_000) / 10).unwrap_or(u64::MAX)
}

impl Signing {
    /// Signing with `key`, or off.
    pub fn new(key: Option<[u8; 32]>) -> Self {
        let s = Self::default();
        s.set_key(key, 0);
        s
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Option<State>> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Sets the key (`None` or all zeros: signing off); our timestamps start at
    /// max(now, `initial_timestamp`).
    pub fn set_key(&self, key: Option<[u8; 32]>, initial_timestamp: u64) {
        *self.lock() = key.filter(|k| k.iter().any(|&b| b != 0)).map(|key| State {
            key,
            next: now().max(initial_timestamp),
            streams: HashMap::new(),
        });
    }

    /// Whether signing is on.
    pub fn enabled(&self) -> bool {
        self.lock().is_some()
    }

    /// Checks a received frame.
    pub fn check(&self, raw: &MAVLinkMessageRaw) -> Verdict {
        let mut guard = self.lock();
        let MAVLinkMessageRaw::V2(f) = raw else { return Verdict::Unsigned };
        if f.incompatibility_flags() & IFLAG_SIGNED == 0 {
            return Verdict::Unsigned;
        }
        let Some(state) = guard.as_mut() else { return Verdict::Unsigned };
        let (ts, t) = (f.signature_timestamp(), now());
        let stream = (f.signature_link_id(), f.system_id(), f.component_id());
        let fresh = match state.streams.get(&stream) {
            Some(&(last, _)) => ts > last,
            None => ts + MINUTE >= t,
        };
        if !fresh || ts > t + MINUTE {
            return Verdict::BadSignature;
        }
        let mut signature = [0u8; SIGNATURE_VALUE_SIZE];
        f.calculate_signature(&state.key, &mut signature);
        if signature != f.signature_value() {
            return Verdict::BadSignature;
        }
        if state.streams.len() >= MAX_STREAMS && !state.streams.contains_key(&stream) {
            let oldest = state.streams.iter().min_by_key(|(_, (_, heard))| *heard).map(|(k, _)| *k);
            if let Some(k) = oldest {
                state.streams.remove(&k);
            }
        }
        state.streams.insert(stream, (ts, t));
        Verdict::Signed
    }

    /// Signs `frame` (a MAVLink 2 frame built with [`super::link::frame`]`(.., signed = true)`, its
    /// signature bytes still zero) in place. Without a key the frame is left as it is.
    pub fn sign(&self, frame: &mut [u8]) {
        let mut guard = self.lock();
        let Some(state) = guard.as_mut() else { return };
        let ts = state.next.max(now());
        state.next = ts + 1;
        let mut buf = [0u8; MAX_FRAME_SIZE];
        buf[..frame.len()].copy_from_slice(frame);
        let mut raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
        *raw.signature_link_id_mut() = LINK_ID;
        raw.signature_timestamp_bytes_mut().copy_from_slice(&ts.to_le_bytes()[..6]);
        let mut signature = [0u8; SIGNATURE_VALUE_SIZE];
        raw.calculate_signature(&state.key, &mut signature);
        raw.signature_value_mut().copy_from_slice(&signature);
        let n = frame.len();
        frame[n - SIGNATURE_SIZE..].copy_from_slice(&raw.raw_bytes()[n - SIGNATURE_SIZE..n]);
    }
}

/// SETUP_SIGNING from `from` to one of our vehicles: the key for the whole interface, our
/// timestamps from its `initial_timestamp` on. Who may send it is the access model's call (it is a
/// change: signed with the key in force once there is one). Protected access cannot turn signing off.
pub fn setup(v: &Vehicles, asker: &Asker, k: &apm::SETUP_SIGNING_DATA, from: (u8, u8)) {
    let vehicles = v.link.targets(k.target_system);
    if vehicles.is_empty() {
        return;
    }
    if v.link.protected && k.secret_key.iter().all(|&b| b == 0) {
        for i in vehicles {
            let text = "signing cannot be turned off: the server's access is protected";
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_WARNING, text);
        }
        return;
    }
    v.link.signing.set_key(Some(k.secret_key), k.initial_timestamp);
    tracing::info!(from = ?from, enabled = v.link.signing.enabled(), "mavlink: SETUP_SIGNING");
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::MavHeader;
    use ::mavlink::dialects::ardupilotmega as apm;

    fn heartbeat(signing: &Signing) -> MAVLinkMessageRaw {
        let h = MavHeader { system_id: 1, component_id: 1, sequence: 0 };
        let msg = apm::MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default());
        let mut bytes = super::super::link::encode(h, &msg, signing.enabled());
        signing.sign(&mut bytes);
        ::mavlink::MavlinkReader::new(&bytes[..]).read_any_raw_message::<apm::MavMessage>().unwrap()
    }

    fn timestamp(raw: &MAVLinkMessageRaw) -> u64 {
        let MAVLinkMessageRaw::V2(f) = raw else { unreachable!() };
        f.signature_timestamp()
    }

    #[test]
    fn the_passphrase_key_is_sha256() {
        // SHA-256("") (FIPS 180-2 test vector), as MAVProxy's `signing setup` hashes it.
        assert_eq!(key_from_passphrase("")[..4], [0xe3, 0xb0, 0xc4, 0x42]);
    }

    #[test]
    fn a_signed_frame_passes_with_its_key_and_fails_with_another_or_replayed() {
        let ours = Signing::new(Some(key_from_passphrase("swoop")));
        let frame = heartbeat(&ours);
        let receiver = Signing::new(Some(key_from_passphrase("swoop")));
        assert_eq!(receiver.check(&frame), Verdict::Signed);
        assert_eq!(receiver.check(&frame), Verdict::BadSignature, "a replay is refused");
        let other = Signing::new(Some(key_from_passphrase("dive")));
        assert_eq!(other.check(&heartbeat(&ours)), Verdict::BadSignature);
        assert_eq!(receiver.check(&heartbeat(&Signing::new(None))), Verdict::Unsigned);
        assert_eq!(Signing::new(None).check(&frame), Verdict::Unsigned, "signing off: not checked");
        assert!(!Signing::new(Some([0; 32])).enabled(), "an all-zero key is signing off");
    }

    #[test]
    fn timestamps_start_now_honour_the_initial_one_and_the_future_is_refused() {
        let t = now();
        let ours = Signing::new(Some([7; 32]));
        let a = timestamp(&heartbeat(&ours));
        assert!(a >= t && a < t + 100_000, "starts at the current time, not 0: a restart replays nothing");
        let b = timestamp(&heartbeat(&ours));
        assert!(b > a, "strictly increasing");
        let ahead = t + 30 * 100_000;
        ours.set_key(Some([7; 32]), ahead);
        assert!(timestamp(&heartbeat(&ours)) >= ahead, "SETUP_SIGNING's initial timestamp is honoured");
        // A frame signed 2 minutes ahead is refused and does not move its stream on: a frame of
        // now still passes after it; one 30 s ahead passes too.
        let receiver = Signing::new(Some([7; 32]));
        let at = |ts: u64| {
            let s = Signing::new(None);
            s.set_key(Some([7; 32]), ts);
            heartbeat(&s)
        };
        // (Explicit timestamps a little ahead: two frames stamped "now" may share a 10 µs tick.)
        assert_eq!(receiver.check(&at(t + 1_000)), Verdict::Signed);
        assert_eq!(receiver.check(&at(t + 2 * MINUTE)), Verdict::BadSignature, "from the future");
        assert_eq!(
            receiver.check(&at(t + 2_000)),
            Verdict::Signed,
            "the refused one did not advance the stream"
        );
        assert_eq!(
            receiver.check(&at(t + MINUTE / 2)),
            Verdict::Signed,
            "30 s ahead: clocks differ that much"
        );
    }
}
