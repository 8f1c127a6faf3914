//! The loop's state machine driven with instants of the tests' own: no thread, no sleeping.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::time::{Duration, Instant};

use mluas_protocol::MissionRequest;
use mluas_protocol::api::SimStatus;
use mluas_protocol::state::RunMode;
use mluas_protocol::streams::{BusEvent, ControlCommand, ControlRequest};
use mluas_sim::control::ControllerKind;
use mluas_sim::scenario::{RunLength, ScenarioConfig};
use tokio::sync::{broadcast, oneshot};

use super::core::{Core, Next};
use super::{Command, LoopConfig, Pace, Refusal, RefusalKind, Shared};

const MS: Duration = Duration::from_millis(1);

struct Rig {
    stop: Arc<AtomicBool>,
    core: Core,
    t0: Instant,
    notices: broadcast::Receiver<BusEvent>,
    requests: Option<std::sync::mpsc::Receiver<ControlRequest>>,
    owner: Arc<super::lockstep::Owner>,
}

/// The busy-wait of the rig's lockstep link.
const SPIN: Duration = Duration::from_micros(50);

fn rig(pace: Pace, paused: bool, external: bool) -> Rig {
    let mut scenario = ScenarioConfig::default();
    let (mut link, rx) = super::transports::channel_link(Duration::from_millis(100));
    link.spin = SPIN;
    let lockstep = external.then_some(link);
    if external {
        scenario.controller = ControllerKind::External;
    }
    let cfg = LoopConfig {
        scenario,
        length: RunLength::settling(100.0).unwrap(),
        pace,
        start_paused: paused,
        queue: 8,
        lockstep,
    };
    let (notices, rx_notices) = broadcast::channel(64);
    let t0 = Instant::now();
    let stop = Arc::new(AtomicBool::new(false));
    let shared = Shared {
        notices,
        dropped: Arc::new(AtomicU64::new(0)),
        liveness: Arc::default(),
        owner: Arc::default(),
        stop: stop.clone(),
        published: tokio::sync::watch::channel(()).0,
    };
    let owner = shared.owner.clone();
    let core = Core::new(cfg, shared, t0).unwrap();
    Rig { stop, core, t0, notices: rx_notices, requests: external.then_some(rx), owner }
}

impl Rig {
    fn at(&self, ms: u64) -> Instant {
        self.t0 + MS * ms as u32
    }

    fn command<T>(&mut self, make: impl FnOnce(super::Reply<T>) -> Command, ms: u64) -> Result<T, Refusal> {
        let (tx, mut rx) = oneshot::channel();
        let now = self.at(ms);
        make(tx).apply(&mut self.core, now);
        rx.try_recv().expect("every command is answered at once")
    }

    fn steps(&self) -> u64 {
        self.core.published().load().steps
    }

    fn request(&mut self) -> Option<ControlRequest> {
        self.requests.as_mut().unwrap().try_recv().ok()
    }

    fn failsafe_notices(&mut self) -> Vec<bool> {
        let mut out = Vec::new();
        while let Ok(n) = self.notices.try_recv() {
            if let BusEvent::Failsafe { active, .. } = n {
                out.push(active);
            }
        }
        out
    }
}

#[test]
fn steps_are_taken_at_their_absolute_deadlines_and_late_ticks_are_counted() {
    let mut r = rig(Pace::Scaled(1.0), false, false);
    assert_eq!(r.core.next(r.at(0)), Next::Step, "the first tick is due at the anchor");
    r.core.step(r.at(0));
    assert_eq!(r.core.next(r.at(0)), Next::Wait(Some(r.at(1))), "the next one dt later");
    assert_eq!(r.core.next(r.at(1)), Next::Step);
    r.core.step(r.at(1));
    // Three periods late: an overrun, and the deadlines do not move (sim time catches up).
    r.core.step(r.at(5));
    assert_eq!(r.core.stats(r.at(0)).overruns, 1);
    assert_eq!(r.core.next(r.at(5)), Next::Step, "tick 3 was due at 3 ms");
    assert_eq!(r.steps(), 3, "published after every step at 1 kHz");
    // Far behind (a suspended process): re-anchored instead of racing.
    r.core.step(r.at(500));
    assert_eq!(r.core.stats(r.at(0)).resyncs, 1);
    assert_eq!(r.core.next(r.at(500)), Next::Wait(Some(r.at(501))));
}

