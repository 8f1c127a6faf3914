//! MAVLink 2 message signing (optional), as QGroundControl and MAVProxy do it: the 32-byte secret
//! key is SHA-256 of a passphrase, and every frame carries link id, a 48-bit timestamp (10 µs units
//! since 2015-01-01) and the first 48 bits of SHA-256(key ‖ frame ‖ link id ‖ timestamp)
//! (mavlink.io, "Message signing"). The crate's [`SigningData`] computes and checks signatures and
//! keeps the per-stream timestamps that stop replays; this module owns the policy:
//!
//! - **Off** (no passphrase): every valid frame is accepted, signed or not, and nothing is signed.
//! - **On**: every frame we send is signed; a received frame that is MAVLink 1, unsigned, wrongly
//!   signed or replayed is dropped and counted (`mluas_mavlink_unsigned_rejected_total`,
//!   `mluas_mavlink_bad_signature_total`), and its sender gets no reply.
//! - `SETUP_SIGNING` (256) to one of our vehicles sets the key for the whole interface (an all-zero
//!   key turns signing off). While signing is on it is accepted only when itself correctly signed,
//!   since unsigned frames are dropped first; while it is off anyone may turn it on, as on a vehicle
//!   whose key was never set.

use std::sync::RwLock;

use ::mavlink::consts::{MAX_FRAME_SIZE, v2::SIGNATURE_SIZE};
use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, SigningConfig, SigningData};
use sha2::Digest;

use super::Vehicles;

/// The link id we sign our frames with.
const LINK_ID: u8 = 0;

/// Whether a received frame may be handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signing off, or a good signature.
    Accept,
    /// Signing on and the frame is MAVLink 1 or unsigned.
    Unsigned,
    /// Signing on and the signature is wrong or its timestamp not newer than the stream's last.
    BadSignature,
}

/// The signing state of the interface.
#[derive(Default)]
pub struct Signing {
    data: RwLock<Option<SigningData>>,
}

/// The secret key of a passphrase: SHA-256 of its UTF-8 bytes (QGroundControl, MAVProxy).
pub fn key_from_passphrase(passphrase: &str) -> [u8; 32] {
    sha2::Sha256::digest(passphrase.as_bytes()).into()
}

impl Signing {
    /// Signing with `key`, or off.
    pub fn new(key: Option<[u8; 32]>) -> Self {
        let s = Self::default();
        s.set_key(key);
        s
    }

    /// Sets the key (`None` or all zeros: signing off).
    pub fn set_key(&self, key: Option<[u8; 32]>) {
        let data = key
            .filter(|k| k.iter().any(|&b| b != 0))
            .map(|k| SigningData::from_config(SigningConfig::new(k, LINK_ID, true, false)));
        *self.data.write().unwrap_or_else(std::sync::PoisonError::into_inner) = data;
    }

    /// Whether signing is on.
    pub fn enabled(&self) -> bool {
        self.data.read().unwrap_or_else(std::sync::PoisonError::into_inner).is_some()
    }

    /// Checks a received frame against the policy.
    pub fn check(&self, raw: &MAVLinkMessageRaw) -> Verdict {
        let guard = self.data.read().unwrap_or_else(std::sync::PoisonError::into_inner);
        let Some(data) = guard.as_ref() else { return Verdict::Accept };
        match raw {
            MAVLinkMessageRaw::V1(_) => Verdict::Unsigned,
            MAVLinkMessageRaw::V2(f)
                if f.incompatibility_flags() & ::mavlink::consts::v2::IFLAG_SIGNED == 0 =>
            {
                Verdict::Unsigned
            }
            MAVLinkMessageRaw::V2(f) if data.verify_signature(f) => Verdict::Accept,
            MAVLinkMessageRaw::V2(_) => Verdict::BadSignature,
        }
    }

    /// Signs `frame` (a MAVLink 2 frame built with [`super::frame`]`(.., signed = true)`, its
    /// signature bytes still zero) in place. Without a key the frame is left as it is.
    pub fn sign(&self, frame: &mut [u8]) {
        let guard = self.data.read().unwrap_or_else(std::sync::PoisonError::into_inner);
        let Some(data) = guard.as_ref() else { return };
        let mut buf = [0u8; MAX_FRAME_SIZE];
        buf[..frame.len()].copy_from_slice(frame);
        let mut raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
        data.sign_message(&mut raw);
        let n = frame.len();
        frame[n - SIGNATURE_SIZE..].copy_from_slice(&raw.raw_bytes()[n - SIGNATURE_SIZE..n]);
    }
}

/// SETUP_SIGNING from `from` to one of our vehicles: the key for the whole interface (see the
/// module documentation for who may set it).
pub fn setup(v: &Vehicles, k: &apm::SETUP_SIGNING_DATA, from: (u8, u8)) {
    if v.link.targets(k.target_system).is_empty() {
        return;
    }
    v.link.signing.set_key(Some(k.secret_key));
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
        assert_eq!(receiver.check(&frame), Verdict::Accept);
        assert_eq!(receiver.check(&frame), Verdict::BadSignature, "a replay is refused");
        let other = Signing::new(Some(key_from_passphrase("dive")));
        assert_eq!(other.check(&heartbeat(&ours)), Verdict::BadSignature);
        assert_eq!(receiver.check(&heartbeat(&Signing::new(None))), Verdict::Unsigned);
        assert_eq!(Signing::new(None).check(&frame), Verdict::Accept);
        assert!(!Signing::new(Some([0; 32])).enabled(), "an all-zero key is signing off");
    }
}
