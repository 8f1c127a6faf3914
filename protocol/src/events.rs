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
}

impl Phase {
    /// The phase's name on the wire and in files.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Reach => "reach",
            Phase::Swoop => "swoop",
            Phase::Stabilise => "stabilise",
        }
    }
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
    /// A MAV stayed at a thrust limit longer than allowed.
    ThrustSaturated {
        /// When, s.
        t: f64,
        /// The MAV, 1–4.
        mav: usize,
    },
}

impl ExitStatus {
    /// The status name: `completed`, `diverged`, `hit_ground`, `thrust_saturated`.
    pub fn name(&self) -> &'static str {
        match self {
            ExitStatus::Completed { .. } => "completed",
            ExitStatus::Diverged { .. } => "diverged",
            ExitStatus::HitGround { .. } => "hit_ground",
            ExitStatus::ThrustSaturated { .. } => "thrust_saturated",
        }
    }

    /// Whether the run ended as planned.
    pub fn is_success(&self) -> bool {
        matches!(self, ExitStatus::Completed { .. })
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
    /// The event's kind as on the wire: `phase_change`, `pick`, `miss`, `fault_injected`,
    /// `fault_cleared`, `wind_changed`, `intercept_replanned`, `intercept_aborted`, `exit`.
    pub fn kind(&self) -> &'static str {
        match self {
            Event::PhaseChange { .. } => "phase_change",
            Event::Pick { .. } => "pick",
            Event::Miss { .. } => "miss",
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
