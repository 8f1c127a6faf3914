//! Mission phases (Table II), how a run ends, and the events a run reports.

use serde::{Deserialize, Serialize};

use crate::disturbance::{Fault, WindConfig};

/// A mission phase (Table II).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Reaching A_z and v_h.
    Reach,
    /// Avian swoop and picking.
    Swoop,
    /// Stabilisation at A_z.
    Stabilise,
    /// Flying to a commanded point and holding there (goto: DO_REPOSITION, `POST /api/v1/sim/goto`).
    Reposition,
    /// Flying back over the start at the return altitude (Return).
    Return,
    /// Flying a ground station's plan of waypoints (a plan without a pick).
    Path,
    /// Following a companion computer's position or velocity setpoints (PX4's Offboard,
    /// ArduPilot's Guided).
    Offboard,
    /// Descending to the ground where the chain is (Land, and the end of Return).
    Land,
}

impl Phase {
    /// The phase's name on the wire and in files.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Reach => "reach",
            Phase::Swoop => "swoop",
            Phase::Stabilise => "stabilise",
            Phase::Reposition => "reposition",
            Phase::Return => "return",
            Phase::Path => "path",
            Phase::Offboard => "offboard",
            Phase::Land => "land",
        }
    }
}

/// What a geofence breach does (PX4's `GF_ACTION`, ArduPilot's `FENCE_ACTION`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum FenceAction {
    /// Report it (the event), and fly on.
    Report,
    /// Brake and hold where the chain is.
    #[default]
    Hold,
    /// Return over the start and land.
    Return,
    /// Land where the chain is.
    Land,
}

/// Why a hook missed its object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum MissReason {
    /// The hook never came within the capture radius.
    OutOfReach,
    /// It came within the radius only faster than `max_capture_speed`: the hook could not close.
    TooFast,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum ExitStatus {
    /// Ran for the requested duration.
    Completed {
        /// When, s.
        t: f64,
    },
    /// The state left the limits or stopped being finite.
    Diverged {
        /// When, s.
        t: f64,
        /// What left its limit.
        reason: String,
    },
    /// A MAV, a link or a carried payload touched the ground (z < 0).
    HitGround {
        /// When, s.
        t: f64,
        /// Which body: `mav1`..`mav4`, `link1`..`link3`, `payload1`..`payload3`.
        body: String,
    },
    /// The chain landed, as commanded (Land, or the end of Return): every MAV back below the
    /// take-off height, its payloads set down first.
    Landed {
        /// When, s.
        t: f64,
    },
    /// A MAV stayed at a thrust limit longer than allowed.
    ThrustSaturated {
        /// When, s.
        t: f64,
        /// The MAV, 1–4.
        mav: usize,
    },
}

impl ExitStatus {
    /// The status name: `completed`, `diverged`, `hit_ground`, `landed`, `thrust_saturated`.
    pub fn name(&self) -> &'static str {
        match self {
            ExitStatus::Completed { .. } => "completed",
            ExitStatus::Diverged { .. } => "diverged",
            ExitStatus::HitGround { .. } => "hit_ground",
            ExitStatus::Landed { .. } => "landed",
            ExitStatus::ThrustSaturated { .. } => "thrust_saturated",
        }
    }

    /// When the run ended, s.
    pub fn t(&self) -> f64 {
        match self {
            ExitStatus::Completed { t }
            | ExitStatus::Diverged { t, .. }
            | ExitStatus::HitGround { t, .. }
            | ExitStatus::Landed { t }
            | ExitStatus::ThrustSaturated { t, .. } => *t,
        }
    }

    /// What ended it, in a word or a rule: the limit a divergence left, the body that touched the
    /// ground, the saturated MAV; empty for a run that ended as planned.
    pub fn detail(&self) -> String {
        match self {
            ExitStatus::Diverged { reason, .. } => reason.clone(),
            ExitStatus::HitGround { body, .. } => body.clone(),
            ExitStatus::ThrustSaturated { mav, .. } => format!("mav{mav}"),
            ExitStatus::Completed { .. } | ExitStatus::Landed { .. } => String::new(),
        }
    }

    /// Whether the run ended as planned (completed, or landed as commanded).
    pub fn is_success(&self) -> bool {
        matches!(self, ExitStatus::Completed { .. } | ExitStatus::Landed { .. })
    }
}

