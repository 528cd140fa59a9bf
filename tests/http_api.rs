//! HTTP API tests: router tests (`oneshot`) for every route and every error status, auth, the
//! committed OpenAPI spec, and real-server tests on 127.0.0.1:0. The loop behind the router is
//! the real one — supervisor, controller, drive layer and codec against the simulated drives,
//! in lockstep (`common::SimLoop`, shared with `tests/mavlink_endpoint.rs`) — so every
//! transition and refusal here is the supervisor's own answer.

mod common;

use std::time::Duration;

use axum::body::Body;
use axum::http::{Method, Request, StatusCode, header};
use common::{Answers, Options, SimLoop};
use futures_util::StreamExt;
use hexd::config::Config;
use hexd::control::api::{LinkHandle, SystemState};
use hexd::http::{HttpState, router};
use hexd::sim::faults::FaultRequest;
use serde_json::{Value, json};
use tower::ServiceExt;

fn app_with(link: LinkHandle, token: Option<&str>) -> axum::Router {
    let mut cfg = Config::default();
    cfg.http.token = token.map(str::to_string);
    cfg.http.max_body_bytes = 1024;
    router(HttpState::new(&cfg.http, link))
}

/// The router in front of the real loop (standby, disarmed); keep the loop alive with it.
fn app() -> (axum::Router, SimLoop) {
    let sim = SimLoop::standby();
    (app_with(sim.link(), None), sim)
}

/// A loop that takes commands and never answers them (it still cycles and publishes).
fn silent_loop(command_timeout: Duration) -> SimLoop {
    SimLoop::standby_with(
        &common::sim_config(),
        Options {
            command_timeout,
            answers: Answers::Never,
            ..Options::default()
        },
    )
}

/// The same with the bearer token required.
fn app_with_token() -> (axum::Router, SimLoop) {
    let sim = SimLoop::standby();
    (app_with(sim.link(), Some(TOKEN)), sim)
}

struct Reply {
    status: StatusCode,
    headers: axum::http::HeaderMap,
    body: Vec<u8>,
}

impl Reply {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!(
                "status {}: body is not JSON ({e}): {:?}",
                self.status,
                String::from_utf8_lossy(&self.body)
            )
        })
    }

    /// Assert an error reply: the status and the JSON error shape with this code.
    fn assert_error(&self, status: u16, code: &str) -> String {
        assert_eq!(
            self.status.as_u16(),
            status,
            "body: {}",
            String::from_utf8_lossy(&self.body)
        );
        let ct = self
            .headers
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok());
        assert_eq!(ct, Some("application/json"), "error content type");
        let v = self.json();
        assert_eq!(v["error"], code, "{v}");
        let message = v["message"]
            .as_str()
            .expect("message is a string")
            .to_string();
        assert!(!message.is_empty());
        assert_eq!(
            v.as_object().map(|o| o.len()),
            Some(2),
            "exactly error+message: {v}"
        );
        message
    }
}

async fn send(app: &axum::Router, req: Request<Body>) -> Reply {
    let resp = tokio::time::timeout(Duration::from_secs(10), app.clone().oneshot(req))
        .await
        .expect("request timed out")
        .expect("infallible");
    let status = resp.status();
    let headers = resp.headers().clone();
    let body = tokio::time::timeout(
        Duration::from_secs(10),
        axum::body::to_bytes(resp.into_body(), 1 << 20),
    )
    .await
    .expect("body timed out")
    .expect("body");
    Reply {
        status,
        headers,
        body: body.to_vec(),
    }
}

fn get(uri: &str) -> Request<Body> {
    Request::get(uri).body(Body::empty()).expect("request")
}

fn json_req(method: Method, uri: &str, body: Value) -> Request<Body> {
    Request::builder()
        .method(method)
        .uri(uri)
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(body.to_string()))
        .expect("request")
}

fn post(uri: &str) -> Request<Body> {
    Request::post(uri).body(Body::empty()).expect("request")
}

