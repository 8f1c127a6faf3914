//! The telemetry each vehicle streams: which messages, at which rates (`SET_MESSAGE_INTERVAL` and
//! the legacy `REQUEST_DATA_STREAM` change them, for the four vehicles together: one rigid
//! system), the scheduler that sends them as a step ends, and the per-MAV batteries.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use ::mavlink::MessageData;
use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::state::State;
use tokio_util::sync::CancellationToken;

use super::Vehicles;
use super::battery::{Battery, battery_status};
use super::flavour::Flavour;
use super::vehicle;
use super::world::Home;

/// The scheduler's tick.
pub const TICK: Duration = Duration::from_millis(10);
/// Fastest rate of one message that SET_MESSAGE_INTERVAL may ask for, Hz (faster is clamped).
pub const MAX_RATE_HZ: f64 = 50.0;
/// Fastest rate REQUEST_DATA_STREAM may set for every stream at once, Hz (faster is clamped).
pub const MAX_LEGACY_RATE_HZ: f64 = 10.0;
/// Slowest interval a message may be given (slower is clamped).
pub const MAX_INTERVAL: Duration = Duration::from_secs(3600);

/// Telemetry messages and their default rates, Hz.
pub const DEFAULT_RATES: [(u32, f64); 15] = [
    (apm::HEARTBEAT_DATA::ID, 1.0),
    (apm::SYS_STATUS_DATA::ID, 1.0),
    (apm::SYSTEM_TIME_DATA::ID, 1.0),
    (apm::BATTERY_STATUS_DATA::ID, 1.0),
    (apm::MISSION_CURRENT_DATA::ID, 1.0),
    (apm::NAMED_VALUE_FLOAT_DATA::ID, 4.0), // THETA1..3, BETA1..3 (from MAV 1)
    (apm::GPS_RAW_INT_DATA::ID, 5.0),
    (apm::ATTITUDE_DATA::ID, 20.0),
    (apm::LOCAL_POSITION_NED_DATA::ID, 10.0),
    (apm::GLOBAL_POSITION_INT_DATA::ID, 10.0),
    (apm::SERVO_OUTPUT_RAW_DATA::ID, 4.0), // thrust
    (apm::VFR_HUD_DATA::ID, 4.0),
    (apm::HOME_POSITION_DATA::ID, 0.5),
    (apm::EXTENDED_SYS_STATE_DATA::ID, 1.0),
    (apm::CURRENT_MODE_DATA::ID, 0.5), // MAVLink standard modes: "broadcast at low rate"
];

/// The rates in force, the batteries, and how the vehicles declare themselves.
pub struct Telemetry {
    /// Message intervals (the same for the four vehicles), by message id (sent in id order).
    intervals: Mutex<BTreeMap<u32, Duration>>,
    batteries: Mutex<[Battery; 4]>,
    f_max: f64,
    /// The autopilot and mode encoding declared.
    pub flavour: Flavour,
    /// The arm state reported.
    pub arming: vehicle::Arming,
}

/// The default interval of telemetry message `id`, if it is one.
pub fn default_interval(id: u32) -> Option<Duration> {
    DEFAULT_RATES.iter().find(|(m, _)| *m == id).map(|&(_, hz)| Duration::from_secs_f64(1.0 / hz))
}

/// Whether message `id` is a telemetry message we can stream.
pub fn is_telemetry(id: u32) -> bool {
    default_interval(id).is_some()
}

impl Telemetry {
    /// The default rates; `f_max` scales the thrust outputs; the vehicles declared as `flavour`.
    pub fn new(f_max: f64, flavour: Flavour) -> Self {
        let intervals =
            DEFAULT_RATES.iter().filter_map(|&(id, _)| Some((id, default_interval(id)?))).collect();
        Self {
            intervals: Mutex::new(intervals),
            batteries: Mutex::new(Default::default()),
            f_max,
            flavour,
            arming: vehicle::Arming::default(),
        }
    }

    /// Sets the interval of message `id` (`None`: stop sending it).
    pub fn set_interval(&self, id: u32, interval: Option<Duration>) {
        let mut map = self.intervals.lock().unwrap_or_else(PoisonError::into_inner);
        match interval {
            Some(d) => map.insert(id, d),
            None => map.remove(&id),
        };
    }

    /// The messages whose interval makes them due on tick `k` after the pass on tick `prev`.
    fn due(&self, prev: Option<u64>, k: u64) -> Vec<u32> {
        let intervals = self.intervals.lock().unwrap_or_else(PoisonError::into_inner);
        intervals.iter().filter(|&(_, &every)| due_on(prev, k, every)).map(|(&id, _)| id).collect()
    }

