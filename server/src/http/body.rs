//! JSON request bodies in and problems out: the extractor every mutating route reads its body
//! with (too large, not JSON, malformed, wrong shape: each a problem naming the field), and how a
//! [`ApiError`] becomes an `application/problem+json` response.

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;

use super::App;
use crate::problem::{ApiError, PROBLEM_JSON, parse_json};

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.0.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = serde_json::to_vec(&self.0).unwrap_or_default();
        let mut response = (status, [(header::CONTENT_TYPE, PROBLEM_JSON)], body).into_response();
        if status == StatusCode::UNAUTHORIZED {
            response.headers_mut().insert(header::WWW_AUTHENTICATE, "Bearer".parse().expect("static header"));
        }
        response
    }
}

/// A JSON request body; an empty body (or `null`) means `T::default()` when `EMPTY_OK`.
pub struct JsonBody<T, const EMPTY_OK: bool>(pub T);

impl<T: DeserializeOwned + Default, const EMPTY_OK: bool> FromRequest<App> for JsonBody<T, EMPTY_OK> {
    type Rejection = ApiError;

    async fn from_request(req: Request, app: &App) -> Result<Self, ApiError> {
        let headers: HeaderMap = req.headers().clone();
        let body = Bytes::from_request(req, app).await.map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                too_large(app.body_limit)
            } else {
                ApiError::new(e.status(), "bad-body", "Unreadable body", e.body_text())
            }
        })?;
        if body.is_empty() && !EMPTY_OK {
            return Err(ApiError::invalid("body", "a JSON object is required"));
        }
        if EMPTY_OK && body.trim_ascii() == b"null" && is_json(&headers) {
            return Ok(JsonBody(T::default())); // an optional body given as `null`: none
        }
        parse_body(&headers, &body, EMPTY_OK).map(JsonBody)
    }
}

/// Whether the request says its body is JSON (`application/json` or any `+json` type).
fn is_json(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|m| {
            let m = m.trim().to_ascii_lowercase();
            m == "application/json" || (m.starts_with("application/") && m.ends_with("+json"))
        })
}

/// Parses a JSON body; an empty body gives `T::default()` when `empty_is_default`.
fn parse_body<T: DeserializeOwned + Default>(
    headers: &HeaderMap,
    body: &Bytes,
    empty_is_default: bool,
) -> Result<T, ApiError> {
    if body.is_empty() && empty_is_default {
        return Ok(T::default());
    }
    if !is_json(headers) {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            "Body must be JSON",
            "send the body with `Content-Type: application/json`",
        ));
    }
    parse_json(body)
}

/// The answer to a body over the size limit.
fn too_large(limit: usize) -> ApiError {
    let mut e = ApiError::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        "too-large",
        "Body too large",
        format!("request bodies are limited to {limit} bytes"),
    );
    e.0.field = Some("body".into());
    e.0.rule = Some(format!("at most {limit} bytes"));
    e
}
