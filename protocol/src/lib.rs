//! Serde types that cross mluas's wire. Every interface (the `inspect` command, the HTTP API, Zenoh,
//! the MAVLink bridge's mission mapping) speaks these types, so clients reuse them instead of
//! re-declaring them. With the `openapi` feature (the server's), each type also derives its OpenAPI schema (utoipa);
//! without it the crate needs serde alone, so the pure core does not build utoipa.
//!
//! **Owns:** the shape of every message. **Must not touch:** behaviour (no I/O, no validation
//! beyond what serde enforces; the server and the simulation decide what is valid).
//!
//! - [`inspect`]: input and output of `mluas-server inspect`.
//! - [`mission`]: missions, the requests that change them, and the controller/allocation choices.
//! - [`disturbance`]: the wind and the injected faults.
//! - [`events`]: mission phases, how a run ends, and the events of a run.
//! - [`state`]: the full snapshot of the running simulation and the loop's own statistics.
//! - [`streams`]: the Zenoh keys, stream payloads and lockstep messages.
//! - [`api`]: the small request and response bodies of the HTTP API, and its error body.

pub mod api;
pub mod disturbance;
pub mod events;
pub mod inspect;
pub mod mission;
pub mod state;
pub mod streams;

pub use disturbance::{Fault, FaultKind, FaultPhase, FaultRecord, WindConfig, WindState};
pub use events::{Event, ExitStatus, MissReason, Phase};
pub use mission::{
    AllocationKind, ControllerKind, Mission, MissionRequest, ObjectLocation, ObjectMotion, TargetAccepted,
    TargetEstimate, TargetOutcome, TrajectoryKind, Waypoint,
};
