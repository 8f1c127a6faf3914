//! Objects that move: the plan intercepts them, the physics moves them, the capture is made at
//! their velocity (or refused as too fast), and an impossible intercept is refused with its rule.

use mluas_protocol::MissReason;
use mluas_sim::mission::{Mission, ObjectLocation, Timing, plan};
use mluas_sim::objects::{ObjectMotion, Waypoint};
use mluas_sim::params::PlantParams;
use mluas_sim::run::{RunOutput, run};
use mluas_sim::scenario::ScenarioConfig;
use mluas_sim::simulation::{Event, ExitStatus};
use mluas_sim::trajectory::Start;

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

fn picked(out: &RunOutput) -> Vec<usize> {
    let mut hooks: Vec<usize> = out
        .summary
        .picks
        .iter()
        .map(|p| match p {
            Event::Pick { hook, .. } => *hook,
            other => panic!("{other:?}"),
        })
        .collect();
    hooks.sort_unstable();
    hooks
}

#[test]
fn the_aismc_picks_all_three_objects_moving_either_way_at_up_to_two_tenths() {
    for vx in [-0.2, -0.1, 0.1, 0.2] {
        let out = fly(moving(vx));
        let s = &out.summary;
        assert!(matches!(s.exit_status, Some(ExitStatus::Completed { .. })), "vx {vx}: {:?}", s.exit_status);
        assert_eq!(picked(&out), [1, 2, 3], "vx {vx}: picks {:?} misses {:?}", s.picks, s.misses);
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
