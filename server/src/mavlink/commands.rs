//! What a ground station sends, and what it does to the chain. The four MAVs are one rigid system,
//! so a command addressed to any of them acts on the whole chain, and the addressed vehicle acks it
//! (target system 0: all four ack). A refusal comes with a STATUSTEXT saying why.
//!
//! | command | effect |
//! |---|---|
//! | `COMPONENT_ARM_DISARM` (400) | arm: resume a paused run; disarm: pause it, reported disarmed until the run moves again (the chain freezes; it cannot drop out of the sky) |
//! | `DO_SET_MODE` (176), and the SET_MODE message | in the flavour's numbering ([`super::flavour`]): Mission resumes (after a goto, Land, Return or Offboard it re-plans the mission from where the chain is, as `POST /api/v1/mission` with no field), Hold pauses, Land and Return as below, Offboard follows the setpoints ([`super::offboard`]; PX4 refuses it with no setpoint in the last second) |
//! | `MISSION_START` (300), `DO_PAUSE_CONTINUE` (193) | resume; param 1 = 0 pauses, 1 resumes |
//! | `NAV_TAKEOFF` (22) | param 7 (NaN: unchanged): the cruise altitude A_z, in the command's frame (COMMAND_LONG: AMSL for `px4`, above home for `ardupilot`, as each autopilot reads it); for `px4` an altitude at or below the chain's keeps `MIS_TAKEOFF_ALT`, as PX4 does |
//! | `NAV_LAND` (21) | Land: the chain stops, descends where it is, sets its payloads down and lands; the run ends `landed` (and resumes if paused) |
//! | `NAV_RETURN_TO_LAUNCH` (20) | Return: back over the start at the return altitude (`RTL_RETURN_ALT` for PX4, `RTL_ALT` for ArduPilot, above home; 0: the cruise altitude), then Land |
//! | `DO_CHANGE_SPEED` (178) | param 2 (−1 or NaN: unchanged): the cruise speed v_h, m/s |
//! | `DO_REPOSITION` (192) | goto: the chain's centre flies to the point (its x along the heading, its altitude), in the command's frame ([`super::world::Home::from_frame`]; COMMAND_LONG: degrees, AMSL), at the cruise speed, and holds there (mode Hold); a NaN coordinate keeps the chain's; param 2 bit 0 (CHANGE_MODE) also resumes a paused run; all NaN (PX4's pause) pauses. Refused in the swoop |
//! | `INJECT_FAILURE` (420) | a fault ([`super::failure`]); under `px4` only once `SYS_FAILURE_EN` is 1, else DENIED (PX4's rule) |
//! | `REQUEST_MESSAGE` (512) | sends the message once: AUTOPILOT_VERSION, PROTOCOL_VERSION, AVAILABLE_MODES (param 2: index from 1, 0 all), CURRENT_MODE, HOME_POSITION, any telemetry; others UNSUPPORTED |
//! | `REQUEST_AUTOPILOT_CAPABILITIES` (520) | sends AUTOPILOT_VERSION |
//! | `SET_MESSAGE_INTERVAL` (511) | param 1 message id, param 2 interval µs (−1 stop, 0 default) |
//! | `GET_HOME_POSITION` (410) | sends HOME_POSITION |
//! | anything else | UNSUPPORTED |
//!
//! A mission change is validated exactly as `POST /api/v1/mission`, a manoeuvre as
//! `POST /api/v1/sim/manoeuvre`: an invalid value is DENIED, a change not possible now (during the
//! swoop) TEMPORARILY_REJECTED.

use ::mavlink::MessageData;
use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::api::SimStatus;
use mluas_protocol::mission::Manoeuvre;
use mluas_protocol::state::RunMode;
use mluas_protocol::{MissionRequest, Phase};

