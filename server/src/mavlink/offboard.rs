//! Offboard control: a companion computer streams position or velocity setpoints of the chain's
//! centre, as PX4 users steer every vehicle (MAVSDK's `offboard`), and the chain's reference
//! follows them ([`mluas_sim::route::Setpoint`], the same limits as every route; refused in the
//! swoop).
//!
//! | message | read as |
//! |---|---|
//! | `SET_POSITION_TARGET_LOCAL_NED` (84), frame `LOCAL_NED` | position x north, y east, z down from home (m), projected on the chain's plane; or, with the position ignored (type mask bits 0–2), velocity vx, vy, vz (m/s) |
//! | `SET_POSITION_TARGET_GLOBAL_INT` (86), a global frame | position lat/lon·1e7 and altitude in the frame; or velocity as above |
//!
//! A setpoint that gives neither a whole position nor a whole velocity, or in another frame, is
//! ignored (and counted as such nowhere else: it is not an error on the wire). Yaw, acceleration
//! and the across-track part of a position or velocity are not flown: the chain stays in its plane.
//!
//! The rules are PX4's: setpoints are followed only in Offboard mode (ArduPilot's Guided); the
//! switch to it is refused unless a setpoint came within the last [`LOSS_TIMEOUT`] (so stream
//! before switching, as MAVSDK's `offboard.start()` requires); and when they stop for that long the
//! chain brakes and holds (Hold), with a STATUSTEXT. Under `ardupilot` Guided is entered without a
//! setpoint too (the chain brakes and waits), and only a velocity setpoint times out, after
//! [`ARDUPILOT_VELOCITY_TIMEOUT`], as ArduCopter's Guided does.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::Phase;
use mluas_protocol::state::RunMode;
use mluas_sim::route::Setpoint;
use mluas_sim::simulation::Followed;
use tokio_util::sync::CancellationToken;

use super::flavour::Flavour;
use super::world::{Home, Scaling, SimPoint};
use super::{Asker, Vehicles};
use crate::realtime::{Command, RequestError};

/// How long PX4 waits for the next setpoint before its offboard failsafe (`COM_OF_LOSS_T`).
pub const LOSS_TIMEOUT: Duration = Duration::from_secs(1);
/// How long ArduCopter's Guided flies a velocity setpoint without the next.
pub const ARDUPILOT_VELOCITY_TIMEOUT: Duration = Duration::from_secs(3);
/// How often the loss of setpoints is looked for.
const WATCH_PERIOD: Duration = Duration::from_millis(100);

const IGNORE_POSITION: u16 = 0b111;
const IGNORE_VELOCITY: u16 = 0b111_000;

/// The last setpoint heard, and what was said about them.
#[derive(Debug, Default)]
pub struct Offboard {
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    /// The last setpoint, and when it came.
    last: Option<(Instant, Setpoint)>,
    /// The last setpoint said to be limited (said once while it is repeated).
    limited: Option<Setpoint>,
}

impl Offboard {
    fn inner(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The last setpoint, if it came within `timeout` of `now`.
    fn fresh(&self, now: Instant, timeout: Duration) -> Option<Setpoint> {
        self.inner().last.filter(|(at, _)| now.saturating_duration_since(*at) <= timeout).map(|(_, sp)| sp)
    }
}

/// A setpoint from its type mask, frame and values (position, velocity as sent).
fn read(
    home: &Home,
    mask: u16,
    frame: u8,
    position: [f64; 3],
    velocity: [f32; 3],
    scaling: Scaling,
) -> Option<Setpoint> {
    if mask & IGNORE_POSITION == 0 {
        let [x, y, z] = position;
        return match home.from_frame(frame, x, y, z, scaling) {
            Ok(SimPoint { x: Some(x), z: Some(z) }) => Some(Setpoint::Position { x, z }),
            _ => None,
        };
    }
    let local = frame == apm::MavFrame::MAV_FRAME_LOCAL_NED as u8;
    let global = matches!(frame, 0 | 3 | 5 | 6 | 10 | 11);
    if mask & IGNORE_VELOCITY == 0 && (local || global) {
        let [vn, ve, vd] = velocity.map(f64::from);
        let (s, c) = home.heading.to_radians().sin_cos();
        return Some(Setpoint::Velocity { vx: vn * c + ve * s, vz: -vd });
    }
    None
}

/// The setpoint a SET_POSITION_TARGET_* message carries, and the system it is for.
pub fn setpoint_of(home: &Home, msg: &apm::MavMessage) -> Option<(u8, Option<Setpoint>)> {
    match msg {
        apm::MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
            let p = [m.x, m.y, m.z].map(f64::from);
            let sp = read(
                home,
                m.type_mask.bits(),
                m.coordinate_frame as u8,
                p,
                [m.vx, m.vy, m.vz],
                Scaling::Float,
            );
            Some((m.target_system, sp))
        }
        apm::MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => {
            let p = [f64::from(m.lat_int), f64::from(m.lon_int), f64::from(m.alt)];
            let frame = m.coordinate_frame as u8;
            // Degrees·1e7 and m, in a global frame only.
            let local = frame == apm::MavFrame::MAV_FRAME_LOCAL_NED as u8;
            let sp = if local {
                None
            } else {
                read(home, m.type_mask.bits(), frame, p, [m.vx, m.vy, m.vz], Scaling::Int)
            };
            Some((m.target_system, sp))
        }
        _ => None,
    }
}

