//! TIMESYNC: a request (`tc1 == 0`) is answered with `tc1` = the vehicles' time since boot in ns
//! (the clock of every `time_boot_ms` and `time_usec` they send, [`super::vehicle::boot_time`]) and
//! its `ts1` echoed, addressed back to the sender (mavlink.io, "Time Synchronization"; MAVSDK and
//! MAVROS use it to map the vehicles' timestamps onto their own clock).

use ::mavlink::dialects::ardupilotmega as apm;

use super::{Asker, Vehicles};

/// Answers a TIMESYNC request from `from` (system, component).
pub fn answer(v: &Vehicles, asker: &Asker, t: &apm::TIMESYNC_DATA, from: (u8, u8)) {
    if t.tc1 != 0 {
        return; // an answer, not a request
    }
    // The snapshot's `stats.sim_time` is its state's `vehicle::boot_time`.
    let us = super::vehicle::micros(v.handle.snapshot().stats.sim_time);
    let now = i64::try_from(us.saturating_mul(1000)).unwrap_or(i64::MAX);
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