async fn arm_and(app: &axum::Router, behaviors: &[&str]) {
    let r = send(
        app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    for b in behaviors {
        let r = send(
            app,
            json_req(Method::PUT, "/api/v1/behavior", json!({"behavior": b})),
        )
        .await;
        assert_eq!(
            r.status,
            StatusCode::OK,
            "{b}: {}",
            String::from_utf8_lossy(&r.body)
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Routes
// ---------------------------------------------------------------------------------------------

#[tokio::test]
async fn status_reports_the_snapshot_with_design_field_names() {
    let (app, _sim) = app();
    let r = send(&app, get("/api/v1/status")).await;
    assert_eq!(r.status, StatusCode::OK);
    let v = r.json();
    for key in [
        "behavior", "armed", "paused", "state", "faults", "power", "legs", "gcs", "loop", "can",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["behavior"], "sit");
    assert_eq!(v["state"], "standby");
    for key in [
        "copper_loss_w",
        "copper_loss_w_avg",
        "electrical_w",
        "bus_voltage_v",
        "energy_j",
        "copper_energy_j",
    ] {
        assert!(v["power"][key].is_number(), "power.{key}: {v}");
    }
    let legs = v["legs"].as_array().expect("legs");
    assert_eq!(legs.len(), 6);
    for key in [
        "index",
        "name",
        "angle_rad",
        "velocity_rad_s",
        "torque_nm",
        "current_a",
        "copper_loss_w",
        "copper_energy_j",
        "winding_temp_c",
        "online",
    ] {
        assert!(legs[5].get(key).is_some(), "legs[].{key}");
    }
    assert_eq!(legs[5]["index"], 5);
    // The simulated robot: every drive answers, the bus is powered, the body attitude is known.
    let cfg = Config::default();
    for (k, l) in legs.iter().enumerate() {
        assert_eq!(l["name"], cfg.legs[k].name.as_str(), "{l}");
        assert_eq!(l["online"], true, "{l}");
    }
    assert!(
        v["power"]["bus_voltage_v"].as_f64().expect("V") > 10.0,
        "{v}"
    );
    for key in ["roll_rad", "pitch_rad", "yaw_rad"] {
        assert!(v["attitude"][key].is_number(), "attitude.{key}: {v}");
    }
}

#[tokio::test]
async fn commands_return_the_new_state() {
    let (app, sim) = app();
    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["armed"], true);
    assert_eq!(r.json()["state"], "active");

    let r = send(
        &app,
        json_req(
            Method::PUT,
            "/api/v1/behavior",
            json!({"behavior": "stand"}),
        ),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["behavior"], "stand");

    let r = send(
        &app,
        json_req(
            Method::PUT,
            "/api/v1/behavior",
            json!({"behavior": "reactive_walk"}),
        ),
    )
    .await;
    assert_eq!(r.json()["behavior"], "reactive_walk");

    let r = send(
        &app,
        json_req(
            Method::PUT,
            "/api/v1/walk",
            json!({"speed": -0.5, "turn": 1.0}),
        ),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    // The snapshot reports what the walk does (its clock rate, ramped), not the command: on
    // its way at first, then walking backward and turning fully.
    let (speed, turn) = (
        r.json()["walk_speed"].as_f64().expect("speed"),
        r.json()["walk_turn"].as_f64().expect("turn"),
    );
    assert!((-0.5..=0.0).contains(&speed), "{speed}");
    assert!((0.0..=1.0).contains(&turn), "{turn}");
    sim.advance(3.0).await;
    let v = send(&app, get("/api/v1/status")).await.json();
    let speed = v["walk_speed"].as_f64().expect("speed");
    assert!((-0.5..-0.1).contains(&speed), "backward: {speed}");
    assert!(
        (v["walk_turn"].as_f64().expect("turn") - 1.0).abs() < 1e-9,
        "{v}"
    );

    let r = send(&app, post("/api/v1/pause")).await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["paused"], true);
    assert_eq!(r.json()["behavior"], "reactive_stand");
    // Re-sending the behavior the paused robot is in keeps the pause (as on MAVLink).
    let r = send(
        &app,
        json_req(
            Method::PUT,
            "/api/v1/behavior",
            json!({"behavior": "reactive_stand"}),
        ),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["paused"], true);
    assert_eq!(r.json()["paused_behavior"], "reactive_walk");

    let r = send(&app, post("/api/v1/resume")).await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["paused"], false);
    assert_eq!(r.json()["behavior"], "reactive_walk");

    // /status agrees with the last command response.
    let r = send(&app, get("/api/v1/status")).await;
    assert_eq!(r.json()["behavior"], "reactive_walk");

    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": false})),
    )
    .await;
    assert_eq!(r.json()["armed"], false);
}

#[tokio::test]
async fn refusals_are_409_with_the_supervisors_reason() {
    let (app, _sim) = app();
    let r = send(
        &app,
        json_req(
            Method::PUT,
            "/api/v1/behavior",
            json!({"behavior": "stand"}),
        ),
    )
    .await;
    let msg = r.assert_error(409, "denied");
    assert!(msg.contains("disarmed"), "{msg}");

    arm_and(&app, &["sit"]).await;
    // Out of sit only into the open-loop stand (docs/behaviors.md).
    for b in ["walk", "reactive_walk", "reactive_stand"] {
        let r = send(
            &app,
            json_req(Method::PUT, "/api/v1/behavior", json!({"behavior": b})),
        )
        .await;
        let msg = r.assert_error(409, "denied");
        assert!(msg.contains("stand first"), "{b}: {msg}");
    }
    // Pause and resume only apply to a walk.
    let msg = send(&app, post("/api/v1/pause"))
        .await
        .assert_error(409, "denied");
    assert!(msg.contains("only while walking"), "{msg}");
    let msg = send(&app, post("/api/v1/resume"))
        .await
        .assert_error(409, "denied");
    assert!(msg.contains("not paused"), "{msg}");
    // A walk cannot sit down mid-stride.
    arm_and(&app, &["stand", "walk"]).await;
    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/behavior", json!({"behavior": "sit"})),
    )
    .await;
    let msg = r.assert_error(409, "denied");
    assert!(msg.contains("stop walking first"), "{msg}");
    let s = send(&app, get("/api/v1/status")).await.json();
    assert_eq!(s["behavior"], "walk", "refusals change nothing");
}

/// The walk command (speed, turn) is the operator's setting, not a behavior: the supervisor
/// takes it in every state — sitting, standing, even disarmed — and the walks follow it once
/// one runs (as MANUAL_CONTROL and DO_CHANGE_SPEED on the MAVLink link).
#[tokio::test]
async fn walk_command_is_accepted_while_not_walking_and_used_by_the_next_walk() {
    let (app, sim) = app();
    let walk = |speed: f64| {
        json_req(
            Method::PUT,
            "/api/v1/walk",
            json!({"speed": speed, "turn": 0.0}),
        )
    };
    let r = send(&app, walk(0.3)).await;
    assert_eq!(r.status, StatusCode::OK, "disarmed");
    assert_eq!(r.json()["walk_speed"], 0.0, "not walking: nothing moves");
    arm_and(&app, &["stand"]).await;
    let r = send(&app, walk(0.6)).await;
    assert_eq!(r.status, StatusCode::OK, "standing");
    assert_eq!(r.json()["behavior"], "stand");
    assert_eq!(r.json()["walk_speed"], 0.0);
    // The walk starts with the speed set while standing.
    arm_and(&app, &["walk"]).await;
    let s = sim.advance(3.0).await;
    assert!(s.walk_speed > 0.1, "forward: {}", s.walk_speed);
}

#[tokio::test]
async fn starting_loop_gives_409_temporarily_rejected() {
    let sim = SimLoop::starting();
    let app = app_with(sim.link(), None);
    for req in [
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
        json_req(Method::PUT, "/api/v1/behavior", json!({"behavior": "sit"})),
        post("/api/v1/pause"),
    ] {
        let msg = send(&app, req)
            .await
            .assert_error(409, "temporarily_rejected");
        assert!(msg.contains("starting"), "{msg}");
    }
    assert_eq!(sim.snapshot().state, SystemState::Starting);
}

#[tokio::test]
async fn invalid_values_are_422() {
    let (app, _sim) = app();
    arm_and(&app, &["stand", "walk"]).await;
    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/behavior", json!({"behavior": "fly"})),
    )
    .await;
    let msg = r.assert_error(422, "invalid_value");
    assert!(msg.contains("fly") && msg.contains("behavior"), "{msg}");
    for body in [
        json!({"speed": 1.5, "turn": 0.0}),
        json!({"speed": 0.0, "turn": -1.01}),
        json!({"speed": "fast", "turn": 0.0}),
        json!({"speed": 0.5}),
        json!({"speed": 0.5, "turn": 0.0, "extra": 1}),
    ] {
        let r = send(&app, json_req(Method::PUT, "/api/v1/walk", body.clone())).await;
        r.assert_error(422, "invalid_value");
    }
    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": "yes"})),
    )
    .await;
    r.assert_error(422, "invalid_value");
    let r = send(&app, json_req(Method::PUT, "/api/v1/arm", json!([true]))).await;
    r.assert_error(422, "invalid_value");
    // Nothing changed.
    assert_eq!(
        send(&app, get("/api/v1/status")).await.json()["walk_speed"],
        0.0
    );
}

