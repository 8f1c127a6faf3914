//! Live estimates of the target (hook 2's object) and the intercept planned from them: each
//! estimate re-plans the swoop to meet the target where it predicts it, at most once per
//! [`REPLAN_INTERVAL`] (a later estimate waits: pending), never in the swoop (committed: a
//! re-plan there would jump Θ^d), never into the past; an intercept that cannot be flown at all
//! aborts the swoop (altitude held, the cruise on). The estimates come from a ground station or
//! from the scenario's simulated [`Tracker`].

use crate::geometry::Point;
use crate::mission::{MAX_PLAN_HORIZON, Mission, ObjectLocation, Timing, plan};
use crate::objects::{MAX_OBJECT_SPEED, ObjectMotion, Track};
use crate::params::PlantParams;
use crate::tracker::{Tracker, TrackerConfig};
use crate::trajectory::{Phase, Trajectory};
use mluas_protocol::Event;
use mluas_protocol::mission::{MAX_TARGET_AGE, TargetEstimate, TargetOutcome};

/// At most one re-plan from target estimates per this interval, s: a later estimate waits for it.
pub const REPLAN_INTERVAL: f64 = 1.0;

/// A target estimate that cannot be taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// A field is invalid.
    #[error("{field}: {rule}")]
    Invalid {
        /// The field, as spelled on the wire.
        field: String,
        /// The rule it broke.
        rule: String,
    },
    /// The run has ended.
    #[error("the run has ended")]
    Ended,
    /// Hook 2 has no object left to pick.
    #[error("hook 2 has no object left to pick: there is no target to plan for")]
    NoTarget,
}

/// What a plan from an estimate starts from: the mission and model, and the plan flown now.
#[derive(Clone, Copy)]
pub(crate) struct Planning<'a> {
    /// The mission flown.
    pub mission: &'a Mission,
    /// The plant's parameters.
    pub plant: &'a PlantParams,
    /// The plan's timing.
    pub timing: &'a Timing,
    /// The plan flown now.
    pub trajectory: &'a Trajectory,
}

impl<'a> Planning<'a> {
    /// The mission, model and timing of `cfg`, and the plan flown now.
    pub(crate) fn of(cfg: &'a crate::scenario::ScenarioConfig, trajectory: &'a Trajectory) -> Self {
        Self { mission: &cfg.mission, plant: &cfg.plant, timing: &cfg.timing, trajectory }
    }
}

/// What an estimate did to the plan.
pub(crate) struct Taken {
    /// Re-planned, pending, committed or aborted.
    pub outcome: TargetOutcome,
    /// Why the plan was kept or aborted.
    pub reason: Option<String>,
    /// The new plan, if the estimate made one.
    pub plan: Option<Trajectory>,
}

/// The latest estimate, the re-planning it drives, and the simulated tracker if there is one.
pub(crate) struct Intercept {
    /// The latest live estimate, its `t` filled in.
    estimate: Option<TargetEstimate>,
    /// When the plan was last made from an estimate, s.
    planned_at: f64,
    /// Whether a newer estimate waits for [`REPLAN_INTERVAL`] to pass.
    pending: bool,
    /// Whether the plan has a swoop (not since an intercept was aborted).
    swoop_planned: bool,
    tracker: Option<Tracker>,
    /// The event of the last re-plan or abort, reported at the next step.
    event: Option<Event>,
}

/// Where estimate `e` predicts the target at `t`: at constant velocity from its fix, m.
fn predicted(e: &TargetEstimate, t: f64) -> Point {
    let age = t - e.t.unwrap_or(t);
    Point::new(e.position.x + e.velocity.x * age, e.position.z + e.velocity.z * age)
}

fn invalid<T>(field: &str, rule: String) -> Result<T, TargetError> {
    Err(TargetError::Invalid { field: field.into(), rule })
}

