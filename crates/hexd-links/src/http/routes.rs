//! The handlers, each annotated with its OpenAPI description (collected in
//! [`super::openapi::ApiDoc`]), so the spec is generated from the code that serves it.

use hexd_core::config::fmt_f64;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use super::HttpState;
use super::error::{ApiError, ApiJson, ApiQuery, ErrorBody};
use super::sse::TelemetryQuery;
use hexd_control::control::api::{
    BehaviorKind, Command, CommandSource, Event, ParamValue, Snapshot, SystemState,
};

/// How long a command response waits for the first snapshot after the supervisor accepted it
/// (the loop publishes every cycle, so normally one cycle; bounded in case it stalls).
const SNAPSHOT_WAIT: Duration = Duration::from_millis(250);

/// Serialize to a JSON response without cloning the (shared) snapshot.
pub fn json_response<T: Serialize + ?Sized>(status: StatusCode, value: &T) -> Response {
    match serde_json::to_vec(value) {
        Ok(body) => (status, [(header::CONTENT_TYPE, "application/json")], body).into_response(),
        Err(e) => ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            format!("cannot serialize response: {e}"),
        )
        .into_response(),
    }
}

/// Send a command through the supervisor; on acceptance, answer with the first snapshot
/// published after the answer (the state the command produced), on refusal with its reason.
async fn run_command(state: &HttpState, command: Command) -> Result<Arc<Snapshot>, ApiError> {
    let mut snapshots = state.link().snapshots.clone();
    state
        .link()
        .commands
        .request(command, CommandSource::Http)
        .await
        .map_err(ApiError::from)?;
    snapshots.mark_unchanged();
    // A timeout or a stopped loop still leaves the latest snapshot to report.
    let _ = tokio::time::timeout(SNAPSHOT_WAIT, snapshots.changed()).await;
    let snap = snapshots.borrow().clone();
    Ok(snap)
}

/// `PUT /behavior` body.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BehaviorRequest {
    pub behavior: BehaviorKind,
}

/// `PUT /arm` body.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ArmRequest {
    /// `true` puts the axes in closed loop, `false` idles them.
    pub armed: bool,
}

/// `POST /calibrate` body.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateRequest {
    /// The angle every leg is held at right now, rad (0 = toes straight down; positive swings
    /// the toe forward). Within ±π.
    #[schema(schema_with = calibration_angle_schema)]
    pub angle_rad: f64,
}

/// The schema of [`CalibrateRequest::angle_rad`]: a double within ±π (the `schema` attribute
/// takes literals only, and π written out is not π).
fn calibration_angle_schema() -> utoipa::openapi::Object {
    use std::f64::consts::PI;
    use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, SchemaFormat, Type};
    ObjectBuilder::new()
        .schema_type(Type::Number)
        .format(Some(SchemaFormat::KnownFormat(KnownFormat::Double)))
        .description(Some(
            "The angle every leg is held at right now, rad (0 = toes straight down; positive \
             swings the toe forward). Within ±π.",
        ))
        .minimum(Some(-PI))
        .maximum(Some(PI))
        .build()
}

/// `PUT /walk` body.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WalkRequest {
    /// Forward speed as a fraction of full speed; negative walks backward.
    #[schema(minimum = -1.0, maximum = 1.0)]
    pub speed: f64,
    /// Turn rate as a fraction of the maximum; positive turns left. With speed 0 the robot
    /// turns in place (the two sides' legs run in opposite directions, at the clock rate |turn|
    /// would give as a speed).
    #[schema(minimum = -1.0, maximum = 1.0)]
    pub turn: f64,
}

/// `GET|PATCH /params` response.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ParamsResponse {
    pub params: Vec<ParamValue>,
}

/// `PATCH /params` body: parameter name → new value. All are applied or none.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ParamChanges(pub BTreeMap<String, f64>);

impl utoipa::PartialSchema for ParamChanges {
    /// One property per entry of the parameter table, with its range, so the spec carries the
    /// same limits `hexd_core::params::apply` enforces (cross-parameter consistency, e.g.
    /// `RS_REENG_TQ > RS_CONV_TQ`, is checked only at run time and answered with 409).
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{AdditionalProperties, ObjectBuilder, Type};
        let mut obj = ObjectBuilder::new()
            .schema_type(Type::Object)
            .description(Some(
                "Parameter name → new value (same names and values as the MAVLink PARAM \
                 protocol). All or nothing: one invalid entry refuses the whole change.",
            ))
            .additional_properties(Some(
                AdditionalProperties::<utoipa::openapi::schema::Schema>::FreeForm(false),
            ))
            // An empty change is a malformed request (422), not a no-op.
            .min_properties(Some(1));
        for p in hexd_core::params::PARAMS {
            let mut desc = p.description();
            if !p.unit().is_empty() {
                desc.push_str(&format!(" [{}]", p.unit()));
            }
            obj = obj.property(
                p.name,
                ObjectBuilder::new()
                    .schema_type(Type::Number)
                    .minimum(Some(p.min()))
                    .maximum(Some(p.max()))
                    .description(Some(desc))
                    .build(),
            );
        }
        utoipa::openapi::RefOr::T(obj.build().into())
    }
}