#[tokio::test]
async fn calibrate_when_disarmed_409_when_armed_422_for_a_bad_angle() {
    let (app, sim) = app();
    let before = sim.snapshot();
    assert!(
        before
            .legs
            .iter()
            .all(|l| (l.angle_rad - 0.25).abs() > 0.05)
    );
    let r = send(
        &app,
        json_req(
            Method::POST,
            "/api/v1/calibrate",
            json!({"angle_rad": 0.25}),
        ),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    // The drives take the new zero within a few cycles: every encoder then reads 0.25 rad
    // (the disarmed legs on the quasi-static plant do not move).
    sim.advance(0.2).await;
    let v = send(&app, get("/api/v1/status")).await.json();
    let legs = v["legs"].as_array().expect("legs");
    assert!(
        legs.iter()
            .all(|l| (l["angle_rad"].as_f64().expect("angle") - 0.25).abs() < 0.01),
        "{v}"
    );
    for (body, code) in [
        (json!({"angle_rad": 4.0}), "invalid_value"),
        (json!({"angle_rad": "down"}), "invalid_value"),
        (json!({}), "invalid_value"),
        (json!({"angle_rad": 0.0, "legs": [1]}), "invalid_value"),
    ] {
        let r = send(&app, json_req(Method::POST, "/api/v1/calibrate", body)).await;
        r.assert_error(422, code);
    }
    let bad = Request::builder()
        .method(Method::POST)
        .uri("/api/v1/calibrate")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from("{\"angle_rad\": "))
        .unwrap();
    send(&app, bad).await.assert_error(400, "bad_request");
    arm_and(&app, &[]).await;
    let r = send(
        &app,
        json_req(Method::POST, "/api/v1/calibrate", json!({"angle_rad": 0.0})),
    )
    .await;
    let msg = r.assert_error(409, "denied");
    assert!(msg.contains("disarmed"), "{msg}");
}

#[tokio::test]
async fn sim_fault_needs_the_simulator_and_checks_its_values() {
    let (app, _sim) = app();
    // Not serving on the simulator: 409 with the reason.
    let r = send(
        &app,
        json_req(Method::POST, "/api/v1/sim/fault", json!({"fault": "clear"})),
    )
    .await;
    let msg = r.assert_error(409, "not_simulated");
    assert!(msg.contains("--sim"), "{msg}");
    // Unknown or incomplete faults are 422 before anything else.
    for body in [
        json!({"fault": "meteor"}),
        json!({"fault": "heat", "leg": 1}),
        json!({"leg": 1}),
    ] {
        let r = send(&app, json_req(Method::POST, "/api/v1/sim/fault", body)).await;
        r.assert_error(422, "invalid_value");
    }
}

#[tokio::test]
async fn malformed_bodies_are_400() {
    let (app, _sim) = app();
    let raw = |ct: Option<&str>, body: &'static str| {
        let mut b = Request::put("/api/v1/arm");
        if let Some(ct) = ct {
            b = b.header(header::CONTENT_TYPE, ct);
        }
        b.body(Body::from(body)).expect("request")
    };
    send(&app, raw(Some("application/json"), "{\"armed\": tr"))
        .await
        .assert_error(400, "bad_request");
    send(&app, raw(Some("application/json"), ""))
        .await
        .assert_error(400, "bad_request");
    send(&app, raw(Some("application/json"), "{\"armed\": true}{}"))
        .await
        .assert_error(400, "bad_request");
    send(&app, raw(None, "{\"armed\": true}"))
        .await
        .assert_error(400, "bad_content_type");
    send(&app, raw(Some("text/plain"), "{\"armed\": true}"))
        .await
        .assert_error(400, "bad_content_type");
    // A charset parameter is fine.
    let r = send(
        &app,
        raw(Some("application/json; charset=utf-8"), "{\"armed\": true}"),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
}

#[tokio::test]
async fn oversized_body_is_413() {
    let (app, _sim) = app();
    let big = format!("{{\"armed\": true, \"pad\": \"{}\"}}", "x".repeat(4096));
    let req = Request::put("/api/v1/arm")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(big))
        .expect("request");
    send(&app, req).await.assert_error(413, "payload_too_large");
}

#[tokio::test]
async fn unknown_route_is_json_404_and_wrong_method_json_405() {
    let (app, _sim) = app();
    send(&app, get("/api/v1/nope"))
        .await
        .assert_error(404, "not_found");
    send(&app, get("/nope"))
        .await
        .assert_error(404, "not_found");
    send(&app, get("/dashboard/"))
        .await
        .assert_error(404, "not_found");
    let r = send(&app, post("/api/v1/status")).await;
    r.assert_error(405, "method_not_allowed");
    let allow = r
        .headers
        .get(header::ALLOW)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    assert!(allow.contains("GET"), "Allow: {allow}");
    send(&app, get("/api/v1/arm"))
        .await
        .assert_error(405, "method_not_allowed");
    send(
        &app,
        Request::delete("/api/v1/params")
            .body(Body::empty())
            .expect("req"),
    )
    .await
    .assert_error(405, "method_not_allowed");
}

#[tokio::test]
async fn unavailable_loop_is_503() {
    // The loop takes commands but never answers: CommandSender's bounded wait gives up.
    let silent = silent_loop(Duration::from_millis(100));
    let app = app_with(silent.link(), None);
    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
    )
    .await;
    let msg = r.assert_error(503, "unavailable");
    assert!(msg.contains("in time"), "{msg}");
    assert_eq!(silent.received().len(), 1, "the loop took the command");

    // The loop has stopped: commands 503, healthz 503, status still answers (last snapshot).
    let (app, mut sim) = self::app();
    sim.stop().await;
    let msg = send(&app, post("/api/v1/pause"))
        .await
        .assert_error(503, "unavailable");
    assert!(msg.contains("stopped"), "{msg}");
    send(&app, get("/healthz"))
        .await
        .assert_error(503, "unavailable");
    send(&app, get("/api/v1/telemetry"))
        .await
        .assert_error(503, "unavailable");
    assert_eq!(
        send(&app, get("/api/v1/status")).await.status,
        StatusCode::OK
    );
}

#[tokio::test]
async fn request_timeout_is_503_timeout() {
    let mut cfg = Config::default();
    cfg.http.request_timeout_ms = 100;
    let silent = silent_loop(Duration::from_secs(5));
    let app = router(HttpState::new(&cfg.http, silent.link()));
    let started = std::time::Instant::now();
    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
    )
    .await;
    r.assert_error(503, "timeout");
    assert!(started.elapsed() < Duration::from_secs(4));
}

