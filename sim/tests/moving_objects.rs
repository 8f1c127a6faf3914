//! Objects that move: the plan intercepts them, the physics moves them, the capture is made at
//! their velocity (or refused as too fast), and an impossible intercept is refused with its rule.

mod common;

use common::picked_hooks;
use mluas_protocol::mission::{TargetAccepted, TargetEstimate, TargetOutcome};
use mluas_protocol::state::Vec2;
use mluas_protocol::{MissReason, TrajectoryKind};
use mluas_sim::mission::{Mission, ObjectLocation, Timing, plan};
use mluas_sim::objects::{ObjectMotion, Waypoint};
use mluas_sim::params::PlantParams;
use mluas_sim::run::{RunOutput, run};
use mluas_sim::scenario::{RunLength, ScenarioConfig};
use mluas_sim::simulation::{Event, ExitStatus, Simulation, StepOutcome, TargetError};
use mluas_sim::trajectory::{Phase, Reference, Start};

/// The paper scenario with every object moving at `vx` along x, placed so that the cruise meets
/// object 2 at 50 s as in the paper: x_o = (v_h − vx) · 50.
fn moving(vx: f64) -> ScenarioConfig {
    let mut cfg = ScenarioConfig::default();
    let m = &mut cfg.mission;
    m.object = ObjectLocation { x: (m.cruise_speed - vx) * 50.0, z: 0.5 };
    m.object_motions = [ObjectMotion::Velocity { vx, vz: 0.0 }; 3];
    cfg
}

fn fly(cfg: ScenarioConfig) -> RunOutput {
    run(cfg, 100.0, 0.01).expect("a valid scenario")
}

#[test]
fn the_aismc_picks_all_three_objects_moving_either_way_at_up_to_two_tenths() {
    for vx in [-0.2, -0.1, 0.1, 0.2] {
        let out = fly(moving(vx));
        let s = &out.summary;
        assert!(matches!(s.exit_status, Some(ExitStatus::Completed { .. })), "vx {vx}: {:?}", s.exit_status);
        assert_eq!(
            picked_hooks(&out.summary.picks),
            [1, 2, 3],
            "vx {vx}: picks {:?} misses {:?}",
            s.picks,
            s.misses
        );
        for p in &s.picks {
            let Event::Pick { t, relative_speed, .. } = p else { unreachable!() };
            // Met about the bottom of the dip (50 s). The slower the hook closes along x, the
            // earlier the dip's descent alone brings it within the radius: measured 47.66 s at
            // vx = 0.2 (closing at 0.05 m/s), 49.67–49.74 s at vx = −0.2.
            assert!((47.0..50.0).contains(t), "vx {vx}: pick at {t}");
            // The hook's speed relative to the moving object: the cruise's |v_h − vx| along x, plus
            // the last of the dip's descent (measured within +0.06 m/s of it).
            let closing = (0.25 - vx).abs();
            assert!((closing - 0.03..closing + 0.07).contains(relative_speed), "vx {vx}: {relative_speed}");
        }
        assert!(s.max_z_error_after_first_pick < 0.05, "vx {vx}: {}", s.max_z_error_after_first_pick);
    }
}

#[test]
fn the_plan_meets_a_moving_object_where_it_will_be() {
    let p = PlantParams::default();
    let cfg = moving(0.1);
    let tr = plan(&cfg.mission, &p, &Timing::default(), Start::default()).unwrap();
    // 0.25 t = 7.5 + 0.1 t at t = 50 s, at x = 12.5 m.
    assert!((tr.grasp_time() - 50.0).abs() < 1e-9, "{}", tr.grasp_time());
    assert!((tr.spec().x_o - 12.5).abs() < 1e-9, "{}", tr.spec().x_o);
    // The same objects at rest, placed at their meeting point, give the same plan.
    let rest = plan(&Mission::default(), &p, &Timing::default(), Start::default()).unwrap();
    assert!((rest.grasp_time() - tr.grasp_time()).abs() < 1e-9);
}

