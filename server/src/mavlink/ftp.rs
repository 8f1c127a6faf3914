//! MAVFTP is not served: every `FILE_TRANSFER_PROTOCOL` request gets a NAK (UnknownCommand) from
//! each vehicle addressed (target 0: each of the four, as four SITL instances would), so that
//! MAVProxy's parameter download falls back to the parameter protocol at once instead of timing out.

use ::mavlink::dialects::ardupilotmega as apm;

use super::{Asker, Vehicles};

/// Answers an FTP request from `from` (system, component).
pub fn refuse(v: &Vehicles, asker: &Asker, request: &apm::FILE_TRANSFER_PROTOCOL_DATA, from: (u8, u8)) {
    for i in v.link.targets(request.target_system) {
        v.reply(asker, i, &ftp_nak(request, from));
    }
}

/// MAVFTP's NAK opcode.
const FTP_NAK: u8 = 129;
/// MAVFTP's error code for a command the server does not know.
const FTP_ERR_UNKNOWN_COMMAND: u8 = 7;

/// The MAVFTP NAK (UnknownCommand) answering `request` from `to` (system, component): the reply
/// header echoes the session and the request's opcode, with the next sequence number.
fn ftp_nak(request: &apm::FILE_TRANSFER_PROTOCOL_DATA, to: (u8, u8)) -> apm::MavMessage {
    let q = &request.payload;
    let mut payload = [0u8; 251];
    let seq = u16::from_le_bytes([q[0], q[1]]).wrapping_add(1);
    payload[..2].copy_from_slice(&seq.to_le_bytes());
    payload[2] = q[2]; // session
    payload[3] = FTP_NAK;
    payload[4] = 1; // size: the error code
    payload[5] = q[3]; // req_opcode
    payload[12] = FTP_ERR_UNKNOWN_COMMAND;
    apm::MavMessage::FILE_TRANSFER_PROTOCOL(apm::FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: to.0,
        target_component: to.1,
        payload,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ftp_request_is_answered_by_a_nak_echoing_its_session_and_opcode() {
        let mut payload = [0u8; 251];
        payload[..6].copy_from_slice(&[0xff, 0xff, 9, 4, 16, 0]); // seq 65535, session 9, OpenFileRO
        let req = apm::FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 3,
            target_component: 1,
            payload,
        };
        let apm::MavMessage::FILE_TRANSFER_PROTOCOL(r) = ftp_nak(&req, (255, 230)) else { panic!("not FTP") };
        assert_eq!((r.target_system, r.target_component), (255, 230));
        assert_eq!(&r.payload[..6], &[0, 0, 9, FTP_NAK, 1, 4], "seq wraps to 0, size 1, req_opcode 4");
        assert_eq!(r.payload[12], FTP_ERR_UNKNOWN_COMMAND);
    }
}