#[tokio::test]
async fn params_get_and_patch_all_or_nothing() {
    let (app, _sim) = app();
    let r = send(&app, get("/api/v1/params")).await;
    assert_eq!(r.status, StatusCode::OK);
    let params = r.json()["params"].as_array().cloned().expect("params");
    assert_eq!(params.len(), hexd::params::PARAMS.len());
    let value_of = |v: &Value, name: &str| {
        v["params"]
            .as_array()
            .and_then(|ps| ps.iter().find(|p| p["name"] == name))
            .map(|p| p["value"].as_f64().expect("number"))
            .expect("param present")
    };
    let k_mean0 = value_of(&r.json(), "RS_K_MEAN");
    let expected0 = Config::default().reactive_stand.k_mean;
    assert!((k_mean0 - expected0).abs() < 1e-9);

    let r = send(
        &app,
        json_req(
            Method::PATCH,
            "/api/v1/params",
            json!({"RS_K_MEAN": 0.6, "WALK_DUTY": 0.6}),
        ),
    )
    .await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    assert!((value_of(&r.json(), "RS_K_MEAN") - 0.6).abs() < 1e-9);
    assert!((value_of(&r.json(), "WALK_DUTY") - 0.6).abs() < 1e-9);

    // Unknown name and out of range: 422 naming both, nothing applied.
    let r = send(
        &app,
        json_req(
            Method::PATCH,
            "/api/v1/params",
            json!({"RS_K_MEAN": 1.0, "NOPE": 1, "WALK_DUTY": 5}),
        ),
    )
    .await;
    let msg = r.assert_error(422, "invalid_value");
    assert!(msg.contains("NOPE") && msg.contains("WALK_DUTY"), "{msg}");
    // Each value in range but inconsistent with the rest (re-engage below converge): the loop
    // refuses it; the answer is a 409 conflict with its reason.
    let r = send(
        &app,
        json_req(
            Method::PATCH,
            "/api/v1/params",
            json!({"RS_K_MEAN": 1.0, "RS_REENG_TQ": 0.02}),
        ),
    )
    .await;
    let msg = r.assert_error(409, "conflict");
    assert!(
        msg.contains("reengage") || msg.contains("RS_") || msg.contains("converge"),
        "{msg}"
    );
    let r = send(
        &app,
        json_req(Method::PATCH, "/api/v1/params", json!({"RS_K_MEAN": "x"})),
    )
    .await;
    r.assert_error(422, "invalid_value");
    // No parameter at all: a malformed request (spec: minProperties 1), not a conflict.
    let r = send(&app, json_req(Method::PATCH, "/api/v1/params", json!({}))).await;
    let msg = r.assert_error(422, "invalid_value");
    assert!(msg.contains("no parameters"), "{msg}");
    let r = send(&app, get("/api/v1/params")).await;
    assert!(
        (value_of(&r.json(), "RS_K_MEAN") - 0.6).abs() < 1e-9,
        "all or nothing"
    );
}

#[tokio::test]
async fn events_since_newest_last() {
    let (app, sim) = app();
    arm_and(&app, &["stand", "reactive_stand"]).await;
    // Hold the loop still so that two reads see the same log.
    sim.stall();
    let r = send(&app, get("/api/v1/events")).await;
    assert_eq!(r.status, StatusCode::OK);
    let events = r.json()["events"].as_array().cloned().expect("events");
    let texts: Vec<&str> = events
        .iter()
        .map(|e| e["text"].as_str().expect("text"))
        .collect();
    // The supervisor's own events, in order: start-up, then the three accepted commands.
    let want = [
        "drives online: standby",
        "armed (http)",
        "behavior sit → stand (http)",
        "behavior stand → reactive_stand (http)",
    ];
    let mut at = 0;
    for w in want {
        at += texts[at..]
            .iter()
            .position(|t| t.contains(w))
            .unwrap_or_else(|| panic!("{w:?} after #{at} in {texts:?}"));
    }
    let ids: Vec<u64> = events
        .iter()
        .map(|e| e["id"].as_u64().expect("id"))
        .collect();
    assert!(ids.len() >= 4, "{texts:?}");
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "newest last: {ids:?}");
    let r = send(&app, get(&format!("/api/v1/events?since={}", ids[1]))).await;
    let later: Vec<u64> = r.json()["events"]
        .as_array()
        .expect("events")
        .iter()
        .map(|e| e["id"].as_u64().expect("id"))
        .collect();
    assert_eq!(later, ids[2..].to_vec());
    let newest = ids[ids.len() - 1];
    let r = send(&app, get(&format!("/api/v1/events?since={newest}"))).await;
    assert_eq!(r.json()["events"], json!([]));
    send(&app, get("/api/v1/events?since=-1"))
        .await
        .assert_error(422, "invalid_query");
    send(&app, get("/api/v1/events?since=abc"))
        .await
        .assert_error(422, "invalid_query");
}

#[tokio::test]
async fn telemetry_streams_snapshots_and_validates_rate() {
    let (app, _sim) = app();
    for q in ["rate_hz=0", "rate_hz=51", "rate_hz=abc", "rate_hz=-3"] {
        send(&app, get(&format!("/api/v1/telemetry?{q}")))
            .await
            .assert_error(422, "invalid_query");
    }
    let resp = app
        .clone()
        .oneshot(get("/api/v1/telemetry?rate_hz=50"))
        .await
        .expect("infallible");
    assert_eq!(resp.status(), StatusCode::OK);
    let ct = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    assert!(ct.starts_with("text/event-stream"), "{ct}");
    let mut body = resp.into_body().into_data_stream();
    let mut text = String::new();
    let events = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            let chunk = body.next().await.expect("stream open").expect("chunk");
            text.push_str(&String::from_utf8_lossy(&chunk));
            let datas: Vec<Value> = text
                .lines()
                .filter_map(|l| l.strip_prefix("data: "))
                .map(|d| serde_json::from_str(d).expect("data is JSON"))
                .collect();
            if datas.len() >= 3 {
                return datas;
            }
        }
    })
    .await
    .expect("three events within 5 s");
    assert!(
        events
            .iter()
            .all(|e| e["legs"].as_array().map(Vec::len) == Some(6))
    );
    assert!(text.contains("event: snapshot"));
}

