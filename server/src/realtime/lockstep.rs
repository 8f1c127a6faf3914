//! The external controller: a controller in another process, flown in lockstep (a transport,
//! Zenoh or UDP, carries its requests and answers). It is the implementation of
//! [`Controller`] that answers "not yet": each control tick it is polled for becomes a numbered
//! request, and the tick is held ([`Poll::Pending`]) until the run's owner answers it.
//!
//! One `ExternalController` outlives runs: its numbering goes on across them, so that an answer
//! to an old run's request can never pass for a new one's, and each run is bound afresh to the
//! first controller that answers it ([`Owner`]). It owns the answer slot, the numbering, the owner
//! binding and the resend: a request unanswered for the timeout is re-sent every timeout while
//! the loop holds the run in its failsafe ([`ExternalController::wait`]).
//!
//! The requests go out through the link's [`Transports`] (`super::transports`), from the loop's
//! thread. The answers the transports hear go into the loop's one-slot control channel, apart from
//! the command queue, so a burst of HTTP or MAVLink commands can never push a controller's answer
//! out.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::Poll;
use std::time::{Duration, Instant};

use arc_swap::ArcSwapOption;

use mluas_protocol::streams::{ControlCommand, ControlRequest, ReducedModel};
use mluas_sim::control::{ControlInput, Controller};
use mluas_sim::dynamics::{Q5, reduced};
use mluas_sim::params::PlantParams;

use super::transports::{Buffers, Transports};

/// The loop's side of the lockstep link to an external controller.
#[derive(Clone)]
pub struct LockstepLink {
    /// The transports each request goes to.
    pub transports: Arc<Transports>,
    /// How long the loop waits for an answer before the failsafe.
    pub timeout: Duration,
    /// While free-running, how long the loop busy-waits for an answer before it sleeps.
    pub spin: Duration,
}

impl std::fmt::Debug for LockstepLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.transports.count();
        f.debug_struct("LockstepLink")
            .field("transports", &n)
            .field("timeout", &self.timeout)
            .field("spin", &self.spin)
            .finish()
    }
}

/// The controller the current run is bound to, shared with the services: another controller's
/// answers are refused where they arrive ([`super::Handle::send_control`]), before they could take
/// the one-slot control channel from the owner's, and counted (`foreign_controls`). The external
/// controller binds and clears it; its own check ([`ExternalController::offer`]) covers answers
/// already in the slot.
#[derive(Debug, Default)]
pub struct Owner {
    name: ArcSwapOption<String>,
    foreign: AtomicU64,
}

impl Owner {
    /// Whether an answer from `controller` may go to the loop: no run is bound, or it is its owner.
    pub fn admits(&self, controller: Option<&str>) -> bool {
        self.name.load().as_deref().is_none_or(|o| o == controller.unwrap_or(""))
    }

    /// Counts an answer refused as another controller's.
    pub fn refuse(&self) {
        self.foreign.fetch_add(1, Ordering::Relaxed);
    }

    /// Answers refused as another controller's, since start.
    pub fn foreign(&self) -> u64 {
        self.foreign.load(Ordering::Relaxed)
    }
}

/// What became of an answer offered to the external controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// It answers the request out: the held tick goes on with it.
    Taken,
    /// It answers no request out (late, duplicated, withdrawn, another run's) or its u is not finite.
    Stale,
    /// It comes from another controller than the one the run is bound to.
    Foreign,
}

/// What the external controller says of the request the held tick waits for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wait {
    /// Its answer is in (or no request is out): step.
    Answered,
    /// Waiting; look again at this instant.
    Until(Instant),
    /// The controller has been silent for the timeout; look again at this instant.
    Silent(Instant),
}

/// The request out now, and when it left.
#[derive(Debug, Clone)]
struct Outstanding {
    request: ControlRequest,
    /// The tick it asks about.
    input: ControlInput,
    /// When it was first seen waited for (the failsafe counts from here), and last sent.
    since: Option<(Instant, Instant)>,
    /// Its answer, once taken.
    answer: Option<Q5>,
}

struct State {
    link: LockstepLink,
    /// Number of the last request, over all runs.
    seq: u64,
    /// The run polled for, and its plant (the requests carry its reduced model).
    run: u64,
    plant: PlantParams,
    out: Option<Outstanding>,
    /// The first controller that answered this run (`Some("")`: the anonymous one).
    owner: Option<String>,
    /// The same, as the services see it.
    shared: Arc<Owner>,
    /// Where each request is written.
    buffers: Buffers,
}

/// The external controller (cheap to clone: every clone is the same controller).
#[derive(Clone)]
pub struct ExternalController(Arc<Mutex<State>>);

impl ExternalController {
    /// The controller on `link`; `shared` is where the services see the run's owner.
    pub fn new(link: LockstepLink, shared: Arc<Owner>) -> Self {
        let state = State {
            link,
            seq: 0,
            run: 0,
            plant: PlantParams::default(),
            out: None,
            owner: None,
            shared,
            buffers: Buffers::default(),
        };
        Self(Arc::new(Mutex::new(state)))
    }

