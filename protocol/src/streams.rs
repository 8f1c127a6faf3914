//! The Zenoh interface: key expressions, the payload of each stream, and the lockstep messages by
//! which an external controller flies the chain. Every payload is JSON (`application/json`); its
//! schema is [`schemas`]. The lockstep messages also go in a binary layout ([`crate::binary`]).
//!
//! | key | what | how |
//! |---|---|---|
//! | `mluas/v1/{chain}/mav/{i}/telemetry`, i = 1..4 | [`MavTelemetry`] | publication, drop on congestion, latest kept for late joiners |
//! | `mluas/v1/{chain}/chain/state` | [`ChainTelemetry`] | same |
//! | `mluas/v1/{chain}/payload/{j}/state`, j = 1..3 | [`PayloadTelemetry`] | same |
//! | `mluas/v1/{chain}/sim/clock` | [`SimClock`] | same |
//! | `mluas/v1/{chain}/events` | [`BusEvent`] | publication, blocking (never dropped) |
//! | `mluas/v1/{chain}/state` | [`crate::state::State`] | queryable |
//! | `mluas/v1/{chain}/mission` | [`crate::mission::ActiveMission`]; a query with a [`crate::MissionRequest`] payload submits one | queryable |
//! | `mluas/v1/{chain}/alive` | | liveliness token |
//! | `mluas/v1/{chain}/control/request` | [`ControlRequest`] (server → controller) | publication, drop on congestion (the failsafe re-sends) |
//! | `mluas/v1/{chain}/control/request/binary` | the same in the binary layout ([`crate::binary`], `application/octet-stream`), published while someone subscribes | same |
//! | `mluas/v1/{chain}/control/command` | [`ControlCommand`], JSON or binary (controller → server) | subscription |

use serde::{Deserialize, Serialize};

use crate::events::{Event, Phase};
use crate::mission::ActiveMission;
use crate::state::{ChainState, ChainVector, MavState, PayloadState, ReferenceState, RunMode};

/// The version chunk of every key.
pub const KEY_ROOT: &str = "mluas/v1";

/// Key expressions of one chain (`chain` is the server's chain name).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    /// The keys of the chain named `chain`.
    pub fn new(chain: &str) -> Self {
        Self { prefix: format!("{KEY_ROOT}/{chain}") }
    }
    /// `mluas/v1/{chain}/mav/{i}/telemetry`, i = 1..4.
    pub fn mav_telemetry(&self, i: usize) -> String {
        format!("{}/mav/{i}/telemetry", self.prefix)
    }
    /// `mluas/v1/{chain}/chain/state`.
    pub fn chain_state(&self) -> String {
        format!("{}/chain/state", self.prefix)
    }
    /// `mluas/v1/{chain}/payload/{j}/state`, j = 1..3.
    pub fn payload_state(&self, j: usize) -> String {
        format!("{}/payload/{j}/state", self.prefix)
    }
    /// `mluas/v1/{chain}/sim/clock`.
    pub fn clock(&self) -> String {
        format!("{}/sim/clock", self.prefix)
    }
    /// `mluas/v1/{chain}/events`.
    pub fn events(&self) -> String {
        format!("{}/events", self.prefix)
    }
    /// `mluas/v1/{chain}/state` (queryable).
    pub fn state(&self) -> String {
        format!("{}/state", self.prefix)
    }
    /// `mluas/v1/{chain}/mission` (queryable).
    pub fn mission(&self) -> String {
        format!("{}/mission", self.prefix)
    }
    /// `mluas/v1/{chain}/faults` (queryable: no payload lists the faults; a `Fault` injects one).
    pub fn faults(&self) -> String {
        format!("{}/faults", self.prefix)
    }
    /// `mluas/v1/{chain}/faults/clear` (queryable: no payload clears all; `{"id": n}` one).
    pub fn faults_clear(&self) -> String {
        format!("{}/faults/clear", self.prefix)
    }
    /// `mluas/v1/{chain}/wind` (queryable: no payload reads the wind; a `WindConfig` sets it).
    pub fn wind(&self) -> String {
        format!("{}/wind", self.prefix)
    }
    /// `mluas/v1/{chain}/target` (queryable: no payload reads the latest estimate; a
    /// `TargetEstimate` is one, answered with `TargetAccepted`).
    pub fn target(&self) -> String {
        format!("{}/target", self.prefix)
    }
    /// `mluas/v1/{chain}/target/estimates` (the server subscribes: a tracker that publishes rather
    /// than queries puts each `TargetEstimate` here; the newest 8 are kept, older ones dropped).
    pub fn target_estimates(&self) -> String {
        format!("{}/target/estimates", self.prefix)
    }
    /// `mluas/v1/{chain}/target/refused` (the problem of each estimate put on
    /// `target/estimates` and refused: a put has no reply).
    pub fn target_refused(&self) -> String {
        format!("{}/target/refused", self.prefix)
    }
    /// `mluas/v1/{chain}/alive` (liveliness token).
    pub fn alive(&self) -> String {
        format!("{}/alive", self.prefix)
    }
    /// `mluas/v1/{chain}/control/request` (lockstep, server → controller).
    pub fn control_request(&self) -> String {
        format!("{}/control/request", self.prefix)
    }
    /// `mluas/v1/{chain}/control/request/binary` (lockstep, server → controller, in the binary
    /// layout of [`crate::binary`]).
    pub fn control_request_binary(&self) -> String {
        format!("{}/control/request/binary", self.prefix)
    }
    /// `mluas/v1/{chain}/control/command` (lockstep, controller → server).
    pub fn control_command(&self) -> String {
        format!("{}/control/command", self.prefix)
    }
}