#[tokio::test]
async fn healthz_and_metrics() {
    let (app, sim) = app();
    let r = send(&app, get("/healthz")).await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["status"], "ok");
    send(&app, get("/api/v1/status")).await;
    send(&app, get("/api/v1/nope")).await;
    // Hold the loop so the metrics and the snapshot are of the same cycle.
    sim.stall();
    tokio::time::sleep(Duration::from_millis(20)).await;
    let snap = sim.snapshot();
    let r = send(&app, get("/metrics")).await;
    assert_eq!(r.status, StatusCode::OK);
    let ct = r
        .headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    assert!(ct.starts_with("text/plain; version=0.0.4"), "{ct}");
    let text = String::from_utf8_lossy(&r.body).to_string();
    let cycles = format!("hexd_loop_cycles_total {}\n", snap.loop_stats.cycles);
    let overruns = format!("hexd_loop_overruns_total {}\n", snap.loop_stats.overruns);
    let frames = format!(
        "hexd_can_frames_sent_total{{interface=\"{}\"}} {}\n",
        snap.can.interface, snap.can.frames_sent
    );
    assert!(snap.loop_stats.cycles > 0 && snap.can.frames_sent > 0);
    for needle in [
        "hexd_loop_rate_hz 200",
        cycles.as_str(),
        overruns.as_str(),
        "hexd_loop_cycle_time_us{stat=\"p99\"}",
        "hexd_copper_loss_watts ",
        "hexd_energy_joules_total",
        "hexd_leg_winding_temp_celsius{leg=",
        "hexd_leg_current_amperes{leg=",
        "hexd_leg_online{leg=\"left_front\",index=\"0\"} 1",
        frames.as_str(),
        "hexd_http_requests_total{route=\"/api/v1/status\",method=\"GET\",status=\"200\"} 1",
        "hexd_http_requests_total{route=\"unmatched\",method=\"GET\",status=\"404\"} 1",
        "hexd_http_requests_total{route=\"/healthz\",method=\"GET\",status=\"200\"} 1",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
}

// ---------------------------------------------------------------------------------------------
// Auth
// ---------------------------------------------------------------------------------------------

const TOKEN: &str = "correct-horse-battery";

fn with_auth(mut req: Request<Body>, value: &str) -> Request<Body> {
    req.headers_mut()
        .insert(header::AUTHORIZATION, value.parse().expect("header"));
    req
}

