//! The app: wiring and lifecycle of a running hexd (ARCHITECTURE.md §1–2).
//!
//! [`App::start`] validates the config, checks the CAN bus budget, opens the configured
//! transport (or, with `sim`, starts the built-in simulator in real time on its own in-process
//! bus), builds the controller and starts the control thread. The operator links get a
//! [`LinkHandle`] each ([`App::link`]); nothing else is shared with them. [`App::shutdown`] is
//! graceful: an armed robot sits down, the axes go idle, the threads are joined.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, watch};

use crate::config::{CanInterface, Config, ConfigError, ValidConfig};
use crate::control::api::{CommandSender, LinkHandle, Snapshot};
use crate::control::clock::RealClock;
use crate::control::controller::{ControlError, Controller};
use crate::control::runner::Runner;
use crate::drive;
use crate::drive::DriveError;
use crate::drive::budget::{self, BusBudget};
use crate::drive::loopback::{LoopbackBus, LoopbackBuses};
use crate::drive::motor_bus::MotorBus;
use crate::mavlink::imu::{ImuLinkError, ImuStream, MavlinkImu};
use crate::model::attitude::ImuSourceSpec;
use crate::record::{Overflow, RecordError, Recorder};
use crate::sim::imu::SimImu;
use crate::sim::realtime::RealtimeSim;
use crate::sim::robot::{SimError, SimRobot};

/// How long a link waits for the control loop to take and answer a command. The loop answers
/// within one cycle (5 ms at 200 Hz); a second means it is stuck or gone.
pub const COMMAND_TIMEOUT: Duration = Duration::from_secs(1);

/// How long [`App::shutdown`] waits for the control thread beyond the loop's own bound on a
/// graceful stop (`sit.duration_s` + [`crate::control::runner::SHUTDOWN_MARGIN_S`]): a loop
/// that is still running after that is stalled, and the axes are idled without it.
pub const SHUTDOWN_SLACK: Duration = Duration::from_secs(1);

/// Why a shutdown was not clean.
#[derive(Debug, thiserror::Error)]
pub enum ShutdownError {
    /// The control loop did not finish its graceful stop in time (stalled); the axes were sent
    /// IDLE directly on a fresh CAN handle (`idled`), or that failed too.
    #[error(
        "the control loop did not stop within {grace_s:.1} s (stalled); {}",
        if *.idled { "IDLE sent to every axis directly".to_string() } else { format!("could not idle the axes: {}", .idle_error) }
    )]
    Stalled {
        grace_s: f64,
        idled: bool,
        idle_error: String,
    },
}