#[test]
fn pause_step_resume_and_reset_follow_the_run_lifecycle() {
    let mut r = rig(Pace::Scaled(1.0), false, false);
    r.core.step(r.at(0));
    let st: SimStatus = r.command(Command::Pause, 1).unwrap();
    assert_eq!((st.mode, st.steps), (RunMode::Paused, 1));
    assert_eq!(r.core.next(r.at(50)), Next::Wait(None), "paused: nothing is due");
    assert_eq!(r.command(Command::Pause, 2).unwrap_err().kind, RefusalKind::Already);
    let st = r.command(|t| Command::Step(10, t), 3).unwrap();
    assert_eq!((st.mode, st.steps), (RunMode::Paused, 11));
    assert!(
        matches!(r.command(|t| Command::Step(0, t), 3), Err(Refusal { kind: RefusalKind::Invalid, field: Some(f), .. }) if f == "steps")
    );
    let st = r.command(Command::Reset, 4).unwrap();
    assert_eq!((st.run, st.steps, st.mode), (2, 0, RunMode::Paused), "reset keeps the pause");
    let st = r.command(Command::Resume, 5).unwrap();
    assert_eq!(st.mode, RunMode::Running);
    assert_eq!(r.command(|t| Command::Step(1, t), 6).unwrap_err().kind, RefusalKind::Mode);
    assert_eq!(r.core.next(r.at(5)), Next::Step, "resuming re-anchors the deadlines at now");
}

#[test]
fn a_run_that_ends_refuses_pause_and_a_mission_starts_the_next() {
    let mut r = rig(Pace::FreeRunning, false, false);
    let mut n = 0;
    while r.core.mode() != RunMode::Ended {
        assert_eq!(r.core.next(r.at(0)), Next::Step, "free-running: always due");
        r.core.step(r.at(0));
        n += 1;
    }
    assert_eq!(n, 100_000, "the paper scenario completes at 100 s");
    assert_eq!(r.core.next(r.at(0)), Next::Wait(None));
    assert!(matches!(r.command(Command::Pause, 1), Err(Refusal { kind: RefusalKind::Ended, .. })));
    let req = MissionRequest { cruise_speed: Some(0.3), ..Default::default() };
    let m = r.command(|t| Command::Mission(Box::new(req), t), 2).unwrap();
    assert_eq!((m.run, m.mission.cruise_speed), (2, 0.3));
    assert_eq!(r.core.mode(), RunMode::Running);
}

#[test]
fn lockstep_holds_each_tick_until_its_answer_and_refuses_stale_ones() {
    let mut r = rig(Pace::FreeRunning, false, true);
    assert_eq!(r.core.next(r.at(0)), Next::Step, "the tick is tried");
    r.core.step(r.at(0));
    assert_eq!(r.steps(), 0, "held: the controller has not answered");
    let req = r.request().expect("request 1 is out");
    assert_eq!((req.seq, req.run), (1, 1));
    assert_eq!(r.core.next(r.at(0)), Next::Wait(Some(r.at(100))), "waits until the timeout");
    r.core.next(r.at(10));
    assert!(r.request().is_none(), "sent once, not on every look");
    r.core.on_control(&ControlCommand { seq: 7, u: [0.0; 5], controller: None }, r.at(11));
    r.core.on_control(&ControlCommand { seq: 1, u: [f64::NAN; 5], controller: None }, r.at(11));
    assert_eq!(r.core.stats(r.at(11)).stale_controls, 2, "a wrong seq and a non-finite u are refused");
    r.core.on_control(&ControlCommand { seq: 1, u: [0.0, 8.0, 0.0, 0.0, 0.0], controller: None }, r.at(12));
    assert_eq!(r.core.next(r.at(12)), Next::Step);
    r.core.step(r.at(12));
    assert_eq!(r.steps(), 1);
    r.core.step(r.at(13));
    assert_eq!(r.request().map(|q| q.seq), Some(2), "the next tick asks again");
    r.core.on_control(&ControlCommand { seq: 1, u: [0.0; 5], controller: None }, r.at(14));
    assert_eq!(r.core.stats(r.at(14)).stale_controls, 3, "an answer to an answered request is stale");
}

#[test]
fn a_silent_controller_holds_the_run_in_the_failsafe_until_it_answers() {
    let mut r = rig(Pace::FreeRunning, false, true);
    r.core.step(r.at(0));
    assert_eq!(r.request().map(|q| q.seq), Some(1));
    r.core.next(r.at(0));
    r.core.next(r.at(99));
    assert_eq!(r.core.mode(), RunMode::Running, "not yet");
    r.core.next(r.at(100));
    assert_eq!((r.core.mode(), r.core.stats(r.at(100)).failsafes), (RunMode::Failsafe, 1));
    assert_eq!(r.failsafe_notices(), [true]);
    assert_eq!(r.request().map(|q| q.seq), Some(1), "re-sent on entering the failsafe");
    r.core.next(r.at(150));
    assert!(r.request().is_none());
    r.core.next(r.at(200));
    assert_eq!(r.request().map(|q| q.seq), Some(1), "and every timeout after");
    assert_eq!(r.command(Command::Resume, 201).unwrap_err().kind, RefusalKind::Mode);
    r.core.on_control(&ControlCommand { seq: 1, u: [0.0; 5], controller: None }, r.at(210));
    assert_eq!(r.core.mode(), RunMode::Running);
    assert_eq!(r.failsafe_notices(), [false]);
    r.core.step(r.at(210));
    assert_eq!(r.core.status().steps, 1);
    // A new run continues the numbering, so the old run's answers cannot pass for the new one's.
    r.command(Command::Reset, 211).unwrap();
    r.core.step(r.at(212));
    let q = r.request().unwrap();
    assert_eq!((q.seq, q.run), (2, 2));
}