#[tokio::test]
async fn token_required_everywhere_but_healthz() {
    let (app, _sim) = app_with_token();
    for uri in [
        "/api/v1/status",
        "/api/v1/params",
        "/api/v1/events",
        "/api/v1/telemetry",
        "/metrics",
    ] {
        let r = send(&app, get(uri)).await;
        let msg = r.assert_error(401, "unauthorized");
        assert!(msg.contains("missing"), "{uri}: {msg}");
        let www = r
            .headers
            .get(header::WWW_AUTHENTICATE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        assert!(www.starts_with("Bearer"), "{www}");
        let r = send(&app, with_auth(get(uri), "Bearer wrong-token-value")).await;
        let msg = r.assert_error(401, "unauthorized");
        assert!(msg.contains("invalid"), "{msg}");
    }
    // Wrong scheme, a prefix of the token, the token with a suffix: all refused.
    for bad in [
        "Basic Y29ycmVjdA==",
        "Bearer correct-horse",
        "Bearer correct-horse-battery-staple",
        TOKEN,
    ] {
        send(&app, with_auth(get("/api/v1/status"), bad))
            .await
            .assert_error(401, "unauthorized");
    }
    // Commands are refused before they reach the loop.
    let r = send(
        &app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
    )
    .await;
    r.assert_error(401, "unauthorized");
    let r = send(
        &app,
        with_auth(get("/api/v1/status"), &format!("Bearer {TOKEN}")),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(
        r.json()["armed"],
        false,
        "the unauthorized arm had no effect"
    );
    let r = send(
        &app,
        with_auth(
            json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
            &format!("bearer {TOKEN}"),
        ),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(send(&app, get("/healthz")).await.status, StatusCode::OK);
}

#[tokio::test]
async fn dashboard_is_open_with_content_types_and_its_api_calls_still_need_the_token() {
    let (app, _sim) = app_with_token();
    let want = [
        ("/", "text/html; charset=utf-8", "<!doctype html>"),
        (
            "/dashboard/dashboard.js",
            "text/javascript; charset=utf-8",
            "'use strict'",
        ),
        (
            "/dashboard/dashboard.css",
            "text/css; charset=utf-8",
            ":root",
        ),
        (
            "/dashboard/vendor/uPlot.iife.min.js",
            "text/javascript; charset=utf-8",
            "var uPlot=",
        ),
        (
            "/dashboard/vendor/uPlot.min.css",
            "text/css; charset=utf-8",
            ".uplot",
        ),
        (
            "/dashboard/vendor/uPlot.LICENSE",
            "text/plain; charset=utf-8",
            "MIT License",
        ),
    ];
    assert_eq!(want.len(), hexd::http::dashboard::ASSETS.len());
    for (path, ctype, start) in want {
        let r = send(&app, get(path)).await;
        assert_eq!(r.status, StatusCode::OK, "{path} without the token");
        let h = |name| {
            r.headers
                .get(name)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("")
                .to_string()
        };
        assert_eq!(h(header::CONTENT_TYPE), ctype, "{path}");
        assert_eq!(h(header::X_CONTENT_TYPE_OPTIONS), "nosniff", "{path}");
        assert!(
            h(header::CONTENT_SECURITY_POLICY).contains("script-src 'self'"),
            "{path}"
        );
        let body = String::from_utf8_lossy(&r.body);
        assert!(body.contains(start), "{path} does not contain {start:?}");
        // With the token it is the same file.
        let r2 = send(&app, with_auth(get(path), &format!("Bearer {TOKEN}"))).await;
        assert_eq!((r2.status, &r2.body), (StatusCode::OK, &r.body), "{path}");
    }
    // HEAD works too (axum answers it from the GET route), still without the token.
    let r = send(
        &app,
        Request::head("/dashboard/dashboard.js")
            .body(Body::empty())
            .expect("req"),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    // Only the exact asset paths are open: neighbours need the token like any route.
    for uri in [
        "/dashboard/",
        "/dashboard/nope.js",
        "/dashboard/dashboard.js/",
        "/index.html",
    ] {
        send(&app, get(uri)).await.assert_error(401, "unauthorized");
    }
    // What the page calls still needs it.
    for uri in [
        "/api/v1/telemetry?rate_hz=10",
        "/api/v1/events",
        "/api/v1/status",
    ] {
        send(&app, get(uri)).await.assert_error(401, "unauthorized");
    }
    send(
        &app,
        json_req(Method::PUT, "/api/v1/arm", json!({"armed": true})),
    )
    .await
    .assert_error(401, "unauthorized");
    // Wrong method on the page: JSON 405.
    send(&app, post("/"))
        .await
        .assert_error(405, "method_not_allowed");
}

// ---------------------------------------------------------------------------------------------
// The spec
// ---------------------------------------------------------------------------------------------

fn spec_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("api/openapi.yaml")
}

#[test]
fn committed_spec_is_the_generated_one() {
    let generated = hexd::http::openapi_yaml();
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::write(spec_path(), &generated).expect("write api/openapi.yaml");
    }
    let committed = std::fs::read_to_string(spec_path()).unwrap_or_default();
    assert!(
        committed == generated,
        "api/openapi.yaml is stale: regenerate with `cargo run -- openapi > api/openapi.yaml` \
         (or `UPDATE_OPENAPI=1 cargo test --test http_api committed_spec`)"
    );
}

#[test]
fn spec_describes_every_route_error_and_the_security_scheme() {
    use utoipa::OpenApi;
    let doc = serde_json::to_value(hexd::http::ApiDoc::openapi()).expect("json");
    assert!(doc["openapi"].as_str().unwrap_or("").starts_with("3.1"));
    let expect: &[(&str, &str, &[&str])] = &[
        ("/api/v1/status", "get", &["200", "401"]),
        (
            "/api/v1/behavior",
            "put",
            &["200", "400", "401", "409", "413", "422", "503"],
        ),
        (
            "/api/v1/arm",
            "put",
            &["200", "400", "401", "409", "413", "422", "503"],
        ),
        // The walk command is never refused for the state (docs/behaviors.md "Behaviors and
        // transitions"): no 409.
        (
            "/api/v1/walk",
            "put",
            &["200", "400", "401", "413", "422", "503"],
        ),
        ("/api/v1/pause", "post", &["200", "401", "409", "503"]),
        ("/api/v1/resume", "post", &["200", "401", "409", "503"]),
        (
            "/api/v1/calibrate",
            "post",
            &["200", "400", "401", "409", "413", "422", "503"],
        ),
        (
            "/api/v1/sim/fault",
            "post",
            &["200", "400", "401", "409", "413", "422"],
        ),
        ("/api/v1/telemetry", "get", &["200", "401", "422"]),
        ("/api/v1/params", "get", &["200", "401"]),
        (
            "/api/v1/params",
            "patch",
            &["200", "400", "401", "409", "413", "422", "503"],
        ),
        ("/api/v1/events", "get", &["200", "401", "422"]),
        ("/api/v1/recording", "get", &["200", "401", "409"]),
        (
            "/api/v1/recording",
            "post",
            &["200", "400", "401", "409", "413", "422", "500"],
        ),
        ("/healthz", "get", &["200", "503"]),
        ("/readyz", "get", &["200", "503"]),
        ("/metrics", "get", &["200", "401"]),
        ("/", "get", &["200"]),
    ];
    let paths = doc["paths"].as_object().expect("paths");
    let ops: usize = paths
        .values()
        .map(|p| p.as_object().map_or(0, |o| o.len()))
        .sum();
    assert_eq!(ops, expect.len(), "every operation is listed here");
    for (path, method, statuses) in expect {
        let op = &doc["paths"][path][method];
        assert!(op.is_object(), "{method} {path} missing from the spec");
        for s in *statuses {
            assert!(op["responses"][s].is_object(), "{method} {path} lacks {s}");
            if *s != "200" {
                let r = &op["responses"][s]["content"]["application/json"]["schema"]["$ref"];
                assert_eq!(r, "#/components/schemas/ErrorBody", "{method} {path} {s}");
            }
        }
    }
    assert!(
        doc["paths"]["/api/v1/walk"]["put"]["responses"]["409"].is_null(),
        "PUT /walk is accepted in every state"
    );
    assert_eq!(
        doc["components"]["securitySchemes"]["bearer_token"]["scheme"],
        "bearer"
    );
    assert_eq!(doc["security"][0]["bearer_token"], json!([]));
    // /healthz and the dashboard page are open.
    assert_eq!(doc["paths"]["/healthz"]["get"]["security"], json!([{}]));
    assert_eq!(doc["paths"]["/"]["get"]["security"], json!([{}]));
    assert!(doc["paths"]["/"]["get"]["responses"]["200"]["content"]["text/html"].is_object());
    // Request bodies: the behavior enum, walk ranges, every parameter with its range.
    let schemas = &doc["components"]["schemas"];
    assert_eq!(
        schemas["BehaviorKind"]["enum"],
        json!(["sit", "stand", "reactive_stand", "walk", "reactive_walk"])
    );
    assert_eq!(
        schemas["WalkRequest"]["properties"]["speed"]["minimum"],
        -1.0
    );
    let pc = &schemas["ParamChanges"];
    assert_eq!(pc["additionalProperties"], false);
    for p in hexd::params::PARAMS {
        assert_eq!(
            pc["properties"][p.name]["maximum"].as_f64(),
            Some(p.max()),
            "{}",
            p.name
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Real server on 127.0.0.1:0
// ---------------------------------------------------------------------------------------------

fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(10))
        .build()
        .expect("client")
}

/// Start `serve` on an ephemeral loopback port; returns the base URL, a shutdown trigger and
/// the server task.
async fn start_server(
    cfg: Config,
    link: LinkHandle,
) -> (
    String,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<Result<(), hexd::http::HttpError>>,
) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let base = format!("http://{}", listener.local_addr().expect("addr"));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(hexd::http::serve(cfg, listener, link, async move {
        let _ = stop_rx.await;
    }));
    (base, stop_tx, task)
}

/// Read `n` SSE `data:` payloads from a streaming response (bounded by the caller).
async fn read_sse(resp: &mut reqwest::Response, n: usize) -> Vec<Value> {
    let mut text = String::new();
    loop {
        let datas: Vec<Value> = text
            .lines()
            .filter_map(|l| l.strip_prefix("data: "))
            .filter_map(|d| serde_json::from_str(d).ok())
            .collect();
        if datas.len() >= n {
            return datas;
        }
        match resp.chunk().await.expect("chunk") {
            Some(c) => text.push_str(&String::from_utf8_lossy(&c)),
            None => panic!("stream ended after {} events", datas.len()),
        }
    }
}

#[tokio::test]
async fn real_server_sse_and_graceful_shutdown_ends_streams() {
    let sim = SimLoop::standby();
    let (base, stop, task) = start_server(Config::default(), sim.link()).await;
    let c = client();
    let r = c
        .get(format!("{base}/api/v1/status"))
        .send()
        .await
        .expect("status");
    assert_eq!(r.status(), 200);
    let r = c
        .get(format!("{base}/api/v1/nope"))
        .send()
        .await
        .expect("404");
    assert_eq!(r.status(), 404);
    let v: Value = serde_json::from_str(&r.text().await.expect("text")).expect("JSON 404");
    assert_eq!(v["error"], "not_found");

    let mut sse = c
        .get(format!("{base}/api/v1/telemetry?rate_hz=20"))
        .timeout(Duration::from_secs(30))
        .send()
        .await
        .expect("sse");
    assert_eq!(sse.status(), 200);
    let events = tokio::time::timeout(Duration::from_secs(5), read_sse(&mut sse, 3))
        .await
        .expect("three events in 5 s");
    assert_eq!(events.len(), 3);

    // Shutdown with the stream still open: the stream ends and serve returns.
    let _ = stop.send(());
    let rest = tokio::time::timeout(Duration::from_secs(5), async {
        while let Ok(Some(_)) = sse.chunk().await {}
    })
    .await;
    assert!(rest.is_ok(), "SSE stream did not end on shutdown");
    let served = tokio::time::timeout(Duration::from_secs(5), task)
        .await
        .expect("serve returned within 5 s")
        .expect("join");
    assert!(served.is_ok(), "{served:?}");
}

/// Median of `n` samples of `copper_loss_w` from /status, 50 ms apart.
async fn copper_loss_median(c: &reqwest::Client, base: &str, n: usize) -> f64 {
    let mut v = Vec::with_capacity(n);
    for _ in 0..n {
        let s = get_json(c, &format!("{base}/api/v1/status")).await;
        v.push(s["power"]["copper_loss_w"].as_f64().expect("copper_loss_w"));
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    v.sort_by(f64::total_cmp);
    v[n / 2]
}

async fn get_json(c: &reqwest::Client, url: &str) -> Value {
    let r = c.get(url).send().await.expect("GET");
    assert_eq!(r.status(), 200, "{url}");
    serde_json::from_str(&r.text().await.expect("text")).expect("JSON")
}

async fn put_json(c: &reqwest::Client, url: &str, body: Value) -> (u16, Value) {
    let r = c.put(url).json_body(&body).send().await.expect("PUT");
    let status = r.status().as_u16();
    (
        status,
        serde_json::from_str(&r.text().await.expect("text")).expect("JSON"),
    )
}

trait JsonBody {
    fn json_body(self, v: &Value) -> Self;
}

impl JsonBody for reqwest::RequestBuilder {
    fn json_body(self, v: &Value) -> Self {
        self.header(header::CONTENT_TYPE.as_str(), "application/json")
            .body(v.to_string())
    }
}

/// The real simulated robot (App::start with `sim`) behind the real server, in real time:
/// a refused transition is a 409 with the supervisor's reason; arm, stand, reactive stand and
/// the copper loss in /status falls; three SSE events arrive.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_robot_stand_then_reactive_stand_lowers_copper_loss() {
    let mut cfg = Config::default();
    cfg.http.token = Some(TOKEN.into());
    // This test is about the API, not real-time margins: on a loaded 2-core machine (parallel
    // tests, builds) the real-time simulator thread can miss the default 250 ms feedback
    // timeout and the supervisor rightly faults. Give it slack.
    cfg.can.drive_timeout_ms = 1000;
    let app = hexd::app::App::start(
        hexd::config::ValidConfig::new(cfg.clone()).expect("valid"),
        true,
    )
    .expect("app starts");
    let (base, stop, task) = start_server(cfg, app.link()).await;
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {TOKEN}").parse().expect("header"),
    );
    let c = reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(10))
        .default_headers(headers)
        .build()
        .expect("client");

    // Drives configured: standby (bounded wait).
    tokio::time::timeout(Duration::from_secs(10), async {
        while get_json(&c, &format!("{base}/api/v1/status")).await["state"] != "standby" {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .expect("standby within 10 s");

    // Refused: a behavior while disarmed, and resume while not paused.
    let (status, v) = put_json(
        &c,
        &format!("{base}/api/v1/behavior"),
        json!({"behavior": "stand"}),
    )
    .await;
    assert_eq!(status, 409, "{v}");
    assert!(
        v["error"] == "denied" || v["error"] == "temporarily_rejected",
        "{v}"
    );
    assert!(!v["message"].as_str().unwrap_or("").is_empty(), "{v}");
    let r = c
        .post(format!("{base}/api/v1/resume"))
        .send()
        .await
        .expect("resume");
    assert_eq!(r.status(), 409);
    let v: Value = serde_json::from_str(&r.text().await.expect("text")).expect("JSON");
    assert!(
        v["message"].as_str().unwrap_or("").contains("paused"),
        "{v}"
    );

    let (status, v) = put_json(&c, &format!("{base}/api/v1/arm"), json!({"armed": true})).await;
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["armed"], true);
    let (status, v) = put_json(
        &c,
        &format!("{base}/api/v1/behavior"),
        json!({"behavior": "stand"}),
    )
    .await;
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["behavior"], "stand");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let stand_w = copper_loss_median(&c, &base, 9).await;

    let (status, v) = put_json(
        &c,
        &format!("{base}/api/v1/behavior"),
        json!({"behavior": "reactive_stand"}),
    )
    .await;
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["behavior"], "reactive_stand");
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let reactive_w = copper_loss_median(&c, &base, 9).await;
    assert!(
        stand_w > 0.0 && reactive_w < stand_w,
        "copper loss should fall: stand {stand_w:.2} W, reactive stand {reactive_w:.2} W"
    );
    eprintln!("copper loss: stand {stand_w:.2} W -> reactive stand {reactive_w:.2} W");

    let mut sse = c
        .get(format!("{base}/api/v1/telemetry?rate_hz=20"))
        .timeout(Duration::from_secs(30))
        .send()
        .await
        .expect("sse");
    assert_eq!(sse.status(), 200);
    let events = tokio::time::timeout(Duration::from_secs(5), read_sse(&mut sse, 3))
        .await
        .expect("three events in 5 s");
    let cycles: Vec<u64> = events
        .iter()
        .map(|e| e["loop"]["cycles"].as_u64().unwrap_or(0))
        .collect();
    assert!(
        cycles.windows(2).all(|w| w[0] < w[1]),
        "live snapshots: {cycles:?}"
    );
    assert!(events.iter().all(|e| e["behavior"] == "reactive_stand"));
    drop(sse);

    let _ = stop.send(());
    let served = tokio::time::timeout(Duration::from_secs(5), task)
        .await
        .expect("serve returned")
        .expect("join");
    assert!(served.is_ok(), "{served:?}");
    let clean = tokio::task::spawn_blocking(move || app.shutdown())
        .await
        .expect("join");
    assert!(clean, "app shut down in time");
}

