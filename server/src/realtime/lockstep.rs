//! The external controller (lockstep over Zenoh): the loop's side of the exchange that
//! [`mluas_sim::simulation::Exchange`] keeps in the simulation. The simulation knows which request
//! the next step waits for; this file knows when it was sent, sends it, re-sends it to a silent
//! controller, and says when the controller has been silent for the timeout (the failsafe).
//!
//! The Zenoh service publishes the requests this link hands it and puts the answers it hears into
//! the loop's one-slot control channel, apart from the command queue, so a burst of HTTP or
//! MAVLink commands can never push a controller's answer out.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use arc_swap::ArcSwapOption;

use mluas_protocol::streams::{ControlRequest, ReducedModel};
use mluas_sim::control::ControllerKind;
use mluas_sim::dynamics::{Q5, reduced};
use mluas_sim::scenario::{ConfigError, ScenarioConfig};
use mluas_sim::simulation::ControlInput;

/// The loop's side of the lockstep link to an external controller.
#[derive(Debug, Clone)]
pub struct LockstepLink {
    /// Where the loop sends each control request (the Zenoh service publishes them); bounded,
    /// and never waited on: a full channel drops the send (the failsafe re-sends a timeout later).
    pub requests: tokio::sync::mpsc::Sender<ControlRequest>,
    /// How long the loop waits for an answer before the failsafe.
    pub timeout: Duration,
}

/// The one check that a control source can fly: `external` needs the lockstep link (the Zenoh
/// session). The config file, the loop's start and every new run ask it.
pub fn check_control_source(kind: ControllerKind, have_link: bool) -> Result<(), ConfigError> {
    if kind == ControllerKind::External && !have_link {
        return Err(ConfigError::Field {
            field: "controller".into(),
            rule:
                "`external` needs the Zenoh session (enable [zenoh]: `zenoh.enabled = true`, no --no-zenoh)"
                    .into(),
        });
    }
    Ok(())
}

/// The request out now, and when it left.
#[derive(Debug, Clone)]
struct Outstanding {
    request: ControlRequest,
    /// When it was first sent (the failsafe counts from here).
    since: Instant,
    /// When it was last sent (a silent controller gets it again every timeout).
    sent: Instant,
}

/// What the lockstep link says of the request the next step waits for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wait {
    /// Waiting; look again at this instant.
    Until(Instant),
    /// The controller has been silent for the timeout; look again at this instant.
    Silent(Instant),
}

/// The controller the current run is bound to, shared with the services: another controller's
/// answers are refused where they arrive ([`super::Handle::send_control`]), before they could take
/// the one-slot control channel from the owner's, and counted (`foreign_controls`). The loop binds
/// and clears it; its own check ([`Lockstep::may_answer`]) covers answers already in the slot.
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

/// The lockstep link, the request out on it, and the controller the run is bound to.
pub struct Lockstep {
    link: LockstepLink,
    out: Option<Outstanding>,
    /// The first controller that answered this run (`Some("")`: the anonymous one).
    owner: Option<String>,
    /// The same, as the services see it.
    shared: Arc<Owner>,
}

impl Lockstep {
    /// A link with no request out; `shared` is where the services see the owner.
    pub fn new(link: LockstepLink, shared: Arc<Owner>) -> Self {
        Self { link, out: None, owner: None, shared }
    }

    /// A new run: bound to no controller yet.
    pub fn new_run(&mut self) {
        self.owner = None;
        self.shared.name.store(None);
    }

    /// Whether an answer from `controller` may be taken: the run is bound to no one yet, or to it.
    pub fn may_answer(&self, controller: Option<&str>) -> bool {
        self.owner.as_deref().is_none_or(|o| o == controller.unwrap_or(""))
    }

    /// `controller` answered this run: the run is bound to it, if it was to no one.
    pub fn answered_by(&mut self, controller: Option<&str>) {
        if self.owner.is_none() {
            let name = controller.unwrap_or("").to_string();
            self.shared.name.store(Some(Arc::new(name.clone())));
            self.owner = Some(name);
        }
    }

    /// The next step waits for request `seq` of `input`: sends it the first time it is seen, and
    /// again every timeout while `failsafe` (so a controller that reconnects gets it).
    pub fn wait(
        &mut self,
        seq: u64,
        input: &ControlInput,
        run: u64,
        cfg: &ScenarioConfig,
        failsafe: bool,
        now: Instant,
    ) -> Wait {
        let timeout = self.link.timeout;
        let out = match &self.out {
            Some(o) if o.request.seq == seq => o.clone(),
            _ => {
                let mut request = control_request(seq, run, cfg, input);
                request.controller.clone_from(&self.owner);
                let _ = self.link.requests.try_send(request.clone());
                self.out = Some(Outstanding { request, since: now, sent: now });
                return Wait::Until(now + timeout);
            }
        };
        if failsafe && now - out.sent >= timeout {
            let _ = self.link.requests.try_send(out.request.clone());
            self.out = Some(Outstanding { sent: now, ..out });
            return Wait::Silent(now + timeout);
        }
        if now - out.since >= timeout {
            Wait::Silent(out.sent + timeout)
        } else {
            Wait::Until(out.since + timeout)
        }
    }

    /// How long the loop waits for an answer.
    pub fn timeout(&self) -> Duration {
        self.link.timeout
    }
}

/// The lockstep request for `input`: the observation, the reference and the reduced model at both.
fn control_request(seq: u64, run: u64, cfg: &ScenarioConfig, input: &ControlInput) -> ControlRequest {
    let model = |q: &Q5, qd: &Q5| {
        let (m, bias) = reduced(&cfg.plant, q, qd);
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
