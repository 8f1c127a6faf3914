//! The queryables: `state`, `mission`, `faults`, `faults/clear`, `wind` and `target`. A query
//! without a payload reads; one with a payload asks for the change exactly as the HTTP API's route
//! does (the same parsing and validation), and a refusal is an error reply carrying the problem.

use mluas_protocol::MissionRequest;
use mluas_protocol::api::FaultsCleared;
use mluas_protocol::disturbance::{Fault, WindConfig};
use mluas_protocol::mission::TargetEstimate;
use zenoh::bytes::Encoding;

use super::{Ctx, json};
use crate::problem::{ApiError, parse_json};
use crate::realtime::{Command, FaultFilter, Handle};

/// The queryables: `state`, `mission`, `faults`, `faults/clear`, `wind` and `target`. A query without a
/// payload reads; one with a payload asks for the change exactly as the HTTP API's route does, and
/// a refusal is an error reply carrying the problem.
pub(super) async fn run(c: Ctx) {
    let keys = [
        c.keys.state(),
        c.keys.mission(),
        c.keys.faults(),
        c.keys.faults_clear(),
        c.keys.wind(),
        c.keys.target(),
    ];
    let mut declared = Vec::with_capacity(keys.len());
    for key in keys {
        match c.session.declare_queryable(key).await {
            Ok(q) => declared.push(q),
            Err(e) => return tracing::error!(error = %e, "zenoh queryables"),
        }
    }
    let [state_q, mission_q, faults_q, clear_q, wind_q, target_q] =
        <[_; 6]>::try_from(declared).expect("six declared");
    loop {
        let (q, topic) = tokio::select! {
            q = state_q.recv_async() => (q, Topic::State),
            q = mission_q.recv_async() => (q, Topic::Mission),
            q = faults_q.recv_async() => (q, Topic::Faults),
            q = clear_q.recv_async() => (q, Topic::ClearFaults),
            q = wind_q.recv_async() => (q, Topic::Wind),
            q = target_q.recv_async() => (q, Topic::Target),
            () = c.shutdown.cancelled() => return,
        };
        let Ok(q) = q else { return };
        let payload = q.payload().map(|p| p.to_bytes().into_owned());
        let answer = answer(&c.handle, topic, payload.as_deref()).await.map_err(|e| {
            c.stats.rejected();
            json(&e.0)
        });
        let _ = match answer {
            Ok(body) => q.reply(q.key_expr().clone(), body).encoding(Encoding::APPLICATION_JSON).await,
            Err(problem) => q.reply_err(problem).encoding(Encoding::APPLICATION_JSON).await,
        };
    }
}

/// What a query asks about.
#[derive(Clone, Copy)]
pub(super) enum Topic {
    State,
    Mission,
    Faults,
    ClearFaults,
    Wind,
    Target,
}

/// A clearing asked for over Zenoh: one fault, or all (no payload).
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ClearRequest {
    id: u32,
}

/// The answer to a query on `topic` with `payload`: parsed and validated exactly as the HTTP
/// route's body.
pub(super) async fn answer(
    handle: &Handle,
    topic: Topic,
    payload: Option<&[u8]>,
) -> Result<Vec<u8>, ApiError> {
    Ok(match (topic, payload) {
        (Topic::State, _) => json(&handle.snapshot().to_state()),
        (Topic::Mission, None) => json(&handle.snapshot().mission),
        (Topic::Mission, Some(p)) => {
            let req: MissionRequest = parse_json(p)?;
            json(&handle.request(|r| Command::Mission(Box::new(req), r)).await?)
        }
        (Topic::Faults, None) => json(&handle.snapshot().faults),
        (Topic::Faults, Some(p)) => {
            let fault: Fault = parse_json(p)?;
            json(&handle.request(|r| Command::InjectFault(fault, r)).await?)
        }
        (Topic::ClearFaults, p) => {
            let filter = match p {
                None => FaultFilter::All,
                Some(p) => FaultFilter::Id(parse_json::<ClearRequest>(p)?.id),
            };
            let cleared = handle.request(|r| Command::ClearFaults(filter, r)).await?;
            json(&FaultsCleared { cleared })
        }
        (Topic::Wind, None) => json(&handle.snapshot().to_state().wind),
        (Topic::Wind, Some(p)) => {
            let wind: WindConfig = parse_json(p)?;
            json(&handle.request(|r| Command::SetWind(wind, r)).await?)
        }
        (Topic::Target, None) => json(&handle.snapshot().target),
        (Topic::Target, Some(p)) => {
            let estimate: TargetEstimate = parse_json(p)?;
            json(&handle.request(|r| Command::Target(estimate, r)).await?)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_query_reads_and_a_payload_changes_as_the_http_route_does() {
        let (c, _thread) = super::super::tests::rig(None).await;
        let state: serde_json::Value =
            serde_json::from_slice(&answer(&c.handle, Topic::State, None).await.unwrap()).unwrap();
        assert_eq!(state["mode"], "paused");
        let e = answer(&c.handle, Topic::Mission, Some(br#"{"cruise_speed": 9}"#)).await.unwrap_err();
        assert_eq!(e.0.field.as_deref(), Some("cruise_speed"), "the field is named: {:?}", e.0);
        let e = answer(&c.handle, Topic::Faults, Some(b"[1]")).await.unwrap_err();
        assert!(e.0.detail.contains("object"), "{:?}", e.0);
        let ok = answer(&c.handle, Topic::Mission, Some(br#"{"cruise_speed": 0.3}"#)).await.unwrap();
        let m: serde_json::Value = serde_json::from_slice(&ok).unwrap();
        assert_eq!(m["mission"]["cruise_speed"], 0.3);
        let cleared = answer(&c.handle, Topic::ClearFaults, None).await.unwrap();
        assert_eq!(cleared, br#"{"cleared":0}"#);
    }
}
