//! TIMESYNC: a request (`tc1 == 0`) is answered with `tc1` = the server's Unix time in ns and its
//! `ts1` echoed, addressed back to the sender (mavlink.io, "Time Synchronization"; MAVSDK and
//! MAVROS use it).

use ::mavlink::dialects::ardupilotmega as apm;

use super::{Asker, Vehicles};

/// Answers a TIMESYNC request from `from` (system, component).
pub fn answer(v: &Vehicles, asker: &Asker, t: &apm::TIMESYNC_DATA, from: (u8, u8)) {
    if t.tc1 != 0 {
        return; // an answer, not a request
    }
    let now =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
    let reply = apm::MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
        tc1: now,
        ts1: t.ts1,
        target_system: from.0,
        target_component: from.1,
    });
    for i in v.link.targets(t.target_system) {
        v.reply(asker, i, &reply);
    }
}