/// One MAV's telemetry: the header of every stream, then the MAV's state as in `/api/v1/state`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MavTelemetry {
    /// Sim time, s.
    pub sim_time: f64,
    /// Unix time at which the loop published this step, s (for latency measurements).
    pub wall_clock: f64,
    /// Publication number on this key, from 1, with no gaps.
    pub seq: u64,
    /// Run number.
    pub run: u64,
    /// The MAV.
    #[serde(flatten)]
    pub mav: MavState,
}

/// The chain's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ChainTelemetry {
    /// Sim time, s.
    pub sim_time: f64,
    /// Publication number on this key, from 1.
    pub seq: u64,
    /// Run number.
    pub run: u64,
    /// Phase of the reference.
    pub phase: Phase,
    /// q and q̇.
    pub chain: ChainState,
    /// q^d, q̇^d, q̈^d.
    pub reference: ReferenceState,
    /// e = q − q^d.
    pub tracking_error: ChainVector,
    /// u.
    pub control: ChainVector,
    /// The air's velocity at the chain, m/s in (x, z).
    pub wind: [f64; 2],
    /// How many faults are acting (the `state` and `faults` queryables list them).
    pub active_faults: usize,
}

/// One payload's state, as in `/api/v1/state`, after the stream header.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PayloadTelemetry {
    /// Sim time, s.
    pub sim_time: f64,
    /// Publication number on this key, from 1.
    pub seq: u64,
    /// Run number.
    pub run: u64,
    /// The payload.
    #[serde(flatten)]
    pub payload: PayloadState,
}

/// The simulation clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SimClock {
    /// Sim time, s.
    pub sim_time: f64,
    /// Publication number on this key, from 1.
    pub seq: u64,
    /// Run number.
    pub run: u64,
    /// Steps of this run.
    pub steps: u64,
    /// Whether the loop is stepping.
    pub mode: RunMode,
    /// Sim seconds per wall second over the last second.
    pub real_time_factor: f64,
}

/// What goes out on `mluas/v1/{chain}/events`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum BusEvent {
    /// An event of the run.
    Run {
        /// Run number.
        run: u64,
        /// The event.
        event: Event,
    },
    /// A mission was accepted or restarted.
    Mission {
        /// The active mission (boxed: with its objects' paths it is larger than the other events).
        mission: Box<ActiveMission>,
    },
    /// The lockstep controller stopped answering (the simulation holds), or answered again.
    Failsafe {
        /// Run number.
        run: u64,
        /// True on entering the failsafe, false on leaving it.
        active: bool,
        /// Sim time, s.
        sim_time: f64,
        /// Why.
        reason: String,
    },
}