impl utoipa::ToSchema for ParamChanges {}

/// `GET /events` query.
#[derive(Debug, Clone, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct EventsQuery {
    /// Only events with an id greater than this. (Signed so the accepted range is exactly
    /// the spec's int64 with minimum 0; negative values are refused with 422.)
    #[param(minimum = 0)]
    pub since: Option<i64>,
}

/// `GET /events` response.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EventsResponse {
    /// Recent supervisor events, oldest first (newest last).
    pub events: Vec<Event>,
}

/// `GET /healthz` response.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct HealthResponse {
    /// `ok`: the control loop completed a cycle during this request.
    pub status: String,
    pub state: SystemState,
    /// The loop's cycle counter as seen by this check.
    pub cycles: u64,
}

/// `GET /readyz` response.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReadyResponse {
    /// `ready`: the loop is cycling, start-up is over and every drive answers.
    pub status: String,
    pub state: SystemState,
}

/// How long a liveness check waits for the loop's cycle counter to move: a few periods (five,
/// for scheduling jitter on a loaded machine), at least 50 ms and at most 2 s.
fn liveness_window(rate_hz: f64) -> Duration {
    let rate = if rate_hz.is_finite() && rate_hz > 0.0 {
        rate_hz
    } else {
        200.0
    };
    Duration::try_from_secs_f64(5.0 / rate)
        .unwrap_or(Duration::from_secs(2))
        .clamp(Duration::from_millis(50), Duration::from_secs(2))
}

/// Wait (bounded by [`liveness_window`]) for a snapshot with a new cycle count: the newest
/// snapshot if the loop is cycling, else why not. The snapshot channel existing is not enough:
/// a loop stuck inside a cycle keeps it open but publishes nothing.
async fn loop_alive(state: &HttpState) -> Result<Arc<Snapshot>, String> {
    let mut rx = state.link().snapshots.clone();
    if rx.has_changed().is_err() {
        return Err("the control loop has stopped".into());
    }
    let before = rx.borrow_and_update().clone();
    let window = liveness_window(before.loop_stats.rate_hz);
    let moved = tokio::time::timeout(window, async {
        loop {
            if rx.changed().await.is_err() {
                return None;
            }
            let snap = rx.borrow_and_update().clone();
            if snap.loop_stats.cycles != before.loop_stats.cycles {
                return Some(snap);
            }
        }
    })
    .await;
    match moved {
        Ok(Some(snap)) => Ok(snap),
        Ok(None) => Err("the control loop has stopped".into()),
        Err(_) => Err(format!(
            "the control loop is stalled: no cycle completed in {} ms (cycle counter at {})",
            window.as_millis(),
            before.loop_stats.cycles
        )),
    }
}

/// Current status: behavior, state, power, legs, attitude, links, loop and CAN counters.
#[utoipa::path(
    get,
    path = "/api/v1/status",
    tag = "status",
    responses(
        (status = 200, description = "The latest snapshot", body = Snapshot),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 503, description = "Request timed out", body = ErrorBody),
    )
)]
pub async fn status(State(state): State<HttpState>) -> Response {
    match state.snapshot_json() {
        Ok(body) => (
            StatusCode::OK,
            [(header::CONTENT_TYPE, "application/json")],
            body,
        )
            .into_response(),
        Err(e) => ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            format!("cannot serialize the snapshot: {e}"),
        )
        .into_response(),
    }
}

/// Switch behavior through the supervisor's transition table.
#[utoipa::path(
    put,
    path = "/api/v1/behavior",
    tag = "commands",
    request_body = BehaviorRequest,
    responses(
        (status = 200, description = "Accepted; the snapshot after the change", body = Snapshot),
        (status = 400, description = "Malformed JSON or wrong content type", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "Refused by the supervisor in the current state", body = ErrorBody),
        (status = 413, description = "Body larger than http.max_body_bytes", body = ErrorBody),
        (status = 422, description = "Unknown behavior name or invalid body", body = ErrorBody),
        (status = 503, description = "Control loop unavailable or request timed out", body = ErrorBody),
    )
)]
pub async fn set_behavior(
    State(state): State<HttpState>,
    ApiJson(req): ApiJson<BehaviorRequest>,
) -> Result<Response, ApiError> {
    let snap = run_command(&state, Command::SetBehavior(req.behavior)).await?;
    Ok(json_response(StatusCode::OK, &*snap))
}