use super::flavour::{AVAILABLE, Flavour, Intent, Mode};
use super::number::{given, whole};
use super::telemetry::{is_telemetry, requested_interval};
use super::world::{Scaling, SimPoint};
use super::{Asker, Vehicles};
use crate::realtime::{Command, Handle, RefusalKind, RequestError};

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
    /// Parameters 1–7 (for COMMAND_INT, 5 and 6 are x and y as sent, lat/lon·1e7 or m·1e4, and
    /// 7 is z).
    pub params: [f64; 7],
    /// COMMAND_INT's frame (`None`: a COMMAND_LONG, whose positions are degrees and AMSL).
    pub frame: Option<u8>,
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

/// Reads a COMMAND_LONG or COMMAND_INT payload (MAVLink 2 truncation undone).
pub fn read_command(msg_id: u32, payload: &[u8]) -> Option<RawCommand> {
    let mut p = [0u8; 40];
    let n = payload.len().min(p.len());
    p[..n].copy_from_slice(&payload[..n]);
    let id = u16::from_le_bytes([p[28], p[29]]);
    let (target_system, target_component) = (p[30], p[31]);
    let (params, frame) = match msg_id {
        apm::COMMAND_LONG_DATA::ID => (core::array::from_fn(|k| f32_at(&p, 4 * k)), None),
        apm::COMMAND_INT_DATA::ID => {
            let mut q = [0.0; 7];
            for (k, v) in q.iter_mut().enumerate().take(4) {
                *v = f32_at(&p, 4 * k);
            }
            q[4] = i32_at(&p, 16);
            q[5] = i32_at(&p, 20);
            q[6] = f32_at(&p, 24);
            (q, Some(p[32]))
        }
        _ => return None,
    };
    Some(RawCommand { id, params, frame, target_system, target_component })
}

/// Whether command `id` asks for a change (everything but asking for a message).
pub fn changes(id: u16) -> bool {
    !matches!(id, cmd::REQUEST_MESSAGE | cmd::REQUEST_CAPABILITIES | cmd::GET_HOME_POSITION)
}

/// What a command did: its result, the messages to send after the ACK, and why, when refused.
#[derive(Debug, Default)]
pub struct Outcome {
    ack: Option<Ack>,
    replies: Vec<apm::MavMessage>,
    text: Option<String>,
}

impl Outcome {
    fn done(ack: Ack) -> Self {
        Self { ack: Some(ack), ..Self::default() }
    }

    fn replying(replies: Vec<apm::MavMessage>) -> Self {
        Self { ack: Some(Ack::Accepted), replies, text: None }
    }

    fn refused(ack: Ack, why: impl Into<String>) -> Self {
        Self { ack: Some(ack), replies: Vec::new(), text: Some(why.into()) }
    }

    fn result(&self) -> Ack {
        self.ack.unwrap_or(Ack::Unsupported)
    }
}

/// Handles a command from `from` (system, component): runs it if it is addressed to one of ours
/// and acks it from each vehicle addressed.
pub async fn handle(v: &Vehicles, asker: &Asker, cmd: &RawCommand, from: (u8, u8)) {
    if !addressed(v, cmd) {
        return;
    }
    let outcome = execute(v, cmd).await;
    answer(v, asker, cmd, from, &outcome);
}

/// Handles a SET_MODE message (the older way to change mode, which QGroundControl's PX4 plugin and
/// pymavlink's `set_mode` still use): as DO_SET_MODE, acked as ArduPilot acks it (COMMAND_ACK with
/// the message id as the command).
#[allow(deprecated)] // superseded by DO_SET_MODE, still sent by QGroundControl and pymavlink
pub async fn set_mode_message(v: &Vehicles, asker: &Asker, m: &apm::SET_MODE_DATA, from: (u8, u8)) {
    let cmd = RawCommand {
        id: apm::SET_MODE_DATA::ID as u16,
        params: [0.0; 7],
        frame: None,
        target_system: m.target_system,
        target_component: 0,
    };
    if addressed(v, &cmd) {
        let outcome = change_mode(v, m.custom_mode).await;
        answer(v, asker, &cmd, from, &outcome);
    }
}