// ---------------------------------------------------------------------------------------------
// Robustness findings
// ---------------------------------------------------------------------------------------------

fn raw_json(method: Method, uri: &str, body: &'static str) -> Request<Body> {
    Request::builder()
        .method(method)
        .uri(uri)
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(body))
        .expect("request")
}

/// Robustness finding: `{"armed":false,"armed":true}` armed the robot (serde keeps the last key).
/// Every command body with a repeated key is refused with 400 and nothing reaches the loop.
#[tokio::test]
async fn duplicate_json_keys_are_refused_on_every_command_body() {
    let (app, _sim) = app();
    for (method, uri, body) in [
        (
            Method::PUT,
            "/api/v1/arm",
            r#"{"armed":false,"armed":true}"#,
        ),
        (
            Method::PUT,
            "/api/v1/behavior",
            r#"{"behavior":"sit","behavior":"stand"}"#,
        ),
        (
            Method::PUT,
            "/api/v1/walk",
            r#"{"speed":0,"turn":0,"speed":1}"#,
        ),
        (
            Method::POST,
            "/api/v1/calibrate",
            r#"{"angle_rad":0.0,"angle_rad":0.5}"#,
        ),
        (
            Method::PATCH,
            "/api/v1/params",
            r#"{"RS_K_MEAN":1.0,"RS_K_MEAN":2.0}"#,
        ),
        (
            Method::POST,
            "/api/v1/sim/fault",
            r#"{"fault":"clear","fault":"clear"}"#,
        ),
    ] {
        let msg = send(&app, raw_json(method.clone(), uri, body))
            .await
            .assert_error(400, "bad_request");
        assert!(msg.contains("duplicate key"), "{method} {uri}: {msg}");
    }
    let s = send(&app, get("/api/v1/status")).await.json();
    assert_eq!(s["armed"], false, "the ambiguous arm had no effect");
    let p = send(&app, get("/api/v1/params")).await.json();
    let k_mean = p["params"]
        .as_array()
        .and_then(|p| p.iter().find(|p| p["name"] == "RS_K_MEAN"))
        .map(|p| p["value"].clone());
    assert_eq!(k_mean, Some(json!(Config::default().reactive_stand.k_mean)));
}

