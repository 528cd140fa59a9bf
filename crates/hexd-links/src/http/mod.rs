//! The HTTP/JSON API (ARCHITECTURE.md §4): axum router, auth, limits, metrics, SSE, OpenAPI.
//!
//! The API talks to the control loop only through a [`LinkHandle`]: reads come from the latest
//! snapshot (never blocking the loop), commands go through the supervisor and are answered with
//! what it decided. Every response that is not a success is the JSON error shape of
//! [`error::ErrorBody`] — the layers below make sure nothing else (plain-text rejections, empty
//! 404/405 bodies, panics) reaches a client.

pub(crate) mod auth;
pub mod dashboard;
pub mod error;
pub(crate) mod head_guard;
pub(crate) mod metrics;
pub mod openapi;
pub mod recording;
pub mod routes;
pub(crate) mod server;
pub mod sim;
pub(crate) mod sse;

use std::any::Any;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use tokio::net::TcpListener;
use tokio::sync::watch;

use hexd_control::control::api::{LinkHandle, Snapshot};
use hexd_core::config::{Config, HttpConfig};

pub use error::{ApiError, ErrorBody, HttpError};
pub use metrics::HttpMetrics;
pub use openapi::{ApiDoc, openapi_yaml};

/// Everything the handlers share: the link to the loop, the token, counters, limits and the
/// shutdown signal for open SSE streams. Cheap to clone.
#[derive(Clone)]
pub struct HttpState {
    inner: Arc<Inner>,
}

struct Inner {
    link: LinkHandle,
    token: Option<String>,
    metrics: HttpMetrics,
    max_body_bytes: usize,
    request_timeout: Duration,
    shutdown: watch::Sender<bool>,
    /// The latest snapshot's JSON, serialized once per published snapshot no matter how many
    /// clients poll /status or stream /telemetry: serialization is most of a request's cost,
    /// and the CPU it takes competes with the control loop on a small machine.
    json_cache: std::sync::Mutex<Option<(Arc<Snapshot>, Bytes)>>,
}

impl std::fmt::Debug for HttpState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HttpState")
            .field("token", &self.inner.token.as_ref().map(|_| "<set>"))
            .field("max_body_bytes", &self.inner.max_body_bytes)
            .field("request_timeout", &self.inner.request_timeout)
            .finish_non_exhaustive()
    }
}

impl HttpState {
    pub fn new(cfg: &HttpConfig, link: LinkHandle) -> HttpState {
        let (shutdown, _) = watch::channel(false);
        HttpState {
            inner: Arc::new(Inner {
                link,
                token: cfg.token.clone().filter(|t| !t.is_empty()),
                metrics: HttpMetrics::default(),
                max_body_bytes: cfg.max_body_bytes,
                request_timeout: Duration::from_millis(cfg.request_timeout_ms),
                shutdown,
                json_cache: std::sync::Mutex::new(None),
            }),
        }
    }

    pub fn link(&self) -> &LinkHandle {
        &self.inner.link
    }

    pub fn token(&self) -> Option<&str> {
        self.inner.token.as_deref()
    }

    pub fn metrics(&self) -> &HttpMetrics {
        &self.inner.metrics
    }

    /// The latest snapshot (shared; no copy).
    pub fn snapshot(&self) -> Arc<Snapshot> {
        self.inner.link.snapshots.borrow().clone()
    }

    /// The latest snapshot as compact JSON (cached per snapshot).
    pub fn snapshot_json(&self) -> Result<Bytes, serde_json::Error> {
        self.snapshot_json_of(self.snapshot())
    }

    /// `snap` as compact JSON, from the cache when it is the cached snapshot.
    pub fn snapshot_json_of(&self, snap: Arc<Snapshot>) -> Result<Bytes, serde_json::Error> {
        // A poisoned lock only means a panic while swapping the cache entry; the entry is
        // either old or new, both usable.
        let mut cache = self
            .inner
            .json_cache
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if let Some((cached, json)) = cache.as_ref()
            && Arc::ptr_eq(cached, &snap)
        {
            return Ok(json.clone());
        }
        let json = Bytes::from(serde_json::to_vec(&*snap)?);
        *cache = Some((snap, json.clone()));
        Ok(json)
    }

    /// Tell open SSE streams to end (graceful shutdown waits for them).
    pub fn begin_shutdown(&self) {
        self.inner.shutdown.send_replace(true);
    }

    pub fn shutdown_receiver(&self) -> watch::Receiver<bool> {
        self.inner.shutdown.subscribe()
    }
}

/// Build the router with all routes and layers (auth, limits, timeout, metrics, JSON errors),
/// without the simulator (its route answers 409).
pub fn router(state: HttpState) -> Router {
    router_with(state, sim::router(None))
}