/// A setpoint from a companion computer: kept, and followed in Offboard mode; a setpoint brought
/// within the chain's limits is said once in a STATUSTEXT.
pub async fn handle(v: &Vehicles, asker: &Asker, target: u8, setpoint: Setpoint) {
    if v.link.targets(target).is_empty() {
        return;
    }
    v.offboard.inner().last = Some((Instant::now(), setpoint));
    if v.handle.snapshot().to_state().phase != Phase::Offboard {
        return;
    }
    match v.handle.request(|r| Command::Offboard(Some(setpoint), r)).await {
        Ok(Followed::Limited(flown)) => {
            let first = v.offboard.inner().limited.replace(setpoint) != Some(setpoint);
            if first {
                let text = match flown {
                    Setpoint::Position { x, z } => {
                        format!("offboard: flying to x {x:.2} m, z {z:.2} m, the chain's limit")
                    }
                    Setpoint::Velocity { vx, vz } => {
                        format!("offboard: flying at vx {vx:.2} m/s, vz {vz:.2} m/s, the chain's limit")
                    }
                };
                v.reply_text(asker, 1, apm::MavSeverity::MAV_SEVERITY_WARNING, &text);
            }
        }
        Ok(Followed::AsSent) => v.offboard.inner().limited = None,
        Err(RequestError::Refused(r)) => {
            let text = format!("offboard setpoint refused: {r}");
            v.reply_text(asker, 1, apm::MavSeverity::MAV_SEVERITY_WARNING, &text);
        }
        Err(_) => {}
    }
}

/// The setpoint a switch to Offboard flies now, or why it is refused.
pub fn entry(v: &Vehicles) -> Result<Setpoint, String> {
    match (v.offboard.fresh(Instant::now(), LOSS_TIMEOUT), v.telemetry.flavour) {
        (Some(sp), _) => Ok(sp),
        (None, Flavour::Ardupilot) => Ok(Setpoint::Velocity { vx: 0.0, vz: 0.0 }),
        (None, Flavour::Px4) => Err(format!(
            "Offboard refused: no setpoint in the last {} s; stream SET_POSITION_TARGET_LOCAL_NED first (PX4's rule)",
            LOSS_TIMEOUT.as_secs_f64()
        )),
    }
}

/// Watches for the setpoints to stop while they are followed: after the flavour's timeout the
/// chain brakes and holds, and every ground station is told.
pub async fn watch(v: Arc<Vehicles>, shutdown: CancellationToken) {
    let mut tick = tokio::time::interval(WATCH_PERIOD);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = shutdown.cancelled() => return,
        }
        let s = v.handle.snapshot().to_state();
        if s.phase != Phase::Offboard || !matches!(s.mode, RunMode::Running | RunMode::Failsafe) {
            continue;
        }
        let last = v.offboard.inner().last;
        let timeout = match (v.telemetry.flavour, last) {
            (Flavour::Px4, _) => LOSS_TIMEOUT,
            (Flavour::Ardupilot, Some((_, Setpoint::Velocity { .. }))) => ARDUPILOT_VELOCITY_TIMEOUT,
            (Flavour::Ardupilot, _) => continue,
        };
        if last.is_some_and(|(at, _)| at.elapsed() <= timeout) {
            continue;
        }
        if v.handle.request(|r| Command::Offboard(None, r)).await.is_ok() {
            let text = format!("offboard setpoints lost for {} s: holding", timeout.as_secs_f64());
            for msg in v.texts.status_text(apm::MavSeverity::MAV_SEVERITY_WARNING, &text) {
                for i in 0..4 {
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
    fn setpoints_are_read_in_the_chains_plane() {
        let home = Home { heading: 90.0, ..Home::default() };
        let pos = apm::MavMessage::SET_POSITION_TARGET_LOCAL_NED(apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 3.0,
            y: 5.0,
            z: -8.0,
            coordinate_frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask: apm::PositionTargetTypemask::from_bits_truncate(0b0000_1111_1111_1000),
            target_system: 1,
            ..Default::default()
        });
        let Some((1, Some(Setpoint::Position { x, z }))) = setpoint_of(&home, &pos) else { panic!() };
        assert!((x - 5.0).abs() < 1e-9 && z == 8.0, "east is along a heading of 90°: {x} {z}");
        let vel = apm::MavMessage::SET_POSITION_TARGET_LOCAL_NED(apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx: 0.0,
            vy: 1.5,
            vz: 0.5,
            coordinate_frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask: apm::PositionTargetTypemask::from_bits_truncate(0b0000_1111_1100_0111),
            target_system: 1,
            ..Default::default()
        });
        let Some((_, Some(Setpoint::Velocity { vx, vz }))) = setpoint_of(&home, &vel) else { panic!() };
        assert!((vx - 1.5).abs() < 1e-9 && vz == -0.5);
        let neither =
            apm::MavMessage::SET_POSITION_TARGET_LOCAL_NED(apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
                type_mask: apm::PositionTargetTypemask::from_bits_truncate(0b0000_1111_1111_1111),
                ..Default::default()
            });
        assert_eq!(setpoint_of(&home, &neither), Some((0, None)));
        let (lat, lon) = home.lat_lon(12.0);
        let global =
            apm::MavMessage::SET_POSITION_TARGET_GLOBAL_INT(apm::SET_POSITION_TARGET_GLOBAL_INT_DATA {
                lat_int: (lat * 1e7).round() as i32,
                lon_int: (lon * 1e7).round() as i32,
                alt: 6.0,
                coordinate_frame: apm::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                type_mask: apm::PositionTargetTypemask::from_bits_truncate(0b0000_1111_1111_1000),
                target_system: 2,
                ..Default::default()
            });
        let Some((2, Some(Setpoint::Position { x, z }))) = setpoint_of(&home, &global) else { panic!() };
        assert!((x - 12.0).abs() < 0.02 && (z - 6.0).abs() < 1e-6, "{x} {z}");
    }
}