impl Intercept {
    /// No estimate yet; the tracker of `tracker`, if it is on.
    pub(crate) fn new(tracker: TrackerConfig) -> Self {
        Self {
            estimate: None,
            planned_at: f64::NEG_INFINITY,
            pending: false,
            swoop_planned: true,
            tracker: tracker.is_active().then(|| Tracker::new(tracker, 0.0)),
            event: None,
        }
    }

    /// A new mission at `t`: its object replaces the estimate, and the tracker starts over.
    pub(crate) fn restart(&mut self, t: f64) {
        self.estimate = None;
        self.pending = false;
        self.swoop_planned = true;
        if let Some(k) = &mut self.tracker {
            k.restart(t);
        }
    }

    /// The latest estimate.
    pub(crate) fn estimate(&self) -> Option<&TargetEstimate> {
        self.estimate.as_ref()
    }

    /// Where the latest estimate puts the target at `t` (not below the ground), m.
    pub(crate) fn predicted(&self, t: f64) -> Option<Point> {
        self.estimate.map(|e| {
            let p = predicted(&e, t);
            Point::new(p.x, p.y.max(0.0))
        })
    }

    /// Whether an estimate waits for its interval to pass.
    pub(crate) fn is_pending(&self) -> bool {
        self.pending
    }

    /// When a pending estimate will be planned from, s.
    pub(crate) fn replan_at(&self) -> Option<f64> {
        self.pending.then_some(self.planned_at + REPLAN_INTERVAL)
    }

    /// The event of the last re-plan or abort, once.
    pub(crate) fn take_event(&mut self) -> Option<Event> {
        self.event.take()
    }

    /// The simulated tracker's fix of `truth` due at `t0`, if any.
    pub(crate) fn fix(&mut self, t0: f64, truth: &Track) -> Option<TargetEstimate> {
        self.tracker.as_mut()?.poll(t0, |t| (truth.position(t), truth.velocity(t)))
    }

    /// At the start of a step at `t0`: a pending estimate is committed in the swoop, or planned
    /// from once its interval has passed (the new plan returned).
    pub(crate) fn due(&mut self, t0: f64, ctx: Planning) -> Option<Trajectory> {
        if !self.pending {
            return None;
        }
        if ctx.trajectory.phase(t0) == Phase::Swoop {
            self.pending = false; // committed
            return None;
        }
        if t0 < self.planned_at + REPLAN_INTERVAL {
            return None;
        }
        self.plan(t0, ctx).1 // an abort is its own event
    }

    /// Takes `estimate` at `now` (a step is `dt`): it drives the plan from now on, outside the
    /// swoop at once or after the interval, in the swoop kept but not planned from.
    pub(crate) fn take(
        &mut self,
        estimate: TargetEstimate,
        now: f64,
        dt: f64,
        ctx: Planning,
    ) -> Result<Taken, TargetError> {
        let (p, v) = (estimate.position, estimate.velocity);
        for (field, x) in [("position.x", p.x), ("position.z", p.z), ("velocity.x", v.x), ("velocity.z", v.z)]
        {
            if !x.is_finite() {
                return invalid(field, format!("must be a finite number (got {x})"));
            }
        }
        if p.z < 0.0 {
            return invalid("position.z", format!("must be at or above the ground, z ≥ 0 (got {})", p.z));
        }
        if v.x.hypot(v.z) > MAX_OBJECT_SPEED {
            return invalid(
                "velocity",
                format!("must be at most {MAX_OBJECT_SPEED} m/s (got {})", v.x.hypot(v.z)),
            );
        }
        let fix = estimate.t.unwrap_or(now);
        if !(fix.is_finite() && fix <= now + 0.5 * dt && fix >= now - MAX_TARGET_AGE) {
            return invalid(
                "t",
                format!("must be within [now − {MAX_TARGET_AGE}, now] s (now = {now}, got {fix})"),
            );
        }
        self.estimate = Some(TargetEstimate { t: Some(fix), ..estimate });
        let taken = |outcome, reason, plan| Ok(Taken { outcome, reason, plan });
        if ctx.trajectory.phase(now) == Phase::Swoop {
            self.pending = false;
            return taken(TargetOutcome::Committed, None, None);
        }
        if now < self.planned_at + REPLAN_INTERVAL {
            self.pending = true;
            return taken(TargetOutcome::Pending, None, None);
        }
        match self.plan(now, ctx) {
            (Retarget::Replanned, plan) => taken(TargetOutcome::Replanned, None, plan),
            (Retarget::Kept(why), plan) => taken(TargetOutcome::Committed, Some(why), plan),
            (Retarget::Aborted(why), plan) => taken(TargetOutcome::Aborted, Some(why), plan),
        }
    }