/// [`router`], with extra routes behind the same layers: the app passes the simulator's
/// ([`sim::router`]) when it runs one, so this module never reaches into the simulator.
pub fn router_with(state: HttpState, extra: Router<HttpState>) -> Router {
    let max_body = state.inner.max_body_bytes;
    Router::new()
        .route("/api/v1/status", get(routes::status))
        .route("/api/v1/behavior", put(routes::set_behavior))
        .route("/api/v1/arm", put(routes::set_arm))
        .route("/api/v1/walk", put(routes::set_walk))
        .route("/api/v1/pause", post(routes::pause))
        .route("/api/v1/resume", post(routes::resume))
        .route("/api/v1/calibrate", post(routes::calibrate))
        .route("/api/v1/telemetry", get(routes::telemetry))
        .route(
            "/api/v1/params",
            get(routes::get_params).patch(routes::patch_params),
        )
        .route("/api/v1/events", get(routes::events))
        .route("/healthz", get(routes::healthz))
        .route("/readyz", get(routes::readyz))
        .route("/metrics", get(routes::metrics))
        .merge(extra)
        .merge(dashboard::router())
        .fallback(routes::not_found)
        // Innermost first: body limit, auth, timeout, counting, then the JSON safety net and
        // panic catcher outermost so they see every response.
        .layer(DefaultBodyLimit::max(max_body))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            declared_length_limit,
        ))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ))
        .layer(middleware::from_fn_with_state(state.clone(), timeout))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            metrics::count_requests,
        ))
        .layer(middleware::from_fn(json_errors))
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(
            panic_response,
        ))
        .with_state(state)
}

/// A body declared (`Content-Length`) larger than `http.max_body_bytes` is refused at once with
/// 413. The body-limit extractor only notices the excess while reading, so a client that sent
/// the header and then nothing kept the handler waiting for its request timeout (and got 503).
async fn declared_length_limit(
    State(state): State<HttpState>,
    req: Request,
    next: Next,
) -> Response {
    let max = state.inner.max_body_bytes;
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    if declared.is_some_and(|n| n > max as u64) {
        return ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
            format!("request body is larger than http.max_body_bytes ({max} bytes)"),
        )
        .into_response();
    }
    next.run(req).await
}

/// Bound the time to produce a response head. The SSE handler returns its head at once, so the
/// stream itself is not cut off.
async fn timeout(State(state): State<HttpState>, req: Request, next: Next) -> Response {
    let limit = state.inner.request_timeout;
    match tokio::time::timeout(limit, next.run(req)).await {
        Ok(resp) => resp,
        Err(_) => ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "timeout",
            format!("request took longer than {} ms", limit.as_millis()),
        )
        .into_response(),
    }
}

fn is_json(resp: &Response) -> bool {
    resp.headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"))
}

/// Safety net: any error response without a JSON body (axum's empty 405, a layer's bare status)
/// gets the JSON error shape, keeping its status and headers such as `Allow`.
async fn json_errors(req: Request, next: Next) -> Response {
    let resp = next.run(req).await;
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) || is_json(&resp) {
        return resp;
    }
    let (mut parts, body) = resp.into_parts();
    let text = axum::body::to_bytes(body, 4096)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .unwrap_or_default();
    let message = if text.is_empty() {
        status.canonical_reason().unwrap_or("error").to_string()
    } else {
        text
    };
    let fresh = ApiError::new(status, ApiError::code_for_status(status), message).into_response();
    parts.headers.remove(header::CONTENT_LENGTH);
    parts.headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    Response::from_parts(parts, fresh.into_body())
}

fn panic_response(_err: Box<dyn Any + Send + 'static>) -> Response {
    tracing::error!("HTTP handler panicked");
    ApiError::new(
        StatusCode::INTERNAL_SERVER_ERROR,
        "internal",
        "internal error",
    )
    .into_response()
}

/// True when the API is reachable from beyond this host with no token: anyone on the network
/// could command the robot, which deserves a warning at start.
pub fn exposed_without_token(addr: &std::net::SocketAddr, token: Option<&str>) -> bool {
    token.is_none() && !addr.ip().is_loopback()
}

/// Serve the API on `listener` until `shutdown` resolves; then end SSE streams and finish
/// in-flight requests (graceful shutdown).
pub async fn serve(
    cfg: Config,
    listener: TcpListener,
    link: LinkHandle,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), HttpError> {
    serve_with(cfg, listener, link, sim::router(None), shutdown).await
}

/// [`serve`], with extra routes (the simulator's, under `serve --sim`).
pub async fn serve_with(
    cfg: Config,
    listener: TcpListener,
    link: LinkHandle,
    extra: Router<HttpState>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), HttpError> {
    let addr = listener.local_addr()?;
    let state = HttpState::new(&cfg.http, link);
    if exposed_without_token(&addr, state.token()) {
        tracing::warn!(
            %addr,
            "HTTP API listening beyond loopback without http.token: anyone who can reach it can command the robot"
        );
    }
    tracing::info!(%addr, auth = state.token().is_some(), "HTTP API listening");
    let app = router_with(state.clone(), extra);
    let signal_state = state.clone();
    // Not `axum::serve`: it bounds neither the header read, nor idle connections, nor their
    // number; see `server`.
    server::run(
        listener,
        app,
        server::ConnLimits::from_config(&cfg.http),
        async move {
            shutdown.await;
            tracing::info!("HTTP API shutting down");
            signal_state.begin_shutdown();
        },
    )
    .await;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warns_only_when_exposed_without_token() {
        let lo: std::net::SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let lo6: std::net::SocketAddr = "[::1]:8080".parse().unwrap();
        let any: std::net::SocketAddr = "0.0.0.0:8080".parse().unwrap();
        assert!(!exposed_without_token(&lo, None));
        assert!(!exposed_without_token(&lo6, None));
        assert!(exposed_without_token(&any, None));
        assert!(!exposed_without_token(&any, Some("a-long-token")));
    }
}
