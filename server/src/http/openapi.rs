//! The OpenAPI 3.1 document (`GET /api/v1/openapi.json`): utoipa's, from the routes' own
//! declarations, with the problem responses every kind of route can answer declared once, and what
//! utoipa cannot derive added by hand ([`document`]).

use mluas_protocol::Event;
use mluas_protocol::api::{Problem, TimeScaleRequest};
use mluas_protocol::streams::BusEvent;
use utoipa::OpenApi;
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};

use crate::problem::PROBLEM_JSON;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "mluas",
        description = "Co-simulation server for the ML-UAS flying kinematic chain: missions, \
                       simulation controls, state and events. Errors are application/problem+json \
                       (RFC 9457) naming the field and the rule."
    ),
    modifiers(&BearerAuth),
    components(schemas(Event, Problem, BusEvent))
)]
/// The document's derived part.
pub struct ApiDoc;

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)));
    }
}

/// The problems a route that reads a JSON body can answer.
#[derive(utoipa::IntoResponses)]
#[allow(dead_code)] // documentation only
pub enum BodyProblems {
    /// Malformed JSON (not well-formed, or a number that is not finite).
    #[response(status = 400, content_type = PROBLEM_JSON)]
    Malformed(Problem),
    /// The body is larger than `http.body_limit`.
    #[response(status = 413, content_type = PROBLEM_JSON)]
    TooLarge(Problem),
    /// The body is not JSON.
    #[response(status = 415, content_type = PROBLEM_JSON)]
    NotJson(Problem),
    /// A field is invalid: the field and the rule are named.
    #[response(status = 422, content_type = PROBLEM_JSON)]
    Invalid(Problem),
}

/// The problems every mutating route can answer.
#[derive(utoipa::IntoResponses)]
#[allow(dead_code)] // documentation only
pub enum CommandProblems {
    /// A token is configured and the request does not carry it.
    #[response(status = 401, content_type = PROBLEM_JSON)]
    Unauthorized(Problem),
    /// The simulation's command queue is full (retry shortly), or the loop has stopped.
    #[response(status = 503, content_type = PROBLEM_JSON)]
    Unavailable(Problem),
}

/// The OpenAPI document served: utoipa's, with what it cannot derive: the schema of each event of
/// `GET /api/v1/events` (a `text/event-stream`: per OpenAPI 3.1 and Schemathesis, the schema of one
/// parsed event, its `data` the JSON of the type its `event` names), and the time-scale body's
/// `oneOf`.
pub fn document(api: &utoipa::openapi::OpenApi, max_event_rate: f64) -> String {
    let mut doc = serde_json::to_value(api).unwrap_or_default();
    let data = |schema: &str| {
        serde_json::json!({
            "type": "string",
            "contentMediaType": "application/json",
            "contentSchema": {"$ref": format!("#/components/schemas/{schema}")}
        })
    };
    let event = |names: serde_json::Value, data: serde_json::Value| {
        serde_json::json!({
            "type": "object",
            "required": ["event", "data"],
            "properties": {"event": {"enum": names}, "data": data}
        })
    };
    let events = serde_json::json!({
        "oneOf": [
            event(serde_json::json!(["state"]), data("State")),
            event(
                serde_json::json!([
                    "phase_change",
                    "pick",
                    "miss",
                    "fault_injected",
                    "fault_cleared",
                    "wind_changed",
                    "exit"
                ]),
                data("Event"),
            ),
            event(serde_json::json!(["mission"]), data("ActiveMission")),
            event(serde_json::json!(["failsafe"]), data("BusEvent")),
            event(serde_json::json!(["lagged"]), serde_json::json!({"type": "string", "pattern": "^[0-9]+$"})),
        ]
    });
    if let Some(content) =
        doc.pointer_mut("/paths/~1api~1v1~1events/get/responses/200/content/text~1event-stream")
    {
        content["schema"] = events;
    }
    if let Some(schema) = doc.pointer_mut("/components/schemas/TimeScaleRequest") {
        *schema = TimeScaleRequest::exact_schema();
    }
    // The event rate: 0, or in [MIN_EVENT_RATE, the configured maximum].
    if let Some(rate) = doc.pointer_mut("/paths/~1api~1v1~1events/get/parameters/0/schema") {
        *rate = serde_json::json!({
            "anyOf": [{"const": 0}, {"type": "number", "minimum": super::MIN_EVENT_RATE, "maximum": max_event_rate}]
        });
    }
    serde_json::to_string_pretty(&doc).unwrap_or_default()
}