    fn state(&self) -> MutexGuard<'_, State> {
        // Only the loop's thread locks it, one call at a time: a poisoned lock is a panic there,
        // which ends the loop anyway; the state is still whole.
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// This controller for run `run` of `plant`: no request out, bound to no one yet.
    pub fn for_run(&self, run: u64, plant: PlantParams) -> Box<dyn Controller> {
        let mut s = self.state();
        (s.run, s.plant, s.out, s.owner) = (run, plant, None, None);
        s.shared.name.store(None);
        drop(s);
        Box::new(self.clone())
    }

    /// An answer from the wire: taken if it is the run's owner's (or the first) and answers the
    /// request out with a finite u; the run is then bound to its controller.
    pub fn offer(&self, cmd: &ControlCommand) -> Offer {
        let mut s = self.state();
        let controller = cmd.controller.as_deref();
        if s.owner.as_deref().is_some_and(|o| o != controller.unwrap_or("")) {
            s.shared.refuse();
            return Offer::Foreign;
        }
        let u = Q5::from(cmd.u);
        let Some(out) = s.out.as_mut().filter(|o| o.request.seq == cmd.seq && o.answer.is_none()) else {
            return Offer::Stale;
        };
        if !u.iter().all(|v| v.is_finite()) {
            return Offer::Stale;
        }
        out.answer = Some(u);
        if s.owner.is_none() {
            let name = controller.unwrap_or("").to_string();
            s.shared.name.store(Some(Arc::new(name.clone())));
            s.owner = Some(name);
        }
        Offer::Taken
    }

    /// The held tick's request at `now`: answered, or when to look again. Sent again every timeout
    /// while `failsafe` (so a controller that reconnects gets it).
    pub fn wait(&self, failsafe: bool, now: Instant) -> Wait {
        let mut s = self.state();
        let s = &mut *s;
        let timeout = s.link.timeout;
        // Nothing out (never so while a tick is held): step, and the poll asks.
        let Some(out) = s.out.as_mut() else { return Wait::Answered };
        if out.answer.is_some() {
            return Wait::Answered;
        }
        let (since, sent) = *out.since.get_or_insert((now, now));
        if failsafe && now - sent >= timeout {
            s.link.transports.send(&out.request, &mut s.buffers);
            out.since = Some((since, now));
            return Wait::Silent(now + timeout);
        }
        if now - since >= timeout { Wait::Silent(sent + timeout) } else { Wait::Until(since + timeout) }
    }

    /// How long the loop waits for an answer.
    pub fn timeout(&self) -> Duration {
        self.state().link.timeout
    }
}

impl Controller for ExternalController {
    /// The answer to the request for `input`, once in; a tick not asked about yet (or asked with
    /// another input: withdrawn) is numbered, sent, and waited for.
    fn poll(&mut self, input: &ControlInput) -> Poll<Q5> {
        let mut s = self.state();
        if let Some(out) = s.out.as_ref().filter(|o| o.input == *input) {
            return match out.answer {
                Some(u) => {
                    s.out = None;
                    Poll::Ready(u)
                }
                None => Poll::Pending,
            };
        }
        s.seq += 1;
        let mut request = control_request(s.seq, s.run, &s.plant, input);
        request.controller.clone_from(&s.owner);
        let s = &mut *s;
        s.link.transports.send(&request, &mut s.buffers);
        s.out = Some(Outstanding { request, input: *input, since: None, answer: None });
        Poll::Pending
    }
}