    /// The telemetry messages `id` of vehicle `i` in state `s` (none, one, or for
    /// NAMED_VALUE_FLOAT the chain's six values from MAV 1).
    pub fn messages(&self, home: &Home, id: u32, s: &State, i: usize) -> Vec<apm::MavMessage> {
        let m = &s.mavs[i];
        let one = match id {
            apm::NAMED_VALUE_FLOAT_DATA::ID if i == 0 => return vehicle::chain_values(s),
            apm::NAMED_VALUE_FLOAT_DATA::ID => return Vec::new(),
            apm::SYS_STATUS_DATA::ID | apm::BATTERY_STATUS_DATA::ID => {
                let r = self.batteries.lock().unwrap_or_else(PoisonError::into_inner)[i].update(s, m);
                if id == apm::SYS_STATUS_DATA::ID {
                    vehicle::sys_status(s, m, &r)
                } else {
                    battery_status(&r)
                }
            }
            apm::MISSION_CURRENT_DATA::ID => vehicle::mission_current(s),
            apm::HEARTBEAT_DATA::ID => vehicle::heartbeat(s, self.flavour, self.arming.armed(s)),
            apm::CURRENT_MODE_DATA::ID => self.flavour.current_mode(s),
            apm::SYSTEM_TIME_DATA::ID => vehicle::system_time(s),
            apm::GPS_RAW_INT_DATA::ID => vehicle::gps_raw(home, s, m),
            apm::ATTITUDE_DATA::ID => vehicle::attitude(home, s, m),
            apm::LOCAL_POSITION_NED_DATA::ID => vehicle::local_position(home, s, m),
            apm::GLOBAL_POSITION_INT_DATA::ID => vehicle::global_position(home, s, m),
            apm::SERVO_OUTPUT_RAW_DATA::ID => vehicle::thrust_output(s, m, self.f_max),
            apm::VFR_HUD_DATA::ID => vehicle::vfr_hud(home, m, self.f_max),
            apm::HOME_POSITION_DATA::ID => vehicle::home_position(home, s),
            apm::EXTENDED_SYS_STATE_DATA::ID => vehicle::extended_sys_state(s),
            _ => return Vec::new(),
        };
        vec![one]
    }
}

/// An interval that is none: not finite, or negative other than −1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadInterval;

/// The interval SET_MESSAGE_INTERVAL's param 2 asks for, µs: `Ok(None)` stops the message (−1),
/// `Ok(Some)` is the default (0) or the interval clamped to [1/[`MAX_RATE_HZ`],
/// [`MAX_INTERVAL`]]; `Err` for anything else (not finite, or negative other than −1).
pub fn requested_interval(id: u32, us: f64) -> Result<Option<Duration>, BadInterval> {
    if us == -1.0 {
        return Ok(None);
    }
    if us == 0.0 {
        return Ok(default_interval(id));
    }
    if !(us.is_finite() && us > 0.0) {
        return Err(BadInterval);
    }
    let fastest = Duration::from_secs_f64(1.0 / MAX_RATE_HZ);
    let asked = Duration::try_from_secs_f64(us * 1e-6).unwrap_or(MAX_INTERVAL);
    Ok(Some(asked.clamp(fastest, MAX_INTERVAL)))
}

/// REQUEST_DATA_STREAM (legacy, MAVProxy still sends it): one rate for every stream but the
/// HEARTBEAT, at most [`MAX_LEGACY_RATE_HZ`] (0 or stop: back to the defaults).
#[allow(deprecated)]
pub fn request_data_stream(v: &Vehicles, r: &apm::REQUEST_DATA_STREAM_DATA) {
    if v.link.targets(r.target_system).is_empty() {
        return;
    }
    for (id, hz) in DEFAULT_RATES {
        let rate = if r.start_stop == 0 || r.req_message_rate == 0 {
            hz
        } else {
            f64::from(r.req_message_rate).min(MAX_LEGACY_RATE_HZ)
        };
        if id != apm::HEARTBEAT_DATA::ID {
            v.telemetry.set_interval(id, Some(Duration::from_secs_f64(1.0 / rate)));
        }
    }
}

