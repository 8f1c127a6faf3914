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

/// A router's state that says how large a body may be.
pub trait BodyLimit {
    /// Bytes at most.
    fn body_limit(&self) -> usize;
}

impl BodyLimit for App {
    fn body_limit(&self) -> usize {
        self.body_limit
    }
}

impl<S: BodyLimit + Send + Sync, T: DeserializeOwned + Default> FromRequest<S> for JsonBody<T, true> {
    type Rejection = ApiError;

    async fn from_request(req: Request, app: &S) -> Result<Self, ApiError> {
        extract(req, app.body_limit(), Some(T::default)).await.map(JsonBody)
    }
}

impl<S: BodyLimit + Send + Sync, T: DeserializeOwned> FromRequest<S> for JsonBody<T, false> {
    type Rejection = ApiError;

    async fn from_request(req: Request, app: &S) -> Result<Self, ApiError> {
        extract(req, app.body_limit(), None).await.map(JsonBody)
    }
}

/// Reads and parses a body of at most `limit` bytes; `empty` makes the value an empty body (or
/// `null`) stands for.
async fn extract<T: DeserializeOwned>(
    req: Request,
    limit: usize,
    empty: Option<fn() -> T>,
) -> Result<T, ApiError> {
    let headers: HeaderMap = req.headers().clone();
    let body = match read(req, limit).await {
        Read::Whole(body) => body,
        Read::TooLarge => return Err(too_large(limit)),
        Read::Failed(why) => {
            return Err(ApiError::new(StatusCode::BAD_REQUEST, "bad-body", "Unreadable body", why));
        }
    };
    match empty {
        None if body.is_empty() => Err(ApiError::invalid("body", "a JSON object is required")),
        // An optional body, given empty or as `null`: none.
        Some(none) if body.is_empty() || (body.trim_ascii() == b"null" && is_json(&headers)) => Ok(none()),
        _ => parse_body(&headers, &body),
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

/// Parses a JSON body.
fn parse_body<T: DeserializeOwned>(headers: &HeaderMap, body: &Bytes) -> Result<T, ApiError> {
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

/// Longest the rest of a body that will not be used is read for before the answer goes out.
const DRAIN_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(1);
/// Most of such a body read (and dropped): beyond it, the connection is closed unread.
const DRAIN_MAX: usize = 16 << 20;

/// A request body, read.
enum Read {
    /// All of it, within the limit.
    Whole(Bytes),
    /// Over the limit (the rest read and dropped, within [`DRAIN_MAX`] and [`DRAIN_TIMEOUT`]).
    TooLarge,
    /// The client's stream failed.
    Failed(String),
}

/// Reads the body of `req`, keeping at most `limit` bytes. Whatever is not kept is still read and
/// dropped (a lingering close): a connection closed with its body unread is reset, and the reset
/// can destroy the answer before the client reads it.
async fn read(req: Request, limit: usize) -> Read {
    use futures_util::StreamExt;
    let mut stream = req.into_body().into_data_stream();
    let mut kept = Vec::new();
    let mut seen = 0usize;
    let deadline = tokio::time::Instant::now() + DRAIN_TIMEOUT;
    loop {
        let next = if seen <= limit {
            stream.next().await
        } else if seen > DRAIN_MAX {
            return Read::TooLarge;
        } else {
            match tokio::time::timeout_at(deadline, stream.next()).await {
                Ok(next) => next,
                Err(_) => return Read::TooLarge,
            }
        };
        match next {
            None if seen <= limit => return Read::Whole(Bytes::from(kept)),
            None => return Read::TooLarge,
            Some(Err(e)) => return Read::Failed(e.to_string()),
            Some(Ok(chunk)) => {
                seen = seen.saturating_add(chunk.len());
                if seen <= limit {
                    kept.extend_from_slice(&chunk);
                }
            }
        }
    }
}

/// Reads and drops the body of a request answered without it (refused: 401, 404, 405).
pub async fn drain(req: Request) {
    let _ = read(req, 0).await;
}
