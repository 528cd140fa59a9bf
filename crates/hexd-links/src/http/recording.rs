//! `GET|POST /api/v1/recording`: start, stop and watch an MCAP recording ([`hexd_record::record`]).
//!
//! A router of its own with its own state, merged in by the app like the simulator's: the
//! recorder is shared with the control loop, which follows it without ever waiting. A peer may
//! only name a file inside `record.dir` (or let hexd name it); without `record.dir` the API
//! cannot start a recording at all, because it may not choose where hexd writes.

use std::sync::Arc;

use axum::Router;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing::get;
use serde::{Deserialize, Serialize};

use super::error::{ApiError, ApiJson, ErrorBody};
use super::routes::json_response;
use hexd_record::record::{RecordError, Recorder, RecordingStatus};

/// The recording routes, for any outer state (they carry their own). `None`: no recorder
/// (the routes answer 409).
pub fn router<S: Clone + Send + Sync + 'static>(recorder: Option<Arc<Recorder>>) -> Router<S> {
    Router::new()
        .route(
            "/api/v1/recording",
            get(recording_status).post(recording_control),
        )
        .with_state(recorder)
}

/// What to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RecordingAction {
    Start,
    Stop,
}

/// `POST /recording` body.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordingRequest {
    pub action: RecordingAction,
    /// `start`: a file name inside `record.dir` (letters, digits, `.`, `_`, `-`, ending in
    /// `.mcap`; never a path). Omitted: `hexd-<unix seconds>.mcap`.
    #[serde(default)]
    #[schema(
        pattern = r"^[A-Za-z0-9_-][A-Za-z0-9._-]{0,122}\.mcap$",
        max_length = 128
    )]
    pub file: Option<String>,
}

fn unavailable() -> ApiError {
    ApiError::new(
        StatusCode::CONFLICT,
        "recording_unavailable",
        "this server has no recorder",
    )
}

fn api_error(e: RecordError) -> ApiError {
    let msg = e.to_string();
    match e {
        RecordError::InvalidName(_) => ApiError::invalid_value(msg),
        RecordError::NoDirectory => ApiError::new(StatusCode::CONFLICT, "no_record_dir", msg),
        RecordError::AlreadyRecording(_) => {
            ApiError::new(StatusCode::CONFLICT, "already_recording", msg)
        }
        RecordError::NotRecording => ApiError::new(StatusCode::CONFLICT, "not_recording", msg),
        RecordError::Exists(_) => ApiError::new(StatusCode::CONFLICT, "file_exists", msg),
        RecordError::Io { .. } | RecordError::Mcap(_) | RecordError::Thread(_) => {
            ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "recording_failed", msg)
        }
    }
}

/// The running recording's file, size, message count and drops; or the last one's, with
/// `recording: false`.
#[utoipa::path(
    get,
    path = "/api/v1/recording",
    tag = "recording",
    responses(
        (status = 200, description = "Recording status", body = RecordingStatus),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "This server has no recorder", body = ErrorBody),
    )
)]
pub async fn recording_status(
    State(rec): State<Option<Arc<Recorder>>>,
) -> Result<Response, ApiError> {
    let rec = rec.ok_or_else(unavailable)?;
    Ok(json_response(StatusCode::OK, &rec.status()))
}

/// Start an MCAP recording (every control cycle's observation, targets and telemetry, every
/// command and event, the raw CAN frames; open it in Foxglove) or stop the running one.
#[utoipa::path(
    post,
    path = "/api/v1/recording",
    tag = "recording",
    request_body = RecordingRequest,
    responses(
        (status = 200, description = "Started or stopped; the recording's status", body = RecordingStatus),
        (status = 400, description = "Malformed JSON or wrong content type", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "Already recording, not recording, the file exists, no `record.dir` configured, no recorder, or a stop that names a file", body = ErrorBody),
        (status = 413, description = "Body larger than http.max_body_bytes", body = ErrorBody),
        (status = 422, description = "A file name that is not a plain `.mcap` name, or invalid body", body = ErrorBody),
        (status = 500, description = "The file could not be created or finished", body = ErrorBody),
    )
)]
pub async fn recording_control(
    State(rec): State<Option<Arc<Recorder>>>,
    ApiJson(req): ApiJson<RecordingRequest>,
) -> Result<Response, ApiError> {
    let rec = rec.ok_or_else(unavailable)?;
    if req.action == RecordingAction::Stop && req.file.is_some() {
        // A stop names no file: one that does asks to stop a recording that is not this one.
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            ApiError::code_for_status(StatusCode::CONFLICT),
            "stop takes no file: it stops the running recording, whatever its name",
        ));
    }
    // File creation and the writer's final flush are blocking I/O: off the async workers.
    let r = tokio::task::spawn_blocking(move || match req.action {
        RecordingAction::Start => rec.start_named(req.file.as_deref()),
        RecordingAction::Stop => rec.stop(),
    })
    .await
    .map_err(|e| {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "recording_failed",
            e.to_string(),
        )
    })?;
    Ok(json_response(StatusCode::OK, &r.map_err(api_error)?))
}
