//! Recordings: `POST|GET /api/v1/recording` on a real `serve --sim` stack (control thread, real
//! time, simulated drives): start, status, stop, the refusals (bad name, already recording, not
//! recording, existing file, no `record.dir`), and the file read back with the `mcap` crate —
//! channels, schemas, the HTTP command with its answer, events, CAN frames in both directions.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{Method, Request, StatusCode};
use hexd::app::App;
use hexd::config::{Config, ValidConfig};
use hexd::control::api::{Snapshot, SystemState};
use tower::ServiceExt;

/// A test's config, validated as every constructor requires.
fn valid(cfg: &Config) -> ValidConfig {
    ValidConfig::new(cfg.clone()).expect("valid test config")
}

fn wait_for(app: &App, what: &str, timeout: Duration, pred: impl Fn(&Snapshot) -> bool) {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if pred(&app.snapshot()) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("timed out waiting for {what}");
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hexd-rec-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

struct Api {
    router: axum::Router,
    rt: tokio::runtime::Runtime,
}

impl Api {
    fn new(cfg: &Config, app: &App) -> Api {
        Api {
            router: hexd::http::router_with(
                hexd::http::HttpState::new(&cfg.http, app.link()),
                hexd::http::recording::router(Some(app.recorder())),
            ),
            rt: tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .enable_all()
                .build()
                .unwrap(),
        }
    }

    fn call(
        &self,
        method: Method,
        uri: &str,
        body: Option<&str>,
    ) -> (StatusCode, serde_json::Value) {
        let mut req = Request::builder().method(method).uri(uri);
        if body.is_some() {
            req = req.header("content-type", "application/json");
        }
        let req = req
            .body(body.map_or_else(Body::empty, |b| Body::from(b.to_string())))
            .unwrap();
        self.rt.block_on(async {
            let resp =
                tokio::time::timeout(Duration::from_secs(10), self.router.clone().oneshot(req))
                    .await
                    .expect("answered in time")
                    .unwrap();
            let status = resp.status();
            let bytes = axum::body::to_bytes(resp.into_body(), 1 << 20)
                .await
                .unwrap();
            (
                status,
                serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null),
            )
        })
    }

    fn post(&self, body: &str) -> (StatusCode, serde_json::Value) {
        self.call(Method::POST, "/api/v1/recording", Some(body))
    }
}

fn fast_sim() -> Config {
    let mut cfg = Config::default();
    cfg.sim.plant_rate_hz = cfg.control.rate_hz;
    cfg.sim.drive_substeps = 2;
    // The simulator's IMU, as `serve --sim` has it: the recording carries `/hexd/imu`.
    cfg.imu.source = "sim".into();
    cfg
}

