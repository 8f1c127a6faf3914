//! The telemetry messages of one MAV, built from the wire [`State`]: pure functions of the state
//! (and of the world mapping, [`super::world`]).

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::disturbance::{FaultKind, FaultPhase};
use mluas_protocol::state::{MavState, RunMode, State};

use super::battery::{BatteryReading, CELLS};
use super::flavour::{Flavour, Mode};
use super::number::{clamp_i16, clamp_i32};
use super::world::Home;

/// Time since boot, s: the sim time flown since the server started, over every run (monotonic
/// across runs and resets, so a ground station's clock estimate never jumps back; the run's own
/// time is `sim_time`).
pub fn boot_time(s: &State) -> f64 {
    s.loop_stats.sim_time
}

/// Milliseconds since boot ([`boot_time`]), as MAVLink's `time_boot_ms`.
pub fn boot_ms(s: &State) -> u32 {
    (boot_time(s) * 1000.0).clamp(0.0, u32::MAX as f64) as u32
}

/// Microseconds since boot ([`boot_time`]), as MAVLink's `time_usec`.
pub fn boot_us(s: &State) -> u64 {
    micros(boot_time(s))
}

/// `seconds` as whole microseconds, clamped (0 if not finite).
pub fn micros(seconds: f64) -> u64 {
    if seconds.is_finite() { (seconds * 1e6).clamp(0.0, u64::MAX as f64) as u64 } else { 0 }
}

/// Whether the run is under way: started (not at t = 0) and not ended. The chain is in the air.
pub fn under_way(s: &State) -> bool {
    under_way_in(s.mode, s.steps)
}

/// Whether a run in `mode` at `steps` is under way ([`under_way`]).
fn under_way_in(mode: RunMode, steps: u64) -> bool {
    steps > 0 && mode != RunMode::Ended
}

/// What a ground station must hear of at once, not at the next 1 Hz HEARTBEAT: the mode, the arm
/// state and whether the run has ended.
pub type Status = (RunMode, bool, bool);

/// The arm state the vehicles report: armed while the run is under way, except after an accepted
/// DISARM, which pauses the run and holds until the run moves again (a resume or a step, from any
/// interface) or a new run starts.
#[derive(Debug, Default)]
pub struct Arming {
    /// The (run, steps) at which a DISARM paused the chain.
    disarmed_at: std::sync::Mutex<Option<(u64, u64)>>,
}

impl Arming {
    /// Records an accepted DISARM that left run `run` paused at `steps`.
    pub fn disarmed(&self, run: u64, steps: u64) {
        *self.disarmed_at.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some((run, steps));
    }

    /// Whether the vehicles are armed in state `s`.
    pub fn armed(&self, s: &State) -> bool {
        self.armed_in(s.mode, s.run, s.steps)
    }

    /// Whether the vehicles are armed in `mode` at `steps` of run `run`.
    pub fn armed_in(&self, mode: RunMode, run: u64, steps: u64) -> bool {
        let at = *self.disarmed_at.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        under_way_in(mode, steps) && !(mode == RunMode::Paused && at == Some((run, steps)))
    }
}

/// Whether the run has ended in a failure (diverged, crashed, ...).
pub fn run_failed(s: &State) -> bool {
    s.exit_status.as_ref().is_some_and(|e| !e.is_success())
}

/// HEARTBEAT of any of the four MAVs (they fly as one rigid system: same mode, same status),
/// declared as `flavour` says.
pub fn heartbeat(s: &State, flavour: Flavour, armed: bool) -> apm::MavMessage {
    use apm::MavModeFlag as F;
    let mut base = F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | F::MAV_MODE_FLAG_AUTO_ENABLED;
    if armed {
        base |= F::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let system_status = if run_failed(s) {
        apm::MavState::MAV_STATE_EMERGENCY
    } else if s.mode == RunMode::Failsafe {
        apm::MavState::MAV_STATE_CRITICAL
    } else if armed && s.mode != RunMode::Paused {
        apm::MavState::MAV_STATE_ACTIVE
    } else {
        apm::MavState::MAV_STATE_STANDBY
    };
    apm::MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: flavour.custom_mode(Mode::of(s)),
        mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
        autopilot: flavour.autopilot(),
        base_mode: base,
        system_status,
        mavlink_version: 3,
    })
}

