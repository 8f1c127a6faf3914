//! The closed loop's tests: polling, manoeuvres, and what ends a run.

use super::*;

/// A controller that answers every tick after being asked twice, with the inputs it saw.
struct Slow {
    asked: Vec<ControlInput>,
}

impl Controller for Slow {
    fn poll(&mut self, input: &ControlInput) -> Poll<Q5> {
        self.asked.push(*input);
        if self.asked.len() % 2 == 1 { Poll::Pending } else { Poll::Ready(Q5::zeros()) }
    }
}

fn slow() -> Simulation {
    let c = Box::new(Slow { asked: Vec::new() });
    Simulation::with_controller(ScenarioConfig::default(), RunLength::fixed(10.0).unwrap(), c).unwrap()
}

#[test]
fn a_controller_that_is_not_ready_holds_the_tick_and_is_asked_again_with_the_same_input() {
    let mut sim = slow();
    assert_eq!(sim.step(&mut |_| {}), StepOutcome::AwaitingControl);
    assert_eq!((sim.plant().steps(), sim.plant().time()), (0, 0.0), "nothing stepped");
    assert_eq!(sim.step(&mut |_| {}), StepOutcome::Stepped);
    assert_eq!(sim.plant().steps(), 1);
    assert_eq!(sim.step(&mut |_| {}), StepOutcome::AwaitingControl, "the next tick asks again");
}

#[test]
fn a_replan_withdraws_the_tick_asked_for_the_old_reference() {
    let mut sim = slow();
    assert_eq!(sim.step(&mut |_| {}), StepOutcome::AwaitingControl);
    assert!(sim.asked.is_some(), "the tick's input is held");
    let mut m = sim.config().mission;
    m.cruise_speed = 0.3;
    sim.replan(m).unwrap();
    assert!(sim.asked.is_none(), "withdrawn: the next poll samples the new reference");
    assert_eq!(sim.step(&mut |_| {}), StepOutcome::Stepped);
    assert_eq!(sim.config().mission.cruise_speed, 0.3);
}

/// Steps `sim` until sim time `t` or its end, with every event.
pub(super) fn fly_until(sim: &mut Simulation, t: f64, events: &mut Vec<Event>) {
    while sim.plant().time() < t && sim.step(&mut |e| events.push(e)) == StepOutcome::Stepped {}
}

pub(super) fn served() -> Simulation {
    Simulation::new(ScenarioConfig::default(), RunLength::settling(60.0).unwrap()).unwrap()
}

#[test]
fn land_in_the_climb_descends_where_the_chain_is_and_ends_the_run_landed() {
    let mut sim = served();
    let mut events = Vec::new();
    fly_until(&mut sim, 10.0, &mut events);
    let x = sim.plant().state().q[IX];
    sim.land_here().unwrap();
    fly_until(&mut sim, 200.0, &mut events);
    let Some(ExitStatus::Landed { t }) = sim.exit() else { panic!("{:?}", sim.exit()) };
    assert!(*t > 10.0 && *t < 60.0, "landed at {t}");
    let s = sim.plant().state();
    assert!(s.q[IZ] < TAKEOFF_HEIGHT && (s.q[IX] - x).abs() < 2.0, "down near where it was: {:?}", s.q);
    assert!(events.iter().any(|e| matches!(e, Event::PhaseChange { to: Phase::Land, .. })));
    assert!(sim.exit().unwrap().is_success());
    assert_eq!(sim.land_here(), Err(ReplanError::Ended));
}

