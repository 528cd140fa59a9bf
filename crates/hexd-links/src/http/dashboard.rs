//! `GET /`: the live dashboard, one page and its assets compiled into the binary.
//!
//! The page (`dashboard/index.html`, `dashboard.js`, `dashboard.css`) plots the telemetry stream
//! with the vendored uPlot (`dashboard/vendor/`, MIT) and sends the same commands as any other
//! client. Its files hold no secret, so they are served without the bearer token (see
//! [`is_asset`], used by [`super::auth`]); every API call the page makes still carries it.
//!
//! The token is typed into the page and kept in `sessionStorage` (this tab only, gone when it
//! closes). The telemetry stream is read with `fetch` and a stream reader instead of
//! `EventSource`, because `EventSource` cannot send an `Authorization` header: accepting the
//! token in the query string instead would put it in URLs, which end up in access logs, proxy
//! logs and the browser history, and would add a second way to authenticate to harden.

use axum::Router;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::HttpState;

/// One embedded file and where it is served.
#[derive(Debug, Clone, Copy)]
pub struct Asset {
    /// URL path.
    pub path: &'static str,
    pub content_type: &'static str,
    pub body: &'static [u8],
}

/// The page and every file it loads. Nothing else is served without the token.
pub const ASSETS: &[Asset] = &[
    Asset {
        path: "/",
        content_type: "text/html; charset=utf-8",
        body: include_bytes!("dashboard/index.html"),
    },
    Asset {
        path: "/dashboard/dashboard.js",
        content_type: "text/javascript; charset=utf-8",
        body: include_bytes!("dashboard/dashboard.js"),
    },
    Asset {
        path: "/dashboard/dashboard.css",
        content_type: "text/css; charset=utf-8",
        body: include_bytes!("dashboard/dashboard.css"),
    },
    Asset {
        path: "/dashboard/vendor/uPlot.iife.min.js",
        content_type: "text/javascript; charset=utf-8",
        body: include_bytes!("dashboard/vendor/uPlot.iife.min.js"),
    },
    Asset {
        path: "/dashboard/vendor/uPlot.min.css",
        content_type: "text/css; charset=utf-8",
        body: include_bytes!("dashboard/vendor/uPlot.min.css"),
    },
    Asset {
        path: "/dashboard/vendor/uPlot.LICENSE",
        content_type: "text/plain; charset=utf-8",
        body: include_bytes!("dashboard/vendor/uPlot.LICENSE"),
    },
];

/// Scripts, styles and API calls from this origin only; no inline script or style, no frames,
/// no forms posting elsewhere. (uPlot sizes its elements through the CSSOM, which CSP allows.)
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; \
     style-src 'self'; connect-src 'self'; img-src 'self' data:; base-uri 'none'; \
     form-action 'none'; frame-ancestors 'none'";

/// True for the exact paths of [`ASSETS`] (the auth middleware lets these through).
pub fn is_asset(path: &str) -> bool {
    ASSETS.iter().any(|a| a.path == path)
}

fn respond(asset: &Asset) -> Response {
    let mut resp = (StatusCode::OK, asset.body).into_response();
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(asset.content_type),
    );
    // Embedded in the binary: a new build may change them under the same name.
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CONTENT_SECURITY_POLICY),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    resp
}

/// The live dashboard: a page plotting `/api/v1/telemetry` with buttons for the commands. Its
/// assets (`/dashboard/…`) are served with it; none of them needs the token, which the page
/// asks for and sends on every API call.
#[utoipa::path(
    get,
    path = "/",
    tag = "dashboard",
    security(()),
    responses(
        (status = 200, description = "The dashboard page", content_type = "text/html", body = String),
    )
)]
pub async fn index() -> Response {
    respond(&ASSETS[0])
}

/// The routes of [`ASSETS`].
pub fn router() -> Router<HttpState> {
    ASSETS.iter().fold(Router::new(), |r, asset| {
        if asset.path == "/" {
            r.route("/", get(index))
        } else {
            r.route(asset.path, get(move || async move { respond(asset) }))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assets_are_distinct_and_nonempty() {
        assert_eq!(ASSETS[0].path, "/");
        for (i, a) in ASSETS.iter().enumerate() {
            assert!(!a.body.is_empty(), "{}", a.path);
            assert!(a.path.starts_with('/'), "{}", a.path);
            assert!(
                ASSETS[..i].iter().all(|b| b.path != a.path),
                "{} twice",
                a.path
            );
        }
        assert!(is_asset("/dashboard/dashboard.js"));
        assert!(!is_asset("/dashboard/"));
        assert!(!is_asset("/dashboard/dashboard.js/"));
        assert!(!is_asset("/api/v1/status"));
    }

    /// Every `src="…"` and `href="…"` of the page is served (or a `data:` URL), so the page
    /// never asks for a file that needs the token or does not exist.
    #[test]
    fn the_page_loads_only_served_assets() {
        let html = std::str::from_utf8(ASSETS[0].body).expect("utf-8");
        let mut refs = Vec::new();
        for attr in ["src=\"", "href=\""] {
            for (i, _) in html.match_indices(attr) {
                let rest = &html[i + attr.len()..];
                refs.push(&rest[..rest.find('"').expect("closing quote")]);
            }
        }
        assert!(refs.len() >= 4, "{refs:?}");
        for r in refs {
            assert!(r.starts_with("data:") || is_asset(r), "{r} is not served");
        }
    }
}
