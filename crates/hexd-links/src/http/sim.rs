//! The simulator's routes (`POST /api/v1/sim/fault`), a router of their own that the HTTP
//! server merges in: with the built-in simulator they reach it over its command channel
//! ([`RealtimeSim::inject`]: no handler ever locks the robot or waits for a plant step);
//! without it the route answers 409, so a client learns why rather than meeting a 404.

use std::sync::Arc;

use axum::Router;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing::post;
use serde::{Deserialize, Serialize};

use super::error::{ApiError, ApiJson, ErrorBody};
use super::routes::json_response;
use hexd_core::config::LEG_COUNT;
use hexd_sim::sim::faults::FaultRequest;
use hexd_sim::sim::realtime::RealtimeSim;

/// The simulator's routes, for any outer state (they carry their own).
pub fn router<S: Clone + Send + Sync + 'static>(sim: Option<Arc<RealtimeSim>>) -> Router<S> {
    Router::new()
        .route("/api/v1/sim/fault", post(sim_fault))
        .with_state(sim)
}

/// `POST /sim/fault` body: one fault for the built-in simulator (`serve --sim` only), so an
/// operator can rehearse the failsafes and a researcher can script disturbances. (Unlike the
/// other bodies, fields beyond a variant's own are ignored, not refused: OpenAPI cannot say
/// "no other properties" per variant of a tagged union, and the spec must not promise less
/// than the server accepts.)
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "fault", rename_all = "snake_case")]
pub enum SimFault {
    /// Take a leg's drive off the bus (`offline: true`: it neither sends nor hears frames, as
    /// with a loose CAN wire) or put it back.
    Offline {
        #[serde(deserialize_with = "integral_usize")]
        #[schema(value_type = u8, minimum = 0, maximum = 5)]
        leg: usize,
        offline: bool,
    },
    /// Raise ODrive axis error bits on a leg's drive (it disarms, as on a firmware fault).
    AxisError {
        #[serde(deserialize_with = "integral_usize")]
        #[schema(value_type = u8, minimum = 0, maximum = 5)]
        leg: usize,
        #[serde(deserialize_with = "integral_u32")]
        #[schema(value_type = u32, minimum = 1, maximum = 2147483647)]
        bits: u32,
    },
    /// Heat a leg's motor winding at once, K.
    Heat {
        #[serde(deserialize_with = "integral_usize")]
        #[schema(value_type = u8, minimum = 0, maximum = 5)]
        leg: usize,
        #[schema(minimum = 0, maximum = 200)]
        delta_k: f64,
    },
    /// Push the body with a world-frame force (x forward, y left, z up) for a while.
    Push {
        #[schema(minimum = -300, maximum = 300)]
        force_x_n: f64,
        #[schema(minimum = -300, maximum = 300)]
        force_y_n: f64,
        #[schema(minimum = -300, maximum = 300)]
        force_z_n: f64,
        #[schema(minimum = 0.01, maximum = 10)]
        duration_s: f64,
    },
    /// Lose this fraction of the frames the drives send and receive.
    DropFrames {
        #[schema(minimum = 0, maximum = 1)]
        fraction: f64,
    },
    /// Change the toe/ground friction coefficient (small: the toes slip).
    Friction {
        #[schema(minimum = 0.05, maximum = 2)]
        mu: f64,
    },
    /// Take a whole CAN bus down (`down: true`: a cut cable, a controller gone bus-off — every
    /// frame on it is lost and hexd's transport reports the link down) or bring it back. `bus`
    /// is a bus name, `legs[k].bus` (`can0` unless the legs are split).
    BusDown {
        #[schema(max_length = 15)]
        bus: String,
        down: bool,
    },
    /// Put every drive back on the bus, every bus up, and stop dropping frames (one-shot faults
    /// stay done).
    Clear,
}

/// A JSON number with an integral value (`2` or `2.0`: JSON Schema's "integer" allows both).
fn integral<'de, D: serde::Deserializer<'de>>(d: D, max: f64) -> Result<f64, D::Error> {
    let v = f64::deserialize(d)?;
    if v.fract() == 0.0 && (0.0..=max).contains(&v) {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!(
            "{v} is not an integer in 0..={max}"
        )))
    }
}

fn integral_usize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    // Legs are 0..=5; anything up to u16 is decoded so the handler can name the bad leg.
    integral(d, u16::MAX as f64).map(|v| v as usize)
}

fn integral_u32<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    integral(d, i32::MAX as f64).map(|v| v as u32)
}

/// `POST /sim/fault` answer.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SimFaultReply {
    /// What was injected, in words.
    pub applied: String,
}

