//! Every failure the API can report, as one JSON shape: `{"error": "<code>", "message": "<text>"}`.
//!
//! axum's stock extractors answer malformed input with plain-text bodies and their own status
//! choices; the wrappers here ([`ApiJson`], [`ApiQuery`]) replace those rejections so a client
//! only ever has to parse one error format, and so the status follows one rule: 400 when the
//! request cannot be read (syntax, content type), 422 when it was read but a value is wrong.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Query, Request};
use axum::http::{HeaderValue, StatusCode, header, request::Parts};
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use hexd_control::control::api::{Refusal, RefusalKind};

/// The body of every error response.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// Machine-readable code, e.g. `denied`, `invalid_value`, `unauthorized`.
    #[schema(example = "denied")]
    pub error: String,
    /// Human-readable reason (for refusals: the supervisor's reason).
    #[schema(example = "arm first: the robot is disarmed")]
    pub message: String,
}

/// An error response: status, code and message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> ApiError {
        ApiError {
            status,
            code,
            message: message.into(),
        }
    }

    pub fn bad_request(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::BAD_REQUEST, "bad_request", message)
    }

    pub fn invalid_value(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_value", message)
    }

    pub fn unauthorized(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", message)
    }

    pub fn not_found(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    pub fn unavailable(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "unavailable", message)
    }

    /// Map the supervisor's refusal to its HTTP status (ARCHITECTURE.md §4): 409 for "not in this
    /// state", 422 for "bad value", 503 when the loop did not answer.
    pub fn from_refusal(refusal: &Refusal) -> ApiError {
        let (status, code) = match refusal.kind {
            RefusalKind::Denied => (StatusCode::CONFLICT, "denied"),
            RefusalKind::TemporarilyRejected => (StatusCode::CONFLICT, "temporarily_rejected"),
            RefusalKind::InvalidValue => (StatusCode::UNPROCESSABLE_ENTITY, "invalid_value"),
            RefusalKind::Unavailable => (StatusCode::SERVICE_UNAVAILABLE, "unavailable"),
        };
        ApiError::new(status, code, refusal.reason.clone())
    }

    /// The generic code for a status, used when some layer produced a bare status (404, 405,
    /// 413 …) and the safety net has to give it a JSON body.
    pub fn code_for_status(status: StatusCode) -> &'static str {
        match status.as_u16() {
            400 => "bad_request",
            401 => "unauthorized",
            403 => "forbidden",
            404 => "not_found",
            405 => "method_not_allowed",
            408 => "timeout",
            409 => "conflict",
            413 => "payload_too_large",
            415 => "unsupported_media_type",
            422 => "invalid_value",
            429 => "too_many_requests",
            500 => "internal",
            503 => "unavailable",
            _ if status.is_client_error() => "client_error",
            _ => "server_error",
        }
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {}: {}",
            self.status.as_u16(),
            self.code,
            self.message
        )
    }
}

impl From<Refusal> for ApiError {
    fn from(r: Refusal) -> ApiError {
        ApiError::from_refusal(&r)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: self.code.to_string(),
            message: self.message,
        };
        let mut resp = (self.status, axum::Json(body)).into_response();
        if self.status == StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"hexd\""),
            );
        }
        resp
    }
}

/// Errors of [`crate::http::serve`].
#[derive(Debug, thiserror::Error)]
pub enum HttpError {
    #[error("HTTP server I/O error: {0}")]
    Io(#[from] std::io::Error),
}

/// A JSON request body with JSON rejections: 400 for a missing/wrong content type, unreadable
/// body or malformed JSON; 413 above `http.max_body_bytes`; 422 for well-formed JSON whose
/// values do not fit (wrong type, unknown behavior name, unknown field).
#[derive(Debug, Clone)]
pub struct ApiJson<T>(pub T);

/// `application/json` or any `application/*+json`, parameters (charset) ignored.
fn is_json_content_type(value: Option<&HeaderValue>) -> bool {
    let Some(value) = value.and_then(|v| v.to_str().ok()) else {
        return false;
    };
    let mime = value
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    mime == "application/json" || (mime.starts_with("application/") && mime.ends_with("+json"))
}

/// Walks a JSON document and fails on the first object with a repeated key. serde_json (and so
/// `serde_json::Value` and every derived struct) silently keeps the last of duplicate keys, so
/// `{"armed":false,"armed":true}` armed the robot while a reviewer reading the first key saw a
/// disarm: an ambiguous command must be refused instead.
struct NoDuplicateKeys;

impl<'de> Deserialize<'de> for NoDuplicateKeys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = NoDuplicateKeys;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("any JSON value")
            }
            fn visit_bool<E>(self, _: bool) -> Result<Self::Value, E> {
                Ok(NoDuplicateKeys)
            }
            fn visit_i64<E>(self, _: i64) -> Result<Self::Value, E> {
                Ok(NoDuplicateKeys)
            }
            fn visit_u64<E>(self, _: u64) -> Result<Self::Value, E> {
                Ok(NoDuplicateKeys)
            }
            fn visit_f64<E>(self, _: f64) -> Result<Self::Value, E> {
                Ok(NoDuplicateKeys)
            }
            fn visit_str<E>(self, _: &str) -> Result<Self::Value, E> {
                Ok(NoDuplicateKeys)
            }
            fn visit_unit<E>(self) -> Result<Self::Value, E> {
                Ok(NoDuplicateKeys)
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Self::Value, A::Error> {
                while seq.next_element::<NoDuplicateKeys>()?.is_some() {}
                Ok(NoDuplicateKeys)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<Self::Value, A::Error> {
                let mut seen = std::collections::HashSet::new();
                while let Some(key) = map.next_key::<String>()? {
                    map.next_value::<NoDuplicateKeys>()?;
                    if !seen.insert(key.clone()) {
                        return Err(serde::de::Error::custom(format!("duplicate key {key:?}")));
                    }
                }
                Ok(NoDuplicateKeys)
            }
        }
        d.deserialize_any(V)
    }
}

