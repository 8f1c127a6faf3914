//! The commanded manoeuvres of a [`Simulation`]: goto, Land, Return, a ground station's path,
//! offboard setpoints and hold, each a [`Route`] flown instead of the swoop (refused in the swoop,
//! whose Θ^d is not zero, and after the end); and the geofence, whose breach is an event and acts
//! as its [`FenceAction`] says (an action refused in the swoop waits for the swoop's end).

use super::{Event, ReplanError, Simulation};
use crate::fence::{FenceAction, FenceConfig};
use crate::geometry::Point;
use crate::mission::{ALTITUDE_MARGIN, MAX_ALTITUDE, MAX_CRUISE_SPEED, MAX_OBJECT_DISTANCE, MissionError};
use crate::route::{Bounds, MAX_WAYPOINTS, PathEnd, Route, Setpoint, Speeds};
use crate::scenario::ConfigError;
use crate::trajectory::{Phase, Start};

/// What an offboard setpoint became: followed as sent, or brought within the chain's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Followed {
    /// As sent (or the same as the one followed already).
    AsSent,
    /// Brought within the limits: what is flown.
    Limited(Setpoint),
}

impl Simulation {
    /// Flies `route` from now on, if a manoeuvre may begin now (not in the swoop, whose Θ^d is
    /// not zero, nor after the end). A tick asked and not answered is withdrawn.
    pub(super) fn fly(&mut self, route: impl FnOnce(Start, Speeds) -> Route) -> Result<(), ReplanError> {
        let speeds = self.speeds(self.cfg.mission.cruise_speed);
        self.fly_at(speeds, route)
    }

    /// A route's speeds: `horizontal`, and the timing's vertical ones.
    fn speeds(&self, horizontal: f64) -> Speeds {
        let timing = &self.cfg.timing;
        Speeds { horizontal, vertical: timing.vertical_speed, land: timing.land_speed }
    }

    fn fly_at(
        &mut self,
        speeds: Speeds,
        route: impl FnOnce(Start, Speeds) -> Route,
    ) -> Result<(), ReplanError> {
        if self.exit.is_some() {
            return Err(ReplanError::Ended);
        }
        let t = self.plant.time();
        if self.phase_at(t) == Phase::Swoop {
            return Err(ReplanError::Swooping);
        }
        let r = route(self.reference_start(t), speeds);
        self.route = Some(r);
        self.end_time = self.length.route_end_time(&r).max(t + self.cfg.dt);
        self.asked = None;
        Ok(())
    }

    /// The lowest the chain's centre may be flown to, m: its longest pendulum, and the margin.
    fn lowest_point(&self) -> f64 {
        self.cfg.plant.l_p.iter().copied().fold(0.0, f64::max) + ALTITUDE_MARGIN
    }

    /// Checks a commanded point of the chain's centre: `x` within reach of the origin, `z` between
    /// [`Simulation::lowest_point`] and [`MAX_ALTITUDE`]; `names` are its fields on the wire.
    fn check_point(&self, x: f64, z: f64, names: [&str; 2]) -> Result<(), MissionError> {
        let lowest = self.lowest_point();
        let fail = |field: &str, rule: String| MissionError { field: field.to_string(), rule };
        if !(x.is_finite() && x.abs() <= MAX_OBJECT_DISTANCE) {
            return Err(fail(
                names[0],
                format!("must be within ±{MAX_OBJECT_DISTANCE} m of the origin (got {x})"),
            ));
        }
        if !(z.is_finite() && (lowest..=MAX_ALTITUDE).contains(&z)) {
            return Err(fail(
                names[1],
                format!(
                    "must be in [max l_p + {ALTITUDE_MARGIN}, {MAX_ALTITUDE}] = [{lowest}, {MAX_ALTITUDE}] m, so the \
                     payloads hang clear of the ground (got {z})"
                ),
            ));
        }
        Ok(())
    }

