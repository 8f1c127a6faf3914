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
//! A mission change is validated exactly as `POST /api/v1/mission`: an invalid value is DENIED, a
//! change not possible now (during the swoop) TEMPORARILY_REJECTED.

use ::mavlink::MessageData;
use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::{MissionRequest, ObjectLocation};

use super::telemetry::{is_telemetry, requested_interval};
use super::{Asker, Vehicles};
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

/// `v` as a whole number of type `T`, if it is one (a command parameter that names a message id
/// or a mode; 3.5, NaN and 1e30 are not).
pub fn whole<T: TryFrom<i64>>(v: f64) -> Option<T> {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 { T::try_from(v as i64).ok() } else { None }
}

fn f32_at(p: &[u8], i: usize) -> f64 {
    f64::from(f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]))
}

fn i32_at(p: &[u8], i: usize) -> f64 {
    f64::from(i32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]))
}

/// Reads a COMMAND_LONG or COMMAND_INT payload (MAVLink 2 truncation undone).
pub fn read_command(msg_id: u32, payload: &[u8]) -> Option<RawCommand> {
    let mut p = [0u8; 40];
    let n = payload.len().min(p.len());
    p[..n].copy_from_slice(&payload[..n]);
    let id = u16::from_le_bytes([p[28], p[29]]);
    let (target_system, target_component) = (p[30], p[31]);
    let params = match msg_id {
        apm::COMMAND_LONG_DATA::ID => core::array::from_fn(|k| f32_at(&p, 4 * k)),
        apm::COMMAND_INT_DATA::ID => {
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

/// Whether command `id` asks for a change (everything but asking for a message).
pub fn changes(id: u16) -> bool {
    !matches!(id, cmd::REQUEST_MESSAGE | cmd::REQUEST_CAPABILITIES | cmd::GET_HOME_POSITION)
}

/// Handles a command from `from` (system, component): runs it if it is addressed to one of ours
/// and acks it from each vehicle addressed.
pub async fn handle(v: &Vehicles, asker: &Asker, cmd: &RawCommand, from: (u8, u8)) {
    if !addressed(v, cmd) {
        return;
    }
    let (result, reply) = execute(v, cmd).await;
    answer(v, asker, cmd, from, result, reply.as_ref(), None);
}

/// Refuses a command addressed to one of ours: DENIED from each vehicle addressed, and `why` as a
/// STATUSTEXT.
pub fn refuse(v: &Vehicles, asker: &Asker, cmd: &RawCommand, from: (u8, u8), why: &str) {
    if addressed(v, cmd) {
        answer(v, asker, cmd, from, Ack::Denied, None, Some(why));
    }
}

fn addressed(v: &Vehicles, cmd: &RawCommand) -> bool {
    !v.link.targets(cmd.target_system).is_empty() && (cmd.target_component == 0 || cmd.target_component == 1)
}

/// The COMMAND_ACK of `cmd` from each vehicle addressed, then `reply`, then `text`, to the asker.
fn answer(
    v: &Vehicles,
    asker: &Asker,
    cmd: &RawCommand,
    from: (u8, u8),
    result: Ack,
    reply: Option<&apm::MavMessage>,
    text: Option<&str>,
) {
    for i in v.link.targets(cmd.target_system) {
        // Written raw: the command id is any u16, ids the dialect does not know included.
        let mut ack = [0u8; 10];
        ack[..2].copy_from_slice(&cmd.id.to_le_bytes());
        ack[2] = result as u8;
        ack[8] = from.0;
        ack[9] = from.1;
        if asker.spend(ack.len() + 12) {
            v.link.deliver_raw(i, apm::COMMAND_ACK_DATA::ID, &ack, Some(asker.key));
        }
        if let Some(msg) = reply {
            v.reply(asker, i, msg);
        }
        if let Some(t) = text {
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_WARNING, t);
        }
    }
}

fn refused(e: &RequestError) -> Ack {
    match e {
        RequestError::Refused(Refusal::Invalid { .. }) => Ack::Denied,
        RequestError::Refused(Refusal::Conflict { .. }) | RequestError::QueueFull => Ack::TemporarilyRejected,
        RequestError::Stopped => Ack::Failed,
    }
}

async fn mission(handle: &Handle, req: MissionRequest) -> Ack {
    match handle.request(|r| Command::Mission(req, r)).await {
        Ok(_) => Ack::Accepted,
        Err(e) => refused(&e),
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
        Err(e) => refused(&e),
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

/// The MAV_CMD ids handled, named through the dialect.
mod cmd {
    use super::apm::MavCmd as C;
    pub const ARM_DISARM: u16 = C::MAV_CMD_COMPONENT_ARM_DISARM as u16;
    pub const SET_MODE: u16 = C::MAV_CMD_DO_SET_MODE as u16;
    pub const TAKEOFF: u16 = C::MAV_CMD_NAV_TAKEOFF as u16;
    pub const CHANGE_SPEED: u16 = C::MAV_CMD_DO_CHANGE_SPEED as u16;
    pub const REPOSITION: u16 = C::MAV_CMD_DO_REPOSITION as u16;
    // Superseded by REQUEST_MESSAGE, still sent: MAVProxy asks for home every 2 s this way.
    #[allow(deprecated)]
    pub const GET_HOME_POSITION: u16 = C::MAV_CMD_GET_HOME_POSITION as u16;
    #[allow(deprecated)]
    pub const REQUEST_CAPABILITIES: u16 = C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES as u16;
    pub const REQUEST_MESSAGE: u16 = C::MAV_CMD_REQUEST_MESSAGE as u16;
    pub const SET_MESSAGE_INTERVAL: u16 = C::MAV_CMD_SET_MESSAGE_INTERVAL as u16;
}

/// Runs `cmd`; the result, and a message to send after the ACK.
async fn execute(v: &Vehicles, command: &RawCommand) -> (Ack, Option<apm::MavMessage>) {
    let (link, handle) = (&v.link, &v.handle);
    let p = &command.params;
    let state = || handle.snapshot().to_state();
    let vehicle = link.vehicle(command.target_system).unwrap_or(0);
    let sysid = link.sysid(vehicle);
    match command.id {
        cmd::ARM_DISARM => (pause_or_resume(handle, p[0] >= 0.5).await, None),
        cmd::SET_MODE => match whole::<u32>(p[1]).unwrap_or(u32::MAX) {
            super::vehicle::modes::AUTO => (pause_or_resume(handle, true).await, None),
            super::vehicle::modes::BRAKE | super::vehicle::modes::LOITER => {
                (pause_or_resume(handle, false).await, None)
            }
            _ => (Ack::Denied, None),
        },
        cmd::TAKEOFF => {
            (mission(handle, MissionRequest { altitude: Some(p[6]), ..Default::default() }).await, None)
        }
        cmd::CHANGE_SPEED => {
            (mission(handle, MissionRequest { cruise_speed: Some(p[1]), ..Default::default() }).await, None)
        }
        cmd::REPOSITION => {
            let (lat, lon) = (p[4] * 1e-7, p[5] * 1e-7);
            let x = v.home.x_of(lat, lon);
            let object = ObjectLocation { x, z: p[6] };
            (mission(handle, MissionRequest { object: Some(object), ..Default::default() }).await, None)
        }
        cmd::GET_HOME_POSITION => (Ack::Accepted, Some(super::vehicle::home_position(&v.home, &state()))),
        cmd::REQUEST_CAPABILITIES => (Ack::Accepted, Some(autopilot_version(sysid))),
        cmd::REQUEST_MESSAGE => match whole::<u32>(p[0]).unwrap_or(u32::MAX) {
            apm::AUTOPILOT_VERSION_DATA::ID => (Ack::Accepted, Some(autopilot_version(sysid))),
            id if is_telemetry(id) => {
                let s = state();
                (Ack::Accepted, v.telemetry.messages(&v.home, id, &s, vehicle).into_iter().next())
            }
            _ => (Ack::Unsupported, None),
        },
        cmd::SET_MESSAGE_INTERVAL => {
            let Some(id) = whole::<u32>(p[0]) else { return (Ack::Denied, None) };
            if !is_telemetry(id) {
                return (Ack::Unsupported, None);
            }
            let Ok(interval) = requested_interval(id, p[1]) else { return (Ack::Denied, None) };
            v.telemetry.set_interval(id, interval);
            (Ack::Accepted, None)
        }
        _ => (Ack::Unsupported, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_that_name_ids_must_be_whole_numbers() {
        assert_eq!(whole::<u32>(33.0), Some(33));
        for bad in [33.5, -1.0, f64::NAN, f64::INFINITY, 1e30, 4.3e9] {
            assert_eq!(whole::<u32>(bad), None, "{bad}");
        }
        assert_eq!(whole::<i16>(-5.0), Some(-5));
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
        let c = read_command(apm::COMMAND_LONG_DATA::ID, &p[..32]).unwrap();
        assert_eq!((c.id, c.target_system, c.target_component), (65000, 3, 1));
        assert_eq!((c.params[0], c.params[6]), (1.0, 7.5));
        let mut q = [0u8; 35];
        q[16..20].copy_from_slice(&473977420i32.to_le_bytes());
        q[28..30].copy_from_slice(&192u16.to_le_bytes());
        let c = read_command(apm::COMMAND_INT_DATA::ID, &q).unwrap();
        assert_eq!((c.id, c.params[4]), (192, 473977420.0));
        assert!(read_command(0, &q).is_none());
    }
}