#[test]
fn an_intercept_that_cannot_be_flown_is_refused_with_its_rule() {
    let p = PlantParams::default();
    let refuse = |m: Mission| plan(&m, &p, &Timing::default(), Start::default()).unwrap_err();
    // Faster than the chain cruises, moving away: never met.
    let e = refuse(Mission {
        object_motions: [ObjectMotion::Velocity { vx: 0.3, vz: 0.0 }; 3],
        ..Default::default()
    });
    assert_eq!(e.field, "object_motions[1]");
    assert!(e.rule.contains("no intercept") && e.rule.contains("ahead"), "{e}");
    // Coming so fast it would pass under the chain before the swoop can begin.
    let e = refuse(Mission {
        object_motions: [ObjectMotion::Velocity { vx: -0.2, vz: 0.0 }; 3],
        ..Default::default()
    });
    assert_eq!(e.field, "object.x");
    assert!(e.rule.contains("behind"), "{e}");
    // A path climbing to where the dip could not leave its margin over it.
    let up =
        ObjectMotion::Path { waypoints: vec![Waypoint { t: 40.0, dx: 0.0, dz: 6.0 }].try_into().unwrap() };
    let e = refuse(Mission {
        object_motions: [ObjectMotion::Rest, up, ObjectMotion::Rest],
        ..Default::default()
    });
    assert_eq!(e.field, "altitude", "{e}");
    // And a bad motion names its field before anything is planned.
    let e = refuse(Mission {
        object_motions: [
            ObjectMotion::Rest,
            ObjectMotion::Velocity { vx: f64::NAN, vz: 0.0 },
            ObjectMotion::Rest,
        ],
        ..Default::default()
    });
    assert_eq!(e.field, "object_motions[1].vx");
}

#[test]
fn a_contact_faster_than_the_hook_can_close_is_a_miss_too_fast() {
    let mut cfg = moving(-0.2);
    // The hooks meet these objects at about 0.45 m/s: a hook that closes only below 0.2 m/s misses.
    cfg.max_capture_speed = 0.2;
    let out = fly(cfg);
    assert!(out.summary.picks.is_empty(), "{:?}", out.summary.picks);
    assert_eq!(out.summary.misses.len(), 3);
    for m in &out.summary.misses {
        let Event::Miss { reason, contact_speed, closest_distance, .. } = m else { panic!("{m:?}") };
        assert_eq!(*reason, MissReason::TooFast);
        assert!(contact_speed.is_some_and(|v| v > 0.2), "{contact_speed:?}");
        assert!(*closest_distance <= 0.15);
    }
}

#[test]
fn the_same_moving_scenario_gives_the_same_run() {
    let (a, b) = (fly(moving(0.2)), fly(moving(0.2)));
    assert_eq!(a.samples.len(), b.samples.len());
    for (x, y) in a.samples.iter().zip(&b.samples) {
        assert_eq!(x.state, y.state);
    }
    assert_eq!(a.summary.picks, b.summary.picks);
}

/// Flies `cfg` for `duration` s, sending the target estimate `estimate(t, sim)` at every whole
/// second (none if it answers `None`); returns the events, the reference at every step and the
/// estimates' answers.
fn fly_tracked(
    cfg: ScenarioConfig,
    duration: f64,
    mut estimate: impl FnMut(f64, &Simulation) -> Option<TargetEstimate>,
) -> (Vec<Event>, Vec<Reference>, Vec<TargetAccepted>) {
    let mut sim = Simulation::new(cfg, RunLength::fixed(duration).unwrap()).unwrap();
    let (mut events, mut refs, mut answers) = (Vec::new(), Vec::new(), Vec::new());
    while sim.step(&mut |e| events.push(e)) == StepOutcome::Stepped {
        refs.push(sim.trajectory().at(sim.plant().time()));
        let steps = sim.plant().steps();
        if steps.is_multiple_of(1000)
            && let Some(e) = estimate(sim.plant().time(), &sim)
            && let Ok(a) = sim.update_target(e)
        {
            answers.push(a);
        }
    }
    (events, refs, answers)
}