/// Arm (axes to closed loop) or disarm (axes idle).
#[utoipa::path(
    put,
    path = "/api/v1/arm",
    tag = "commands",
    request_body = ArmRequest,
    responses(
        (status = 200, description = "Accepted; the snapshot after the change", body = Snapshot),
        (status = 400, description = "Malformed JSON or wrong content type", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "Refused by the supervisor in the current state", body = ErrorBody),
        (status = 413, description = "Body larger than http.max_body_bytes", body = ErrorBody),
        (status = 422, description = "Invalid body", body = ErrorBody),
        (status = 503, description = "Control loop unavailable or request timed out", body = ErrorBody),
    )
)]
pub async fn set_arm(
    State(state): State<HttpState>,
    ApiJson(req): ApiJson<ArmRequest>,
) -> Result<Response, ApiError> {
    let snap = run_command(&state, Command::Arm(req.armed)).await?;
    Ok(json_response(StatusCode::OK, &*snap))
}

/// Set the walk command: speed and turn, each −1..1.
///
/// Accepted in every state (standing, sitting, disarmed): the walk behaviors follow it from the
/// moment one runs; while none runs it moves nothing.
#[utoipa::path(
    put,
    path = "/api/v1/walk",
    tag = "commands",
    request_body = WalkRequest,
    responses(
        (status = 200, description = "Accepted; the snapshot after the change", body = Snapshot),
        (status = 400, description = "Malformed JSON or wrong content type", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 413, description = "Body larger than http.max_body_bytes", body = ErrorBody),
        (status = 422, description = "Speed or turn outside −1..1, or invalid body", body = ErrorBody),
        (status = 503, description = "Control loop unavailable or request timed out", body = ErrorBody),
    )
)]
pub async fn set_walk(
    State(state): State<HttpState>,
    ApiJson(req): ApiJson<WalkRequest>,
) -> Result<Response, ApiError> {
    for (name, v) in [("speed", req.speed), ("turn", req.turn)] {
        if !(-1.0..=1.0).contains(&v) {
            return Err(ApiError::invalid_value(format!(
                "{name} must be in -1..=1, got {v}"
            )));
        }
    }
    let snap = run_command(
        &state,
        Command::Walk {
            speed: req.speed,
            turn: req.turn,
        },
    )
    .await?;
    Ok(json_response(StatusCode::OK, &*snap))
}

/// Pause-and-stand: while walking, reactive stand in place.
#[utoipa::path(
    post,
    path = "/api/v1/pause",
    tag = "commands",
    responses(
        (status = 200, description = "Accepted; the snapshot after the change", body = Snapshot),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "Refused by the supervisor in the current state", body = ErrorBody),
        (status = 503, description = "Control loop unavailable or request timed out", body = ErrorBody),
    )
)]
pub async fn pause(State(state): State<HttpState>) -> Result<Response, ApiError> {
    let snap = run_command(&state, Command::Pause).await?;
    Ok(json_response(StatusCode::OK, &*snap))
}

/// Leg calibration: every leg is held at `angle_rad` (a jig, or by hand); each drive's
/// encoder is set to read that (CANSimple Set_Absolute_Position). Only while disarmed with all
/// six axes online; arming is refused for 0.1 s afterwards while the drives take it.
#[utoipa::path(
    post,
    path = "/api/v1/calibrate",
    tag = "commands",
    request_body = CalibrateRequest,
    responses(
        (status = 200, description = "Accepted; the snapshot after the change", body = Snapshot),
        (status = 400, description = "Malformed JSON or wrong content type", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "Refused: armed, starting, or an axis offline", body = ErrorBody),
        (status = 413, description = "Body larger than http.max_body_bytes", body = ErrorBody),
        (status = 422, description = "Angle not finite or beyond ±π, or invalid body", body = ErrorBody),
        (status = 503, description = "Control loop unavailable or request timed out", body = ErrorBody),
    )
)]
pub async fn calibrate(
    State(state): State<HttpState>,
    ApiJson(req): ApiJson<CalibrateRequest>,
) -> Result<Response, ApiError> {
    let snap = run_command(
        &state,
        Command::Calibrate {
            angle_rad: req.angle_rad,
        },
    )
    .await?;
    Ok(json_response(StatusCode::OK, &*snap))
}

