//! The live web dashboard at `/`: static files embedded in the binary (`server/dashboard/`, no
//! build step; uPlot 1.6.32 vendored, minified, with its MIT licence), served with their content
//! types, an ETag (`Cache-Control: no-cache`: the browser revalidates, a 304 costs no body), a
//! Content-Security-Policy that allows only this origin, and `nosniff`.
//!
//! **Owns:** those files and their headers. **Must not touch:** anything else: the page uses only
//! the public HTTP API and event stream, like any client, and reading it needs no token (its
//! mutations send the token the user types, under the same rule as every client).

use axum::Router;
use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use sha2::Digest;

/// One embedded file.
struct Asset {
    path: &'static str,
    content_type: &'static str,
    body: &'static [u8],
}

macro_rules! asset {
    ($path:literal, $type:literal) => {
        Asset { path: $path, content_type: $type, body: include_bytes!(concat!("../dashboard/", $path)) }
    };
}

/// Every file of the dashboard.
const ASSETS: [Asset; 7] = [
    asset!("index.html", "text/html; charset=utf-8"),
    asset!("app.js", "text/javascript; charset=utf-8"),
    asset!("style.css", "text/css; charset=utf-8"),
    asset!("vendor/uPlot.iife.min.js", "text/javascript; charset=utf-8"),
    asset!("vendor/uPlot.min.css", "text/css; charset=utf-8"),
    asset!("vendor/uPlot.LICENSE", "text/plain; charset=utf-8"),
    asset!("favicon.svg", "image/svg+xml"),
];

/// Only this origin's scripts, styles, images and connections; no frames, objects or inline script.
pub const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
                       connect-src 'self'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

/// The dashboard's routes: `/` (the page) and `/dashboard/{file}`.
pub fn router<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new().route("/", get(|headers: HeaderMap| async move { serve("index.html", &headers) })).route(
        "/dashboard/{*file}",
        get(|Path(file): Path<String>, headers: HeaderMap| async move { serve(&file, &headers) }),
    )
}

fn etag(body: &[u8]) -> String {
    let d = sha2::Sha256::digest(body);
    format!("\"{}\"", d[..8].iter().map(|b| format!("{b:02x}")).collect::<String>())
}

fn serve(file: &str, headers: &HeaderMap) -> Response {
    let Some(a) = ASSETS.iter().find(|a| a.path == file) else {
        return crate::problem::ApiError::not_found(&format!("/dashboard/{file}")).into_response();
    };
    let tag = etag(a.body);
    let fresh = headers.get(header::IF_NONE_MATCH).is_some_and(|v| v.as_bytes() == tag.as_bytes());
    let mut r = if fresh { StatusCode::NOT_MODIFIED.into_response() } else { a.body.into_response() };
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(a.content_type));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    if let Ok(v) = HeaderValue::from_str(&tag) {
        h.insert(header::ETAG, v);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_the_page_names_is_embedded() {
        let page = std::str::from_utf8(ASSETS[0].body).unwrap();
        for link in page.split('"').filter(|s| s.starts_with("/dashboard/")) {
            let file = link.trim_start_matches("/dashboard/");
            assert!(ASSETS.iter().any(|a| a.path == file), "{link} is not embedded");
        }
        assert!(!page.contains("<script>") && !page.contains("style="), "no inline script or style (CSP)");
    }
}
