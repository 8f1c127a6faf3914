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
//! - [`binary`]: the lockstep messages in their compact binary layout (version 1).
//! - [`api`]: the small request and response bodies of the HTTP API, and its error body.

pub mod api;
pub mod binary;
pub mod disturbance;
pub mod events;
pub mod inspect;
pub mod mission;
pub mod state;
pub mod streams;

pub use disturbance::{Fault, FaultKind, FaultPhase, FaultRecord, WindConfig, WindState};
pub use events::{Event, ExitStatus, FenceAction, MissReason, Phase};
pub use mission::{
    AllocationKind, ControllerKind, Mission, MissionRequest, ObjectLocation, ObjectMotion, TargetAccepted,
    TargetEstimate, TargetOutcome, TrajectoryKind, Waypoint,
};

/// An integer that may be written as a whole float (`4.0`, as JSON Schema counts integers and
/// JavaScript writes them), read exactly when written as an integer; anything else is refused
/// with the range of `T`. Every integer a client sends is read so.
pub(crate) fn whole<'de, D: serde::Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<T, D::Error> {
    use serde::de::{Error, Visitor};
    struct Whole;
    impl Visitor<'_> for Whole {
        type Value = u64;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a whole number")
        }
        fn visit_u64<E: Error>(self, v: u64) -> Result<u64, E> {
            Ok(v)
        }
        fn visit_i64<E: Error>(self, v: i64) -> Result<u64, E> {
            u64::try_from(v).map_err(|_| E::custom(format!("must be a whole number, not negative (got {v})")))
        }
        fn visit_f64<E: Error>(self, v: f64) -> Result<u64, E> {
            // 2⁶⁴ as f64: anything at or past it does not fit a u64.
            if v.fract() != 0.0 || !(0.0..18_446_744_073_709_551_616.0).contains(&v) {
                return Err(E::custom(format!("must be a whole number (got {v})")));
            }
            Ok(v as u64)
        }
    }
    let v = d.deserialize_any(Whole)?;
    T::try_from(v).map_err(|_| D::Error::custom(format!("out of range (got {v})")))
}

#[cfg(test)]
mod tests {
    use crate::api::StepRequest;
    use crate::streams::ControlCommand;

    #[test]
    fn integers_may_be_whole_floats_and_are_read_exactly_as_integers() {
        let steps = |body: &str| serde_json::from_str::<StepRequest>(body).map(|r| r.steps);
        assert_eq!(steps(r#"{"steps": 99999.0}"#).unwrap(), 99999);
        assert_eq!(steps(r#"{"steps": 7}"#).unwrap(), 7);
        assert_eq!(steps("{}").unwrap(), 1);
        for bad in [r#"{"steps": 1.5}"#, r#"{"steps": -1}"#, r#"{"steps": "3"}"#, r#"{"steps": 1e30}"#] {
            let e = steps(bad).unwrap_err().to_string();
            assert!(e.contains("whole number") || e.contains("invalid type"), "{bad}: {e}");
        }
        let seq = (1u64 << 60) + 1;
        let c: ControlCommand =
            serde_json::from_str(&format!(r#"{{"seq": {seq}, "u": [0,0,0,0,0]}}"#)).unwrap();
        assert_eq!(c.seq, seq, "an integer past 2^53 is not rounded through f64");
    }
}