/// Refuses a command addressed to one of ours: DENIED from each vehicle addressed, and `why` as a
/// STATUSTEXT.
pub fn refuse(v: &Vehicles, asker: &Asker, cmd: &RawCommand, from: (u8, u8), why: &str) {
    if addressed(v, cmd) {
        answer(v, asker, cmd, from, &Outcome::refused(Ack::Denied, why));
    }
}

fn addressed(v: &Vehicles, cmd: &RawCommand) -> bool {
    !v.link.targets(cmd.target_system).is_empty() && (cmd.target_component == 0 || cmd.target_component == 1)
}

/// The COMMAND_ACK of `cmd` from each vehicle addressed, then the outcome's replies, then its
/// text, to the asker.
fn answer(v: &Vehicles, asker: &Asker, cmd: &RawCommand, from: (u8, u8), outcome: &Outcome) {
    let result = outcome.result();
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
        for msg in &outcome.replies {
            v.reply(asker, i, msg);
        }
        if let Some(t) = &outcome.text {
            v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_WARNING, t);
        }
    }
}

/// A refused request as an outcome: its ACK, and its rule as the text.
fn refused(e: &RequestError) -> Outcome {
    match e {
        RequestError::Refused(r) if r.is_invalid() => Outcome::refused(Ack::Denied, r.message()),
        RequestError::Refused(r) => Outcome::refused(Ack::TemporarilyRejected, r.rule.clone()),
        RequestError::QueueFull => Outcome::refused(Ack::TemporarilyRejected, "busy: try again"),
        RequestError::Stopped => Outcome::done(Ack::Failed),
    }
}

async fn mission(handle: &Handle, req: MissionRequest) -> Outcome {
    if req == MissionRequest::default() {
        return Outcome::done(Ack::Accepted); // every value NaN: nothing to change
    }
    match handle.request(|r| Command::Mission(Box::new(req), r)).await {
        Ok(_) => Outcome::done(Ack::Accepted),
        Err(e) => refused(&e),
    }
}

/// Pauses (`resume` false) or resumes the run; the status it leaves, when it changed.
async fn pause_or_resume(handle: &Handle, resume: bool) -> Result<Option<SimStatus>, Outcome> {
    let r = if resume { handle.request(Command::Resume).await } else { handle.request(Command::Pause).await };
    match r {
        Ok(status) => Ok(Some(status)),
        // Already in the asked-for state: nothing to do, done.
        Err(RequestError::Refused(r)) if r.kind == RefusalKind::Already => Ok(None),
        Err(e) => Err(refused(&e)),
    }
}

/// Resumes (`running`) or pauses the run, as an outcome.
async fn set_running(handle: &Handle, running: bool) -> Outcome {
    match pause_or_resume(handle, running).await {
        Ok(_) => Outcome::done(Ack::Accepted),
        Err(o) => o,
    }
}

/// DISARM: pauses the run, and the vehicles report disarmed until it moves again. A run that has
/// ended is disarmed already.
async fn disarm(v: &Vehicles) -> Outcome {
    let s = v.handle.snapshot();
    if s.mode == RunMode::Ended {
        return Outcome::done(Ack::Accepted);
    }
    match pause_or_resume(&v.handle, false).await {
        Ok(status) => {
            let (run, steps) = status.map_or((s.run, s.steps), |st| (st.run, st.steps));
            v.telemetry.arming.disarmed(run, steps);
            Outcome::done(Ack::Accepted)
        }
        Err(o) => o,
    }
}