/// Inject a fault into the built-in simulator (`serve --sim` only): rehearse what the robot and
/// the operator links do when a drive drops off the bus, a motor overheats, the body is pushed
/// or the toes slip. The supervisor reacts as it would on the robot; watch `/events`.
#[utoipa::path(
    post,
    path = "/api/v1/sim/fault",
    tag = "simulator",
    request_body = SimFault,
    responses(
        (status = 200, description = "Injected", body = SimFaultReply),
        (status = 400, description = "Malformed JSON or wrong content type", body = ErrorBody),
        (status = 401, description = "Missing or wrong bearer token", body = ErrorBody),
        (status = 404, description = "A bus the simulator does not have", body = ErrorBody),
        (status = 409, description = "Not running on the built-in simulator", body = ErrorBody),
        (status = 413, description = "Body larger than http.max_body_bytes", body = ErrorBody),
        (status = 422, description = "Unknown fault, out-of-range value or invalid body", body = ErrorBody),
    )
)]
pub async fn sim_fault(
    State(sim): State<Option<Arc<RealtimeSim>>>,
    ApiJson(req): ApiJson<SimFault>,
) -> Result<Response, ApiError> {
    let Some(sim) = sim else {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "not_simulated",
            "fault injection needs the built-in simulator (hexd serve --sim)",
        ));
    };
    let (fault, applied) = check(&req, sim.bus_names())?;
    sim.inject(fault).map_err(|e| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "unavailable",
            e.to_string(),
        )
    })?;
    Ok(json_response(StatusCode::OK, &SimFaultReply { applied }))
}

/// Check a fault's values (the schema's ranges, again: the spec is advice to a client, this is
/// the rule) and turn it into the simulator's request, with what it does in words.
fn check(f: &SimFault, buses: &[String]) -> Result<(FaultRequest, String), ApiError> {
    let leg_ok = |leg: usize| {
        if leg < LEG_COUNT {
            Ok(leg)
        } else {
            Err(ApiError::invalid_value(format!("leg {leg}: must be 0..=5")))
        }
    };
    let within = |name: &str, v: f64, lo: f64, hi: f64| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(ApiError::invalid_value(format!(
                "{name} {v}: must be within {lo}..={hi}"
            )))
        }
    };
    Ok(match *f {
        SimFault::BusDown { ref bus, down } => {
            let Some(i) = buses.iter().position(|b| b == bus) else {
                return Err(ApiError::not_found(format!(
                    "bus {bus:?}: the simulator has {}",
                    buses.join(", ")
                )));
            };
            (
                FaultRequest::BusDown { bus: i, down },
                format!("CAN bus {bus} {}", if down { "down" } else { "up" }),
            )
        }
        SimFault::Offline { leg, offline } => {
            let leg = leg_ok(leg)?;
            (
                FaultRequest::Offline { leg, offline },
                format!(
                    "leg {leg} {}",
                    if offline { "offline" } else { "back online" }
                ),
            )
        }
        SimFault::AxisError { leg, bits } => {
            let leg = leg_ok(leg)?;
            if bits == 0 {
                return Err(ApiError::invalid_value("bits: must not be 0"));
            }
            (
                FaultRequest::AxisError { leg, bits },
                format!(
                    "leg {leg} axis error {}",
                    hexd_drive::drive::codec::axis_error::names(bits).join("|")
                ),
            )
        }
        SimFault::Heat { leg, delta_k } => {
            let leg = leg_ok(leg)?;
            let d = within("delta_k", delta_k, 0.0, 200.0)?;
            (
                FaultRequest::Heat { leg, delta_k: d },
                format!("leg {leg} winding heated by {d} K"),
            )
        }
        SimFault::Push {
            force_x_n,
            force_y_n,
            force_z_n,
            duration_s,
        } => {
            let x = within("force_x_n", force_x_n, -300.0, 300.0)?;
            let y = within("force_y_n", force_y_n, -300.0, 300.0)?;
            let z = within("force_z_n", force_z_n, -300.0, 300.0)?;
            let t = within("duration_s", duration_s, 0.01, 10.0)?;
            (
                FaultRequest::Push {
                    force_world_n: nalgebra::Vector3::new(x, y, z),
                    duration_s: t,
                },
                format!("body pushed with ({x}, {y}, {z}) N for {t} s"),
            )
        }
        SimFault::DropFrames { fraction } => {
            let p = within("fraction", fraction, 0.0, 1.0)?;
            (
                FaultRequest::DropFrames { fraction: p },
                format!("dropping {:.0} % of the drives' frames", p * 100.0),
            )
        }
        SimFault::Friction { mu } => {
            let mu = within("mu", mu, 0.05, 2.0)?;
            (
                FaultRequest::Friction { mu },
                format!("toe friction set to {mu}"),
            )
        }
        SimFault::Clear => (
            FaultRequest::Clear,
            "every drive on the bus, every bus up, no frames dropped".into(),
        ),
    })
}