/// Resume the walk behavior that was paused.
#[utoipa::path(
    post,
    path = "/api/v1/resume",
    tag = "commands",
    responses(
        (status = 200, description = "Accepted; the snapshot after the change", body = Snapshot),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "Refused by the supervisor in the current state", body = ErrorBody),
        (status = 503, description = "Control loop unavailable or request timed out", body = ErrorBody),
    )
)]
pub async fn resume(State(state): State<HttpState>) -> Result<Response, ApiError> {
    let snap = run_command(&state, Command::Resume).await?;
    Ok(json_response(StatusCode::OK, &*snap))
}

/// Live telemetry as server-sent events: each `snapshot` event's data is one compact JSON
/// `Snapshot`, its id the loop cycle.
#[utoipa::path(
    get,
    path = "/api/v1/telemetry",
    tag = "status",
    params(TelemetryQuery),
    responses(
        (status = 200, description = "text/event-stream; every `data:` line is a JSON Snapshot",
            content_type = "text/event-stream", body = String),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 422, description = "rate_hz outside 1..50 or not an integer", body = ErrorBody),
        (status = 503, description = "The control loop has stopped, or the request timed out", body = ErrorBody),
    )
)]
pub async fn telemetry(
    State(state): State<HttpState>,
    ApiQuery(query): ApiQuery<TelemetryQuery>,
) -> Result<Response, ApiError> {
    let rate = query.rate()?;
    if state.link().snapshots.has_changed().is_err() {
        return Err(ApiError::unavailable("the control loop has stopped"));
    }
    Ok(super::sse::telemetry_response(&state, rate).into_response())
}

/// The tunable parameters with their current values and ranges.
#[utoipa::path(
    get,
    path = "/api/v1/params",
    tag = "params",
    responses(
        (status = 200, description = "All parameters", body = ParamsResponse),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 503, description = "Request timed out", body = ErrorBody),
    )
)]
pub async fn get_params(State(state): State<HttpState>) -> Response {
    let snap = state.snapshot();
    json_response(
        StatusCode::OK,
        &ParamsRef {
            params: &snap.params,
        },
    )
}

#[derive(Serialize)]
struct ParamsRef<'a> {
    params: &'a [ParamValue],
}

/// Change parameters (validated; all or nothing), the same values as MAVLink PARAM_SET.
#[utoipa::path(
    patch,
    path = "/api/v1/params",
    tag = "params",
    request_body = ParamChanges,
    responses(
        (status = 200, description = "Applied; all parameters after the change", body = ParamsResponse),
        (status = 400, description = "Malformed JSON or wrong content type", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 409, description = "Each value is valid but the set conflicts with the current configuration (e.g. RS_REENG_TQ must exceed RS_CONV_TQ), or the supervisor refused it in the current state", body = ErrorBody),
        (status = 413, description = "Body larger than http.max_body_bytes", body = ErrorBody),
        (status = 422, description = "No parameter given, unknown name, value out of range or not a number", body = ErrorBody),
        (status = 503, description = "Control loop unavailable or request timed out", body = ErrorBody),
    )
)]
pub async fn patch_params(
    State(state): State<HttpState>,
    ApiJson(changes): ApiJson<ParamChanges>,
) -> Result<Response, ApiError> {
    // An empty object is not a change the supervisor could be in conflict with: 422 here (the
    // spec says minProperties 1), not the loop's refusal mapped to 409 below.
    if changes.0.is_empty() {
        return Err(ApiError::invalid_value("no parameters given"));
    }
    // Check names and ranges here too, so the answer names every bad entry at once; the loop
    // re-validates (including cross-parameter consistency) against its live config.
    let problems: Vec<String> = changes
        .0
        .iter()
        .filter_map(|(name, value)| match hexd_core::params::find(name) {
            None => Some(format!("unknown parameter {name}")),
            Some(p) if !value.is_finite() || *value < p.min() || *value > p.max() => Some(format!(
                "{name} = {} is outside [{}, {}]",
                fmt_f64(*value),
                fmt_f64(p.min()),
                fmt_f64(p.max())
            )),
            Some(_) => None,
        })
        .collect();
    if !problems.is_empty() {
        return Err(ApiError::invalid_value(problems.join("; ")));
    }
    // Every value is valid on its own, so a refusal now is a conflict with the current
    // configuration (e.g. RS_REENG_TQ must stay above RS_CONV_TQ): 409, like any other
    // "not in this state" answer, rather than 422.
    let snap = run_command(&state, Command::SetParams(changes.0.into_iter().collect()))
        .await
        .map_err(|e| {
            if e.status == StatusCode::UNPROCESSABLE_ENTITY {
                ApiError::new(StatusCode::CONFLICT, "conflict", e.message)
            } else {
                e
            }
        })?;
    Ok(json_response(
        StatusCode::OK,
        &ParamsRef {
            params: &snap.params,
        },
    ))
}