/// SYSTEM_TIME: the Unix time at which the loop captured this state (µs; 0 if the clock is unset) and
/// its sim time, so a ground station can tell how old any frame with the same `time_boot_ms` is.
pub fn system_time(s: &State) -> apm::MavMessage {
    let unix_us = s.wall_clock * 1e6;
    apm::MavMessage::SYSTEM_TIME(apm::SYSTEM_TIME_DATA {
        time_unix_usec: if unix_us.is_finite() { unix_us.clamp(0.0, u64::MAX as f64) as u64 } else { 0 },
        time_boot_ms: boot_ms(s),
    })
}

/// GLOBAL_POSITION_INT of MAV `m`.
pub fn global_position(home: &Home, s: &State, m: &MavState) -> apm::MavMessage {
    let (lat, lon) = home.lat_lon(m.position.x);
    let (vn, ve, vd) = home.ned_velocity(m.velocity.x, m.velocity.z);
    apm::MavMessage::GLOBAL_POSITION_INT(apm::GLOBAL_POSITION_INT_DATA {
        time_boot_ms: boot_ms(s),
        lat: clamp_i32(lat * 1e7),
        lon: clamp_i32(lon * 1e7),
        alt: clamp_i32((home.alt + m.position.z) * 1000.0),
        relative_alt: clamp_i32(m.position.z * 1000.0),
        vx: clamp_i16(vn * 100.0),
        vy: clamp_i16(ve * 100.0),
        vz: clamp_i16(vd * 100.0),
        hdg: (home.heading.rem_euclid(360.0) * 100.0) as u16,
    })
}

/// ATTITUDE of MAV `m`: pitch = −θ_i (θ_i > 0 tilts the thrust forward, i.e. nose down), yaw = the
/// heading; no roll.
pub fn attitude(home: &Home, s: &State, m: &MavState) -> apm::MavMessage {
    let yaw = mluas_sim::attitude::wrap_angle(home.heading.to_radians());
    apm::MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms: boot_ms(s),
        roll: 0.0,
        pitch: -m.attitude as f32,
        yaw: yaw as f32,
        rollspeed: 0.0,
        pitchspeed: -m.attitude_rate as f32,
        yawspeed: 0.0,
    })
}

/// GPS_RAW_INT of MAV `m`: a simulated 3-D fix, or no fix while the position drops out.
pub fn gps_raw(home: &Home, s: &State, m: &MavState) -> apm::MavMessage {
    let (lat, lon) = home.lat_lon(m.position.x);
    let speed = m.velocity.x.abs();
    apm::MavMessage::GPS_RAW_INT(apm::GPS_RAW_INT_DATA {
        time_usec: boot_us(s),
        lat: clamp_i32(lat * 1e7),
        lon: clamp_i32(lon * 1e7),
        alt: clamp_i32((home.alt + m.position.z) * 1000.0),
        eph: 100,
        epv: 100,
        vel: (speed * 100.0).min(65534.0) as u16,
        cog: (home.heading.rem_euclid(360.0) * 100.0) as u16,
        fix_type: if s
            .faults
            .iter()
            .any(|r| r.phase == FaultPhase::Active && r.fault.kind == FaultKind::PositionDropout {})
        {
            apm::GpsFixType::GPS_FIX_TYPE_NO_FIX
        } else {
            apm::GpsFixType::GPS_FIX_TYPE_3D_FIX
        },
        satellites_visible: 12,
        ..Default::default()
    })
}

/// LOCAL_POSITION_NED of MAV `m`, about the sim's origin.
pub fn local_position(home: &Home, s: &State, m: &MavState) -> apm::MavMessage {
    let (sn, cn) = home.heading.to_radians().sin_cos();
    let (vn, ve, vd) = home.ned_velocity(m.velocity.x, m.velocity.z);
    apm::MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA {
        time_boot_ms: boot_ms(s),
        x: (m.position.x * cn) as f32,
        y: (m.position.x * sn) as f32,
        z: -m.position.z as f32,
        vx: vn as f32,
        vy: ve as f32,
        vz: vd as f32,
    })
}

/// VFR_HUD of MAV `m`; throttle is f_i as a percentage of `f_max`.
pub fn vfr_hud(home: &Home, m: &MavState, f_max: f64) -> apm::MavMessage {
    apm::MavMessage::VFR_HUD(apm::VFR_HUD_DATA {
        airspeed: m.velocity.x.abs() as f32,
        groundspeed: m.velocity.x.abs() as f32,
        alt: (home.alt + m.position.z) as f32,
        climb: m.velocity.z as f32,
        heading: home.heading.rem_euclid(360.0) as i16,
        throttle: (100.0 * m.thrust / f_max).clamp(0.0, 100.0) as u16,
    })
}