/// Robustness finding: two `Authorization` headers (one of them right) are refused, not resolved.
#[tokio::test]
async fn two_authorization_headers_are_refused() {
    let (app, _sim) = app_with_token();
    for pair in [
        [
            format!("Bearer {TOKEN}"),
            "Bearer wrong-token-value".to_string(),
        ],
        [format!("Bearer {TOKEN}"), format!("Bearer {TOKEN}")],
    ] {
        let mut req = json_req(Method::PUT, "/api/v1/arm", json!({"armed": true}));
        for v in &pair {
            req.headers_mut()
                .append(header::AUTHORIZATION, v.parse().expect("header"));
        }
        let msg = send(&app, req).await.assert_error(400, "bad_request");
        assert!(msg.contains("Authorization"), "{msg}");
    }
    let r = send(
        &app,
        with_auth(get("/api/v1/status"), &format!("Bearer {TOKEN}")),
    )
    .await;
    assert_eq!(r.json()["armed"], false);
}

/// Robustness finding: a declared Content-Length above `http.max_body_bytes` is answered 413 at once
/// (it used to wait for the body until the 5 s request timeout and answer 503).
#[tokio::test]
async fn declared_oversized_body_is_413_at_once() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut cfg = Config::default();
    cfg.http.max_body_bytes = 1024;
    let sim = SimLoop::standby();
    let (base, stop, task) = start_server(cfg, sim.link()).await;
    let addr = base.trim_start_matches("http://").to_string();
    let mut s = tokio::net::TcpStream::connect(&addr)
        .await
        .expect("connect");
    s.write_all(
        b"PUT /api/v1/arm HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
          Content-Length: 100000\r\n\r\n{\"armed\":",
    )
    .await
    .expect("write");
    let t0 = std::time::Instant::now();
    let mut buf = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(2), s.read(&mut buf))
        .await
        .expect("answered within 2 s")
        .expect("read");
    let elapsed = t0.elapsed();
    let text = String::from_utf8_lossy(&buf[..n]).to_string();
    assert!(text.starts_with("HTTP/1.1 413"), "{text}");
    assert!(text.contains("payload_too_large"), "{text}");
    assert!(elapsed < Duration::from_millis(500), "{elapsed:?}");
    eprintln!("413 after {elapsed:?}");
    let _ = stop.send(());
    let _ = tokio::time::timeout(Duration::from_secs(5), task).await;
}

/// Robustness finding: /healthz said `ok` while the loop was stalled (the snapshot channel still
/// existed). Liveness now needs the cycle counter to move; a stall is 503 with the reason.
#[tokio::test]
async fn healthz_is_503_while_the_loop_is_stalled() {
    let (app, sim) = app();
    let r = send(&app, get("/healthz")).await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["status"], "ok");
    // The loop now keeps its channels open but completes no cycle (stuck inside one).
    sim.stall();
    let t0 = std::time::Instant::now();
    let msg = send(&app, get("/healthz"))
        .await
        .assert_error(503, "unavailable");
    assert!(msg.contains("stalled"), "{msg}");
    assert!(t0.elapsed() < Duration::from_secs(1), "{:?}", t0.elapsed());
    let msg = send(&app, get("/readyz"))
        .await
        .assert_error(503, "unavailable");
    assert!(msg.contains("stalled"), "{msg}");
    // The last snapshot is still there to report.
    assert_eq!(
        send(&app, get("/api/v1/status")).await.status,
        StatusCode::OK
    );
}

/// Robustness finding: /readyz (open, like /healthz) is 200 only when live, started and every drive
/// online; otherwise 503 naming what is missing.
#[tokio::test]
async fn readyz_needs_a_started_loop_with_every_drive_online() {
    let (app, _sim) = app_with_token();
    let r = send(&app, get("/readyz")).await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    assert_eq!(r.json()["status"], "ready");
    let starting_loop = SimLoop::starting();
    let starting = app_with(starting_loop.link(), None);
    let msg = send(&starting, get("/readyz"))
        .await
        .assert_error(503, "unavailable");
    assert!(msg.contains("starting"), "{msg}");
    // Live, started, but a drive gone: its axis falls silent on the simulated bus.
    let (offline, sim) = self::app();
    sim.with(|rig| {
        rig.sim_mut().apply_fault(FaultRequest::Offline {
            leg: 2,
            offline: true,
        })
    })
    .await;
    assert!(
        sim.advance_until(2.0, |s| !s.legs[2].online).await,
        "the drive timed out"
    );
    assert_eq!(
        sim.snapshot().state,
        SystemState::Standby,
        "disarmed: no fault"
    );
    assert_eq!(send(&offline, get("/healthz")).await.status, StatusCode::OK);
    let msg = send(&offline, get("/readyz"))
        .await
        .assert_error(503, "unavailable");
    assert!(
        msg.contains("offline") && msg.contains("left_rear"),
        "{msg}"
    );
    // Back on the bus: ready again.
    sim.with(|rig| rig.sim_mut().apply_fault(FaultRequest::Clear))
        .await;
    assert!(
        sim.advance_until(2.0, |s| s.legs.iter().all(|l| l.online))
            .await
    );
    assert_eq!(send(&offline, get("/readyz")).await.status, StatusCode::OK);
}