    /// Goto: flies the chain's centre to (x, z), m, at the cruise speed (z at
    /// `timing.vertical_speed`) and holds it there until a new mission or manoeuvre. The objects
    /// wait; the swoop is not flown.
    pub fn goto(&mut self, x: f64, z: f64) -> Result<(), ReplanError> {
        self.check_point(x, z, ["x", "z"])?;
        self.fly(|from, speeds| Route::goto(from, x, z, speeds))
    }

    /// Land: stops where the chain is and descends at `timing.land_speed`; each loaded hook puts
    /// its object down at [`SET_DOWN_HEIGHT`], and the run ends [`ExitStatus::Landed`] when every
    /// MAV is below [`TAKEOFF_HEIGHT`].
    pub fn land_here(&mut self) -> Result<(), ReplanError> {
        self.fly(Route::land)
    }

    /// A ground station's plan without a pick: through each of `points` (x, z), m, in turn, at
    /// rest at each, at `speed` m/s (`None`: the cruise speed), then as `end` says (hold at the
    /// last, land there, or return and land). Each point is checked as a goto's (`waypoints[k].x`,
    /// `.z`); at most [`MAX_WAYPOINTS`]. The mission is not changed: a later one flies the swoop.
    pub fn fly_path(
        &mut self,
        points: &[(f64, f64)],
        end: PathEnd,
        speed: Option<f64>,
    ) -> Result<(), ReplanError> {
        let speed = speed.unwrap_or(self.cfg.mission.cruise_speed);
        crate::rule::Range::above(0.0, crate::mission::MAX_CRUISE_SPEED, "m/s")
            .check(speed)
            .map_err(|rule| MissionError { field: "cruise_speed".into(), rule })?;
        if points.len() > MAX_WAYPOINTS {
            return Err(ReplanError::Mission(MissionError {
                field: "waypoints".into(),
                rule: format!("at most {MAX_WAYPOINTS} waypoints (got {})", points.len()),
            }));
        }
        for (k, &(x, z)) in points.iter().enumerate() {
            self.check_point(x, z, [&format!("waypoints[{k}].x"), &format!("waypoints[{k}].z")])?;
        }
        if let PathEnd::Return { altitude, .. } = end {
            self.check_point(0.0, altitude, ["x", "altitude"])?;
        }
        self.fly_at(self.speeds(speed), |from, speeds| Route::path(from, points, end, speeds))
    }

    /// Return: flies back over the start (x = 0) at `altitude`, m, then lands there.
    pub fn return_to_start(&mut self, altitude: f64) -> Result<(), ReplanError> {
        self.check_point(0.0, altitude, ["x", "altitude"])?;
        self.fly(|from, speeds| Route::return_to(from, 0.0, altitude, speeds))
    }

    /// Offboard: follows `setpoint` from now on ([`Phase::Offboard`]), re-planned from the
    /// reference only when it differs from the one followed. A position is flown within the
    /// chain's reach and altitudes (see [`Simulation::goto`]), a velocity at most at the cruise
    /// speed limit ([`MAX_CRUISE_SPEED`]) and `timing.vertical_speed`, stopping at those edges;
    /// what is flown, if it is not what was sent. A value that is not finite is refused.
    pub fn offboard(&mut self, setpoint: Setpoint) -> Result<Followed, ReplanError> {
        let values = match setpoint {
            Setpoint::Position { x, z } => [("x", x), ("z", z)],
            Setpoint::Velocity { vx, vz } => [("vx", vx), ("vz", vz)],
        };
        if let Some((field, v)) = values.into_iter().find(|(_, v)| !v.is_finite()) {
            let rule = format!("must be a finite number (got {v})");
            return Err(ReplanError::Mission(MissionError { field: field.into(), rule }));
        }
        let bounds = self.bounds();
        let limits = self.speeds(MAX_CRUISE_SPEED);
        let limited = match setpoint {
            Setpoint::Position { x, z } => Setpoint::Position {
                x: x.clamp(-bounds.reach, bounds.reach),
                z: z.clamp(bounds.floor, bounds.ceiling),
            },
            Setpoint::Velocity { vx, vz } => Setpoint::Velocity {
                vx: vx.clamp(-limits.horizontal, limits.horizontal),
                vz: vz.clamp(-limits.vertical, limits.vertical),
            },
        };
        let followed = if limited == setpoint { Followed::AsSent } else { Followed::Limited(limited) };
        let t = self.plant.time();
        if self.exit.is_none() && self.route.is_some_and(|r| r.setpoint() == Some(setpoint)) {
            return Ok(followed);
        }
        let speeds = match setpoint {
            Setpoint::Position { .. } => self.speeds(self.cfg.mission.cruise_speed),
            Setpoint::Velocity { .. } => limits,
        };
        self.fly_at(speeds, |from, speeds| Route::offboard(from, setpoint, speeds, bounds))?;
        debug_assert!(self.phase_at(t) == Phase::Offboard);
        Ok(followed)
    }

