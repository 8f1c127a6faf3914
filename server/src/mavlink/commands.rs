//! What a ground station sends, and what it does to the chain. The four MAVs are one rigid system,
//! so a command addressed to any of them acts on the whole chain, and the addressed vehicle acks it
//! (target system 0: all four ack).
//!
//! | command | effect |
//! |---|---|
//! | `COMPONENT_ARM_DISARM` (400) | arm: resume a paused run; disarm: pause it (the chain holds; it cannot drop out of the sky) |
//! | `DO_SET_MODE` (176), custom mode | `AUTO` (3): resume; `BRAKE` (17) or `LOITER` (5): pause; others DENIED |
//! | `NAV_TAKEOFF` (22) | param 7: the cruise altitude A_z above home, m (a mission re-plan) |
//! | `DO_CHANGE_SPEED` (178) | param 2: the cruise speed v_h, m/s |
//! | `DO_REPOSITION` (192) | lat/lon (and alt above home): the object location x_o (along the heading), z_o |
//! | `REQUEST_MESSAGE` (512) | sends the message once (AUTOPILOT_VERSION, HOME_POSITION, any telemetry) |
//! | `REQUEST_AUTOPILOT_CAPABILITIES` (520) | sends AUTOPILOT_VERSION |
//! | `SET_MESSAGE_INTERVAL` (511) | param 1 message id, param 2 interval µs (−1 stop, 0 default) |
//! | `GET_HOME_POSITION` (410) | sends HOME_POSITION |
//! | anything else | UNSUPPORTED |
//!
//! `SETUP_SIGNING` (message 256) sets the interface's signing key ([`super::signing`]). MAVFTP
//! (`FILE_TRANSFER_PROTOCOL`) is not served: every request gets a NAK, UnknownCommand.
//!
//! A mission change is validated exactly as `POST /api/v1/mission`: an invalid value is DENIED, a
//! change not possible now (during the swoop) TEMPORARILY_REJECTED.

use std::time::Duration;

use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MAVLinkMessageRaw, Message};
use mluas_protocol::{MissionRequest, ObjectLocation};

use super::{DEFAULT_RATES, Link, params};
use crate::realtime::{Command, Handle, Refusal, RequestError};

/// MAV_RESULT values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Ack {
    /// Done.
    Accepted = 0,
    /// Not now.
    TemporarilyRejected = 1,
    /// Invalid parameters.
    Denied = 2,
    /// Not supported.
    Unsupported = 3,
    /// Failed.
    Failed = 4,
}

/// A command as read from a COMMAND_LONG or COMMAND_INT payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawCommand {
    /// The command id (any u16: ids the dialect does not know are kept).
    pub id: u16,
    /// Parameters 1–7 (for COMMAND_INT, 5 and 6 are lat/lon·1e7 as f64 and 7 is z).
    pub params: [f64; 7],
    /// Target system.
    pub target_system: u8,
    /// Target component.
    pub target_component: u8,
}

fn f32_at(p: &[u8], i: usize) -> f64 {
    f64::from(f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]))
}

fn i32_at(p: &[u8], i: usize) -> f64 {
    f64::from(i32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]))
}

/// Reads a COMMAND_LONG (76) or COMMAND_INT (75) payload (MAVLink 2 truncation undone).
pub fn read_command(msg_id: u32, payload: &[u8]) -> Option<RawCommand> {
    let mut p = [0u8; 40];
    let n = payload.len().min(p.len());
    p[..n].copy_from_slice(&payload[..n]);
    let id = u16::from_le_bytes([p[28], p[29]]);
    let (target_system, target_component) = (p[30], p[31]);
    let params = match msg_id {
        76 => core::array::from_fn(|k| f32_at(&p, 4 * k)),
        75 => {
            let mut q = [0.0; 7];
            for (k, v) in q.iter_mut().enumerate().take(4) {
                *v = f32_at(&p, 4 * k);
            }
            q[4] = i32_at(&p, 16);
            q[5] = i32_at(&p, 20);
            q[6] = f32_at(&p, 24);
            q
        }
        _ => return None,
    };
    Some(RawCommand { id, params, target_system, target_component })
}