/// EXTENDED_SYS_STATE: on the ground before the run starts and after it ends, in the air while it
/// is under way (paused or disarmed included: the chain is frozen where it is).
pub fn extended_sys_state(s: &State) -> apm::MavMessage {
    let landed = if under_way(s) {
        apm::MavLandedState::MAV_LANDED_STATE_IN_AIR
    } else {
        apm::MavLandedState::MAV_LANDED_STATE_ON_GROUND
    };
    apm::MavMessage::EXTENDED_SYS_STATE(apm::EXTENDED_SYS_STATE_DATA {
        vtol_state: apm::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: landed,
    })
}

/// HOME_POSITION: the sim's origin, the same for every MAV.
pub fn home_position(home: &Home, s: &State) -> apm::MavMessage {
    apm::MavMessage::HOME_POSITION(apm::HOME_POSITION_DATA {
        latitude: clamp_i32(home.lat * 1e7),
        longitude: clamp_i32(home.lon * 1e7),
        altitude: clamp_i32(home.alt * 1000.0),
        q: [1.0, 0.0, 0.0, 0.0],
        time_usec: boot_us(s),
        ..Default::default()
    })
}

/// SERVO_OUTPUT_RAW: the MAV's thrust on servo 1 as PWM, 1000 µs = 0 N to 2000 µs = `f_max`.
pub fn thrust_output(s: &State, m: &MavState, f_max: f64) -> apm::MavMessage {
    let pwm = (1000.0 + 1000.0 * (m.thrust / f_max).clamp(0.0, 1.0)) as u16;
    apm::MavMessage::SERVO_OUTPUT_RAW(apm::SERVO_OUTPUT_RAW_DATA {
        time_usec: (boot_us(s) & u64::from(u32::MAX)) as u32,
        servo1_raw: pwm,
        ..Default::default()
    })
}

/// What every MAV reports in SYS_STATUS as present and enabled: the sensors and loops the sim has.
pub const SENSORS: apm::MavSysStatusSensor = {
    use apm::MavSysStatusSensor as S;
    S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        .union(S::MAV_SYS_STATUS_SENSOR_3D_ACCEL)
        .union(S::MAV_SYS_STATUS_SENSOR_3D_MAG)
        .union(S::MAV_SYS_STATUS_SENSOR_GPS)
        .union(S::MAV_SYS_STATUS_AHRS)
        .union(S::MAV_SYS_STATUS_SENSOR_BATTERY)
        .union(S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
        .union(CONTROL_LOOPS)
};

/// The control loops and the pre-arm check, reported unhealthy once the run has failed (diverged,
/// crashed, ...): MAVSDK's `health.is_armable` and QGroundControl's "Ready" read the pre-arm bit.
pub const CONTROL_LOOPS: apm::MavSysStatusSensor = {
    use apm::MavSysStatusSensor as S;
    S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        .union(S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION)
        .union(S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL)
        .union(S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
        .union(S::MAV_SYS_STATUS_PREARM_CHECK)
};

/// The sensors and loops of MAV `m` that an active fault makes unhealthy: its motor output under a
/// motor fault, its attitude loop under an attitude fault, the GPS of every MAV under a position
/// fault (bias or dropout).
pub fn faulty(s: &State, m: &MavState) -> apm::MavSysStatusSensor {
    use apm::MavSysStatusSensor as S;
    let mav = u8::try_from(m.index).unwrap_or(0);
    s.faults.iter().filter(|r| r.phase == FaultPhase::Active).fold(S::empty(), |acc, r| {
        acc | match r.fault.kind {
            FaultKind::Motor { mav: k, .. }
            | FaultKind::MotorStuck { mav: k }
            | FaultKind::MotorLag { mav: k, .. }
                if k == mav =>
            {
                S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            }
            FaultKind::Attitude { mav: k, .. } if k == mav => S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION,
            FaultKind::PositionBias { .. } | FaultKind::PositionDropout {} => S::MAV_SYS_STATUS_SENSOR_GPS,
            _ => S::empty(),
        }
    })
}

/// SYS_STATUS of MAV `m` with battery reading `b`: [`SENSORS`] present and enabled, all healthy but
/// the [`CONTROL_LOOPS`] once the run has failed and what an active fault breaks ([`faulty`]). The
/// geofence bit is set healthy as ArduPilot sets it for a fence that has not failed (there is none;
/// without it MAVProxy announces a breach).
pub fn sys_status(s: &State, m: &MavState, b: &BatteryReading) -> apm::MavMessage {
    let mut health = SENSORS | apm::MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
    if run_failed(s) {
        health.remove(CONTROL_LOOPS);
    }
    health.remove(faulty(s, m));
    apm::MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA {
        onboard_control_sensors_present: SENSORS,
        onboard_control_sensors_enabled: SENSORS,
        onboard_control_sensors_health: health,
        load: 100,
        voltage_battery: (CELLS as f64 * b.cell_mv) as u16,
        current_battery: clamp_i16(b.amps * 100.0),
        battery_remaining: b.percent(),
        ..Default::default()
    })
}

/// The chain's shape as NAMED_VALUE_FLOATs: `THETA1`..`THETA3` (link angles, rad) and `BETA1`..
/// `BETA3` (payload angles, rad).
pub fn chain_values(s: &State) -> Vec<apm::MavMessage> {
    let t = boot_ms(s);
    let named = |name: String, v: f64| {
        apm::MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: t,
            value: v as f32,
            name: name.as_str().into(),
        })
    };
    let theta = s.chain.position.theta.iter().enumerate().map(|(j, v)| named(format!("THETA{}", j + 1), *v));
    let beta = s.payloads.iter().map(|p| named(format!("BETA{}", p.index), p.beta));
    theta.chain(beta).collect()
}