/// The reduced model of eq (9) at one state: M(q) q̈ + C(q, q̇) q̇ + G(q) = u.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ReducedModel {
    /// M, row-major 5×5.
    pub mass: [[f64; 5]; 5],
    /// C q̇ + G.
    pub bias: [f64; 5],
}

/// Lockstep, server → controller: the state of this control period. The server holds until it
/// gets the [`ControlCommand`] with the same `seq`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ControlRequest {
    /// Request number, from 1 (per server start), with no gaps.
    pub seq: u64,
    /// Run number.
    pub run: u64,
    /// Sim time, s.
    pub sim_time: f64,
    /// The control period, s (u is held that long).
    pub dt: f64,
    /// Observed q = [x, z, Θ1, Θ2, Θ3] (with the configured noise).
    pub q: [f64; 5],
    /// Observed q̇.
    pub qd: [f64; 5],
    /// q^d.
    pub q_ref: [f64; 5],
    /// q̇^d.
    pub qd_ref: [f64; 5],
    /// q̈^d.
    pub qdd_ref: [f64; 5],
    /// The reduced model at the observed state.
    pub model: ReducedModel,
    /// The reduced model at the reference (q^d, q̇^d).
    pub model_ref: ReducedModel,
    /// The controller this run is bound to: the first that answered one of its requests (absent
    /// until one has). The server refuses the answers of any other.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
}

/// Lockstep, controller → server: the generalized control u = [u_x, u_z, u_Θ1, u_Θ2, u_Θ3] (N,
/// N·m) for request `seq`; the server allocates it to the MAVs exactly as for its own controllers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ControlCommand {
    /// The request answered.
    #[serde(deserialize_with = "crate::whole")]
    pub seq: u64,
    /// u, finite.
    pub u: [f64; 5],
    /// Who answers: any name of at most [`MAX_CONTROLLER_NAME`] bytes, the same on every answer
    /// (a run is bound to the first controller that answers it; absent: the anonymous controller).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
}

/// The longest controller name, bytes.
pub const MAX_CONTROLLER_NAME: usize = 64;

/// The JSON Schema (2020-12, as OpenAPI 3.1 components) of every Zenoh payload, by type name.
#[cfg(feature = "openapi")]
pub fn schemas() -> Vec<(String, utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>)> {
    let mut out = Vec::new();
    fn add<T: utoipa::ToSchema>(
        out: &mut Vec<(String, utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>)>,
    ) {
        out.push((T::name().into_owned(), T::schema()));
        T::schemas(out);
    }
    add::<MavTelemetry>(&mut out);
    add::<ChainTelemetry>(&mut out);
    add::<PayloadTelemetry>(&mut out);
    add::<SimClock>(&mut out);
    add::<BusEvent>(&mut out);
    add::<ControlRequest>(&mut out);
    add::<ControlCommand>(&mut out);
    add::<crate::state::State>(&mut out);
    add::<ActiveMission>(&mut out);
    add::<crate::MissionRequest>(&mut out);
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out.dedup_by(|a, b| a.0 == b.0);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_documented_layout() {
        let k = Keys::new("alpha");
        assert_eq!(k.mav_telemetry(3), "mluas/v1/alpha/mav/3/telemetry");
        assert_eq!(k.payload_state(1), "mluas/v1/alpha/payload/1/state");
        assert_eq!(k.control_command(), "mluas/v1/alpha/control/command");
    }

    #[cfg(feature = "openapi")]
    #[test]
    fn every_payload_has_its_schema() {
        let names: Vec<String> = schemas().into_iter().map(|(n, _)| n).collect();
        for n in ["MavTelemetry", "ControlRequest", "ControlCommand", "State", "Vec2"] {
            assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
        }
    }
}