    /// Hold: brakes the chain's centre to rest where it is and holds it there (PX4's Hold after
    /// offboard setpoints stop; a fence breach's `hold`).
    pub fn hold(&mut self) -> Result<(), ReplanError> {
        self.fly(|from, _| Route::hold(from))
    }

    /// Where a route may take the chain's centre.
    fn bounds(&self) -> Bounds {
        Bounds { reach: MAX_OBJECT_DISTANCE, floor: self.lowest_point(), ceiling: MAX_ALTITUDE }
    }

    /// Sets the geofence from the next step on, and in the config (a new run of this config
    /// keeps it); a breach is reported again if the chain is outside the new one.
    pub fn set_fence(&mut self, fence: FenceConfig) -> Result<(), ConfigError> {
        fence.validate().map_err(|(field, rule)| ConfigError::Field { field, rule })?;
        self.cfg.fence = fence;
        self.fence_breached = false;
        self.fence_pending = None;
        Ok(())
    }

    /// After the step to `t` with the bodies `at`: a MAV outside the fence is a breach (once,
    /// until all four are back inside), and its action is flown as soon as a manoeuvre may begin.
    pub(super) fn watch_fence(&mut self, t: f64, at: &[Point; 10], on_event: &mut dyn FnMut(Event)) {
        let fence = &self.cfg.fence;
        if fence.is_empty() {
            return;
        }
        match at[..4].iter().position(|p| !fence.contains(p.x)) {
            Some(i) if !self.fence_breached => {
                self.fence_breached = true;
                let action = fence.action;
                on_event(Event::FenceBreach { t, mav: i + 1, x: at[i].x, action });
                self.fence_pending = (action != FenceAction::Report).then_some(action);
            }
            None => self.fence_breached = false,
            Some(_) => {}
        }
        if let Some(action) = self.fence_pending {
            let altitude = self.cfg.fence.return_altitude.unwrap_or(self.cfg.mission.altitude);
            let done = match action {
                FenceAction::Report => Ok(()),
                FenceAction::Hold => self.hold(),
                FenceAction::Land => self.land_here(),
                FenceAction::Return => self.return_to_start(altitude.max(self.lowest_point())),
            };
            if !matches!(done, Err(ReplanError::Swooping)) {
                self.fence_pending = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{fly_until, served};
    use super::*;
    use crate::fence::{Zone, ZoneKind};
    use crate::geometry::{IX, IZ};
    use crate::simulation::ExitStatus;

    #[test]
    fn offboard_follows_positions_and_velocities_and_a_repeat_does_not_replan() {
        let mut sim = served();
        let mut events = Vec::new();
        fly_until(&mut sim, 5.0, &mut events);
        let low = Setpoint::Position { x: 2.0, z: 0.0 };
        let Followed::Limited(Setpoint::Position { z, .. }) = sim.offboard(low).unwrap() else { panic!() };
        assert!((z - sim.lowest_point()).abs() < 1e-12, "the floor: {z}");
        let to = Setpoint::Position { x: 3.0, z: 8.0 };
        assert_eq!(sim.offboard(to).unwrap(), Followed::AsSent);
        let route = *sim.route().unwrap();
        fly_until(&mut sim, 6.0, &mut events);
        assert_eq!(sim.offboard(to).unwrap(), Followed::AsSent);
        assert_eq!(sim.route(), Some(&route), "the same setpoint again: the same route");
        fly_until(&mut sim, 60.0, &mut events);
        let q = sim.plant().state().q;
        assert!((q[IX] - 3.0).abs() < 0.05 && (q[IZ] - 8.0).abs() < 0.05, "{q:?}");
        assert_eq!(sim.phase(), Phase::Offboard);
        let up = Setpoint::Velocity { vx: 9.0, vz: 0.25 };
        assert_eq!(sim.offboard(up).unwrap(), Followed::Limited(Setpoint::Velocity { vx: 5.0, vz: 0.25 }));
        fly_until(&mut sim, 80.0, &mut events);
        let qd = sim.plant().state().qd;
        assert!((qd[IZ] - 0.25).abs() < 0.05 && qd[IX] > 1.0, "{qd:?}");
        let nan = Setpoint::Velocity { vx: f64::NAN, vz: 0.0 };
        assert!(matches!(sim.offboard(nan), Err(ReplanError::Mission(e)) if e.field == "vx"));
        sim.hold().unwrap();
        fly_until(&mut sim, 120.0, &mut events);
        assert!(sim.plant().state().qd.fixed_rows::<2>(0).amax() < 0.05, "held");
        assert_eq!((sim.phase(), sim.exit()), (Phase::Reposition, None));
    }

    #[test]
    fn a_breach_is_reported_once_and_flies_its_action() {
        for (action, phase) in [
            (FenceAction::Report, Phase::Reach),
            (FenceAction::Hold, Phase::Reposition),
            (FenceAction::Land, Phase::Land),
            (FenceAction::Return, Phase::Return),
        ] {
            let mut sim = served();
            let zones = vec![
                Zone { kind: ZoneKind::Inclusion, spans: vec![[-10.0, 40.0]] },
                Zone { kind: ZoneKind::Exclusion, spans: vec![[5.0, 6.0]] },
            ];
            sim.set_fence(FenceConfig { action, return_altitude: None, zones }).unwrap();
            let mut events = Vec::new();
            fly_until(&mut sim, 40.0, &mut events);
            let breaches: Vec<_> = events.iter().filter(|e| matches!(e, Event::FenceBreach { .. })).collect();
            let [Event::FenceBreach { mav, x, action: said, t }] = breaches[..] else {
                panic!("{breaches:?}")
            };
            // The chain flies towards +x, its leading MAV (4) first.
            assert_eq!((*mav, *said), (4, action), "{breaches:?}");
            assert!((5.0..5.1).contains(x) && *t > 5.0, "{x} at {t}");
            let entered = events.iter().any(|e| matches!(e, Event::PhaseChange { to, .. } if *to == phase));
            assert!(entered || phase == Phase::Reach, "{action:?}: {events:?}");
            assert!(
                action != FenceAction::Report || sim.route().is_none(),
                "reported only: the swoop flies on"
            );
        }
        let mut sim = served();
        let bad = FenceConfig {
            zones: vec![Zone { kind: ZoneKind::Inclusion, spans: vec![[1.0, 0.0]] }],
            ..FenceConfig::default()
        };
        assert!(
            matches!(sim.set_fence(bad), Err(ConfigError::Field { field, .. }) if field == "fence.zones[0].spans")
        );
        assert!(sim.exit().is_none_or(ExitStatus::is_success));
    }
}