/// Handles one received frame.
pub async fn handle_frame(link: &Link, handle: &Handle, raw: &MAVLinkMessageRaw) {
    let msg_id = raw.message_id();
    if msg_id == 75 || msg_id == 76 {
        if let Some(cmd) = read_command(msg_id, raw.payload()) {
            command(link, handle, &cmd, raw.system_id() as u8, raw.component_id()).await;
        }
        return;
    }
    let Ok(mut msg) = apm::MavMessage::parse(raw.version(), msg_id, raw.payload()) else { return };
    let from = (raw.system_id() as u8, raw.component_id());
    // The deprecated MISSION_REQUEST is answered as its INT form.
    #[allow(deprecated)]
    if let apm::MavMessage::MISSION_REQUEST(r) = &msg {
        msg = apm::MavMessage::MISSION_REQUEST_INT(apm::MISSION_REQUEST_INT_DATA {
            seq: r.seq,
            target_system: r.target_system,
            target_component: r.target_component,
            mission_type: r.mission_type,
        });
    }
    if let Some(target) = msg.target_system_id() {
        let to = link.vehicle(target);
        if let Some(i) = to
            && super::mission::handle(link, handle, i, from, &msg).await
        {
            return;
        }
    }
    match msg {
        // The key for the whole interface (see `signing` for who may set it).
        apm::MavMessage::SETUP_SIGNING(k) if !targets(link, k.target_system).is_empty() => {
            link.signing.set_key(Some(k.secret_key));
            tracing::info!(from = ?from, enabled = link.signing.enabled(), "mavlink: SETUP_SIGNING");
        }
        apm::MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as i64);
            let reply = apm::MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
                tc1: now,
                ts1: t.ts1,
                target_system: raw.system_id() as u8,
                target_component: raw.component_id(),
            });
            for i in targets(link, t.target_system) {
                link.send(i, &reply);
            }
        }
        // MAVFTP is not served: every request is refused at once, so that MAVProxy's parameter
        // download falls back to the parameter protocol instead of timing out.
        // (Target 0: each of the four refuses, as four SITL instances would.)
        apm::MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
            for i in targets(link, f.target_system) {
                link.send(i, &ftp_nak(&f, from));
            }
        }
        // MAVProxy still sends the legacy request.
        #[allow(deprecated)]
        apm::MavMessage::REQUEST_DATA_STREAM(r) if !targets(link, r.target_system).is_empty() => {
            // Legacy: one rate for every stream (0 or stop: back to the defaults).
            for (id, hz) in DEFAULT_RATES {
                let rate = if r.start_stop == 0 || r.req_message_rate == 0 {
                    hz
                } else {
                    f64::from(r.req_message_rate)
                };
                if id != 0 {
                    link.set_interval(id, Some(Duration::from_secs_f64(1.0 / rate)));
                }
            }
        }
        apm::MavMessage::PARAM_REQUEST_LIST(r) => {
            let st = handle.snapshot().to_state();
            for i in targets(link, r.target_system) {
                for k in 0..params::PARAMS.len() {
                    link.send(i, &param_value(k, &st));
                }
            }
        }
        apm::MavMessage::PARAM_REQUEST_READ(r) => {
            let k = if r.param_index >= 0 { Some(r.param_index as usize) } else { param_name(&r.param_id) };
            if let Some(k) = k.filter(|&k| k < params::PARAMS.len()) {
                let st = handle.snapshot().to_state();
                for i in targets(link, r.target_system) {
                    link.send(i, &param_value(k, &st));
                }
            }
        }
        apm::MavMessage::PARAM_SET(r) => {
            let vehicles = targets(link, r.target_system);
            let Some(k) = param_name(&r.param_id) else { return };
            if vehicles.is_empty() {
                return;
            }
            let refusal = params::set(handle, k, f64::from(r.param_value)).await.err();
            let st = handle.snapshot().to_state();
            for i in vehicles {
                // The value now in force: the new one, or the old one if the set was refused.
                link.send(i, &param_value(k, &st));
                if let Some(rule) = &refusal {
                    link.send_text(i, apm::MavSeverity::MAV_SEVERITY_ERROR, rule);
                }
            }
        }
        _ => {}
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

