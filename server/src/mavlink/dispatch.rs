//! What a ground station sends, routed: each admitted frame goes to the handler of its message,
//! ids named through the dialect. Commands ([`super::commands`]), parameters ([`super::params`]),
//! missions ([`super::mission`]), MAVFTP ([`super::ftp`]), TIMESYNC ([`super::timesync`]),
//! signing ([`super::signing`]) and stream rates ([`super::telemetry`]); anything else is ignored.

use ::mavlink::dialects::ardupilotmega as apm;
use ::mavlink::{MAVLinkMessageRaw, Message, MessageData};

use super::{Asker, Vehicles, commands, ftp, mission, params, signing, telemetry, timesync};

/// Handles one admitted frame from `asker`.
pub async fn handle_frame(v: &Vehicles, asker: &Asker, raw: &MAVLinkMessageRaw) {
    let from = (raw.system_id() as u8, raw.component_id());
    let msg_id = raw.message_id();
    if matches!(msg_id, apm::COMMAND_LONG_DATA::ID | apm::COMMAND_INT_DATA::ID) {
        // Read raw: the command id is any u16, so ids the dialect does not know are acked too.
        return commands::handle(v, asker, msg_id, raw.payload(), from).await;
    }
    let Ok(msg) = apm::MavMessage::parse(raw.version(), msg_id, raw.payload()) else { return };
    let msg = mission::as_int(msg);
    if let Some(i) = msg.target_system_id().and_then(|t| v.link.vehicle(t))
        && mission::handle(v, asker, i, from, &msg).await
    {
        return;
    }
    #[allow(deprecated)] // MAVProxy still sends REQUEST_DATA_STREAM.
    match &msg {
        apm::MavMessage::SETUP_SIGNING(k) => signing::setup(v, k, from),
        apm::MavMessage::TIMESYNC(t) => timesync::answer(v, asker, t, from),
        apm::MavMessage::FILE_TRANSFER_PROTOCOL(f) => ftp::refuse(v, asker, f, from),
        apm::MavMessage::REQUEST_DATA_STREAM(r) => telemetry::request_data_stream(v, r),
        apm::MavMessage::PARAM_REQUEST_LIST(r) => params::list(v, asker, r),
        apm::MavMessage::PARAM_REQUEST_READ(r) => params::read(v, asker, r),
        apm::MavMessage::PARAM_SET(r) => params::set(v, asker, r).await,
        _ => {}
    }
}
