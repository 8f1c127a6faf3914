//! FOLLOW_TARGET (144) from a ground station or a tracker: the standard message for a moving
//! target's position and velocity, taken as a live estimate of the target (hook 2's object). Its
//! `lat`/`lon` are projected on the sim's heading ([`super::world::Home`]), `alt` (MSL) above home
//! is z, `vel` (NED, used when `est_capabilities` has bit 1) is projected the same way, and
//! `timestamp` is the fix's time since boot (the sim time, as every `time_boot_ms` here; 0: now).
//! The message has no acknowledgement: a refused estimate is answered with a STATUSTEXT naming the
//! field and the rule, from vehicle 2 (the MAV of link 2, whose object the target is).

use ::mavlink::dialects::ardupilotmega as apm;
use mluas_protocol::mission::TargetEstimate;
use mluas_protocol::state::Vec2;

use super::world::Home;
use super::{Asker, Vehicles};
use crate::realtime::Command;

/// The estimate a FOLLOW_TARGET carries, in sim coordinates.
pub fn estimate(home: &Home, m: &apm::FOLLOW_TARGET_DATA) -> TargetEstimate {
    let (lat, lon) = (f64::from(m.lat) * 1e-7, f64::from(m.lon) * 1e-7);
    let position = Vec2 { x: home.x_of(lat, lon), z: f64::from(m.alt) - home.alt };
    let velocity = if m.est_capabilities & 0b10 != 0 {
        let (north, east, down) = (f64::from(m.vel[0]), f64::from(m.vel[1]), f64::from(m.vel[2]));
        let (s, c) = home.heading.to_radians().sin_cos();
        Vec2 { x: north * c + east * s, z: -down }
    } else {
        Vec2::default()
    };
    // Whole milliseconds since boot, so any u64 maps to a finite time (validated by the loop).
    let t = (m.timestamp > 0).then_some(m.timestamp as f64 * 1e-3);
    TargetEstimate { position, velocity, t }
}

/// Takes a FOLLOW_TARGET: the estimate to the loop; a refusal as a STATUSTEXT to the sender.
pub async fn handle(v: &Vehicles, asker: &Asker, m: &apm::FOLLOW_TARGET_DATA) {
    let e = estimate(&v.home, m);
    if let Err(refusal) = v.handle.request(|r| Command::Target(e, r)).await {
        let text = format!("FOLLOW_TARGET refused: {refusal}");
        v.reply_text(asker, 1, apm::MavSeverity::MAV_SEVERITY_WARNING, &text);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_follow_target_is_placed_on_the_heading_with_its_velocity() {
        let home = Home::default();
        let (lat, lon) = home.lat_lon(14.0);
        let m = apm::FOLLOW_TARGET_DATA {
            timestamp: 30_500,
            est_capabilities: 0b11,
            lat: (lat * 1e7).round() as i32,
            lon: (lon * 1e7).round() as i32,
            alt: (home.alt + 0.5) as f32,
            vel: [0.2, 0.0, 0.0],
            ..Default::default()
        };
        let e = estimate(&home, &m);
        assert!((e.position.x - 14.0).abs() < 0.02, "{e:?}");
        assert!((e.position.z - 0.5).abs() < 1e-6);
        assert!((e.velocity.x - 0.2).abs() < 1e-6 && e.velocity.z == 0.0);
        assert_eq!(e.t, Some(30.5));
        // Without the velocity bit, a position only; without a timestamp, now.
        let e = estimate(&home, &apm::FOLLOW_TARGET_DATA { est_capabilities: 0b01, timestamp: 0, ..m });
        assert_eq!((e.velocity, e.t), (Vec2::default(), None));
    }
}