/// Parse a JSON request body strictly: syntax errors, trailing data and duplicate keys (at any
/// depth) are 400; anything but a JSON object (every body of this API is one; serde would otherwise accept `[true]` for a
/// struct) and values that do not fit are 422, naming the offending field path.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let value: serde_json::Value = serde_json::from_slice(bytes)
        .map_err(|e| ApiError::bad_request(format!("malformed JSON: {e}")))?;
    // Syntax is fine (checked above); a second pass for ambiguity. Bodies are small
    // (`http.max_body_bytes`), so reading twice costs nothing that matters.
    serde_json::from_slice::<NoDuplicateKeys>(bytes)
        .map_err(|e| ApiError::bad_request(format!("ambiguous JSON: {e}")))?;
    if !value.is_object() {
        return Err(ApiError::invalid_value(
            "the request body must be a JSON object",
        ));
    }
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if path.is_empty() || path == "." {
            ApiError::invalid_value(inner.to_string())
        } else {
            ApiError::invalid_value(format!("{path}: {inner}"))
        }
    })
}

impl<S, T> FromRequest<S> for ApiJson<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !is_json_content_type(req.headers().get(header::CONTENT_TYPE)) {
            return Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                "bad_content_type",
                "expected a request body with Content-Type: application/json",
            ));
        }
        // `Bytes` honours `DefaultBodyLimit` (set from `http.max_body_bytes`).
        let bytes = Bytes::from_request(req, state).await.map_err(|r| {
            if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::new(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "payload_too_large",
                    "request body is larger than http.max_body_bytes",
                )
            } else {
                ApiError::bad_request(format!("cannot read the request body: {}", r.body_text()))
            }
        })?;
        parse_json(&bytes).map(ApiJson)
    }
}

/// Query parameters with a JSON 422 rejection (a query that parses as a URL but whose values do
/// not fit the parameter types is "well-formed but invalid").
#[derive(Debug, Clone)]
pub struct ApiQuery<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiQuery<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        Query::<T>::try_from_uri(&parts.uri)
            .map(|Query(v)| ApiQuery(v))
            .map_err(|r| {
                ApiError::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "invalid_query",
                    r.body_text(),
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    #[allow(dead_code)]
    struct Arm {
        armed: bool,
    }

    #[test]
    fn syntax_is_400_and_data_is_422() {
        assert_eq!(
            parse_json::<Arm>(b"{\"armed\": tru").unwrap_err().status,
            StatusCode::BAD_REQUEST
        );
        assert_eq!(
            parse_json::<Arm>(b"{\"armed\": true} x")
                .unwrap_err()
                .status,
            StatusCode::BAD_REQUEST
        );
        assert_eq!(
            parse_json::<Arm>(b"[true]").unwrap_err().status,
            StatusCode::UNPROCESSABLE_ENTITY
        );
        let e = parse_json::<Arm>(b"{\"armed\": 3}").unwrap_err();
        assert_eq!(e.status, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(e.message.contains("armed"), "{}", e.message);
        assert!(parse_json::<Arm>(b"{\"armed\": true}").is_ok());
    }

    #[test]
    fn duplicate_keys_are_400_at_any_depth() {
        for body in [
            &b"{\"armed\":false,\"armed\":true}"[..],
            b"{\"a\":{\"x\":1,\"x\":2},\"armed\":true}",
            b"{\"armed\":true,\"l\":[{\"k\":1,\"k\":1}]}",
        ] {
            let e = parse_json::<serde_json::Value>(body).unwrap_err();
            assert_eq!(e.status, StatusCode::BAD_REQUEST, "{e}");
            assert!(e.message.contains("duplicate key"), "{e}");
        }
        assert!(parse_json::<serde_json::Value>(b"{\"a\":{\"x\":1},\"b\":{\"x\":1}}").is_ok());
    }

    #[test]
    fn json_content_types() {
        let ok = |s: &'static str| is_json_content_type(Some(&HeaderValue::from_static(s)));
        assert!(ok("application/json"));
        assert!(ok("application/json; charset=utf-8"));
        assert!(ok("application/merge-patch+json"));
        assert!(!ok("text/plain"));
        assert!(!is_json_content_type(None));
    }

    #[test]
    fn refusals_map_to_statuses() {
        let s = |r: Refusal| ApiError::from_refusal(&r).status.as_u16();
        assert_eq!(s(Refusal::denied("x")), 409);
        assert_eq!(s(Refusal::temporarily("x")), 409);
        assert_eq!(s(Refusal::invalid("x")), 422);
        assert_eq!(
            s(Refusal {
                kind: RefusalKind::Unavailable,
                reason: "x".into()
            }),
            503
        );
    }
}