fn param_name(id: &::mavlink::types::CharArray<16>) -> Option<usize> {
    params::find(id.to_str().ok()?.trim_end_matches('\0'))
}

fn param_value(k: usize, s: &mluas_protocol::state::State) -> apm::MavMessage {
    apm::MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value: params::value(k, s) as f32,
        param_count: params::PARAMS.len() as u16,
        param_index: k as u16,
        param_id: params::PARAMS[k].name.into(),
        param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// The vehicles a message with `target` addresses (0: all four).
fn targets(link: &Link, target: u8) -> Vec<usize> {
    if target == 0 { (0..4).collect() } else { link.vehicle(target).into_iter().collect() }
}

async fn command(link: &Link, handle: &Handle, cmd: &RawCommand, from_sys: u8, from_comp: u8) {
    let vehicles = targets(link, cmd.target_system);
    if vehicles.is_empty() || !(cmd.target_component == 0 || cmd.target_component == 1) {
        return; // not addressed to us
    }
    let (result, reply) = execute(link, handle, cmd).await;
    for &i in &vehicles {
        let mut payload = [0u8; 10];
        payload[..2].copy_from_slice(&cmd.id.to_le_bytes());
        payload[2] = result as u8;
        payload[8] = from_sys;
        payload[9] = from_comp;
        link.send_raw(i, 77, &payload);
        if let Some(msg) = &reply {
            link.send(i, msg);
        }
    }
}

fn refused(e: RequestError) -> Ack {
    match e {
        RequestError::Refused(Refusal::Invalid { .. }) => Ack::Denied,
        RequestError::Refused(Refusal::Conflict { .. }) | RequestError::QueueFull => Ack::TemporarilyRejected,
        RequestError::Stopped => Ack::Failed,
    }
}

async fn mission(handle: &Handle, req: MissionRequest) -> Ack {
    match handle.request(|r| Command::Mission(req, r)).await {
        Ok(_) => Ack::Accepted,
        Err(e) => refused(e),
    }
}

async fn pause_or_resume(handle: &Handle, resume: bool) -> Ack {
    let r = if resume { handle.request(Command::Resume).await } else { handle.request(Command::Pause).await };
    match r {
        Ok(_) => Ack::Accepted,
        // Already in the asked-for state: nothing to do, done.
        Err(RequestError::Refused(Refusal::Conflict { rule, .. })) if rule.contains("already") => {
            Ack::Accepted
        }
        Err(e) => refused(e),
    }
}

/// The AUTOPILOT_VERSION of every vehicle.
pub fn autopilot_version(sysid: u8) -> apm::MavMessage {
    use apm::MavProtocolCapability as C;
    apm::MavMessage::AUTOPILOT_VERSION(apm::AUTOPILOT_VERSION_DATA {
        // What is implemented: QGroundControl plans with MISSION_ITEM_INT only when MISSION_INT is set.
        capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        uid: 0x6d6c_7561_7300_0000 | u64::from(sysid),
        flight_sw_version: 0x0001_0000,
        ..Default::default()
    })
}

/// Runs `cmd`; the result, and a message to send after the ACK.
async fn execute(link: &Link, handle: &Handle, cmd: &RawCommand) -> (Ack, Option<apm::MavMessage>) {
    let p = &cmd.params;
    let state = || handle.snapshot().to_state();
    let sysid = link.sysid(link.vehicle(cmd.target_system).unwrap_or(0));
    match cmd.id {
        400 => (pause_or_resume(handle, p[0] >= 0.5).await, None),
        176 => match p[1] as u32 {
            super::vehicle::modes::AUTO => (pause_or_resume(handle, true).await, None),
            super::vehicle::modes::BRAKE | 5 => (pause_or_resume(handle, false).await, None),
            _ => (Ack::Denied, None),
        },
        22 => (mission(handle, MissionRequest { altitude: Some(p[6]), ..Default::default() }).await, None),
        178 => {
            (mission(handle, MissionRequest { cruise_speed: Some(p[1]), ..Default::default() }).await, None)
        }
        192 => {
            let (lat, lon) = (p[4] * 1e-7, p[5] * 1e-7);
            let x = link.home.x_of(lat, lon);
            let object = ObjectLocation { x, z: p[6] };
            (mission(handle, MissionRequest { object: Some(object), ..Default::default() }).await, None)
        }
        410 => (Ack::Accepted, Some(super::vehicle::home_position(&link.home, &state()))),
        520 => (Ack::Accepted, Some(autopilot_version(sysid))),
        512 => match p[0] as u32 {
            148 => (Ack::Accepted, Some(autopilot_version(sysid))),
            id if Link::is_telemetry(id) => {
                let s = state();
                (Ack::Accepted, link.telemetry(id, &s, link.vehicle(sysid).unwrap_or(0)).into_iter().next())
            }
            _ => (Ack::Unsupported, None),
        },
        511 => {
            let id = p[0] as u32;
            if !Link::is_telemetry(id) {
                return (Ack::Unsupported, None);
            }
            let interval = match p[1] {
                v if v < 0.0 => None,
                0.0 => DEFAULT_RATES
                    .iter()
                    .find(|(m, _)| *m == id)
                    .map(|&(_, hz)| Duration::from_secs_f64(1.0 / hz)),
                v if v.is_finite() && v >= 1000.0 => Some(Duration::from_secs_f64(v * 1e-6)),
                _ => return (Ack::Denied, None),
            };
            link.set_interval(id, interval);
            (Ack::Accepted, None)
        }
        _ => (Ack::Unsupported, None),
    }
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

    #[test]
    fn commands_are_read_from_raw_payloads_even_with_unknown_ids() {
        let mut p = [0u8; 33];
        p[..4].copy_from_slice(&1.0f32.to_le_bytes());
        p[24..28].copy_from_slice(&7.5f32.to_le_bytes());
        p[28..30].copy_from_slice(&65000u16.to_le_bytes());
        p[30] = 3;
        p[31] = 1;
        // MAVLink 2 truncates trailing zeros: the reader restores them.
        let c = read_command(76, &p[..32]).unwrap();
        assert_eq!((c.id, c.target_system, c.target_component), (65000, 3, 1));
        assert_eq!((c.params[0], c.params[6]), (1.0, 7.5));
        let mut q = [0u8; 35];
        q[16..20].copy_from_slice(&473977420i32.to_le_bytes());
        q[28..30].copy_from_slice(&192u16.to_le_bytes());
        let c = read_command(75, &q).unwrap();
        assert_eq!((c.id, c.params[4]), (192, 473977420.0));
        assert!(read_command(0, &q).is_none());
    }

    #[test]
    fn frames_carry_the_crc_the_dialect_expects() {
        let msg = apm::MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default());
        let bytes = super::super::encode(
            ::mavlink::MavHeader { system_id: 2, component_id: 1, sequence: 9 },
            &msg,
            false,
        );
        let mut r = ::mavlink::MavlinkReader::new(&bytes[..]);
        let (h, m) = r.read_any_message::<apm::MavMessage>().unwrap();
        assert_eq!((h.system_id, h.component_id, h.sequence), (2, 1, 9));
        assert_eq!(m, msg);
    }
}
