//! Bearer-token authentication (`http.token`).
//!
//! One shared token, not a user system: the API moves a robot, so anyone who can reach a
//! non-loopback listener must prove they hold the operator's secret. `/healthz` and `/readyz` stay
//! open so a supervisor process (systemd, Docker, Kubernetes) can probe them without the secret,
//! and so do the dashboard's page and assets ([`super::dashboard::ASSETS`], exact paths): they
//! hold no secret, and the page sends the token on every API call it makes.

use axum::extract::{Request, State};
use axum::http::{HeaderMap, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use subtle::ConstantTimeEq;

use super::HttpState;
use super::error::ApiError;

/// Paths that never require the token.
pub const OPEN_PATHS: &[&str] = &["/healthz", "/readyz"];

/// The token from `Authorization: Bearer <token>` (scheme case-insensitive, RFC 6750 §2.1).
pub fn bearer_token(headers: &HeaderMap) -> Option<&[u8]> {
    let value = headers.get(header::AUTHORIZATION)?.as_bytes();
    let (scheme, rest) = value.split_at_checked(7)?;
    if !scheme.eq_ignore_ascii_case(b"bearer ") {
        return None;
    }
    let token = rest.trim_ascii();
    (!token.is_empty()).then_some(token)
}

/// Constant-time comparison, so response timing does not reveal how many leading bytes of a
/// guess were right (only the length can leak, which `subtle` checks first).
pub fn token_matches(given: &[u8], expected: &[u8]) -> bool {
    given.ct_eq(expected).into()
}

/// Middleware: with a token configured, refuse requests without the right bearer token (401,
/// `WWW-Authenticate: Bearer`).
pub async fn require_token(State(state): State<HttpState>, req: Request, next: Next) -> Response {
    let Some(expected) = state.token() else {
        return next.run(req).await;
    };
    let path = req.uri().path();
    if OPEN_PATHS.contains(&path) || super::dashboard::is_asset(path) {
        return next.run(req).await;
    }
    // Two credentials are ambiguous (which one did a proxy add, which one is checked?): refuse
    // rather than pick one.
    if req.headers().get_all(header::AUTHORIZATION).iter().count() > 1 {
        return ApiError::bad_request("more than one Authorization header").into_response();
    }
    match bearer_token(req.headers()) {
        Some(given) if token_matches(given, expected.as_bytes()) => next.run(req).await,
        Some(_) => ApiError::unauthorized("invalid bearer token").into_response(),
        None => {
            ApiError::unauthorized("missing Authorization: Bearer <token> header").into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(v: &'static str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::AUTHORIZATION, HeaderValue::from_static(v));
        h
    }

    #[test]
    fn parses_bearer() {
        assert_eq!(bearer_token(&headers("Bearer abc")), Some(&b"abc"[..]));
        assert_eq!(bearer_token(&headers("bearer  abc ")), Some(&b"abc"[..]));
        assert_eq!(bearer_token(&headers("Basic abc")), None);
        assert_eq!(bearer_token(&headers("Bearer ")), None);
        assert_eq!(bearer_token(&headers("Bear")), None);
        assert_eq!(bearer_token(&HeaderMap::new()), None);
    }

    #[test]
    fn compares() {
        assert!(token_matches(b"secret-token", b"secret-token"));
        assert!(!token_matches(b"secret-tokeN", b"secret-token"));
        assert!(!token_matches(b"secret", b"secret-token"));
    }
}
