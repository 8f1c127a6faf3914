//! Problems (RFC 9457 `application/problem+json` bodies) and the strict JSON reader that turns
//! every bad payload (not an object, malformed, unknown fields, wrong types, out of range) into one
//! naming the field and the rule. Shared by every interface: HTTP answers with them, Zenoh replies
//! with the same bodies, and no interface imports another to get them.

use http::StatusCode;
use mluas_protocol::api::Problem;
use serde::de::DeserializeOwned;

use crate::realtime::{Refusal, RequestError};

/// The media type of a problem body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// An error answer of the API (boxed: errors are rare, results are everywhere).
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError(pub Box<Problem>);

impl ApiError {
    /// A problem of kind `slug` (the end of its `urn:mluas:problem:` type).
    pub fn new(status: StatusCode, slug: &str, title: &str, detail: impl Into<String>) -> Self {
        Self(Box::new(Problem {
            kind: format!("urn:mluas:problem:{slug}"),
            title: title.into(),
            status: status.as_u16(),
            detail: detail.into(),
            field: None,
            rule: None,
        }))
    }

    /// A 422 about `field` breaking `rule`.
    pub fn invalid(field: impl Into<String>, rule: impl Into<String>) -> Self {
        let (field, rule) = (field.into(), rule.into());
        let mut e = Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-field",
            "A field is invalid",
            format!("{field}: {rule}"),
        );
        e.0.field = Some(field);
        e.0.rule = Some(rule);
        e
    }

    /// A 409: the command is not valid in the current mode.
    pub fn conflict(field: Option<String>, rule: impl Into<String>) -> Self {
        let rule = rule.into();
        let mut e =
            Self::new(StatusCode::CONFLICT, "invalid-in-mode", "Not valid in the current mode", rule.clone());
        e.0.field = field;
        e.0.rule = Some(rule);
        e
    }

    /// A 404 for a path the API does not have.
    pub fn not_found(path: &str) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not-found", "No such resource", format!("no resource at {path}"))
    }

    /// A 405 for a method the path does not take.
    pub fn method_not_allowed() -> Self {
        Self::new(
            StatusCode::METHOD_NOT_ALLOWED,
            "method-not-allowed",
            "Method not allowed",
            "this resource does not take this method",
        )
    }

    /// A 401 for a missing or wrong bearer token.
    pub fn unauthorized() -> Self {
        Self::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "Unauthorized",
            "this endpoint needs the header `Authorization: Bearer <token>` with the server's API token",
        )
    }
}

impl From<RequestError> for ApiError {
    fn from(e: RequestError) -> Self {
        match e {
            RequestError::QueueFull => Self::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "queue-full",
                "Command queue full",
                "the simulation's command queue is full; retry shortly",
            ),
            RequestError::Stopped => Self::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "stopped",
                "Simulation stopped",
                "the simulation loop has stopped (the server is shutting down)",
            ),
            RequestError::Refused(r) => r.into(),
        }
    }
}

impl From<Refusal> for ApiError {
    fn from(r: Refusal) -> Self {
        match r.field {
            Some(field) if r.is_invalid() => Self::invalid(field, r.rule),
            field => Self::conflict(field, r.rule),
        }
    }
}

/// Parses a JSON object into `T`, naming the field at fault: the rules every interface applies to
/// a body (HTTP) or a payload (Zenoh).
pub fn parse_json<T: DeserializeOwned>(body: &[u8]) -> Result<T, ApiError> {
    if body.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        // serde would read a struct from an array too; every body of this API is an object.
        return Err(match serde_json::from_slice::<serde_json::Value>(body) {
            Ok(_) => ApiError::invalid("body", "must be a JSON object"),
            Err(e) => json_error("body".into(), &e),
        });
    }
    let mut de = serde_json::Deserializer::from_slice(body);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." { "body".to_string() } else { path };
        json_error(field, &e.into_inner())
    })?;
    de.end().map_err(|e| json_error("body".into(), &e))?;
    Ok(value)
}

/// A serde_json error at `field`: 422 for a well-formed body of the wrong shape, else 400.
fn json_error(field: String, e: &serde_json::Error) -> ApiError {
    let message = strip_position(&e.to_string());
    if e.classify() == serde_json::error::Category::Data {
        return ApiError::invalid(field, message);
    }
    // A syntax error has no meaningful field path: the body as a whole is at fault.
    let _ = field;
    let mut p = ApiError::new(StatusCode::BAD_REQUEST, "malformed-json", "Malformed JSON", e.to_string());
    p.0.field = Some("body".into());
    p.0.rule = Some(format!("must be well-formed JSON (RFC 8259) with finite numbers: {message}"));
    p
}

/// serde_json's message without its " at line 1 column 12" suffix.
fn strip_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}
