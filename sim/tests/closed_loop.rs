//! The paper's closed-loop experiment (§V) on the exact plant, headless through the crate's API as
//! a campaign or another program would run it. Bounds are the measured values with a stated margin.

mod common;

use mluas_sim::allocation::AllocationKind;
use mluas_sim::control::{ControllerKind, Switching};
use mluas_sim::run::{PhaseSummary, RunOutput, Summary, run};
use mluas_sim::scenario::ScenarioConfig;
use mluas_sim::simulation::{Event, ExitStatus};

fn paper(cfg: ScenarioConfig) -> RunOutput {
    run(cfg, 100.0, 0.01).expect("a valid scenario")
}

fn phase<'a>(s: &'a Summary, name: &str) -> &'a PhaseSummary {
    s.phases.iter().find(|p| p.name == name).unwrap()
}

#[test]
fn default_aismc_completes_picks_everything_and_holds_altitude() {
    let s = paper(ScenarioConfig::default()).summary;
    assert!(matches!(s.exit_status, Some(ExitStatus::Completed { .. })), "{:?}", s.exit_status);
    assert_eq!(s.steps, 100_000);
    assert_eq!(common::picked_hooks(&s.picks), [1, 2, 3], "{:?}", s.picks);
    assert!(s.misses.is_empty());
    for p in &s.picks {
        let Event::Pick { t, miss_distance, .. } = p else { unreachable!() };
        // At the bottom of the dip, x_o / v_h = 50 s: measured 49.40–49.55 s, as each hook's
        // capture radius reaches its object just before the bottom.
        assert!((49.0..50.0).contains(t), "pick at {t}");
        assert!(*miss_distance <= 0.15, "within the capture radius");
    }
    // Measured 0.0162 m (the integral term removes the objects' weight): 25 % margin.
    assert!(
        s.max_z_error_after_first_pick < 0.02,
        "max |e_z| after the first pick {}",
        s.max_z_error_after_first_pick
    );
    // Table II phases at 30 s and 70 s (ERRATA §10 reading iv).
    let names: Vec<&str> = s.phases.iter().map(|p| p.name).collect();
    assert_eq!(names, ["reach", "swoop", "stabilise"]);
    assert!((phase(&s, "swoop").t_start - 30.0).abs() < 2e-3);
    assert!(phase(&s, "stabilise").rms.z.is_finite());
}

#[test]
fn pd_sags_under_the_payload_weight() {
    let out = paper(ScenarioConfig { controller: ControllerKind::Pd, ..Default::default() });
    assert!(matches!(out.summary.exit_status, Some(ExitStatus::Completed { .. })));
    // PD has no integral action and its feed-forward model (eq 9) has no payloads: once the 1.0 kg of
    // objects hangs from the chain, the z loop settles where K_P,z·e_z balances their weight,
    // e_z ≈ −Σm_p g / K_P,z = −1.0 · 9.81 / 25.02 = −0.392 m (the paper: PD does not follow the
    // picking trajectory). Measured at the end: −0.39209 m, within 1e-4 of the prediction.
    let ez = out.samples.last().unwrap().error[1];
    let predicted = -(0.3 + 0.3 + 0.4) * 9.81 / 25.02;
    assert!(ez < 0.0 && ((ez - predicted) / predicted).abs() < 0.005, "e_z = {ez}, predicted {predicted}");
    // Measured 0.390 m RMS over the stabilise phase (the AISMC's is 0.0017 m).
    assert!(phase(&out.summary, "stabilise").rms.z > 0.38);
}

#[test]
fn the_printed_allocation_diverges_on_the_exact_plant() {
    let mut cfg = ScenarioConfig::default();
    cfg.allocation.kind = AllocationKind::Paper;
    let s = paper(cfg).summary;
    let Some(ExitStatus::Diverged { t, reason }) = s.exit_status else { panic!("{:?}", s.exit_status) };
    // ERRATA §8: the AISMC with the printed allocation diverges at 0.64 s; measured here 0.591 s.
    assert!(t < 0.7, "diverged at {t}");
    assert!(!reason.is_empty());
}

#[test]
fn the_printed_sign_switching_diverges_too() {
    let mut cfg = ScenarioConfig::default();
    cfg.aismc.switching = Switching::Sign;
    cfg.aismc.dead_zone = false;
    let s = paper(cfg).summary;
    assert!(matches!(s.exit_status, Some(ExitStatus::Diverged { .. })), "{:?}", s.exit_status);
    // It chatters against the thrust limits all the way (measured 4771–6329 saturated steps per
    // MAV); with the boundary layer and dead zone (the default, above) the same gains complete.
    assert!(s.saturated_steps.iter().all(|&n| n > 4000), "{:?}", s.saturated_steps);
}

#[test]
fn same_config_and_seed_give_bit_identical_runs() {
    let noisy = |seed: u64| {
        let mut cfg = ScenarioConfig::default();
        cfg.noise.position_std = 0.002;
        cfg.noise.angle_std = 0.002;
        cfg.noise.rate_std = 0.01;
        cfg.noise.seed = seed;
        run(cfg, 20.0, 0.01).unwrap().samples
    };
    let (a, b, c) = (noisy(7), noisy(7), noisy(8));
    assert_eq!(a, b, "same seed, same numbers");
    assert_ne!(a, c, "the seed matters once noise is on");
}