/// Errors starting the app.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("can.interface: {0}")]
    Interface(String),
    #[error(transparent)]
    Drive(#[from] DriveError),
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    #[error(transparent)]
    Control(#[from] ControlError),
    #[error("recording: {0}")]
    Record(#[from] RecordError),
    #[error(transparent)]
    Imu(#[from] ImuLinkError),
    #[error("{0}")]
    ImuSource(String),
}

/// A running hexd: control thread, drives (real or simulated), and the links' handle.
pub struct App {
    cfg: ValidConfig,
    link: LinkHandle,
    budget: Vec<BusBudget>,
    runner: Option<Runner>,
    sim: Option<Arc<RealtimeSim>>,
    /// What a stalled loop's shutdown needs to reach the drives without the control thread.
    iface: CanInterface,
    sim_buses: Option<LoopbackBuses>,
    /// The recording switch the control loop follows (HTTP `/api/v1/recording`, `--record`).
    recorder: Arc<Recorder>,
    /// The simulator's IMU stream (`serve --sim --imu-stream`), while it runs.
    imu_stream: Option<ImuStream>,
    /// Tests only: while set, the control cycle blocks in its attitude read (a stalled loop).
    #[cfg(test)]
    stall: Arc<std::sync::atomic::AtomicBool>,
}

impl App {
    /// Start everything. `sim` forces `can.interface = "sim"` (`serve --sim`).
    pub fn start(cfg: ValidConfig, sim: bool) -> Result<App, AppError> {
        App::start_recording(cfg, sim, None)
    }

    /// [`App::start`], recording from the first cycle to `record` (`serve --record FILE`; the
    /// operator's own path, refused if the file exists).
    pub fn start_recording(
        cfg: ValidConfig,
        sim: bool,
        record: Option<&std::path::Path>,
    ) -> Result<App, AppError> {
        let cfg = if sim { cfg.on_sim() } else { cfg };
        // Refuses above 80 % on any bus, logs each bus's figure (a warning above 60 %).
        let budget = budget::check_budget(&cfg)?;
        let iface = CanInterface::parse(&cfg.can.interface).map_err(AppError::Interface)?;

        let (sim_buses, realtime) = if iface == CanInterface::Sim {
            // One in-process bus per bus the legs name.
            let buses = LoopbackBuses::new(cfg.buses().into_iter().map(|b| b.name));
            let robot = SimRobot::on_buses(&cfg, &buses)?;
            (Some(buses), Some(Arc::new(RealtimeSim::spawn(robot))))
        } else {
            (None, None)
        };
        let transports = drive::open_buses(&cfg, sim_buses.as_ref())?;
        for (bus, t) in &transports {
            tracing::info!("CAN bus {bus}: transport {} open", t.name());
        }
        let motors = MotorBus::on_buses(&cfg, transports)?;
        let mut controller = Controller::new(&cfg, motors)?;
        #[cfg(test)]
        let stall = Arc::new(std::sync::atomic::AtomicBool::new(false));
        match cfg.imu.spec() {
            ImuSourceSpec::None => {}
            ImuSourceSpec::Sim => {
                let Some(rt) = &realtime else {
                    return Err(AppError::ImuSource(
                        "imu.source = \"sim\" is the simulator's plant truth: it needs \
                         can.interface = \"sim\" (or serve --sim); on a robot set \
                         imu.source = \"none\" or \"mavlink:…\""
                            .into(),
                    ));
                };
                // The plant's truth through the simulated board (noise, bias, latency). Read
                // lock-free: the control thread never waits for a plant step.
                let truth = rt.truth();
                let mut imu = SimImu::new(&cfg);
                #[cfg(test)]
                let stall = Arc::clone(&stall);
                controller.set_attitude_source(Some(Box::new(move |now_s: f64| {
                    #[cfg(test)]
                    while stall.load(std::sync::atomic::Ordering::SeqCst) {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    imu.observe(now_s, truth.body_rpy_rad());
                    imu.read(now_s)
                })));
            }
            ImuSourceSpec::Mavlink(link) => {
                let imu = MavlinkImu::start(&link)?;
                controller.set_attitude_source(Some(Box::new(imu)));
            }
        }

        // Loop time 0 is the clock's origin: recordings carry wall-clock time from there.
        let clock = RealClock::new();
        let recorder = Recorder::new(&cfg.record, crate::record::unix_now_ns(), Overflow::Drop);
        if let Some(path) = record {
            recorder.start_path(path)?;
        }
        controller.set_recorder(Some(&recorder));

        let (cmd_tx, cmd_rx) = mpsc::channel(cfg.control.command_queue.max(1));
        let (snap_tx, snap_rx) = watch::channel(Arc::new(Snapshot::initial(&cfg)));
        let runner = Runner::spawn(controller, cmd_rx, snap_tx, Box::new(clock))?;
        tracing::info!(
            "control loop running at {} Hz on {}",
            cfg.control.rate_hz,
            cfg.can.interface
        );
        Ok(App {
            link: LinkHandle {
                commands: CommandSender::new(cmd_tx, COMMAND_TIMEOUT),
                snapshots: snap_rx,
            },
            cfg,
            budget,
            runner: Some(runner),
            sim: realtime,
            iface,
            sim_buses,
            recorder,
            imu_stream: None,
            #[cfg(test)]
            stall,
        })
    }

    /// Serve the simulator's IMU as a MAVLink stream (ATTITUDE_QUATERNION and ATTITUDE at
    /// `imu.stream_rate_hz`) to `to` (HOST:PORT, UDP): what an IMU board on the robot sends, so
    /// `imu.source = "mavlink:udp:…"` can be run against the simulator. Needs the simulator.
    pub fn start_imu_stream(&mut self, to: &str) -> Result<(), AppError> {
        let Some(rt) = &self.sim else {
            return Err(AppError::ImuSource(
                "--imu-stream serves the simulator's IMU: it needs serve --sim".into(),
            ));
        };
        let truth = rt.truth();
        let mut imu = SimImu::new(&self.cfg);
        let t0 = std::time::Instant::now();
        let stream = ImuStream::start(to, self.cfg.imu.stream_rate_hz, move || {
            let t = t0.elapsed().as_secs_f64();
            imu.observe(t, truth.body_rpy_rad());
            imu.read(t).map(|(_, s)| s)
        })?;
        tracing::info!(
            "IMU stream: the simulator's attitude to udp:{to} at {} Hz",
            self.cfg.imu.stream_rate_hz
        );
        self.imu_stream = Some(stream);
        Ok(())
    }

    /// A handle for one operator link (HTTP, MAVLink): commands in, snapshots out.
    pub fn link(&self) -> LinkHandle {
        self.link.clone()
    }

    /// The recording switch (for the HTTP routes).
    pub fn recorder(&self) -> Arc<Recorder> {
        Arc::clone(&self.recorder)
    }

    /// The configuration the app runs with (after `--sim`).
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The CAN bus budget of every bus, computed at start.
    pub fn bus_budgets(&self) -> &[BusBudget] {
        &self.budget
    }

    /// The latest snapshot.
    pub fn snapshot(&self) -> Arc<Snapshot> {
        Arc::clone(&self.link.snapshots.borrow())
    }

    /// A shared handle on the real-time simulator (for the HTTP fault-injection route).
    pub fn sim_handle(&self) -> Option<Arc<RealtimeSim>> {
        self.sim.clone()
    }

    /// The real-time simulator when running with `sim` (ground truth, fault injection).
    pub fn sim(&self) -> Option<&RealtimeSim> {
        self.sim.as_deref()
    }

    /// True while the control thread runs.
    pub fn is_running(&self) -> bool {
        self.runner.as_ref().is_some_and(Runner::is_running)
    }

    /// The simulator's (first) CAN bus when running with `sim` (to watch the frames in tests).
    pub fn sim_bus(&self) -> Option<&LoopbackBus> {
        self.sim_buses
            .as_ref()
            .and_then(|b| b.iter().next().map(|(_, bus)| bus))
    }

    /// Every simulated bus by name when running with `sim`.
    pub fn sim_buses(&self) -> Option<&LoopbackBuses> {
        self.sim_buses.as_ref()
    }

    /// The longest [`App::shutdown`] waits for the control thread.
    pub fn shutdown_grace(&self) -> Duration {
        Duration::try_from_secs_f64(
            self.cfg.sit.duration_s + crate::control::runner::SHUTDOWN_MARGIN_S,
        )
        .unwrap_or(Duration::from_secs(10))
            + SHUTDOWN_SLACK
    }

    /// Graceful shutdown: sit if armed, axes idle, threads joined. Blocks up to
    /// [`App::shutdown_grace`]; call it from a blocking context (e.g. `spawn_blocking`) when
    /// inside an async runtime. Returns false if the control thread did not finish in time.
    pub fn shutdown(self) -> bool {
        self.shutdown_checked().is_ok()
    }

    /// [`App::shutdown`] with the reason when it was not clean: a loop that does not finish
    /// within the grace is left behind, and IDLE goes to every axis on a CAN handle of its own,
    /// so a stalled loop can neither keep the motors powered nor keep the process alive.
    pub fn shutdown_checked(mut self) -> Result<(), ShutdownError> {
        self.stop()
    }

    fn stop(&mut self) -> Result<(), ShutdownError> {
        let grace = self.shutdown_grace();
        let ok = match self.runner.take() {
            Some(mut r) => r.stop(grace),
            None => true,
        };
        let result = if ok {
            Ok(())
        } else {
            let (idled, idle_error) = match self.idle_axes_directly() {
                Ok(()) => (true, String::new()),
                Err(e) => (false, e.to_string()),
            };
            let e = ShutdownError::Stalled {
                grace_s: grace.as_secs_f64(),
                idled,
                idle_error,
            };
            tracing::error!("{e}");
            Err(e)
        };
        // After the loop's last cycle: whatever it recorded is in the file, which gets its
        // summary and index now.
        let _ = self.recorder.stop();
        // The control thread held the other reference (the attitude source); dropping ours
        // stops the simulator thread once the loop is gone (a stalled loop keeps it: joining
        // it here could block).
        self.sim = None;
        result
    }

    /// IDLE to every configured node on freshly opened transports (one per bus), bypassing the
    /// controller. Every bus is tried; the first failure is the error.
    fn idle_axes_directly(&self) -> Result<(), DriveError> {
        use crate::drive::codec::{AxisState, Message, encode};
        let idle = Message::SetAxisState {
            requested_state: AxisState::Idle.as_u32(),
        };
        let mut first = Ok(());
        for spec in self.cfg.buses() {
            let iface = self.iface.with_channel(&spec.name);
            let sim = self.sim_buses.as_ref().and_then(|b| b.get(&spec.name));
            let mut t = match drive::open(&iface, &self.cfg.can, sim) {
                Ok(t) => t,
                Err(e) => {
                    if first.is_ok() {
                        first = Err(e);
                    }
                    continue;
                }
            };
            for &k in &spec.legs {
                if let Err(e) = t.send(&encode(self.cfg.legs[k].node_id, &idle))
                    && first.is_ok()
                {
                    first = Err(e);
                }
            }
        }
        first
    }
}

impl Drop for App {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A test's config, validated as every constructor requires.
    fn valid(cfg: &Config) -> ValidConfig {
        ValidConfig::new(cfg.clone()).expect("valid test config")
    }
    use crate::behavior::BehaviorKind;
    use crate::control::api::{Command, CommandSource, SystemState};
    use std::time::Instant;

    /// Wait (bounded, real time) until the snapshot satisfies `pred`.
    fn wait_for(app: &App, what: &str, timeout: Duration, pred: impl Fn(&Snapshot) -> bool) {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if pred(&app.snapshot()) {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let s = app.snapshot();
        panic!("timed out waiting for {what}: {:?} {:?}", s.state, s.faults);
    }

    /// `POST /api/v1/sim/fault` on a real `serve --sim` stack: a drive taken off the bus is seen
    /// offline by the loop (and reported), `clear` brings it back; an unknown bus is 404 and
    /// out-of-range values are 422.
    #[test]
    fn http_fault_injection_reaches_the_running_simulator() {
        use axum::body::Body;
        use axum::http::{Method, Request, StatusCode};
        use tower::ServiceExt;
        let mut cfg = Config::default();
        // The simulator's IMU, as `serve --sim` has it.
        cfg.imu.source = "sim".into();
        cfg.sim.plant_rate_hz = cfg.control.rate_hz;
        cfg.sim.drive_substeps = 2;
        let app = App::start(valid(&cfg), true).unwrap();
        wait_for(&app, "standby", Duration::from_secs(5), |s| {
            s.state == SystemState::Standby
        });
        let router = crate::http::router_with(
            crate::http::HttpState::new(&cfg.http, app.link()),
            crate::http::sim::router(app.sim_handle()),
        );
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        let post = |body: serde_json::Value| {
            let req = Request::builder()
                .method(Method::POST)
                .uri("/api/v1/sim/fault")
                .header("content-type", "application/json")
                .body(Body::from(body.to_string()))
                .unwrap();
            rt.block_on(async {
                let resp = router.clone().oneshot(req).await.unwrap();
                let status = resp.status();
                let bytes = axum::body::to_bytes(resp.into_body(), 1 << 16)
                    .await
                    .unwrap();
                (status, String::from_utf8_lossy(&bytes).into_owned())
            })
        };
        let (st, body) = post(serde_json::json!({"fault": "offline", "leg": 2, "offline": true}));
        assert_eq!(st, StatusCode::OK, "{body}");
        assert!(body.contains("leg 2 offline"), "{body}");
        wait_for(&app, "leg 2 offline", Duration::from_secs(3), |s| {
            !s.legs[2].online
        });
        let (st, _) = post(serde_json::json!({"fault": "clear"}));
        assert_eq!(st, StatusCode::OK);
        wait_for(&app, "leg 2 back", Duration::from_secs(3), |s| {
            s.legs[2].online
        });
        assert!(
            app.snapshot()
                .events
                .iter()
                .any(|e| e.text.contains("leg 2 (left_rear) back on the bus"))
        );
        // The whole bus down: the link event names the bus and its legs, every leg goes
        // offline; `clear` brings it back.
        let (st, body) =
            post(serde_json::json!({"fault": "bus_down", "bus": "can0", "down": true}));
        assert_eq!(st, StatusCode::OK, "{body}");
        assert!(body.contains("CAN bus can0 down"), "{body}");
        wait_for(
            &app,
            "bus down event, legs offline",
            Duration::from_secs(3),
            |s| {
                s.events.iter().any(|e| {
                    e.text
                        .starts_with("CAN link sim (bus can0: legs 0 left_front")
                        && e.text.contains(" down: ")
                }) && s.legs.iter().all(|l| !l.online)
                    && !s.can.buses[0].connected
            },
        );
        let (st, _) = post(serde_json::json!({"fault": "clear"}));
        assert_eq!(st, StatusCode::OK);
        wait_for(&app, "bus up, legs back", Duration::from_secs(3), |s| {
            s.legs.iter().all(|l| l.online) && s.can.connected
        });
        let (st, body) =
            post(serde_json::json!({"fault": "bus_down", "bus": "can7", "down": true}));
        assert_eq!(st, StatusCode::NOT_FOUND, "{body}");
        assert!(body.contains("can0"), "{body}");
        for bad in [
            serde_json::json!({"fault": "heat", "leg": 9, "delta_k": 10.0}),
            serde_json::json!({"fault": "heat", "leg": 1, "delta_k": 1e9}),
            serde_json::json!({"fault": "axis_error", "leg": 1, "bits": 0}),
        ] {
            let (st, body) = post(bad.clone());
            assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY, "{bad}: {body}");
        }
        let (st, body) = post(serde_json::json!({"fault": "heat", "leg": 1, "delta_k": 30.0}));
        assert_eq!(st, StatusCode::OK, "{body}");
        assert!(app.shutdown());
    }

    #[test]
    fn serve_sim_runs_in_real_time_and_shuts_down_gracefully() {
        // The cheapest plant that still runs the whole stack: this test checks the wiring and the
        // lifecycle in real time, and a debug-build plant at 1 kHz on a loaded 2-core machine
        // can fall behind real time (its drives then look offline, correctly, to the loop).
        let mut cfg = Config::default();
        // The simulator's IMU, as `serve --sim` has it.
        cfg.imu.source = "sim".into();
        cfg.sim.plant_rate_hz = cfg.control.rate_hz;
        cfg.sim.drive_substeps = 2;
        let app = App::start(valid(&cfg), true).unwrap();
        assert!(app.is_running());
        wait_for(&app, "standby", Duration::from_secs(5), |s| {
            s.state == SystemState::Standby
        });
        let link = app.link();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        rt.block_on(async {
            link.commands
                .request(Command::Arm(true), CommandSource::Http)
                .await
                .unwrap();
            link.commands
                .request(
                    Command::SetBehavior(BehaviorKind::Stand),
                    CommandSource::Http,
                )
                .await
                .unwrap();
            // Refused with a reason, not dropped.
            let e = link
                .commands
                .request(Command::Resume, CommandSource::Http)
                .await
                .unwrap_err();
            assert!(e.reason.contains("not paused"));
        });
        wait_for(&app, "standing", Duration::from_secs(5), |s| {
            s.behavior == BehaviorKind::Stand && s.legs.iter().all(|l| l.angle_rad.abs() < 0.2)
        });
        let s = app.snapshot();
        assert!(s.armed && s.attitude.is_some());
        assert!(s.loop_stats.cycles > 100, "{:?}", s.loop_stats);
        let sim_time = app.sim().unwrap().truth().time_s();
        assert!(sim_time > 0.5);
        let snapshots = app.link().snapshots;
        assert!(app.shutdown());
        let last = snapshots.borrow().clone();
        assert!(!last.armed);
        assert_eq!(
            last.state,
            SystemState::Standby,
            "{:?} {:?}",
            last.faults,
            last.events.iter().map(|e| &e.text).collect::<Vec<_>>()
        );
        assert!(
            last.legs.iter().all(|l| (l.angle_rad - 1.6).abs() < 0.3),
            "sat down before idling: {:?}",
            last.legs.iter().map(|l| l.angle_rad).collect::<Vec<_>>()
        );
        // The loop is gone: commands are unavailable.
        let e = rt
            .block_on(
                link.commands
                    .request(Command::Arm(true), CommandSource::Http),
            )
            .unwrap_err();
        assert_eq!(e.kind, crate::control::api::RefusalKind::Unavailable);
    }

    /// Robustness finding: a stalled loop ignored SIGTERM for 11 s. Now shutdown gives up after its
    /// grace, sends IDLE to every axis itself and reports why.
    #[test]
    fn shutdown_of_a_stalled_loop_idles_the_axes_within_the_grace() {
        use crate::drive::codec::{AxisState, Message, decode};
        use std::sync::atomic::Ordering;
        let mut cfg = Config::default();
        // The simulator's IMU, as `serve --sim` has it.
        cfg.imu.source = "sim".into();
        cfg.sim.plant_rate_hz = cfg.control.rate_hz;
        cfg.sim.drive_substeps = 2;
        cfg.sit.duration_s = 0.5;
        let app = App::start(valid(&cfg), true).unwrap();
        wait_for(&app, "standby", Duration::from_secs(5), |s| {
            s.state == SystemState::Standby
        });
        let sniffer = app.sim_bus().unwrap().attach_with_capacity(100_000);
        // Stall: block the control cycle in its attitude read.
        let stall = Arc::clone(&app.stall);
        stall.store(true, Ordering::SeqCst);
        // Let the loop block on the lock.
        std::thread::sleep(Duration::from_millis(100));
        let cycles = app.snapshot().loop_stats.cycles;
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(
            app.snapshot().loop_stats.cycles,
            cycles,
            "the loop is stalled"
        );
        let grace = app.shutdown_grace();
        let t0 = Instant::now();
        let r = app.shutdown_checked();
        let took = t0.elapsed();
        stall.store(false, Ordering::SeqCst);
        let e = r.expect_err("a stalled shutdown is not clean");
        assert!(e.to_string().contains("IDLE sent to every axis"), "{e}");
        assert!(
            took >= grace && took < grace + Duration::from_secs(1),
            "{took:?}"
        );
        let mut frames = Vec::new();
        sniffer.drain_into(&mut frames);
        let idled: std::collections::BTreeSet<u8> = frames
            .iter()
            .filter_map(|f| decode(f).ok())
            .filter(|(_, m)| {
                *m == Message::SetAxisState {
                    requested_state: AxisState::Idle.as_u32(),
                }
            })
            .map(|(node, _)| node)
            .collect();
        let nodes: std::collections::BTreeSet<u8> = cfg.legs.iter().map(|l| l.node_id).collect();
        assert_eq!(idled, nodes);
        eprintln!("stalled shutdown returned after {took:?} (grace {grace:?})");
    }

    #[test]
    fn bad_interface_is_an_error() {
        let mut cfg = Config::default();
        // The simulator's IMU, as `serve --sim` has it.
        cfg.imu.source = "sim".into();
        cfg.can.interface = "socketcand://127.0.0.1:1/can0".into();
        assert!(App::start(valid(&cfg), false).is_err());
    }
}
