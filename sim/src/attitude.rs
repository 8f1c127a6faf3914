//! The MAV attitude loop (§III-B): u_di = −K_p (θ_i − θ_i^d) − K_v (θ̇_i − θ̇_i^d) on I_r θ̈_i = u_di.

use serde::{Deserialize, Serialize};

/// Attitude-loop gains, shared by the four MAVs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudeGains {
    /// K_p, N m/rad. Default: I_r ω² with ω = 25 rad/s, so the MAVs tilt well inside the chain's
    /// bandwidth.
    pub kp: f64,
    /// K_v, N m s/rad. Default: 2 ζ ω I_r with ζ = 1.
    pub kv: f64,
}

impl Default for AttitudeGains {
    fn default() -> Self {
        Self { kp: 158.0, kv: 12.65 }
    }
}

/// The torque u_di for a MAV at attitude θ (rate θ̇) tracking θ^d (rate θ̇^d). The angle error is
/// wrapped to (−π, π] so that a set-point across ±π turns the short way.
pub fn attitude_torque(g: &AttitudeGains, theta: f64, rate: f64, theta_d: f64, rate_d: f64) -> f64 {
    let e = wrap_angle(theta - theta_d);
    -g.kp * e - g.kv * (rate - rate_d)
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let w = a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor();
    if w <= -std::f64::consts::PI { w + two_pi } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_and_pushes_towards_the_set_point() {
        let g = AttitudeGains::default();
        assert!(attitude_torque(&g, 0.1, 0.0, 0.0, 0.0) < 0.0);
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        // 179° to −179° is a 2° turn, not 358°.
        let e = wrap_angle(179f64.to_radians() - (-179f64).to_radians());
        assert!((e + 2f64.to_radians()).abs() < 1e-12);
    }
}
