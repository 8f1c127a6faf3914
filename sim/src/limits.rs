//! When a run is lost: the scenario's [`Limits`] checked after every step. Tracking errors and
//! MAV attitudes past their bounds (diverged), a body below the ground once the chain has taken
//! off (hit the ground), a MAV held at a thrust limit for too long (saturated).

use crate::dynamics::Q5;
use crate::geometry::{FIRST_PAYLOAD, Point};
use crate::scenario::Limits;
use mluas_protocol::ExitStatus;

/// Height every MAV must pass before ground contact counts as a failure, m.
pub const TAKEOFF_HEIGHT: f64 = 0.1;

/// The limit checks' memory: whether the chain has taken off, how long each MAV has been saturated.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Watch {
    airborne: bool,
    saturated_since: [Option<f64>; 4],
    saturated_steps: [u64; 4],
}

/// What the checks look at after one step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Checked<'a> {
    /// Sim time, s.
    pub t: f64,
    /// e = q − q^d over [x, z, Θ1, Θ2, Θ3].
    pub error: &'a Q5,
    /// θ_i, each MAV's attitude, rad.
    pub attitude: &'a [f64; 4],
    /// The bodies ([`crate::plant::Plant::positions`]: rotors, link centres, hooks), m.
    pub at: &'a [Point; 10],
    /// Whether each hook carries a load.
    pub loaded: [bool; 3],
    /// Whether each MAV's thrust allocation is at a limit.
    pub saturated: &'a [bool; 4],
}

impl Watch {
    /// Checks `c` against `lim`: how the run ended, if it has.
    #[inline]
    pub(crate) fn check(&mut self, lim: &Limits, c: Checked) -> Option<ExitStatus> {
        let t = c.t;
        let names = ["x", "z", "theta1", "theta2", "theta3"];
        for (i, name) in names.iter().enumerate() {
            let bound = if i < 2 { lim.max_position_error } else { lim.max_angle_error };
            if c.error[i].abs() > bound {
                let reason = format!("|e_{name}| = {:.3} exceeds {bound}", c.error[i].abs());
                return Some(ExitStatus::Diverged { t, reason });
            }
        }
        for (i, th) in c.attitude.iter().enumerate() {
            if th.abs() > lim.max_attitude {
                let reason =
                    format!("MAV {} attitude |θ| = {:.3} rad exceeds {}", i + 1, th.abs(), lim.max_attitude);
                return Some(ExitStatus::Diverged { t, reason });
            }
        }
        if let Some(body) = self.below_ground(c.at, c.loaded) {
            return Some(ExitStatus::HitGround { t, body });
        }
        for i in 0..4 {
            if c.saturated[i] {
                self.saturated_steps[i] += 1;
                let since = *self.saturated_since[i].get_or_insert(t);
                if t - since > lim.max_saturation_time {
                    return Some(ExitStatus::ThrustSaturated { t, mav: i + 1 });
                }
            } else {
                self.saturated_since[i] = None;
            }
        }
        None
    }

    /// The first body below the ground, by name. The chain starts on the ground and the model has
    /// no ground contact: the ground is armed once every MAV has climbed above [`TAKEOFF_HEIGHT`],
    /// so a chain that folds before taking off is reported as diverged (the cause), not as
    /// touching the ground it never left.
    #[inline]
    fn below_ground(&mut self, at: &[Point; 10], loaded: [bool; 3]) -> Option<String> {
        if !self.airborne {
            self.airborne = (0..4).all(|i| at[i].y > TAKEOFF_HEIGHT);
        }
        let ground = if self.airborne { 0.0 } else { f64::NEG_INFINITY };
        if let Some(i) = at[..4].iter().position(|p| p.y < ground) {
            return Some(format!("mav{}", i + 1));
        }
        for j in 0..3 {
            if at[4 + j].y < ground {
                return Some(format!("link{}", j + 1));
            }
            if loaded[j] && at[FIRST_PAYLOAD + j].y < ground {
                return Some(format!("payload{}", j + 1));
            }
        }
        None
    }

    /// Steps each MAV spent at a thrust limit.
    pub(crate) fn saturated_steps(&self) -> [u64; 4] {
        self.saturated_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checked<'a>(t: f64, error: &'a Q5, at: &'a [Point; 10], saturated: &'a [bool; 4]) -> Checked<'a> {
        Checked { t, error, attitude: &[0.0; 4], at, loaded: [false; 3], saturated }
    }

    #[test]
    fn errors_past_their_bounds_diverge_naming_the_channel() {
        let mut w = Watch::default();
        let mut e = Q5::zeros();
        let up = [Point::new(0.0, 5.0); 10];
        assert_eq!(w.check(&Limits::default(), checked(1.0, &e, &up, &[false; 4])), None);
        e[3] = 1.3;
        let status = w.check(&Limits::default(), checked(1.0, &e, &up, &[false; 4]));
        assert!(
            matches!(status, Some(ExitStatus::Diverged { reason, .. }) if reason.starts_with("|e_theta2| = 1.300"))
        );
    }

    #[test]
    fn the_ground_counts_only_after_take_off() {
        let mut w = Watch::default();
        let e = Q5::zeros();
        let mut at = [Point::new(0.0, 0.0); 10];
        at[5].y = -0.05;
        assert_eq!(w.check(&Limits::default(), checked(0.1, &e, &at, &[false; 4])), None, "not yet airborne");
        let mut up = [Point::new(0.0, 1.0); 10];
        assert_eq!(w.check(&Limits::default(), checked(1.0, &e, &up, &[false; 4])), None);
        up[5].y = -0.05;
        let status = w.check(&Limits::default(), checked(2.0, &e, &up, &[false; 4]));
        assert_eq!(status, Some(ExitStatus::HitGround { t: 2.0, body: "link2".into() }));
    }

    #[test]
    fn saturation_ends_the_run_only_when_held_past_its_time() {
        let mut w = Watch::default();
        let lim = Limits { max_saturation_time: 0.5, ..Limits::default() };
        let (e, up) = (Q5::zeros(), [Point::new(0.0, 1.0); 10]);
        let mut sat = [false, true, false, false];
        assert_eq!(w.check(&lim, checked(1.0, &e, &up, &sat)), None);
        assert_eq!(w.check(&lim, checked(1.4, &e, &up, &sat)), None);
        sat[1] = false;
        assert_eq!(w.check(&lim, checked(1.45, &e, &up, &sat)), None, "a break resets the clock");
        sat[1] = true;
        assert_eq!(w.check(&lim, checked(1.5, &e, &up, &sat)), None);
        assert_eq!(
            w.check(&lim, checked(2.1, &e, &up, &sat)),
            Some(ExitStatus::ThrustSaturated { t: 2.1, mav: 2 })
        );
        assert_eq!(w.saturated_steps(), [0, 4, 0, 0]);
    }
}