/// The truth, as a perfect tracker reports it: hook 2's object where it is, moving as it moves.
fn truthful(t: f64, sim: &Simulation) -> Option<TargetEstimate> {
    let (p, v) = (sim.objects()[1], sim.object_velocities()[1]);
    Some(TargetEstimate { position: Vec2 { x: p.x, z: p.y }, velocity: Vec2 { x: v.x, z: v.y }, t: Some(t) })
}

/// The objects speed up from 0.1 to 0.15 m/s at 25 s. The mission's path says so (it is the
/// truth the physics follows), but once estimates come in only they drive the plan, and a
/// constant-velocity estimate learns of the change only when it happens.
fn speeding_up() -> ScenarioConfig {
    let mut cfg = moving(0.1);
    cfg.mission.trajectory = TrajectoryKind::Smooth;
    let truth = ObjectMotion::Path {
        waypoints: vec![
            Waypoint { t: 25.0, dx: 2.5, dz: 0.0 },
            Waypoint { t: 100.0, dx: 2.5 + 0.15 * 75.0, dz: 0.0 },
        ]
        .try_into()
        .unwrap(),
    };
    cfg.mission.object_motions = [truth; 3];
    cfg
}

#[test]
fn a_target_that_speeds_up_is_still_picked_after_a_jump_free_re_plan() {
    let (events, refs, answers) = fly_tracked(speeding_up(), 100.0, truthful);
    assert_eq!(picked_hooks(&events), [1, 2, 3], "{events:?}");
    // The smooth reference cruises at x^d = 0.25 t − 1.25 after its 10 s speed ramp.
    let replans: Vec<&Event> =
        events.iter().filter(|e| matches!(e, Event::InterceptReplanned { .. })).collect();
    // Before 25 s the estimates say 0.1 m/s: 0.25 t − 1.25 = 7.5 + 0.1 t at 58.33 s.
    let Some(Event::InterceptReplanned { grasp_time, .. }) = replans.first() else { panic!("{events:?}") };
    assert!((grasp_time - 8.75 / 0.15).abs() < 1e-6, "{grasp_time}");
    let Some(Event::InterceptReplanned { grasp_time, intercept, .. }) = replans.last() else {
        panic!("{events:?}")
    };
    // After it, 0.15 m/s: 0.25 t − 1.25 = 10 + 0.15 (t − 25) at 75 s, at x = 17.5 m.
    assert!((grasp_time - 75.0).abs() < 1e-6, "{grasp_time}");
    assert!((intercept[0] - 17.5).abs() < 1e-6, "{intercept:?}");
    // In the swoop the estimates are kept, not planned from.
    let committed: Vec<&TargetAccepted> =
        answers.iter().filter(|a| a.outcome == TargetOutcome::Committed).collect();
    assert!(!committed.is_empty() && committed.iter().all(|a| a.replan_at.is_none()), "{committed:?}");
    // No jump in the reference at any re-plan: from step to step q^d moves by its rate and q̇^d by
    // its acceleration, to within a millimetre (a re-plan's jump would be metres).
    for w in refs.windows(2) {
        for k in 0..5 {
            assert!((w[1].q[k] - w[0].q[k]).abs() < 1e-3, "q^d[{k}] jumps: {:?} → {:?}", w[0].q, w[1].q);
            assert!((w[1].qd[k] - w[0].qd[k]).abs() < 1e-3, "q̇^d[{k}] jumps: {:?} → {:?}", w[0].qd, w[1].qd);
        }
    }
}

