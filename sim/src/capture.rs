//! The objects waiting to be picked and their capture by the hooks (§V): where each object is
//! (at rest, or moving along its [`Track`]), plastic capture when an empty hook comes within the
//! capture radius slowly enough, and the misses said when a swoop ends with an object still
//! waiting (out of reach, or every contact too fast).

use crate::geometry::{FIRST_PAYLOAD, Point};
use crate::mission::{Mission, object_tracks};
use crate::objects::Track;
use crate::params::PlantParams;
use crate::plant::Plant;
use crate::trajectory::Trajectory;
use mluas_protocol::Event;
use mluas_protocol::events::MissReason;

/// The capture rule: how near and how slow a hook must be to take its object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CaptureRule {
    /// Largest hook-to-object distance of a capture, m.
    pub radius: f64,
    /// Largest hook speed relative to the object at a capture, m/s.
    pub max_speed: f64,
}

/// The three objects and how near each hook has come to its own.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Captures {
    /// How each object moves.
    tracks: [Track; 3],
    /// Whether any object moves (else positions are not updated).
    moving: bool,
    /// Where each object is now (a picked one: where it was picked), m.
    objects: [Point; 3],
    /// Whether each hook's object still waits on the ground.
    waiting: [bool; 3],
    /// The closest each hook has come to its object, m.
    closest: [f64; 3],
    /// The slowest hook-to-object speed of a contact too fast to capture, per hook, m/s.
    contact_speed: [Option<f64>; 3],
}

impl Captures {
    /// The objects of `mission`, placed where `trajectory` meets them, at its start.
    pub(crate) fn new(trajectory: &Trajectory, mission: &Mission, params: &PlantParams) -> Self {
        let tracks = object_tracks(trajectory, mission, params);
        Self {
            objects: tracks.map(|k| k.position(0.0)),
            moving: !tracks.iter().all(Track::at_rest),
            tracks,
            waiting: mission.object_masses.map(|m| m > 0.0),
            closest: [f64::INFINITY; 3],
            contact_speed: [None; 3],
        }
    }

    /// A new plan at `t`: objects still waiting (with a mass in `mission`, on a hook that carries
    /// nothing: `loads`) move to its places; the closest approaches start over.
    pub(crate) fn replan(
        &mut self,
        t: f64,
        trajectory: &Trajectory,
        mission: &Mission,
        params: &PlantParams,
        loads: [f64; 3],
    ) {
        self.waiting = core::array::from_fn(|j| loads[j] == 0.0 && mission.object_masses[j] > 0.0);
        let tracks = object_tracks(trajectory, mission, params);
        for (j, track) in tracks.iter().enumerate() {
            if self.waiting[j] {
                self.tracks[j] = *track;
                self.objects[j] = track.position(t);
            }
        }
        self.moving = !self.tracks.iter().all(Track::at_rest);
        self.closest = [f64::INFINITY; 3];
        self.contact_speed = [None; 3];
    }

    /// After a plant step to `t` with the bodies at `at` ([`Plant::positions`]): moves the objects,
    /// and captures each waiting one its hook reaches within `rule`, with mass `masses.0[j]` kg
    /// scaled by `masses.1[j]` (a fault's).
    #[inline]
    pub(crate) fn step(
        &mut self,
        t: f64,
        plant: &mut Plant,
        at: &[Point; 10],
        rule: CaptureRule,
        masses: (&[f64; 3], &[f64; 3]),
        on_event: &mut dyn FnMut(Event),
    ) {
        if self.moving {
            for j in 0..3 {
                if self.waiting[j] {
                    self.objects[j] = self.tracks[j].position(t);
                }
            }
        }
        for j in 0..3 {
            if !self.waiting[j] {
                continue;
            }
            let d = (at[FIRST_PAYLOAD + j] - self.objects[j]).norm();
            self.closest[j] = self.closest[j].min(d);
            if d > rule.radius {
                continue;
            }
            let velocity = self.tracks[j].velocity(t);
            let relative_speed = (plant.hook_velocity(j) - velocity).norm();
            if relative_speed > rule.max_speed {
                let slowest = self.contact_speed[j].map_or(relative_speed, |s| s.min(relative_speed));
                self.contact_speed[j] = Some(slowest);
                continue;
            }
            plant.capture(j, masses.0[j] * masses.1[j], velocity);
            self.waiting[j] = false;
            on_event(Event::Pick { t, hook: j + 1, miss_distance: d, relative_speed });
        }
    }

    /// The swoop ended at `t`: a miss for every object still waiting, and why.
    pub(crate) fn misses(&self, t: f64, on_event: &mut dyn FnMut(Event)) {
        for j in (0..3).filter(|&j| self.waiting[j]) {
            let contact_speed = self.contact_speed[j];
            let reason = if contact_speed.is_some() { MissReason::TooFast } else { MissReason::OutOfReach };
            on_event(Event::Miss {
                t,
                hook: j + 1,
                closest_distance: self.closest[j],
                reason,
                contact_speed,
            });
        }
    }