/// MISSION_CURRENT: the uploaded-plan item being flown (see `mission`): 1 (reach) or 2 (swoop and
/// after), of 3.
pub fn mission_current(s: &State) -> apm::MavMessage {
    use mluas_protocol::Phase;
    let state = match (s.mode, &s.exit_status) {
        (_, Some(e)) if e.is_success() => apm::MissionState::MISSION_STATE_COMPLETE,
        _ if s.steps == 0 => apm::MissionState::MISSION_STATE_NOT_STARTED,
        (RunMode::Paused, _) => apm::MissionState::MISSION_STATE_PAUSED,
        _ => apm::MissionState::MISSION_STATE_ACTIVE,
    };
    apm::MavMessage::MISSION_CURRENT(apm::MISSION_CURRENT_DATA {
        seq: if s.phase == Phase::Reach { 1 } else { 2 },
        total: 3,
        mission_state: state,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boot_time_and_the_arm_state_follow_the_run() {
        let mut s = crate::mavlink::tests::paper_state();
        assert!(!under_way(&s), "t = 0: on the ground");
        s.steps = 10;
        s.mode = RunMode::Running;
        assert!(under_way(&s));
        assert!(!under_way_in(RunMode::Ended, 10));
        assert_eq!(micros(1.5), 1_500_000);
        assert_eq!((micros(f64::NAN), micros(-1.0)), (0, 0), "never garbage on the wire");
        assert_eq!(clamp_i16(1e9), i16::MAX);
        let arming = Arming::default();
        assert!(arming.armed_in(RunMode::Running, 1, 10));
        arming.disarmed(1, 10);
        assert!(!arming.armed_in(RunMode::Paused, 1, 10), "a DISARM pauses: held disarmed where it was");
        assert!(arming.armed_in(RunMode::Paused, 1, 11), "until the run moves again (a step)");
        assert!(arming.armed_in(RunMode::Running, 1, 10), "or resumes");
        assert!(arming.armed_in(RunMode::Paused, 2, 10), "or a new run starts");
    }

    #[test]
    fn the_heartbeat_says_the_flavours_autopilot_and_the_arm_state() {
        let s = crate::mavlink::tests::paper_state();
        let apm::MavMessage::HEARTBEAT(h) = heartbeat(&s, Flavour::Px4, true) else { panic!("HEARTBEAT") };
        assert_eq!(h.autopilot, apm::MavAutopilot::MAV_AUTOPILOT_PX4);
        assert!(h.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        assert_eq!(h.system_status, apm::MavState::MAV_STATE_STANDBY, "armed but paused");
        let apm::MavMessage::HEARTBEAT(h) = heartbeat(&s, Flavour::Ardupilot, false) else { panic!() };
        assert_eq!(h.autopilot, apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert!(!h.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    }
}
