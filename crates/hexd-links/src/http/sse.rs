//! `GET /api/v1/telemetry`: the latest snapshot as server-sent events at `rate_hz`.
//!
//! The stream samples the `watch` channel on its own clock instead of forwarding every
//! snapshot: the loop publishes at 200 Hz, a plotting client wants 10, and a slow client must
//! never back-pressure the control loop (watch never blocks the sender). It ends when the server
//! shuts down or the loop stops, so graceful shutdown does not hang on open streams.

use std::convert::Infallible;
use std::time::Duration;

use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream};
use serde::Deserialize;
use tokio::time::MissedTickBehavior;

use super::HttpState;
use super::error::ApiError;
use hexd_control::control::api::SnapshotReceiver;

pub const MIN_RATE_HZ: u32 = 1;
pub const MAX_RATE_HZ: u32 = 50;
pub const DEFAULT_RATE_HZ: u32 = 10;

/// Query of `GET /telemetry`.
#[derive(Debug, Clone, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TelemetryQuery {
    /// Events per second, 1–50 (default 10).
    #[param(minimum = 1, maximum = 50, default = 10)]
    pub rate_hz: Option<u32>,
}

impl TelemetryQuery {
    /// The validated rate; out of range is a 422.
    pub fn rate(&self) -> Result<u32, ApiError> {
        let rate = self.rate_hz.unwrap_or(DEFAULT_RATE_HZ);
        if (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate) {
            Ok(rate)
        } else {
            Err(ApiError::new(
                axum::http::StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_query",
                format!("rate_hz must be in {MIN_RATE_HZ}..={MAX_RATE_HZ}, got {rate}"),
            ))
        }
    }
}

struct StreamState {
    http: HttpState,
    snapshots: SnapshotReceiver,
    shutdown: tokio::sync::watch::Receiver<bool>,
    tick: tokio::time::Interval,
}

/// The event stream: one `snapshot` event (compact JSON, id = loop cycle) per tick.
pub fn telemetry_stream(
    state: &HttpState,
    rate_hz: u32,
) -> impl Stream<Item = Result<Event, Infallible>> + Send + 'static {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate_hz)));
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let st = StreamState {
        http: state.clone(),
        snapshots: state.link().snapshots.clone(),
        shutdown: state.shutdown_receiver(),
        tick,
    };
    stream::unfold(st, |mut st| async move {
        tokio::select! {
            biased;
            _ = st.shutdown.wait_for(|down| *down) => return None,
            _ = st.tick.tick() => {}
        }
        // The loop has stopped: end the stream rather than repeat a stale snapshot forever.
        if st.snapshots.has_changed().is_err() {
            return None;
        }
        let snap = st.snapshots.borrow_and_update().clone();
        let cycles = snap.loop_stats.cycles;
        // Shared with /status: one serialization per snapshot for all clients.
        let json = st.http.snapshot_json_of(snap);
        let event = match json.as_ref().map(|b| std::str::from_utf8(b)) {
            Ok(Ok(json)) => Event::default()
                .event("snapshot")
                .id(cycles.to_string())
                .data(json),
            Ok(Err(e)) => Event::default()
                .event("error")
                .data(format!("snapshot JSON is not UTF-8: {e}")),
            // Not expected (plain data types); say so in-band instead of killing the stream.
            Err(e) => Event::default()
                .event("error")
                .data(format!("cannot serialize snapshot: {e}")),
        };
        Some((Ok(event), st))
    })
}

/// Wrap the stream in an SSE response with keep-alive comments.
pub fn telemetry_response(
    state: &HttpState,
    rate_hz: u32,
) -> Sse<impl Stream<Item = Result<Event, Infallible>> + Send + 'static> {
    Sse::new(telemetry_stream(state, rate_hz)).keep_alive(KeepAlive::default())
}