/// A mode change to `custom` (in the flavour's numbering).
async fn change_mode(v: &Vehicles, custom: u32) -> Outcome {
    let s = v.handle.snapshot().to_state();
    match v.telemetry.flavour.intent(custom, &s) {
        // After a goto, Land or Return, Mission flies the mission again, from where the chain is.
        Intent::Resume
            if s.mode != RunMode::Ended
                && matches!(s.phase, Phase::Reposition | Phase::Return | Phase::Land | Phase::Offboard) =>
        {
            match v.handle.request(|r| Command::Mission(Box::default(), r)).await {
                Ok(_) => set_running(&v.handle, true).await,
                Err(e) => refused(&e),
            }
        }
        Intent::Resume => set_running(&v.handle, true).await,
        Intent::Pause => set_running(&v.handle, false).await,
        Intent::AlreadyThere => Outcome::done(Ack::Accepted),
        Intent::Land => fly(v, Manoeuvre::Land, true).await,
        Intent::Return => {
            let altitude = super::params::return_altitude(v);
            fly(v, Manoeuvre::Return { altitude }, true).await
        }
        Intent::Offboard => match super::offboard::entry(v) {
            Ok(sp) => match v.handle.request(|r| Command::Offboard(Some(sp), r)).await {
                Ok(_) => set_running(&v.handle, true).await,
                Err(e) => refused(&e),
            },
            Err(why) => Outcome::refused(Ack::Denied, why),
        },
        Intent::Refuse(why) => Outcome::refused(Ack::Denied, why),
    }
}

/// pid.codes, the USB vendor id for open-source hardware and software.
pub const VENDOR_ID: u16 = 0x1209;
/// The product id reported (from pid.codes' range for testing).
pub const PRODUCT_ID: u16 = 0x0001;