#[test]
fn return_after_the_picks_flies_home_sets_the_objects_down_and_lands() {
    let mut sim = served();
    let mut events = Vec::new();
    assert_eq!(sim.return_to_start(0.2), Err(ReplanError::Mission(MissionError {
        field: "altitude".into(),
        rule: "must be in [max l_p + 0.5, 120] = [1, 120] m, so the payloads hang clear of the ground (got 0.2)"
            .into()
    })));
    fly_until(&mut sim, 50.0, &mut events);
    assert_eq!(sim.return_to_start(7.0), Err(ReplanError::Swooping), "not in the swoop");
    fly_until(&mut sim, 75.0, &mut events);
    let picked = events.iter().filter(|e| matches!(e, Event::Pick { .. })).count();
    assert_eq!(picked, 3);
    sim.return_to_start(5.0).unwrap();
    fly_until(&mut sim, 400.0, &mut events);
    assert!(matches!(sim.exit(), Some(ExitStatus::Landed { .. })), "{:?}", sim.exit());
    let downs: Vec<_> = events.iter().filter(|e| matches!(e, Event::SetDown { .. })).collect();
    assert_eq!(downs.len(), 3, "every object put down: {downs:?}");
    assert!(sim.objects().iter().all(|o| o.y == 0.0 && o.x.abs() < 2.0), "{:?}", sim.objects());
    assert!(sim.plant().state().q[IX].abs() < 0.1, "over the start");
    let phases: Vec<_> = events
        .iter()
        .filter_map(|e| if let Event::PhaseChange { to, .. } = e { Some(*to) } else { None })
        .collect();
    assert_eq!(phases[phases.len() - 2..], [Phase::Return, Phase::Land]);
}

#[test]
fn a_new_speed_late_in_the_climb_climbs_only_what_is_left() {
    let mut sim = served();
    fly_until(&mut sim, 14.0, &mut Vec::new());
    let mut m = sim.config().mission;
    m.cruise_speed = 0.27; // MAVSDK's set_current_speed (DO_CHANGE_SPEED) before the swoop
    sim.replan(m).unwrap();
    let tr = sim.trajectory();
    let left = (7.0 - tr.start().z) / 7.0;
    assert!(
        (tr.climb_duration() - 20.0 * left).abs() < 1e-9 && tr.climb_duration() < 20.0,
        "{}",
        tr.climb_duration()
    );
    let mut events = Vec::new();
    fly_until(&mut sim, 200.0, &mut events);
    assert!(sim.exit().is_some_and(ExitStatus::is_success), "{:?}", sim.exit());
    assert_eq!(events.iter().filter(|e| matches!(e, Event::Pick { .. })).count(), 3);
}

#[test]
fn goto_flies_the_centre_there_and_holds_until_a_mission() {
    let mut sim = served();
    let mut events = Vec::new();
    fly_until(&mut sim, 5.0, &mut events);
    assert_eq!(sim.goto(4.0, 0.5).unwrap_err().to_string().split(':').next(), Some("z"));
    assert!(
        matches!(sim.goto(f64::NAN, 5.0), Err(ReplanError::Mission(MissionError { field, .. })) if field == "x")
    );
    sim.goto(4.0, 10.0).unwrap();
    assert!(sim.end_time() > 3000.0, "a hold does not complete soon");
    fly_until(&mut sim, 60.0, &mut events);
    let s = sim.plant().state();
    assert!((s.q[IX] - 4.0).abs() < 0.05 && (s.q[IZ] - 10.0).abs() < 0.05, "{:?}", s.q);
    assert_eq!(sim.phase(), Phase::Reposition);
    assert!(!events.iter().any(|e| matches!(e, Event::PhaseChange { to: Phase::Swoop, .. })));
    // A mission from the hold flies the swoop again, from where the chain is.
    let mut m = sim.config().mission;
    m.object.x = 30.0;
    sim.replan(m).unwrap();
    assert!(sim.route().is_none());
    assert_eq!(sim.phase(), Phase::Reach);
}

#[test]
fn a_non_finite_answer_ends_the_run_as_diverged() {
    struct Broken;
    impl Controller for Broken {
        fn poll(&mut self, _: &ControlInput) -> Poll<Q5> {
            Poll::Ready(Q5::from_element(f64::NAN))
        }
    }
    let cfg = ScenarioConfig::default();
    let mut sim =
        Simulation::with_controller(cfg, RunLength::fixed(10.0).unwrap(), Box::new(Broken)).unwrap();
    let mut events = Vec::new();
    assert_eq!(sim.step(&mut |e| events.push(e)), StepOutcome::Ended);
    assert!(matches!(sim.exit(), Some(ExitStatus::Diverged { reason, .. }) if reason.contains("not finite")));
    assert!(matches!(events.last(), Some(Event::Exit { .. })));
    assert_eq!(sim.step(&mut |_| {}), StepOutcome::Ended, "an ended run stays ended");
}