#[test]
fn bad_configurations_are_refused_with_the_field_named() {
    let mut cfg = ScenarioConfig::default();
    cfg.mission.cruise_speed = -1.0;
    let Err(e) = run(cfg, 100.0, 0.01) else { panic!("refused") };
    assert_eq!(e.field(), "cruise_speed");
    assert!(e.to_string().starts_with("mission.cruise_speed"), "{e}");
    let Err(e) = run(ScenarioConfig::default(), 0.0, 0.01) else { panic!("refused") };
    assert_eq!(e.field(), "duration");
}

fn with_toml(extra: &str) -> ScenarioConfig {
    toml::from_str(extra).expect("a scenario table")
}

#[test]
fn the_aismc_holds_altitude_through_wind_turbulence_and_a_gust() {
    let cfg = with_toml(
        "[wind]\nmean_speed = 5.0\ndirection = 180.0\nturbulence = \"moderate\"\nseed = 1\n\
         [[wind.gusts]]\nstart = 48.5\nduration = 2.0\namplitude_x = -4.0\namplitude_z = -2.0\n",
    );
    let out = paper(cfg);
    let s = &out.summary;
    assert!(matches!(s.exit_status, Some(ExitStatus::Completed { .. })), "{:?}", s.exit_status);
    assert_eq!(s.picks.len(), 3);
    // Measured 0.027 m with all three together (calm: 0.016 m; PD sags 0.4 m in calm air).
    assert!(s.max_z_error_after_first_pick < 0.035, "{}", s.max_z_error_after_first_pick);
    // The air really moved: the samples' air velocity has the headwind's mean and a spread.
    let air: Vec<f64> = out.samples.iter().map(|x| x.air.x).collect();
    let mean = air.iter().sum::<f64>() / air.len() as f64;
    // (σ_u ≈ 3 m/s at 7 m, correlated over L_u / V ≈ 50 s: the run's mean is far from −5.)
    assert!((-9.0..-1.0).contains(&mean), "mean headwind {mean}");
    assert!(air.iter().any(|&v| v > mean + 1.0) && air.iter().any(|&v| v < mean - 1.0), "turbulence");
}

#[test]
fn a_dead_end_mav_after_the_pick_loses_link_3() {
    let cfg = with_toml("[[faults]]\nat = 52.0\nkind = \"motor\"\nmav = 4\nthrust_scale = 0.0\n");
    let out = paper(cfg);
    let Some(ExitStatus::Diverged { t, reason }) = &out.summary.exit_status else {
        panic!("{:?}", out.summary.exit_status)
    };
    assert!((52.0..54.0).contains(t) && reason.contains("theta3"), "{t} {reason}");
    let after = out.samples.iter().find(|x| x.t > 52.01).unwrap();
    assert_eq!(after.thrust[3], 0.0, "MAV 4 delivers nothing");
    assert!(after.allocation.thrust[3] > 0.0, "while the allocation still asks it for thrust");
    assert_eq!(after.faults_active, 1);
    let kinds: Vec<&str> = out.summary.disturbances.iter().map(Event::kind).collect();
    assert_eq!(kinds, ["fault_injected"]);
}

#[test]
fn a_released_object_leaves_the_hook_and_the_chain_keeps_its_velocity() {
    let cfg = with_toml("[[faults]]\nat = 60.0\nkind = \"release\"\nhook = 2\n");
    let out = paper(cfg);
    assert!(matches!(out.summary.exit_status, Some(ExitStatus::Completed { .. })));
    let before = out.samples.iter().rev().find(|x| x.t < 60.0 - 1e-9).unwrap();
    let after = out.samples.iter().find(|x| x.t > 60.0 + 1e-9).unwrap();
    assert!(before.loads[1] > 0.0 && after.loads[1] == 0.0, "{:?} {:?}", before.loads, after.loads);
    assert!((after.state.qd[0] - before.state.qd[0]).abs() < 1e-2, "no impulse on ẋ");
}

#[test]
fn the_same_wind_seed_gives_the_same_run_and_another_seed_another() {
    let cfg = |seed: u64| with_toml(&format!("[wind]\nturbulence = \"severe\"\nseed = {seed}\n"));
    let (a, b, c) =
        (run(cfg(7), 40.0, 0.1).unwrap(), run(cfg(7), 40.0, 0.1).unwrap(), run(cfg(8), 40.0, 0.1).unwrap());
    let xs = |o: &RunOutput| o.samples.iter().map(|s| s.state.q[0]).collect::<Vec<_>>();
    assert_eq!(xs(&a), xs(&b));
    assert_ne!(xs(&a), xs(&c));
}

#[test]
fn a_fence_in_the_config_breaches_and_lands_the_chain_before_its_object() {
    let cfg = with_toml(
        "[fence]\naction = \"land\"\n[[fence.zones]]\nkind = \"inclusion\"\nspans = [[-5.0, 8.0]]\n",
    );
    let out = paper(cfg);
    let s = &out.summary;
    assert!(matches!(s.exit_status, Some(ExitStatus::Landed { .. })), "{:?}", s.exit_status);
    assert!(s.picks.is_empty(), "landed before the swoop reached the object at 12.5 m");
    let breaches: Vec<_> = s.disturbances.iter().filter(|e| matches!(e, Event::FenceBreach { .. })).collect();
    assert!(
        matches!(breaches[..], [Event::FenceBreach { mav: 4, x, .. }] if (8.0..8.1).contains(x)),
        "{breaches:?}"
    );
    assert!(
        out.samples.iter().all(|x| x.state.q[0] < 8.0),
        "the chain's centre stays inside: its MAV 4 is 1.5 m ahead"
    );
}
