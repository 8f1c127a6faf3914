//! What a ground station sends, routed: each admitted frame goes to the handler of its message,
//! ids named through the dialect. Commands ([`super::commands`]), parameters ([`super::params`]),
//! missions ([`super::mission`]), MAVFTP ([`super::ftp`]), TIMESYNC ([`super::timesync`]),
//! signing ([`super::signing`]), stream rates ([`super::telemetry`]) and target estimates
//! ([`super::follow`]); anything else is ignored.

use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MAVLinkMessageRaw, Message, MessageData};

use std::sync::atomic::Ordering;

use super::link::Admission;
use super::{
    Asker, Vehicles, commands, follow, ftp, mission, offboard, params, signing, telemetry, timesync,
};

/// What a refused unsigned change is told (with the ACK or echo its protocol has).
pub const SIGNING_REQUIRED: &str = "signing required: this server takes changes only in frames signed with its key (MAVProxy: signing key <passphrase>)";

/// Handles one admitted frame from `asker`; a frame that may only read (`admission`) and asks for
/// a change is refused instead ([`refuse_unsigned`]).
pub async fn handle_frame(v: &Vehicles, asker: &Asker, raw: &MAVLinkMessageRaw, admission: Admission) {
    let from = (raw.system_id() as u8, raw.component_id());
    let msg_id = raw.message_id();
    let read_only = admission == Admission::ReadOnly;
    if matches!(msg_id, apm::COMMAND_LONG_DATA::ID | apm::COMMAND_INT_DATA::ID) {
        // Read raw: the command id is any u16, so ids the dialect does not know are acked too.
        let Some(cmd) = commands::read_command(msg_id, raw.payload()) else { return };
        if read_only && commands::changes(cmd.id) {
            v.link.stats.unsigned_changes_refused.fetch_add(1, Ordering::Relaxed);
            return commands::refuse(v, asker, &cmd, from, SIGNING_REQUIRED);
        }
        return commands::handle(v, asker, &cmd, from).await;
    }
    let Ok(msg) = apm::MavMessage::parse(raw.version(), msg_id, raw.payload()) else { return };
    let msg = mission::as_int(msg);
    if read_only && changes(&msg) {
        return refuse_unsigned(v, asker, &msg, from);
    }
    if let Some(i) = msg.target_system_id().and_then(|t| v.link.vehicle(t))
        && mission::handle(v, asker, i, from, &msg).await
    {
        return;
    }
    #[allow(deprecated)] // MAVProxy still sends REQUEST_DATA_STREAM.
    match &msg {
        apm::MavMessage::SETUP_SIGNING(k) => signing::setup(v, asker, k, from),
        apm::MavMessage::SET_MODE(m) => commands::set_mode_message(v, asker, m, from).await,
        apm::MavMessage::TIMESYNC(t) => timesync::answer(v, asker, t, from),
        apm::MavMessage::FILE_TRANSFER_PROTOCOL(f) => ftp::refuse(v, asker, f, from),
        apm::MavMessage::REQUEST_DATA_STREAM(r) => telemetry::request_data_stream(v, r),
        apm::MavMessage::PARAM_REQUEST_LIST(r) => params::list(v, asker, r),
        apm::MavMessage::PARAM_REQUEST_READ(r) => params::read(v, asker, r),
        apm::MavMessage::PARAM_SET(r) => params::set(v, asker, r).await,
        apm::MavMessage::FOLLOW_TARGET(m) => follow::handle(v, asker, m).await,
        m => {
            if let Some((target, Some(sp))) = offboard::setpoint_of(&v.home, m) {
                offboard::handle(v, asker, target, sp).await;
            }
        }
    }
}

/// Whether `msg` asks for a change (other than a command, which [`commands::changes`] judges): a
/// plan uploaded or cleared, a parameter set, the signing key, a mode, the stream rates.
#[allow(deprecated)]
fn changes(msg: &apm::MavMessage) -> bool {
    use apm::MavMessage as M;
    matches!(
        msg,
        M::MISSION_COUNT(_)
            | M::MISSION_ITEM_INT(_)
            | M::MISSION_ITEM(_)
            | M::MISSION_CLEAR_ALL(_)
            | M::MISSION_SET_CURRENT(_)
            | M::PARAM_SET(_)
            | M::SETUP_SIGNING(_)
            | M::SET_MODE(_)
            | M::REQUEST_DATA_STREAM(_)
            | M::FOLLOW_TARGET(_)
            | M::SET_POSITION_TARGET_LOCAL_NED(_)
            | M::SET_POSITION_TARGET_GLOBAL_INT(_)
    )
}

/// Refuses an unsigned change, counted: each vehicle addressed answers as its protocol answers a
/// refusal (MISSION_ACK DENIED; the parameter's value unchanged), and says why in a STATUSTEXT.
fn refuse_unsigned(v: &Vehicles, asker: &Asker, msg: &apm::MavMessage, from: (u8, u8)) {
    use apm::MavMessage as M;
    v.link.stats.unsigned_changes_refused.fetch_add(1, Ordering::Relaxed);
    for i in v.link.targets(msg.target_system_id().unwrap_or(0)) {
        match msg {
            M::MISSION_COUNT(_) | M::MISSION_ITEM_INT(_) | M::MISSION_CLEAR_ALL(_) => {
                mission::deny(v, asker, i, from);
            }
            M::PARAM_SET(r) => params::echo(v, asker, i, r),
            _ => {}
        }
        v.reply_text(asker, i, apm::MavSeverity::MAV_SEVERITY_WARNING, SIGNING_REQUIRED);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_parameters_keys_modes_and_rates_are_changes_and_reads_are_not() {
        use apm::MavMessage as M;
        assert!(changes(&M::PARAM_SET(apm::PARAM_SET_DATA::default())));
        assert!(changes(&M::MISSION_CLEAR_ALL(apm::MISSION_CLEAR_ALL_DATA::default())));
        assert!(changes(&M::SETUP_SIGNING(apm::SETUP_SIGNING_DATA::default())));
        assert!(!changes(&M::PARAM_REQUEST_LIST(apm::PARAM_REQUEST_LIST_DATA::default())));
        assert!(!changes(&M::MISSION_REQUEST_LIST(apm::MISSION_REQUEST_LIST_DATA::default())));
        assert!(!changes(&M::TIMESYNC(apm::TIMESYNC_DATA::default())));
        assert!(SIGNING_REQUIRED.len() <= 200, "fits STATUSTEXT's chunks");
    }
}