#[test]
fn start_status_stop_and_refusals_over_http() {
    let dir = tmp_dir("api");
    let mut cfg = fast_sim();
    cfg.record.dir = dir.display().to_string();
    let app = App::start(valid(&cfg), true).unwrap();
    wait_for(&app, "standby", Duration::from_secs(5), |s| {
        s.state == SystemState::Standby
    });
    let api = Api::new(&cfg, &app);

    let (st, v) = api.call(Method::GET, "/api/v1/recording", None);
    assert_eq!(st, StatusCode::OK, "{v}");
    assert_eq!(v["recording"], false);

    for (body, code) in [
        (
            r#"{"action":"start","file":"../evil.mcap"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            r#"{"action":"start","file":"/tmp/evil.mcap"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            r#"{"action":"start","file":"notes.txt"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (r#"{"action":"jump"}"#, StatusCode::UNPROCESSABLE_ENTITY),
        (
            r#"{"action":"start","path":"x.mcap"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (r#"{"action":"stop","file":"x.mcap"}"#, StatusCode::CONFLICT),
        (r#"{"action":"start""#, StatusCode::BAD_REQUEST),
        (r#"{"action":"stop"}"#, StatusCode::CONFLICT),
    ] {
        let (st, v) = api.post(body);
        assert_eq!(st, code, "{body}: {v}");
        assert!(
            v["error"].is_string() && v["message"].is_string(),
            "{body}: {v}"
        );
    }
    assert_eq!(api.post(r#"{"action":"stop"}"#).1["error"], "not_recording");
    assert!(!dir.join("evil.mcap").exists());

    let (st, v) = api.post(r#"{"action":"start","file":"run1.mcap"}"#);
    assert_eq!(st, StatusCode::OK, "{v}");
    assert_eq!(v["recording"], true);
    let file = dir.join("run1.mcap");
    assert_eq!(v["file"], file.display().to_string());
    let (st, v) = api.post(r#"{"action":"start","file":"run2.mcap"}"#);
    assert_eq!(st, StatusCode::CONFLICT, "{v}");
    assert_eq!(v["error"], "already_recording");

    // An HTTP command (refused: not armed yet → stand is denied) and an accepted one.
    let (st, _) = api.call(
        Method::PUT,
        "/api/v1/behavior",
        Some(r#"{"behavior":"stand"}"#),
    );
    assert_eq!(st, StatusCode::CONFLICT);
    let (st, v) = api.call(Method::PUT, "/api/v1/arm", Some(r#"{"armed":true}"#));
    assert_eq!(st, StatusCode::OK, "{v}");
    std::thread::sleep(Duration::from_millis(400));
    let (st, v) = api.call(Method::GET, "/api/v1/recording", None);
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["recording"], true);
    assert!(v["messages"].as_u64().unwrap() > 0, "{v}");

    let (st, done) = api.post(r#"{"action":"stop"}"#);
    assert_eq!(st, StatusCode::OK, "{done}");
    assert_eq!(done["recording"], false);
    assert_eq!(done["dropped"], 0, "{done}");
    let messages = done["messages"].as_u64().unwrap();
    let bytes = std::fs::read(&file).unwrap();
    assert_eq!(done["bytes"].as_u64().unwrap(), bytes.len() as u64);
    // Status after the stop reports the finished file.
    assert_eq!(api.call(Method::GET, "/api/v1/recording", None).1, done);
    // Never overwrites; a default name works.
    assert_eq!(
        api.post(r#"{"action":"start","file":"run1.mcap"}"#).1["error"],
        "file_exists"
    );
    let (st, v) = api.post(r#"{"action":"start"}"#);
    assert_eq!(st, StatusCode::OK, "{v}");
    assert!(v["file"].as_str().unwrap().ends_with(".mcap"));
    assert_eq!(api.post(r#"{"action":"stop"}"#).0, StatusCode::OK);

    // The file: every channel with its schema, the commands with their answers.
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut commands = Vec::new();
    let mut directions = std::collections::BTreeSet::new();
    let mut last_obs = 0u64;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        match m.channel.topic.as_str() {
            "/hexd/command" => commands.push(v),
            "/hexd/can" => {
                directions.insert(v["direction"].as_str().unwrap().to_string());
            }
            "/hexd/observation" => {
                assert!(m.log_time > last_obs, "observation times increase");
                last_obs = m.log_time;
                assert_eq!(v["legs"].as_array().unwrap().len(), 6);
            }
            "/hexd/events" => assert_eq!(schema.name, "foxglove.Log"),
            _ => {}
        }
    }
    assert_eq!(counts.values().sum::<u64>(), messages);
    for t in [
        "/hexd/observation",
        "/hexd/targets",
        "/hexd/telemetry",
        "/hexd/can",
        "/hexd/events",
        "/hexd/imu",
    ] {
        assert!(counts.get(t).copied().unwrap_or(0) > 0, "{t}: {counts:?}");
    }
    assert_eq!(counts["/hexd/observation"], counts["/hexd/telemetry"]);
    assert_eq!(
        counts["/hexd/observation"], counts["/hexd/imu"],
        "one IMU record per cycle"
    );
    assert_eq!(directions.len(), 2, "rx and tx frames");
    let stand = commands
        .iter()
        .find(|c| c["command"] == "set_behavior")
        .expect("stand recorded");
    assert_eq!(stand["source"], "http");
    assert_eq!(stand["accepted"], false);
    assert_eq!(stand["refusal"], "denied");
    assert!(stand["reason"].is_string());
    let arm = commands
        .iter()
        .find(|c| c["command"] == "arm")
        .expect("arm recorded");
    assert_eq!(arm["accepted"], true);
    assert_eq!(arm["args"]["armed"], true);

    assert!(app.shutdown());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_record_dir_a_peer_cannot_start_one_but_serve_record_can() {
    let dir = tmp_dir("nodir");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = fast_sim();
    let file = dir.join("cli.mcap");
    let app = App::start_recording(valid(&cfg), true, Some(&file)).unwrap();
    let api = Api::new(&cfg, &app);
    let (st, v) = api.call(Method::GET, "/api/v1/recording", None);
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["recording"], true);
    let (st, v) = api.post(r#"{"action":"stop"}"#);
    assert_eq!(st, StatusCode::OK, "{v}");
    let (st, v) = api.post(r#"{"action":"start","file":"x.mcap"}"#);
    assert_eq!(st, StatusCode::CONFLICT, "{v}");
    assert_eq!(v["error"], "no_record_dir");
    assert!(file.exists());
    // `--record` never overwrites either.
    drop(api);
    assert!(app.shutdown());
    assert!(App::start_recording(valid(&cfg), true, Some(&file)).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
