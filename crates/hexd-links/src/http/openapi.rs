//! The OpenAPI 3.1 document, generated from the handlers' `#[utoipa::path]` annotations and
//! the types' `ToSchema` derives. `api/openapi.yaml` is this document; a test keeps them equal.

use utoipa::Modify;
use utoipa::OpenApi;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};

use super::error::ErrorBody;
use super::{dashboard, recording, routes, sim};

/// Adds the bearer security scheme (`http.token`).
struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer_token",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "Required on every route but /healthz, /readyz and the dashboard (`/` and \
                         its assets under `/dashboard/`) when `http.token` is set \
                         (`Authorization: Bearer <token>`).",
                    ))
                    .build(),
            ),
        );
    }
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "hexd",
        description = "Behavior server for a RHex-class hexapod: status, commands, live \
            telemetry, parameters and metrics. Every error is `{\"error\": \"<code>\", \
            \"message\": \"<text>\"}`; unknown routes answer 404 and wrong methods 405 in the \
            same shape."
    ),
    paths(
        routes::status,
        routes::set_behavior,
        routes::set_arm,
        routes::set_walk,
        routes::pause,
        routes::resume,
        routes::calibrate,
        sim::sim_fault,
        recording::recording_status,
        recording::recording_control,
        routes::telemetry,
        routes::get_params,
        routes::patch_params,
        routes::events,
        routes::healthz,
        routes::readyz,
        routes::metrics,
        dashboard::index,
    ),
    components(schemas(ErrorBody)),
    modifiers(&BearerAuth),
    security(("bearer_token" = [])),
    tags(
        (name = "status", description = "Robot state and live telemetry"),
        (name = "commands", description = "Operator commands, checked by the supervisor"),
        (name = "params", description = "Tunable parameters (shared with MAVLink)"),
        (name = "ops", description = "Liveness, readiness and Prometheus metrics"),
        (name = "dashboard", description = "The live dashboard page (open; its API calls need the token)"),
        (name = "recording", description = "MCAP recordings for Foxglove (files only inside `record.dir`)"),
        (name = "simulator", description = "Fault injection into the built-in simulator (serve --sim only)"),
    )
)]
pub struct ApiDoc;

/// The spec as YAML (what `api/openapi.yaml` holds and `hexd openapi` prints).
pub fn openapi_yaml() -> String {
    // Serializing plain data to YAML cannot fail; fall back to JSON (also valid YAML) anyway
    // rather than panic.
    let doc = ApiDoc::openapi();
    doc.to_yaml()
        .or_else(|_| doc.to_pretty_json())
        .unwrap_or_default()
}