/// Whether a message sent every `every` is due on scheduler tick `k` when the previous pass was on
/// tick `prev` (none: this is the first). Messages are due on the multiples of their interval in
/// ticks, so those of equal interval always go out together, from one state, whatever ticks a
/// stalled scheduler skips; a stall sends a late message once, not once per missed multiple.
fn due_on(prev: Option<u64>, k: u64, every: Duration) -> bool {
    let n = ((every.as_nanos() + TICK.as_nanos() / 2) / TICK.as_nanos()).max(1) as u64;
    prev.is_none_or(|p| k / n > p / n)
}

/// The scheduler: every [`TICK`], as the loop's next step ends ([`Ticker`](crate::realtime::Ticker)),
/// the messages due go out from its snapshot, from each of the four vehicles (and HEARTBEAT and
/// CURRENT_MODE at once when the mode or arm state changes); once a second, peers silent too long
/// are forgotten.
pub async fn stream(v: Arc<Vehicles>, shutdown: CancellationToken) {
    let start = Instant::now();
    let mut ticker = v.handle.ticker(TICK);
    let mut prev = None;
    let mut status: Option<vehicle::Status> = None;
    let mut last_sweep = start;
    loop {
        tokio::select! {
            () = ticker.tick() => {}
            () = shutdown.cancelled() => return,
        }
        let k = (start.elapsed().as_nanos() / TICK.as_nanos()) as u64;
        if last_sweep.elapsed() >= Duration::from_secs(1) {
            last_sweep = Instant::now();
            let gone = v.link.peers.expire(last_sweep) as u64;
            v.link.stats.peers_expired.fetch_add(gone, std::sync::atomic::Ordering::Relaxed);
        }
        let mut due = v.telemetry.due(prev, k);
        prev = Some(k);
        // A change of mode or arm state goes out at once (MAVLink standard modes: CURRENT_MODE "on
        // any mode change"), so an accepted command is never contradicted for up to a second.
        let snap = v.handle.snapshot();
        v.link.impairment.set(mluas_sim::faults::effects_of(&snap.faults).link);
        let now: vehicle::Status =
            (snap.mode, v.telemetry.arming.armed_in(snap.mode, snap.run, snap.steps), snap.exit.is_some());
        if status.replace(now).is_some_and(|was| was != now) {
            for id in [apm::HEARTBEAT_DATA::ID, apm::CURRENT_MODE_DATA::ID] {
                if !due.contains(&id) {
                    due.push(id);
                }
            }
        }
        if due.is_empty() {
            continue;
        }
        let s = snap.to_state();
        for id in due {
            for i in 0..4 {
                for msg in v.telemetry.messages(&v.home, id, &s, i) {
                    v.link.send(i, &msg);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requested_intervals_are_checked_and_clamped() {
        let att = apm::ATTITUDE_DATA::ID;
        assert_eq!(requested_interval(att, -1.0), Ok(None));
        assert_eq!(requested_interval(att, 0.0), Ok(default_interval(att)));
        assert_eq!(requested_interval(att, 100_000.0), Ok(Some(Duration::from_millis(100))));
        assert_eq!(requested_interval(att, 1.0), Ok(Some(Duration::from_millis(20))), "at most 50 Hz");
        assert_eq!(requested_interval(att, 1e30), Ok(Some(MAX_INTERVAL)), "at most an hour apart");
        for bad in [f64::NAN, f64::INFINITY, -2.0, -1e30] {
            assert_eq!(requested_interval(att, bad), Err(BadInterval), "{bad}");
        }
    }

    #[test]
    fn messages_are_due_on_the_multiples_of_their_interval_whatever_ticks_are_skipped() {
        let (gps, pos, hb) = (Duration::from_millis(200), Duration::from_millis(100), Duration::from_secs(1));
        let mut prev = None;
        let mut sent = [0u32; 3];
        // 10 s of ticks, with a stall of 0.35 s at 3 s and the scheduler waking one tick late now and then.
        for k in (0..1000u64).filter(|k| !(300..335).contains(k) && k % 7 != 3) {
            let due = [due_on(prev, k, gps), due_on(prev, k, pos), due_on(prev, k, hb)];
            if due[0] {
                assert!(due[1], "tick {k}: every 200 ms is also a 100 ms multiple, so from the same state");
            }
            for (n, d) in sent.iter_mut().zip(due) {
                *n += u32::from(d);
            }
            prev = Some(k);
        }
        // The first pass sends everything; the stall costs the multiples inside it, once each.
        assert_eq!(sent, [1 + 49 - 1, 1 + 99 - 3, 1 + 9], "{sent:?}");
        assert!(!due_on(Some(5), 5, pos), "at most once per tick");
        assert!(due_on(Some(5), 6, Duration::from_millis(1)), "faster than the tick: every tick");
    }
}