/// The AUTOPILOT_VERSION of vehicle `sysid`: what is implemented, this server's version
/// (`flight_sw_version`: major, minor, patch, type 255 = official release), a vendor and product,
/// and a hardware uid unique per vehicle (`uid` and the 18-byte `uid2`: "mluas" and the sysid).
pub fn autopilot_version(sysid: u8) -> apm::MavMessage {
    use apm::MavProtocolCapability as C;
    let v = |s: &str| s.parse::<u32>().unwrap_or(0) & 0xff;
    let version = (v(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (v(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (v(env!("CARGO_PKG_VERSION_PATCH")) << 8)
        | 0xff;
    let mut uid2 = [0u8; 18];
    uid2[..5].copy_from_slice(b"mluas");
    uid2[17] = sysid;
    apm::MavMessage::AUTOPILOT_VERSION(apm::AUTOPILOT_VERSION_DATA {
        // What is implemented: QGroundControl plans with MISSION_ITEM_INT only when MISSION_INT is set.
        capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        uid: 0x6d6c_7561_7300_0000 | u64::from(sysid),
        flight_sw_version: version,
        vendor_id: VENDOR_ID,
        product_id: PRODUCT_ID,
        uid2,
        ..Default::default()
    })
}

/// PROTOCOL_VERSION: MAVLink 2 (200), MAVLink 1 accepted as input (100).
#[allow(deprecated)] // deprecated since 2025-11, still asked for by QGroundControl 4.x and 5.0
fn protocol_version() -> apm::MavMessage {
    apm::MavMessage::PROTOCOL_VERSION(apm::PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 100,
        max_version: 200,
        ..Default::default()
    })
}

/// The MAV_CMD ids handled, named through the dialect.
mod cmd {
    use super::apm::MavCmd as C;
    pub const ARM_DISARM: u16 = C::MAV_CMD_COMPONENT_ARM_DISARM as u16;
    pub const SET_MODE: u16 = C::MAV_CMD_DO_SET_MODE as u16;
    pub const TAKEOFF: u16 = C::MAV_CMD_NAV_TAKEOFF as u16;
    pub const LAND: u16 = C::MAV_CMD_NAV_LAND as u16;
    pub const RETURN: u16 = C::MAV_CMD_NAV_RETURN_TO_LAUNCH as u16;
    pub const MISSION_START: u16 = C::MAV_CMD_MISSION_START as u16;
    pub const PAUSE_CONTINUE: u16 = C::MAV_CMD_DO_PAUSE_CONTINUE as u16;
    pub const CHANGE_SPEED: u16 = C::MAV_CMD_DO_CHANGE_SPEED as u16;
    pub const REPOSITION: u16 = C::MAV_CMD_DO_REPOSITION as u16;
    // Superseded by REQUEST_MESSAGE, still sent: MAVProxy asks for home every 2 s this way.
    #[allow(deprecated)]
    pub const GET_HOME_POSITION: u16 = C::MAV_CMD_GET_HOME_POSITION as u16;
    #[allow(deprecated)]
    pub const REQUEST_CAPABILITIES: u16 = C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES as u16;
    pub const REQUEST_MESSAGE: u16 = C::MAV_CMD_REQUEST_MESSAGE as u16;
    pub const SET_MESSAGE_INTERVAL: u16 = C::MAV_CMD_SET_MESSAGE_INTERVAL as u16;
    pub const INJECT_FAILURE: u16 = C::MAV_CMD_INJECT_FAILURE as u16;
}

/// Runs `command`, by family: the run's mode, the mission, the messages asked for, the faults, the
/// telemetry rates.
async fn execute(v: &Vehicles, command: &RawCommand) -> Outcome {
    let (handle, flavour, p) = (&v.handle, v.telemetry.flavour, &command.params);
    match command.id {
        cmd::ARM_DISARM if p[0] >= 0.5 => set_running(handle, true).await,
        cmd::ARM_DISARM => disarm(v).await,
        cmd::SET_MODE => match flavour.commanded(p[1], p[2]) {
            Some(custom) => change_mode(v, custom).await,
            None => {
                Outcome::refused(Ack::Denied, "DO_SET_MODE: param 2 (and for PX4 param 3) must name a mode")
            }
        },
        cmd::MISSION_START => set_running(handle, true).await,
        cmd::PAUSE_CONTINUE => set_running(handle, p[0] >= 0.5).await,
        cmd::LAND => change_mode(v, flavour.custom_mode(Mode::Land)).await,
        cmd::RETURN => change_mode(v, flavour.custom_mode(Mode::Return)).await,
        cmd::TAKEOFF => takeoff(v, command).await,
        cmd::CHANGE_SPEED => {
            let speed = given(p[1]).filter(|&s| s != -1.0);
            mission(handle, MissionRequest { cruise_speed: speed, ..Default::default() }).await
        }
        cmd::REPOSITION => reposition(v, command).await,
        cmd::GET_HOME_POSITION | cmd::REQUEST_CAPABILITIES | cmd::REQUEST_MESSAGE => request(v, command),
        cmd::INJECT_FAILURE if flavour == Flavour::Px4 && !v.settings.failure_injection() => {
            Outcome::refused(Ack::Denied, "Failure injection disabled: set SYS_FAILURE_EN to 1 (PX4's rule)")
        }
        cmd::INJECT_FAILURE => match super::failure::injection(p) {
            Ok(injection) => match super::failure::apply(handle, injection).await {
                Ok(()) => Outcome::done(Ack::Accepted),
                Err(e) => refused(&e),
            },
            Err(super::failure::Unmapped::Unsupported) => Outcome::done(Ack::Unsupported),
            Err(super::failure::Unmapped::Denied(rule)) => {
                Outcome::refused(Ack::Denied, format!("INJECT_FAILURE: {rule}"))
            }
        },
        cmd::SET_MESSAGE_INTERVAL => {
            let Some(id) = whole::<u32>(p[0]) else { return Outcome::done(Ack::Denied) };
            if !is_telemetry(id) {
                return Outcome::done(Ack::Unsupported);
            }
            let Ok(interval) = requested_interval(id, p[1]) else { return Outcome::done(Ack::Denied) };
            v.telemetry.set_interval(id, interval);
            Outcome::done(Ack::Accepted)
        }
        _ => Outcome::done(Ack::Unsupported),
    }
}

/// NAV_TAKEOFF: the cruise altitude. COMMAND_LONG's altitude is AMSL for PX4 and above home for
/// ArduPilot. As PX4's navigator does, an altitude at or below the chain's keeps the takeoff
/// altitude it has (`MIS_TAKEOFF_ALT`: MAVSDK sends its own takeoff altitude above home there).
async fn takeoff(v: &Vehicles, command: &RawCommand) -> Outcome {
    let flavour = v.telemetry.flavour;
    let frame = command.frame.unwrap_or(match flavour {
        Flavour::Px4 => 0,
        Flavour::Ardupilot => 3,
    });
    match v.home.from_frame(frame, f64::NAN, f64::NAN, command.params[6], Scaling::Float) {
        Ok(point) => {
            let here = v.handle.snapshot().to_state().chain.position.z;
            let altitude = point.z.filter(|&z| flavour == Flavour::Ardupilot || z > here);
            mission(&v.handle, MissionRequest { altitude, ..Default::default() }).await
        }
        Err(e) => Outcome::refused(Ack::Denied, e.to_string()),
    }
}

/// Flies manoeuvre `m`; `resume`: and resumes a paused run, so that it flies now.
async fn fly(v: &Vehicles, m: Manoeuvre, resume: bool) -> Outcome {
    match v.handle.request(|r| Command::Manoeuvre(m, resume, r)).await {
        Ok(_) => Outcome::done(Ack::Accepted),
        Err(e) => refused(&e),
    }
}

/// DO_REPOSITION: goto, the chain's centre to the point; no position at all is PX4's pause
/// (QGroundControl's "Pause" sends it so).
async fn reposition(v: &Vehicles, command: &RawCommand) -> Outcome {
    let (handle, p) = (&v.handle, &command.params);
    let (frame, scaling) = match command.frame {
        Some(f) => (f, Scaling::Int),
        None => (0, Scaling::Float),
    };
    match v.home.from_frame(frame, p[4], p[5], p[6], scaling) {
        Ok(SimPoint { x: None, z: None }) => set_running(handle, false).await,
        Ok(point) => {
            let now = handle.snapshot().to_state().chain.position;
            let (x, z) = (point.x.unwrap_or(now.x), point.z.unwrap_or(now.z));
            // CHANGE_MODE (param 2 bit 0, as MAVSDK and QGroundControl send it): fly there now.
            let resume = whole::<u32>(p[1]).is_some_and(|f| f & 1 == 1);
            fly(v, Manoeuvre::Goto { x, z }, resume).await
        }
        Err(e) => Outcome::refused(Ack::Denied, e.to_string()),
    }
}

/// The messages a command asks for: home, the autopilot's version, or REQUEST_MESSAGE's.
fn request(v: &Vehicles, command: &RawCommand) -> Outcome {
    let (flavour, p) = (v.telemetry.flavour, &command.params);
    let state = || v.handle.snapshot().to_state();
    let vehicle = v.link.vehicle(command.target_system).unwrap_or(0);
    let sysid = v.link.sysid(vehicle);
    if command.id == cmd::GET_HOME_POSITION {
        return Outcome::replying(vec![super::vehicle::home_position(&v.home, &state())]);
    }
    if command.id == cmd::REQUEST_CAPABILITIES {
        return Outcome::replying(vec![autopilot_version(sysid)]);
    }
    match whole::<u32>(p[0]).unwrap_or(u32::MAX) {
        apm::AUTOPILOT_VERSION_DATA::ID => Outcome::replying(vec![autopilot_version(sysid)]),
        #[allow(deprecated)]
        apm::PROTOCOL_VERSION_DATA::ID => Outcome::replying(vec![protocol_version()]),
        apm::AVAILABLE_MODES_DATA::ID => match whole::<usize>(given(p[1]).unwrap_or(0.0)) {
            Some(0) => {
                Outcome::replying((1..=AVAILABLE.len()).filter_map(|k| flavour.available_mode(k)).collect())
            }
            Some(k) if k <= AVAILABLE.len() => {
                Outcome::replying(flavour.available_mode(k).into_iter().collect())
            }
            _ => Outcome::refused(
                Ack::Denied,
                format!("AVAILABLE_MODES: index 1 to {}, or 0 for all", AVAILABLE.len()),
            ),
        },
        apm::CURRENT_MODE_DATA::ID => Outcome::replying(vec![flavour.current_mode(&state())]),
        id if is_telemetry(id) => Outcome::replying(
            v.telemetry.messages(&v.home, id, &state(), vehicle).into_iter().take(1).collect(),
        ),
        _ => Outcome::done(Ack::Unsupported),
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