#[test]
fn an_estimate_a_second_late_makes_a_measured_miss() {
    // The hook sweeps along x through the bottom of the dip, which forgives an error in x for as
    // long as the bottom stays within the capture radius of the ground: with the paper's 40 s dip
    // that is about ±3 s, so a late estimate misses only when the target moves fast and the dip is
    // short. Objects coming at 1 m/s, a 12 s smooth dip (its bottom within 0.15 m of the object's
    // height for ±0.43 s), and a hook that closes at up to 2 m/s (it meets them at 1.25 m/s): a
    // second late is 1 m, 0.8 s of closing, off the bottom.
    let mut cfg = moving(-1.0);
    cfg.mission.dip_duration = 12.0;
    cfg.mission.trajectory = TrajectoryKind::Smooth; // Θ^d without the paper's jump at the swoop's start
    cfg.max_capture_speed = 2.0;
    // The tracker reports where the target was a second ago, stamped now: 1 m ahead of it.
    let late = |t: f64, sim: &Simulation| {
        let mut e = truthful(t, sim)?;
        e.position.x += 1.0;
        Some(e)
    };
    let (events, _, _) = fly_tracked(cfg.clone(), 60.0, late);
    let misses: Vec<f64> = events
        .iter()
        .filter_map(
            |e| if let Event::Miss { closest_distance, .. } = e { Some(*closest_distance) } else { None },
        )
        .collect();
    // Measured 0.92, 0.38 and 0.32 m (hooks 1–3) against the 0.15 m radius.
    assert_eq!(misses.len(), 3, "{events:?}");
    assert!(misses.iter().all(|d| *d > 2.0 * cfg.capture_radius), "{misses:?}");
    // The same estimates on time: picked.
    let (events, _, _) = fly_tracked(cfg, 60.0, truthful);
    assert_eq!(picked_hooks(&events), [1, 2, 3], "{events:?}");
}