    /// Re-plans to meet the target where the latest estimate predicts it (constant velocity from
    /// its fix), moving only the swoop: the plan keeps the current plan's start, so its climb and
    /// cruise, x^d and z^d outside the swoop, are the same functions of time (no jump), and its
    /// swoop may not begin before `now`. A swoop that would have had to begin already keeps the
    /// current one (committed: the best that can still be flown); an intercept that cannot be
    /// flown at all plans no swoop (altitude held, the cruise on), said once, when the swoop goes.
    fn plan(&mut self, now: f64, ctx: Planning) -> (Retarget, Option<Trajectory>) {
        let Some(e) = self.estimate else { return (Retarget::Replanned, None) };
        let current = ctx.trajectory;
        let start = current.start();
        // Where the estimate puts the target when the plan starts (the motion starts there).
        let placed = predicted(&e, start.t);
        let v = Point::new(e.velocity.x, e.velocity.z);
        let mut m = *ctx.mission;
        m.object = ObjectLocation { x: placed.x, z: placed.y.max(0.0) };
        m.object_motions[1] = ObjectMotion::Velocity { vx: v.x, vz: v.y };
        self.planned_at = now;
        self.pending = false;
        let why = match plan(&m, ctx.plant, ctx.timing, start) {
            Ok(tr) if tr.swoop_window().0 >= now => {
                let intercept = [tr.spec().x_o, tr.spec().z_o];
                self.event =
                    Some(Event::InterceptReplanned { t: now, grasp_time: tr.grasp_time(), intercept });
                self.swoop_planned = true;
                return (Retarget::Replanned, Some(tr));
            }
            Ok(tr) => {
                let late = format!(
                    "to meet the target at t = {:.2} s the swoop would have begun at {:.2} s, before now ({now:.2} s)",
                    tr.grasp_time(),
                    tr.swoop_window().0
                );
                if self.swoop_planned {
                    return (Retarget::Kept(format!("{late}: the planned swoop is kept")), None);
                }
                format!("object_motions[1]: no intercept: {late}")
            }
            Err(e) => e.to_string(),
        };
        if std::mem::replace(&mut self.swoop_planned, false) {
            self.event = Some(Event::InterceptAborted { t: now, reason: why.clone() });
        }
        // No swoop within the plan's horizon: the same climb and cruise, the grasp far ahead.
        let mut held = *current.spec();
        let (t_c, x_c) = current.cruise_start();
        held.x_o = x_c + held.v_h * (now - t_c + MAX_PLAN_HORIZON);
        (Retarget::Aborted(why), Some(Trajectory::new(held, start)))
    }
}

/// What re-planning to an estimate did.
enum Retarget {
    Replanned,
    /// The current plan kept, and why.
    Kept(String),
    /// No swoop, and why.
    Aborted(String),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Start;
    use mluas_protocol::state::Vec2;

    fn paper() -> (Mission, PlantParams, Timing, Trajectory) {
        let (m, p, t) = (Mission::default(), PlantParams::default(), Timing::default());
        let tr = plan(&m, &p, &t, Start::default()).unwrap();
        (m, p, t, tr)
    }

    fn estimate(x: f64, vx: f64, t: Option<f64>) -> TargetEstimate {
        TargetEstimate { position: Vec2 { x, z: 0.0 }, velocity: Vec2 { x: vx, z: 0.0 }, t }
    }