/// Something that happened during a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Event {
    /// The reference entered a new phase.
    PhaseChange {
        /// When, s.
        t: f64,
        /// The phase left.
        from: Phase,
        /// The phase entered.
        to: Phase,
    },
    /// A hook acquired its object.
    Pick {
        /// When, s.
        t: f64,
        /// Hook, 1–3.
        hook: usize,
        /// Hook-to-object distance at capture, m.
        miss_distance: f64,
        /// Hook speed relative to the object at capture, m/s.
        relative_speed: f64,
    },
    /// The swoop ended with this hook's object still on the ground.
    Miss {
        /// When, s.
        t: f64,
        /// Hook, 1–3.
        hook: usize,
        /// Closest the hook came to its object, m.
        closest_distance: f64,
        /// Why: the hook never came within the capture radius, or it did only faster than the
        /// hook can close (`max_capture_speed`).
        reason: MissReason,
        /// The slowest relative speed at which the hook was within the capture radius, m/s
        /// (absent if it never was).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        contact_speed: Option<f64>,
    },
    /// Landing, a hook put its object down on the ground.
    SetDown {
        /// When, s.
        t: f64,
        /// Hook, 1–3.
        hook: usize,
        /// Where the object now lies, m (x, z).
        at: [f64; 2],
    },
    /// A MAV left the geofence (outside every inclusion area, or inside an exclusion area):
    /// reported once until the whole chain is back inside.
    FenceBreach {
        /// When, s.
        t: f64,
        /// The first MAV outside, 1–4.
        mav: usize,
        /// Its position along the chain's plane, m.
        x: f64,
        /// What the breach does.
        action: FenceAction,
    },
    /// A fault began to act.
    FaultInjected {
        /// When, s.
        t: f64,
        /// Its number, for clearing it.
        id: u32,
        /// The fault.
        fault: Fault,
    },
    /// A fault stopped acting (its `until` passed, or it was cleared).
    FaultCleared {
        /// When, s.
        t: f64,
        /// Its number.
        id: u32,
        /// The fault.
        fault: Fault,
    },
    /// The wind was set.
    WindChanged {
        /// When, s.
        t: f64,
        /// The new setting.
        wind: WindConfig,
    },
    /// A live estimate of the target moved the plan: the swoop now meets it at `intercept`.
    InterceptReplanned {
        /// When, s.
        t: f64,
        /// When hook 2 is now planned to reach it, s.
        grasp_time: f64,
        /// Where the plan predicts it then, m (x, z).
        intercept: [f64; 2],
    },
    /// A live estimate made the intercept impossible in flight: the chain holds its altitude and
    /// cruises on, without a swoop, until a new mission.
    InterceptAborted {
        /// When, s.
        t: f64,
        /// The rule the intercept broke.
        reason: String,
    },
    /// The run ended.
    Exit {
        /// How.
        status: ExitStatus,
    },
}

impl Event {
    /// When it happened, sim time, s.
    pub fn t(&self) -> f64 {
        match self {
            Event::PhaseChange { t, .. }
            | Event::Pick { t, .. }
            | Event::Miss { t, .. }
            | Event::SetDown { t, .. }
            | Event::FenceBreach { t, .. }
            | Event::FaultInjected { t, .. }
            | Event::FaultCleared { t, .. }
            | Event::WindChanged { t, .. }
            | Event::InterceptReplanned { t, .. }
            | Event::InterceptAborted { t, .. } => *t,
            Event::Exit { status } => status.t(),
        }
    }

    /// The event's kind as on the wire: `phase_change`, `pick`, `miss`, `set_down`, `fence_breach`, `fault_injected`,
    /// `fault_cleared`, `wind_changed`, `intercept_replanned`, `intercept_aborted`, `exit`.
    pub fn kind(&self) -> &'static str {
        match self {
            Event::PhaseChange { .. } => "phase_change",
            Event::Pick { .. } => "pick",
            Event::Miss { .. } => "miss",
            Event::SetDown { .. } => "set_down",
            Event::FenceBreach { .. } => "fence_breach",
            Event::FaultInjected { .. } => "fault_injected",
            Event::FaultCleared { .. } => "fault_cleared",
            Event::WindChanged { .. } => "wind_changed",
            Event::InterceptReplanned { .. } => "intercept_replanned",
            Event::InterceptAborted { .. } => "intercept_aborted",
            Event::Exit { .. } => "exit",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_are_internally_tagged_with_their_kind() {
        let e = Event::Exit { status: ExitStatus::ThrustSaturated { t: 3.5, mav: 2 } };
        let json = serde_json::to_value(&e).unwrap();
        assert_eq!(json["kind"], e.kind());
        assert_eq!(json["status"]["status"], "thrust_saturated");
        assert_eq!(json["status"]["mav"], 2);
        assert_eq!(serde_json::from_value::<Event>(json).unwrap(), e);
    }
}