#[test]
fn a_replan_withdraws_the_request_out_for_the_old_reference() {
    let mut r = rig(Pace::FreeRunning, false, true);
    r.core.step(r.at(0));
    r.request().unwrap();
    r.core.on_control(&ControlCommand { seq: 1, u: [0.0; 5], controller: None }, r.at(1));
    r.core.step(r.at(1));
    r.core.step(r.at(2));
    assert_eq!(r.request().map(|q| q.seq), Some(2));
    let req = MissionRequest { cruise_speed: Some(0.3), ..Default::default() };
    r.command(|t| Command::Mission(Box::new(req), t), 3).unwrap();
    assert_eq!(r.core.next(r.at(4)), Next::Step, "the new reference is asked about at once");
    r.core.step(r.at(4));
    assert_eq!(r.request().map(|q| q.seq), Some(3), "the new reference, a new request");
    r.core.on_control(&ControlCommand { seq: 2, u: [0.0; 5], controller: None }, r.at(5));
    assert_eq!(r.core.stats(r.at(5)).stale_controls, 1, "the withdrawn request's answer is stale");
    assert!(matches!(r.core.next(r.at(6)), Next::Wait(_)));
}

#[test]
fn single_stepping_a_run_whose_controller_paces_it_is_refused_with_nothing_stepped() {
    let mut r = rig(Pace::FreeRunning, true, true);
    let e = r.command(|t| Command::Step(10, t), 0).unwrap_err();
    assert!(
        e.kind == RefusalKind::ControllerPaces && e.rule.starts_with("single-stepping stopped after 0 of 10"),
        "{e}"
    );
    assert_eq!(r.steps(), 0);
    assert!(r.core.published().load().paced_by_controller, "the services see who paces the run");
}

#[test]
fn a_long_step_command_stops_within_a_chunk_when_the_loop_is_asked_to_stop() {
    let mut r = rig(Pace::Scaled(1.0), true, false);
    let st = r.command(|t| Command::Step(2500, t), 0).unwrap();
    assert_eq!(st.steps, 2500, "all of them, when nothing asks to stop");
    r.stop.store(true, std::sync::atomic::Ordering::Release);
    let st = r.command(|t| Command::Step(100_000, t), 1).unwrap();
    assert_eq!(st.steps, 2500, "a stop is seen before the next chunk of 1000");
}

#[test]
fn a_run_is_bound_to_the_first_controller_that_answers_it() {
    let mut r = rig(Pace::FreeRunning, false, true);
    let answer = |r: &mut Rig, seq: u64, who: &str| {
        r.core.on_control(&ControlCommand { seq, u: [0.0; 5], controller: Some(who.into()) }, r.at(seq));
    };
    r.core.step(r.at(0));
    assert_eq!(r.request().unwrap().controller, None, "bound to no one yet");
    answer(&mut r, 1, "pilot");
    r.core.step(r.at(1));
    r.core.step(r.at(1));
    assert_eq!(r.request().unwrap().controller.as_deref(), Some("pilot"), "requests say who owns the run");
    assert!(r.owner.admits(Some("pilot")) && !r.owner.admits(Some("intruder")) && !r.owner.admits(None));
    answer(&mut r, 2, "intruder");
    assert_eq!(r.core.stats(r.at(2)).foreign_controls, 1, "another controller is refused");
    assert_eq!(r.core.next(r.at(2)), Next::Wait(Some(r.at(101))), "and its answer is not taken");
    answer(&mut r, 2, "pilot");
    assert_eq!(r.core.next(r.at(3)), Next::Step);
    // A new run is bound afresh.
    r.command(Command::Reset, 4).unwrap();
    r.core.step(r.at(5));
    let seq = r.request().unwrap().seq;
    assert!(r.owner.admits(Some("intruder")), "the services see the new run unbound");
    answer(&mut r, seq, "intruder");
    assert_eq!(r.core.next(r.at(6)), Next::Step, "the new run's first answer binds it");
    assert!(!r.owner.admits(Some("pilot")));
}

#[test]
fn the_loop_busy_waits_only_while_an_external_controller_flies_a_free_running_run() {
    let spin_at_first_tick = |pace, external| {
        let mut r = rig(pace, false, external);
        // The first tick: the built-in controller steps it; the external one holds it for its answer.
        r.core.step(r.at(0));
        r.core.spin()
    };
    assert_eq!(spin_at_first_tick(Pace::FreeRunning, true), SPIN);
    assert_eq!(spin_at_first_tick(Pace::Scaled(1.0), true), Duration::ZERO, "paced: never");
    assert_eq!(spin_at_first_tick(Pace::FreeRunning, false), Duration::ZERO, "the built-in controller");
}