/// Recent supervisor events (transitions, faults, failsafes), newest last.
#[utoipa::path(
    get,
    path = "/api/v1/events",
    tag = "status",
    params(EventsQuery),
    responses(
        (status = 200, description = "Events with id > since, oldest first", body = EventsResponse),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 422, description = "since is not a non-negative integer", body = ErrorBody),
        (status = 503, description = "Request timed out", body = ErrorBody),
    )
)]
pub async fn events(
    State(state): State<HttpState>,
    ApiQuery(query): ApiQuery<EventsQuery>,
) -> Response {
    #[derive(Serialize)]
    struct EventsRef<'a> {
        events: &'a [Event],
    }
    let since = match query.since.map(u64::try_from) {
        None => None,
        Some(Ok(s)) => Some(s),
        Some(Err(_)) => {
            return ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_query",
                "since must be a non-negative integer",
            )
            .into_response();
        }
    };
    let snap = state.snapshot();
    let start = snap
        .events
        .iter()
        .position(|e| since.is_none_or(|s| e.id > s))
        .unwrap_or(snap.events.len());
    json_response(
        StatusCode::OK,
        &EventsRef {
            events: &snap.events[start..],
        },
    )
}

/// Liveness probe; never requires the token. Live means the control loop is cycling: its
/// cycle counter moved during the request (within a few control periods).
#[utoipa::path(
    get,
    path = "/healthz",
    tag = "ops",
    security(()),
    responses(
        (status = 200, description = "The control loop is cycling", body = HealthResponse),
        (status = 503, description = "The control loop has stopped or is stalled (the reason is in the message)", body = ErrorBody),
    )
)]
pub async fn healthz(State(state): State<HttpState>) -> Response {
    match loop_alive(&state).await {
        Ok(snap) => json_response(
            StatusCode::OK,
            &HealthResponse {
                status: "ok".into(),
                state: snap.state,
                cycles: snap.loop_stats.cycles,
            },
        ),
        Err(reason) => ApiError::unavailable(reason).into_response(),
    }
}

/// Readiness probe for orchestrators; never requires the token. Ready means live (see
/// `/healthz`), past start-up and every drive online: the robot can take commands.
#[utoipa::path(
    get,
    path = "/readyz",
    tag = "ops",
    security(()),
    responses(
        (status = 200, description = "Live, started and every drive online", body = ReadyResponse),
        (status = 503, description = "Not ready: loop stalled or stopped, still starting, or drives offline (the reason is in the message)", body = ErrorBody),
    )
)]
pub async fn readyz(State(state): State<HttpState>) -> Response {
    let snap = match loop_alive(&state).await {
        Ok(snap) => snap,
        Err(reason) => return ApiError::unavailable(reason).into_response(),
    };
    if snap.state == SystemState::Starting {
        return ApiError::unavailable("starting: the drives are being configured").into_response();
    }
    let offline: Vec<&str> = snap
        .legs
        .iter()
        .filter(|l| !l.online)
        .map(|l| l.name.as_str())
        .collect();
    if !offline.is_empty() {
        return ApiError::unavailable(format!("drives offline: {}", offline.join(", ")))
            .into_response();
    }
    json_response(
        StatusCode::OK,
        &ReadyResponse {
            status: "ready".into(),
            state: snap.state,
        },
    )
}

/// Prometheus text exposition: loop timing, power, per-leg temperature/current/online, CAN
/// counters and HTTP requests.
#[utoipa::path(
    get,
    path = "/metrics",
    tag = "ops",
    responses(
        (status = 200, description = "Prometheus text format 0.0.4",
            content_type = "text/plain", body = String),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 503, description = "Request timed out", body = ErrorBody),
    )
)]
pub async fn metrics(State(state): State<HttpState>) -> Response {
    let snap = state.snapshot();
    let text = super::metrics::render(&snap, state.metrics());
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, super::metrics::CONTENT_TYPE)],
        text,
    )
        .into_response()
}

/// Unknown route: JSON 404.
pub async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(format!("no route for {}", uri.path()))
}