/// The lockstep request for `input`: the observation, the reference and the reduced model at both.
fn control_request(seq: u64, run: u64, plant: &PlantParams, input: &ControlInput) -> ControlRequest {
    let model = |q: &Q5, qd: &Q5| {
        let (m, bias) = reduced(plant, q, qd);
        ReducedModel {
            mass: core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)])),
            bias: bias.into(),
        }
    };
    let r = &input.reference;
    ControlRequest {
        seq,
        run,
        sim_time: input.t,
        dt: input.period,
        q: input.obs.q.into(),
        qd: input.obs.qd.into(),
        q_ref: r.q.into(),
        qd_ref: r.qd.into(),
        qdd_ref: r.qdd.into(),
        model: model(&input.obs.q, &input.obs.qd),
        model_ref: model(&r.q, &r.qd),
        controller: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realtime::transports::channel_link;
    use mluas_sim::control::Observation;
    use mluas_sim::mission::{Mission, Timing, plan};
    use mluas_sim::trajectory::Start;
    use std::sync::mpsc;

    const MS: Duration = Duration::from_millis(1);

    fn input(t: f64) -> ControlInput {
        let tr =
            plan(&Mission::default(), &PlantParams::default(), &Timing::default(), Start::default()).unwrap();
        ControlInput {
            t,
            period: 1e-3,
            obs: Observation { q: Q5::zeros(), qd: Q5::zeros() },
            reference: tr.at(t),
        }
    }

    fn rig() -> (ExternalController, mpsc::Receiver<ControlRequest>, Arc<Owner>) {
        let (link, rx) = channel_link(100 * MS);
        let owner = Arc::new(Owner::default());
        let ext = ExternalController::new(link, owner.clone());
        (ext, rx, owner)
    }

    fn answer(seq: u64, who: Option<&str>) -> ControlCommand {
        ControlCommand { seq, u: [1.0, 2.0, 3.0, 4.0, 5.0], controller: who.map(Into::into) }
    }

    #[test]
    fn a_tick_is_asked_once_held_until_answered_and_numbered_across_runs() {
        let (ext, rx, _) = rig();
        let mut c = ext.for_run(1, PlantParams::default());
        let a = input(0.0);
        assert_eq!(c.poll(&a), Poll::Pending);
        assert_eq!(c.poll(&a), Poll::Pending, "polled again: the same request");
        let req = rx.try_recv().unwrap();
        assert_eq!((req.seq, req.run, req.sim_time), (1, 1, 0.0));
        assert!(rx.try_recv().is_err(), "sent once");
        assert_eq!(ext.offer(&answer(2, None)), Offer::Stale, "no request 2 is out");
        assert_eq!(ext.offer(&ControlCommand { u: [f64::NAN; 5], ..answer(1, None) }), Offer::Stale);
        assert_eq!(ext.offer(&answer(1, None)), Offer::Taken);
        assert_eq!(ext.offer(&answer(1, None)), Offer::Stale, "answered already");
        assert_eq!(c.poll(&a), Poll::Ready(Q5::from([1.0, 2.0, 3.0, 4.0, 5.0])));
        let mut next = ext.for_run(2, PlantParams::default());
        assert_eq!(next.poll(&input(0.0)), Poll::Pending);
        assert_eq!(rx.try_recv().map(|r| (r.seq, r.run)).unwrap(), (2, 2), "the numbering goes on");
    }

    #[test]
    fn a_new_input_withdraws_the_request_out() {
        let (ext, rx, _) = rig();
        let mut c = ext.for_run(1, PlantParams::default());
        assert_eq!(c.poll(&input(0.0)), Poll::Pending);
        assert_eq!(c.poll(&input(0.5)), Poll::Pending, "the plan changed: asked again");
        let seqs: Vec<u64> = std::iter::from_fn(|| rx.try_recv().ok()).map(|r| r.seq).collect();
        assert_eq!(seqs, [1, 2]);
        assert_eq!(ext.offer(&answer(1, None)), Offer::Stale, "the withdrawn request's answer is stale");
    }

    #[test]
    fn the_first_answer_binds_the_run_and_others_are_foreign() {
        let (ext, rx, owner) = rig();
        let mut c = ext.for_run(1, PlantParams::default());
        let _ = c.poll(&input(0.0));
        assert_eq!(ext.offer(&answer(1, Some("pilot"))), Offer::Taken);
        assert!(c.poll(&input(0.0)).is_ready());
        let _ = c.poll(&input(0.001));
        let _ = rx.try_recv();
        assert_eq!(rx.try_recv().unwrap().controller.as_deref(), Some("pilot"), "requests name the owner");
        assert_eq!(ext.offer(&answer(2, Some("intruder"))), Offer::Foreign);
        assert!(!owner.admits(Some("intruder")) && owner.admits(Some("pilot")));
        assert_eq!(owner.foreign(), 1);
        ext.for_run(2, PlantParams::default());
        assert!(owner.admits(Some("intruder")), "a new run is bound afresh");
    }

    #[test]
    fn a_silent_controller_is_told_again_every_timeout_in_the_failsafe() {
        let (ext, rx, _) = rig();
        let mut c = ext.for_run(1, PlantParams::default());
        let _ = c.poll(&input(0.0));
        let t0 = Instant::now();
        assert_eq!(ext.wait(false, t0), Wait::Until(t0 + 100 * MS));
        assert_eq!(ext.wait(false, t0 + 50 * MS), Wait::Until(t0 + 100 * MS), "counted from the first wait");
        assert_eq!(ext.wait(false, t0 + 100 * MS), Wait::Silent(t0 + 100 * MS));
        let _ = rx.try_recv();
        assert_eq!(ext.wait(true, t0 + 100 * MS), Wait::Silent(t0 + 200 * MS));
        assert_eq!(rx.try_recv().map(|r| r.seq).ok(), Some(1), "re-sent in the failsafe");
        assert_eq!(ext.wait(true, t0 + 150 * MS), Wait::Silent(t0 + 200 * MS));
        assert!(rx.try_recv().is_err(), "not before the next timeout");
        ext.offer(&answer(1, None));
        assert_eq!(ext.wait(true, t0 + 160 * MS), Wait::Answered);
    }
}