    #[test]
    fn an_estimate_re_plans_then_waits_out_the_interval_then_is_planned_from() {
        let (m, p, t, tr) = paper();
        let ctx = Planning { mission: &m, plant: &p, timing: &t, trajectory: &tr };
        let mut i = Intercept::new(TrackerConfig::default());
        let x = m.object.x + 0.5;
        let first = i.take(estimate(x, 0.0, None), 10.0, 1e-3, ctx).unwrap();
        assert_eq!(first.outcome, TargetOutcome::Replanned);
        let moved = first.plan.expect("a new plan");
        assert!((moved.spec().x_o - x).abs() < 1e-9, "the plan meets the estimate");
        assert!(matches!(i.take_event(), Some(Event::InterceptReplanned { t, .. }) if t == 10.0));
        let ctx = Planning { trajectory: &moved, ..ctx };
        let second = i.take(estimate(x + 0.2, 0.0, None), 10.5, 1e-3, ctx).unwrap();
        assert_eq!((second.outcome, second.plan.is_none()), (TargetOutcome::Pending, true));
        assert_eq!(i.replan_at(), Some(11.0));
        assert!(i.due(10.9, ctx).is_none(), "not before the interval has passed");
        let later = i.due(11.0, ctx).expect("planned from once it has");
        assert!((later.spec().x_o - (x + 0.2)).abs() < 1e-9);
        assert_eq!(later.start(), tr.start(), "a re-plan keeps the plan's start: no jump");
    }

    #[test]
    fn estimates_are_checked_field_by_field_and_the_swoop_commits() {
        let (m, p, t, tr) = paper();
        let ctx = Planning { mission: &m, plant: &p, timing: &t, trajectory: &tr };
        let mut i = Intercept::new(TrackerConfig::default());
        let bad = |e: TargetEstimate, now: f64, i: &mut Intercept| match i.take(e, now, 1e-3, ctx) {
            Err(TargetError::Invalid { field, .. }) => field,
            _ => panic!("refused"),
        };
        assert_eq!(bad(estimate(f64::NAN, 0.0, None), 1.0, &mut i), "position.x");
        assert_eq!(bad(estimate(1.0, 9.0, None), 1.0, &mut i), "velocity");
        assert_eq!(bad(estimate(1.0, 0.0, Some(2.0)), 1.0, &mut i), "t");
        assert!(i.estimate().is_none(), "a refused estimate changes nothing");
        let (s0, _) = tr.swoop_window();
        let taken = i.take(estimate(m.object.x, 0.0, None), s0 + 0.5, 1e-3, ctx).unwrap();
        assert_eq!((taken.outcome, taken.plan.is_none()), (TargetOutcome::Committed, true));
        assert_eq!(i.predicted(s0 + 1.5).map(|p| p.x), Some(m.object.x));
    }

    #[test]
    fn an_intercept_that_cannot_be_flown_aborts_once_and_holds_the_cruise() {
        let (m, p, t, tr) = paper();
        let ctx = Planning { mission: &m, plant: &p, timing: &t, trajectory: &tr };
        let mut i = Intercept::new(TrackerConfig::default());
        // An object racing away at the speed limit: the cruise never catches it.
        let taken = i.take(estimate(m.object.x, MAX_OBJECT_SPEED, None), 5.0, 1e-3, ctx).unwrap();
        assert_eq!(taken.outcome, TargetOutcome::Aborted, "{:?}", taken.reason);
        let held = taken.plan.expect("a plan with no swoop");
        assert!(held.grasp_time() > 1000.0, "the grasp far ahead");
        assert!(matches!(i.take_event(), Some(Event::InterceptAborted { .. })));
        let ctx = Planning { trajectory: &held, ..ctx };
        let again = i.take(estimate(m.object.x, MAX_OBJECT_SPEED, None), 6.0, 1e-3, ctx).unwrap();
        assert_eq!(again.outcome, TargetOutcome::Aborted);
        assert!(i.take_event().is_none(), "an abort is said once");
    }
}
