//! How the loop answers a command: a one-shot [`Reply`], and a [`Refusal`] when it will not, with
//! its kind (what code and tests branch on) and its rule (what people read).

use mluas_sim::scenario::ConfigError;
use tokio::sync::oneshot;

/// Why the loop refused a command: what code and tests branch on (never the rule's words).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefusalKind {
    /// A field breaks its rule (HTTP 422; every other kind is 409, not now).
    Invalid,
    /// The loop is in the asked-for mode already (pause while paused): nothing to do.
    Already,
    /// The run has ended: send a mission or a reset.
    Ended,
    /// Not in the loop's current mode (single-stepping while running, resuming in the failsafe).
    Mode,
    /// The run's controller paces the steps (lockstep), so they cannot be single-stepped.
    ControllerPaces,
    /// The chain is in the swoop: its plan is committed.
    Swooping,
    /// The field changes only with a new run.
    NewRunOnly,
    /// There is nothing for it to act on (hook 2 has no object left to target).
    NothingToDo,
}

/// A command refused by the loop: its kind, the field that asked for it, and the rule, said for
/// people.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.message())]
pub struct Refusal {
    /// Why.
    pub kind: RefusalKind,
    /// The field at fault or that asked for it, as spelled on the wire (always set when invalid).
    pub field: Option<String>,
    /// The rule, in words.
    pub rule: String,
}

impl Refusal {
    /// `field` breaks `rule`.
    pub fn invalid(field: impl Into<String>, rule: impl Into<String>) -> Self {
        Self { kind: RefusalKind::Invalid, field: Some(field.into()), rule: rule.into() }
    }

    /// Not now, for `rule`.
    pub fn conflict(kind: RefusalKind, rule: impl Into<String>) -> Self {
        Self { kind, field: None, rule: rule.into() }
    }

    /// Whether a field broke its rule (rather than: not now).
    pub fn is_invalid(&self) -> bool {
        self.kind == RefusalKind::Invalid
    }

    /// "field: rule" when invalid, else the rule.
    pub fn message(&self) -> String {
        match (&self.field, self.is_invalid()) {
            (Some(field), true) => format!("{field}: {}", self.rule),
            _ => self.rule.clone(),
        }
    }

    /// The same refusal about the field as another interface spells it (`time_scale` is
    /// `serve.time_scale` in the file and `SIM_TIME_SCALE` over MAVLink).
    #[must_use]
    pub fn renamed(self, field: &str) -> Self {
        Self { field: self.field.map(|_| field.into()), ..self }
    }
}

impl From<ConfigError> for Refusal {
    fn from(e: ConfigError) -> Self {
        Refusal::invalid(e.field(), e.rule())
    }
}

/// The loop's one-shot answer to a command.
pub type Reply<T> = oneshot::Sender<Result<T, Refusal>>;
