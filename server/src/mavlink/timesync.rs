//! TIMESYNC: a request (`tc1 == 0`) is answered with `tc1` = the vehicles' time since boot in ns
//! (the clock of every `time_boot_ms` and `time_usec` they send, [`super::vehicle::boot_time`]) and
//! its `ts1` echoed, addressed back to the sender (mavlink.io, "Time Synchronization"; MAVSDK and
//! MAVROS use it to map the vehicles' timestamps onto their own clock).

use ::mavlink::dialects::ardupilotmega as apm;

use super::{Asker, Vehicles};

/// Answers a TIMESYNC request from `from` (system, component).
pub fn answer(v: &Vehicles, asker: &Asker, t: &apm::TIMESYNC_DATA, from: (u8, u8)) {
    // The snapshot's `stats.sim_time` is its state's `vehicle::boot_time`.
    let Some(reply) = reply(t, from, v.handle.snapshot().stats.sim_time) else { return };
    for i in v.link.targets(t.target_system) {
        v.reply(asker, i, &reply);
    }
}

/// The answer to `t` from `from` at `boot_time` s since boot; `None` for an answer (`tc1 ≠ 0`).
fn reply(t: &apm::TIMESYNC_DATA, from: (u8, u8), boot_time: f64) -> Option<apm::MavMessage> {
    if t.tc1 != 0 {
        return None;
    }
    let ns = super::vehicle::micros(boot_time).saturating_mul(1000);
    let tc1 = i64::try_from(ns).unwrap_or(i64::MAX);
    Some(apm::MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
        tc1,
        ts1: t.ts1,
        target_system: from.0,
        target_component: from.1,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_is_answered_with_boot_time_in_ns_and_its_stamp_echoed_to_its_sender() {
        let req = apm::TIMESYNC_DATA { tc1: 0, ts1: 42, ..Default::default() };
        let Some(apm::MavMessage::TIMESYNC(a)) = reply(&req, (255, 190), 2.5) else { panic!("answered") };
        assert_eq!((a.tc1, a.ts1, a.target_system, a.target_component), (2_500_000_000, 42, 255, 190));
        assert!(reply(&apm::TIMESYNC_DATA { tc1: 7, ..req }, (255, 190), 2.5).is_none(), "an answer");
        let Some(apm::MavMessage::TIMESYNC(a)) = reply(&req, (1, 1), 1e300) else { panic!() };
        assert_eq!(a.tc1, i64::MAX, "saturates, never wraps");
    }
}