    /// Hook `j` put its object down at `at` (landing): it lies there, picked no more.
    pub(crate) fn set_down(&mut self, j: usize, at: Point) {
        self.objects[j] = at;
        self.waiting[j] = false;
    }

    /// Where each object is now.
    pub(crate) fn objects(&self) -> &[Point; 3] {
        &self.objects
    }

    /// Whether each hook's object still waits.
    pub(crate) fn waiting(&self) -> [bool; 3] {
        self.waiting
    }

    /// How object `j` moves.
    pub(crate) fn track(&self, j: usize) -> &Track {
        &self.tracks[j]
    }

    /// Each object's velocity at `t`, m/s (zero once picked: it rides the hook).
    pub(crate) fn velocities(&self, t: f64) -> [Point; 3] {
        core::array::from_fn(|j| if self.waiting[j] { self.tracks[j].velocity(t) } else { Point::zeros() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::Timing;
    use crate::plant::PlantState;
    use crate::trajectory::Start;

    fn rig(mission: &Mission) -> (Captures, Plant) {
        let p = PlantParams::default();
        let tr = crate::mission::plan(mission, &p, &Timing::default(), Start::default()).unwrap();
        (Captures::new(&tr, mission, &p), Plant::new(p, PlantState::default(), 1e-3))
    }

    const RULE: CaptureRule = CaptureRule { radius: 0.15, max_speed: 1.0 };

    /// The bodies with hook `j` at `p` and every other body far away.
    fn hook_at(j: usize, p: Point) -> [Point; 10] {
        let mut at = [Point::new(-100.0, 100.0); 10];
        at[FIRST_PAYLOAD + j] = p;
        at
    }

    #[test]
    fn a_hook_within_the_radius_takes_its_object_once_with_its_event() {
        let (mut c, mut plant) = rig(&Mission::default());
        let o = c.objects()[0];
        let mut events = Vec::new();
        let near = hook_at(0, o + Point::new(0.1, 0.0));
        c.step(1.0, &mut plant, &near, RULE, (&[0.5; 3], &[1.0; 3]), &mut |e| events.push(e));
        assert_eq!(c.waiting(), [false, true, true]);
        assert_eq!(plant.model().loads[0], 0.5, "the object's mass is on the hook");
        assert!(
            matches!(events[..], [Event::Pick { hook: 1, miss_distance, .. }] if (miss_distance - 0.1).abs() < 1e-12)
        );
        c.step(1.1, &mut plant, &hook_at(0, o), RULE, (&[0.5; 3], &[1.0; 3]), &mut |e| events.push(e));
        assert_eq!(events.len(), 1, "a picked object is not picked again");
    }

    #[test]
    fn misses_say_how_near_each_hook_came_and_a_fast_contact_is_too_fast() {
        let (mut c, mut plant) = rig(&Mission::default());
        let o = c.objects()[1];
        c.step(
            1.0,
            &mut plant,
            &hook_at(1, o + Point::new(0.4, 0.0)),
            RULE,
            (&[0.5; 3], &[1.0; 3]),
            &mut |_| {},
        );
        let fast = CaptureRule { max_speed: -1.0, ..RULE }; // every contact is too fast
        c.step(1.1, &mut plant, &hook_at(2, c.objects()[2]), fast, (&[0.5; 3], &[1.0; 3]), &mut |_| {});
        let mut misses = Vec::new();
        c.misses(2.0, &mut |e| misses.push(e));
        assert_eq!(misses.len(), 3);
        assert!(
            matches!(misses[1], Event::Miss { hook: 2, reason: MissReason::OutOfReach, closest_distance, .. }
            if (closest_distance - 0.4).abs() < 1e-12)
        );
        assert!(matches!(
            misses[2],
            Event::Miss { hook: 3, reason: MissReason::TooFast, contact_speed: Some(_), .. }
        ));
        assert!(
            matches!(misses[0], Event::Miss { hook: 1, closest_distance, .. } if closest_distance > 50.0)
        );
    }

    #[test]
    fn a_replan_moves_only_the_objects_still_waiting() {
        let mission = Mission::default();
        let (mut c, mut plant) = rig(&mission);
        let o = c.objects()[0];
        c.step(1.0, &mut plant, &hook_at(0, o), RULE, (&[0.5; 3], &[1.0; 3]), &mut |_| {});
        let mut further = mission;
        further.object.x += 2.0;
        let p = PlantParams::default();
        let tr = crate::mission::plan(&further, &p, &Timing::default(), Start::default()).unwrap();
        c.replan(1.0, &tr, &further, &p, plant.model().loads);
        assert_eq!(c.objects()[0], o, "the picked object stays where it was picked");
        assert!(
            (c.objects()[1].x - further.object.x).abs() < 1e-9,
            "hook 2's object is the mission's object"
        );
        assert_eq!(c.waiting(), [false, true, true]);
        assert_eq!(c.velocities(1.0), [Point::zeros(); 3], "objects at rest");
    }
}