#[test]
fn estimates_are_rate_limited_checked_and_an_impossible_one_aborts_the_swoop() {
    let mut sim = Simulation::new(moving(0.1), RunLength::fixed(100.0).unwrap()).unwrap();
    let mut events = Vec::new();
    for _ in 0..21_000 {
        sim.step(&mut |e| events.push(e));
    }
    let at = |x: f64, vx: f64| TargetEstimate {
        position: Vec2 { x, z: 0.5 },
        velocity: Vec2 { x: vx, z: 0.0 },
        t: None,
    };
    let first = sim.update_target(at(9.6, 0.1)).unwrap();
    assert_eq!(first.outcome, TargetOutcome::Replanned);
    let second = sim.update_target(at(9.6, 0.12)).unwrap();
    assert_eq!(second.outcome, TargetOutcome::Pending);
    assert!((second.replan_at.unwrap() - 22.0).abs() < 1e-9);
    // Bad estimates name their field and change nothing.
    let bad = [
        (TargetEstimate { t: Some(25.0), ..at(9.6, 0.1) }, "t"),
        (TargetEstimate { t: Some(-50.0), ..at(9.6, 0.1) }, "t"),
        (at(9.6, 9.0), "velocity"),
        (at(f64::NAN, 0.1), "position.x"),
        (TargetEstimate { position: Vec2 { x: 9.6, z: -1.0 }, ..at(9.6, 0.1) }, "position.z"),
    ];
    for (e, field) in bad {
        match sim.update_target(e) {
            Err(TargetError::Invalid { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
    // The pending one is planned from a second after the first (the step that begins at 22 s).
    for _ in 0..1001 {
        sim.step(&mut |e| events.push(e));
    }
    let n = events.iter().filter(|e| matches!(e, Event::InterceptReplanned { .. })).count();
    assert_eq!(n, 2, "{events:?}");
    // An object racing away faster than the chain cruises: the swoop is aborted, the chain holds.
    for _ in 0..1000 {
        sim.step(&mut |e| events.push(e));
    }
    let gone = sim.update_target(at(10.0, 1.0)).unwrap();
    assert_eq!(gone.outcome, TargetOutcome::Aborted);
    assert!(gone.reason.as_deref().unwrap_or_default().contains("no intercept"), "{gone:?}");
    sim.step(&mut |e| events.push(e));
    assert!(matches!(events.last(), Some(Event::InterceptAborted { .. })), "{:?}", events.last());
    for _ in 0..20_000 {
        sim.step(&mut |e| events.push(e));
    }
    assert_eq!(sim.trajectory().phase(sim.plant().time()), Phase::Reach, "no swoop after an abort");
    assert!((sim.trajectory().at(sim.plant().time()).q[1] - 7.0).abs() < 1e-9, "altitude held");
}

#[test]
fn a_simulated_tracker_a_second_late_misses_unless_its_fixes_carry_their_time() {
    use mluas_sim::tracker::{Timestamp, TrackerConfig};
    // As above, the late estimates now from the scenario's own tracker: fixes every 0.2 s, a
    // second old when they arrive.
    let mut cfg = moving(-1.0);
    cfg.mission.dip_duration = 12.0;
    cfg.mission.trajectory = TrajectoryKind::Smooth;
    cfg.max_capture_speed = 2.0;
    let tracker =
        TrackerConfig { period: 0.2, delay: 1.0, timestamp: Timestamp::Arrival, ..Default::default() };
    let late = ScenarioConfig { tracker, ..cfg.clone() };
    let out = run(late.clone(), 60.0, 0.01).unwrap();
    assert!(
        out.summary.intercepts.len() > 10,
        "re-planned about once a second: {:?}",
        out.summary.intercepts
    );
    let misses: Vec<&Event> = out.summary.misses.iter().collect();
    assert_eq!(misses.len(), 3, "{:?}", out.summary);
    // Stamped with the time they were measured, the planner extrapolates them over the delay.
    let stamped =
        ScenarioConfig { tracker: TrackerConfig { timestamp: Timestamp::Measured, ..tracker }, ..cfg };
    let out = run(stamped, 60.0, 0.01).unwrap();
    assert_eq!(out.summary.picks.len(), 3, "{:?}", out.summary);
    // The samples carry the estimate (extrapolated to now: the truth, for a stamped fix of a
    // constant velocity) and the plan's intercept (the last re-plan's).
    let s = out.samples.iter().find(|s| s.t > 20.0).unwrap();
    assert!((s.target.unwrap() - s.objects[1]).norm() < 1e-9, "{:?} {:?}", s.target, s.objects);
    let Some(Event::InterceptReplanned { intercept, grasp_time, .. }) = out
        .summary
        .intercepts
        .iter()
        .rev()
        .find(|e| matches!(e, Event::InterceptReplanned { t, .. } if *t <= s.t))
    else {
        panic!("{:?}", out.summary.intercepts)
    };
    assert_eq!(([s.intercept.x, s.intercept.y], s.grasp_time), (*intercept, *grasp_time));
    // Noise is seeded: the same scenario gives the same run.
    let noisy = ScenarioConfig { tracker: TrackerConfig { position_std: 0.1, seed: 4, ..tracker }, ..late };
    let (a, b) = (run(noisy.clone(), 60.0, 0.01).unwrap(), run(noisy, 60.0, 0.01).unwrap());
    assert_eq!(a.summary.intercepts, b.summary.intercepts);
    assert_eq!(a.summary.misses, b.summary.misses);
}

#[test]
fn an_estimate_that_would_need_the_swoop_begun_already_keeps_the_planned_one() {
    // moving(0.1): the swoop begins at 30 s for the grasp at 50 s. Half a second before, an
    // estimate puts the target 0.5 m nearer: the cruise (closing at 0.15 m/s) would meet it 3.3 s
    // earlier, a swoop begun at 26.7 s. That cannot be flown now, but the planned one still can:
    // it is kept, not aborted.
    let mut sim = Simulation::new(moving(0.1), RunLength::fixed(100.0).unwrap()).unwrap();
    let mut events = Vec::new();
    while sim.plant().time() < 29.5 {
        sim.step(&mut |e| events.push(e));
    }
    let grasp = sim.trajectory().grasp_time();
    let truth = sim.objects()[1];
    let nearer = TargetEstimate {
        position: Vec2 { x: truth.x - 0.5, z: truth.y },
        velocity: Vec2 { x: 0.1, z: 0.0 },
        t: None,
    };
    let kept = sim.update_target(nearer).unwrap();
    assert_eq!(kept.outcome, TargetOutcome::Committed, "{kept:?}");
    assert!(kept.reason.as_deref().is_some_and(|r| r.contains("kept")), "{kept:?}");
    assert_eq!(sim.trajectory().grasp_time(), grasp);
    while sim.step(&mut |e| events.push(e)) == StepOutcome::Stepped {}
    assert!(!events.iter().any(|e| matches!(e, Event::InterceptAborted { .. })), "{events:?}");
    assert_eq!(picked_hooks(&events), [1, 2, 3], "the planned swoop meets the true target");
}
