//! The drive layer against the simulated drives.
//!
//! Lockstep (no threads, simulated time): `MotorBus` and `SimRobot` share one `LoopbackBus`; each
//! control cycle steps the robot, polls the bus and sends targets. Ground truth comes from
//! `robot.axis(i)`.
//!
//! socketcand (real time, loopback, bounded waits): the same arm/move/disarm against
//! `sim::socketcand_server::serve` on 127.0.0.1:0, a server restart on the same port (the
//! client recovers and reports the outage), the server's `< error … >`, and the fan-out of one
//! client's frames to the others.

use hexd::config::{CanInterface, Config, LEG_COUNT, ValidConfig};
use hexd::drive::codec::{self, AxisState, Message, axis_error};
use hexd::drive::loopback::LoopbackBus;
use hexd::drive::motor_bus::{Freshness, MotorBus};
use hexd::drive::socketcand::{SocketcandConfig, SocketcandTransport};
use hexd::drive::transport::CanTransport;
use hexd::drive::{self, CanFrame, DriveError};
use hexd::sim::robot::SimRobot;
use hexd::sim::socketcand_server;
use std::f64::consts::TAU;
use std::time::{Duration, Instant};

/// A test's config, validated as every constructor requires.
fn valid(cfg: &Config) -> ValidConfig {
    ValidConfig::new(cfg.clone()).expect("valid test config")
}

// ───────────────────────────── lockstep ─────────────────────────────

struct Lockstep {
    cfg: Config,
    robot: SimRobot,
    mb: MotorBus,
    dt_s: f64,
    /// Position targets sent every cycle while `streaming` (feeds the drives' watchdog).
    targets: [f64; LEG_COUNT],
    streaming: bool,
}

impl Lockstep {
    fn new() -> Lockstep {
        let cfg = Config::default();
        let bus = LoopbackBus::new();
        let robot = SimRobot::new(&valid(&cfg), &bus).expect("robot");
        let t = drive::open(&CanInterface::Sim, &cfg.can, Some(&bus)).expect("sim transport");
        let mb = MotorBus::new(&valid(&cfg), t).expect("motor bus");
        Lockstep {
            dt_s: 1.0 / cfg.control.rate_hz,
            cfg,
            robot,
            mb,
            targets: [0.0; LEG_COUNT],
            streaming: false,
        }
    }

    fn now(&self) -> f64 {
        self.robot.time_s()
    }

    /// One control cycle: read → write → the drives and plant advance by one period.
    fn cycle(&mut self) {
        let now = self.now();
        self.mb.poll(now);
        if self.streaming {
            self.mb
                .send_positions(&self.targets, &[0.0; LEG_COUNT])
                .unwrap();
        }
        self.robot.step(self.dt_s);
    }

    /// Run until `cond` holds (checked after each poll) or `max_s` of simulated time passed;
    /// returns the simulated time it took.
    fn until(&mut self, max_s: f64, what: &str, mut cond: impl FnMut(&Lockstep) -> bool) -> f64 {
        let t0 = self.now();
        loop {
            self.cycle();
            if cond(self) {
                return self.now() - t0;
            }
            assert!(
                self.now() - t0 <= max_s,
                "{what}: not within {max_s} s (states {:?}, online {:?})",
                self.states(),
                self.mb.freshness().map(|f| f.online())
            );
        }
    }

    fn run(&mut self, secs: f64) {
        let t0 = self.now();
        while self.now() - t0 < secs {
            self.cycle();
        }
    }

    fn states(&self) -> Vec<Option<AxisState>> {
        (0..LEG_COUNT)
            .map(|i| self.mb.feedback(i).axis_state)
            .collect()
    }

    /// Set up and arm, holding every leg where it is.
    fn arm(&mut self) {
        self.until(0.5, "first feedback", |s| {
            (0..LEG_COUNT).all(|i| s.mb.freshness_at(i, s.now()) == Freshness::Fresh)
        });
        self.mb.setup().unwrap();
        self.mb.arm().unwrap();
        for i in 0..LEG_COUNT {
            self.targets[i] = self.mb.feedback(i).pos_turns;
        }
        self.streaming = true;
        self.until(0.5, "all axes armed", |s| {
            (0..LEG_COUNT).all(|i| s.mb.feedback(i).is_armed())
        });
    }
}

#[test]
fn lockstep_setup_and_arm_bring_all_six_axes_to_closed_loop() {
    let mut s = Lockstep::new();
    // The drives start IDLE with firmware defaults.
    s.until(0.5, "heartbeats", |s| {
        (0..LEG_COUNT).all(|i| s.mb.feedback(i).axis_state == Some(AxisState::Idle))
    });
    s.arm();
    for i in 0..LEG_COUNT {
        assert_eq!(
            s.robot.axis(i).state(),
            AxisState::ClosedLoopControl,
            "leg {i}"
        );
        let set = s.robot.axis(i).settings();
        // Set-up reached the drives: the configured limits and gains, not the firmware's.
        let d = &s.cfg.drive;
        assert_eq!(
            set.vel_limit_turns_s, d.vel_limit_turns_s as f32 as f64,
            "leg {i}"
        );
        assert_eq!(
            set.current_limit_a, d.current_limit_a as f32 as f64,
            "leg {i}"
        );
        assert_eq!(set.pos_gain, d.pos_gain as f32 as f64, "leg {i}");
        assert_eq!(set.vel_gain, d.vel_gain as f32 as f64, "leg {i}");
        assert!(s.mb.freshness_at(i, s.now()) == Freshness::Fresh, "leg {i}");
    }
    let c = s.mb.counters();
    assert_eq!(c.malformed, 0);
    assert_eq!(c.unknown_ids, 0);
    assert_eq!(c.foreign_commands, 0);
    assert_eq!(c.timeouts, 0);
    assert_eq!(c.send_errors, 0);
    assert!(c.frames_received > 100 && c.frames_sent >= 6 * 6);
    assert!(c.connected);
    assert!((c.bus_load - 0.52992).abs() < 1e-9);
}

#[test]
fn lockstep_a_position_target_moves_a_leg_and_disarm_idles() {
    let mut s = Lockstep::new();
    s.arm();
    s.run(0.2);
    let before: Vec<f64> = (0..LEG_COUNT)
        .map(|i| s.robot.axis(i).true_angle_rad())
        .collect();
    let enc0 = s.mb.feedback(0).pos_turns;
    let step_turns = 1.0;
    s.targets[0] += step_turns;
    let took = s.until(1.0, "leg 0 reaches its target", |s| {
        (s.mb.feedback(0).pos_turns - (enc0 + step_turns)).abs() < 0.02
    });
    s.run(0.3);
    // Ground truth: leg angle = direction · 2π · turns / gear ratio.
    let cfg = &s.cfg;
    let want = cfg.legs[0].direction as f64 * TAU * step_turns / cfg.motor.gear_ratio;
    let moved = s.robot.axis(0).true_angle_rad() - before[0];
    assert!(
        (moved - want).abs() < 0.05 * want.abs(),
        "leg 0 moved {moved} rad, want {want} (reached in {took} s)"
    );
    assert!(moved > 0.2, "a visible motion: {moved} rad");
    for (i, b) in before.iter().enumerate().skip(1) {
        let d = s.robot.axis(i).true_angle_rad() - b;
        assert!(d.abs() < 0.01, "leg {i} should hold, moved {d} rad");
    }
    // Feedback agrees with ground truth (encoder = true + hidden homing error).
    let enc_moved = s.mb.feedback(0).pos_turns - enc0;
    assert!((enc_moved - step_turns).abs() < 0.02, "{enc_moved}");

    s.mb.disarm().unwrap();
    s.streaming = false;
    s.until(0.5, "all idle", |s| {
        (0..LEG_COUNT).all(|i| s.mb.feedback(i).axis_state == Some(AxisState::Idle))
    });
    for i in 0..LEG_COUNT {
        assert_eq!(s.robot.axis(i).state(), AxisState::Idle, "leg {i}");
        assert!(s.mb.feedback(i).error_names().is_empty(), "leg {i}");
    }
}

#[test]
fn lockstep_an_axis_taken_offline_is_reported_within_the_drive_timeout() {
    let mut s = Lockstep::new();
    s.arm();
    s.run(0.1);
    assert!(s.mb.freshness().map(|f| f.online()).iter().all(|o| *o));
    s.robot.faults().set_offline(3, true);
    // Encoder staleness (3 control cycles) catches it long before the heartbeat timeout …
    let stale = s.until(1.0, "leg 3 stale", |s| {
        s.mb.freshness()[3] != Freshness::Fresh
    });
    assert!(stale <= 4.0 * s.dt_s + 1e-9, "stale after {stale} s");
    // … and it is lost (a fault) within the drive timeout.
    let took = stale
        + s.until(1.0, "leg 3 offline", |s| {
            !s.mb.freshness().map(|f| f.online())[3]
        });
    let limit = s.cfg.can.drive_timeout_ms as f64 / 1000.0;
    assert!(
        took <= limit + 2.0 * s.dt_s,
        "detected after {took} s > {limit} s"
    );
    // Longer than the drives' watchdog (sim.watchdog_timeout_s).
    s.run(s.cfg.sim.watchdog_timeout_s + 0.1);
    let c = s.mb.counters();
    assert_eq!(c.timeouts, 1);
    for i in [0, 1, 2, 4, 5] {
        assert!(
            s.mb.freshness().map(|f| f.online())[i],
            "leg {i} should stay online"
        );
    }
    // Back on the bus → online again (its watchdog disarmed it meanwhile, as on a robot).
    s.robot.faults().set_offline(3, false);
    s.until(0.5, "leg 3 back", |s| {
        s.mb.freshness().map(|f| f.online())[3]
    });
    s.until(0.5, "leg 3 heartbeat", |s| {
        s.mb.feedback(3)
            .heartbeat_time_s
            .is_some_and(|t| s.now() - t < 0.2)
    });
    assert_eq!(s.mb.feedback(3).axis_state, Some(AxisState::Idle));
    // The heartbeat carries the error (the Get_Error sent on change was lost while offline).
    assert_eq!(
        s.mb.feedback(3).error_names(),
        vec!["WATCHDOG_TIMER_EXPIRED".to_string()]
    );
}

#[test]
fn lockstep_an_injected_axis_error_is_decoded_to_its_name() {
    let mut s = Lockstep::new();
    s.arm();
    s.robot
        .faults()
        .raise_axis_error(1, axis_error::DRV_FAULT | axis_error::INVERTER_OVER_TEMP);
    s.until(0.3, "error reported", |s| {
        !s.mb.feedback(1).error_names().is_empty()
    });
    s.run(0.2);
    let fb = s.mb.feedback(1);
    assert_eq!(
        fb.error_names(),
        vec!["DRV_FAULT".to_string(), "INVERTER_OVER_TEMP".to_string()]
    );
    assert_eq!(
        fb.axis_state,
        Some(AxisState::Idle),
        "an error disarms the axis"
    );
    assert!(fb.error_time_s.is_some(), "Get_Error on change arrived");
    for i in [0, 2, 3, 4, 5] {
        assert!(s.mb.feedback(i).error_names().is_empty(), "leg {i}");
        assert!(s.mb.feedback(i).is_armed(), "leg {i}");
    }
    // Clearing the error and re-arming works.
    s.mb.clear_errors(1).unwrap();
    s.targets[1] = s.mb.feedback(1).pos_turns;
    s.mb.set_axis_state(1, AxisState::ClosedLoopControl)
        .unwrap();
    s.until(0.5, "leg 1 re-armed", |s| s.mb.feedback(1).is_armed());
}

// ───────────────────────────── socketcand (real time) ─────────────────────────────

fn test_cfg() -> Config {
    let mut cfg = Config::default();
    cfg.can.reconnect_min_ms = 20;
    cfg.can.reconnect_max_ms = 200;
    cfg
}

/// A sim-drive server on a runtime of its own; `stop()` shuts it down and waits.
struct Server {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<Result<(), DriveError>>>,
    port: u16,
}

impl Server {
    fn start(rt: &tokio::runtime::Runtime, cfg: &Config, port: u16) -> Server {
        let listener = rt
            .block_on(tokio::net::TcpListener::bind(("127.0.0.1", port)))
            .expect("bind");
        let port = listener.local_addr().unwrap().port();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = rt.spawn(socketcand_server::serve(valid(cfg), listener, async {
            let _ = rx.await;
        }));
        Server {
            stop: Some(tx),
            task: Some(task),
            port,
        }
    }

    fn stop(&mut self, rt: &tokio::runtime::Runtime) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(task) = self.task.take() {
            let r = rt
                .block_on(async { tokio::time::timeout(Duration::from_secs(5), task).await })
                .expect("server stops within 5 s")
                .expect("server task");
            r.expect("server result");
        }
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

fn socketcand_iface(port: u16, channel: &str) -> CanInterface {
    CanInterface::Socketcand {
        host: "127.0.0.1".into(),
        port,
        channel: channel.into(),
    }
}

/// A real-time control loop at the configured rate around a MotorBus.
struct RealLoop {
    mb: MotorBus,
    t0: Instant,
    period: Duration,
    targets: [f64; LEG_COUNT],
    streaming: bool,
}

impl RealLoop {
    fn now(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    fn cycle(&mut self) {
        let now = self.now();
        self.mb.poll(now);
        if self.streaming {
            // Sending while the link is down fails (counted); that is expected in outages.
            let _ = self.mb.send_positions(&self.targets, &[0.0; LEG_COUNT]);
        }
        std::thread::sleep(self.period);
    }

    fn until(&mut self, max_s: f64, what: &str, mut cond: impl FnMut(&RealLoop) -> bool) {
        let start = Instant::now();
        loop {
            self.cycle();
            if cond(self) {
                return;
            }
            assert!(
                start.elapsed().as_secs_f64() <= max_s,
                "{what}: not within {max_s} s (states {:?}, link {:?}, counters {:?})",
                (0..LEG_COUNT)
                    .map(|i| self.mb.feedback(i).axis_state)
                    .collect::<Vec<_>>(),
                self.mb.link_status(),
                self.mb.counters()
            );
        }
    }

    /// Every axis sent a heartbeat within the last `age_s`.
    fn all_heard(&self, age_s: f64) -> bool {
        let now = self.now();
        (0..LEG_COUNT).all(|i| {
            self.mb
                .feedback(i)
                .heartbeat_time_s
                .is_some_and(|t| now - t < age_s)
        })
    }
}

#[test]
fn socketcand_arm_move_disarm_against_sim_drive() {
    let rt = runtime();
    let cfg = test_cfg();
    let mut server = Server::start(&rt, &cfg, 0);
    let t = drive::open(&socketcand_iface(server.port, "can0"), &cfg.can, None)
        .expect("connect to sim-drive");
    assert!(t.is_connected());
    assert_eq!(
        t.name(),
        format!("socketcand://127.0.0.1:{}/can0", server.port)
    );
    let mut lp = RealLoop {
        mb: MotorBus::new(&valid(&cfg), t).unwrap(),
        t0: Instant::now(),
        period: Duration::from_secs_f64(1.0 / cfg.control.rate_hz),
        targets: [0.0; LEG_COUNT],
        streaming: false,
    };
    lp.until(3.0, "heartbeats and encoders of all six axes", |l| {
        l.all_heard(0.5) && (0..LEG_COUNT).all(|i| l.mb.feedback(i).encoder_time_s.is_some())
    });
    assert!(
        (0..LEG_COUNT).all(|i| lp.mb.feedback(i).axis_state == Some(AxisState::Idle)),
        "drives start idle"
    );
    lp.mb.setup().unwrap();
    lp.mb.arm().unwrap();
    for i in 0..LEG_COUNT {
        lp.targets[i] = lp.mb.feedback(i).pos_turns;
    }
    lp.streaming = true;
    lp.until(3.0, "all armed", |l| {
        (0..LEG_COUNT).all(|i| l.mb.feedback(i).is_armed())
    });

    // Move leg 4 by one motor turn; its encoder feedback must follow.
    let start = lp.mb.feedback(4).pos_turns;
    lp.targets[4] = start + 1.0;
    lp.until(3.0, "leg 4 reaches its target", |l| {
        (l.mb.feedback(4).pos_turns - (start + 1.0)).abs() < 0.02
    });
    for i in [0, 1, 2, 3, 5] {
        let d = lp.mb.feedback(i).pos_turns - lp.targets[i];
        assert!(d.abs() < 0.02, "leg {i} should hold, off by {d} turns");
    }

    lp.mb.disarm().unwrap();
    lp.streaming = false;
    lp.until(3.0, "all idle", |l| {
        (0..LEG_COUNT).all(|i| l.mb.feedback(i).axis_state == Some(AxisState::Idle))
    });
    let c = lp.mb.counters();
    assert_eq!(c.malformed, 0, "{c:?}");
    assert_eq!(c.unknown_ids, 0, "{c:?}");
    assert_eq!(c.send_errors, 0, "{c:?}");
    assert_eq!(c.reconnects, 0, "{c:?}");
    assert!(c.connected);
    drop(lp);
    server.stop(&rt);
}

#[test]
fn socketcand_client_recovers_from_a_server_restart_and_reports_the_outage() {
    let rt = runtime();
    let cfg = test_cfg();
    let mut server = Server::start(&rt, &cfg, 0);
    let port = server.port;
    let t = drive::open(&socketcand_iface(port, "can0"), &cfg.can, None).expect("connect");
    let mut lp = RealLoop {
        mb: MotorBus::new(&valid(&cfg), t).unwrap(),
        t0: Instant::now(),
        period: Duration::from_millis(5),
        targets: [0.0; LEG_COUNT],
        streaming: false,
    };
    lp.until(3.0, "heartbeats", |l| l.all_heard(0.5));
    assert_eq!(lp.mb.link_status().reconnects, 0);

    // The server goes away (task dropped, every client socket closed).
    server.stop(&rt);
    lp.until(3.0, "outage noticed", |l| !l.mb.link_status().connected);
    let down = lp.mb.link_status();
    assert!(down.last_error.is_some(), "{down:?}");
    assert_eq!(
        lp.mb.send_raw(&codec::encode(0, &Message::Estop)),
        Err(DriveError::Disconnected {
            name: format!("socketcand://127.0.0.1:{port}/can0")
        }),
        "sending during an outage fails at once (never blocks)"
    );
    lp.until(2.0, "axes reported offline", |l| {
        l.mb.freshness().map(|f| f.online()).iter().all(|o| !o)
    });

    // Let a few reconnect attempts fail, then restart on the same port.
    std::thread::sleep(Duration::from_millis(300));
    let mut server = Server::start(&rt, &cfg, port);
    assert_eq!(server.port, port);
    lp.until(5.0, "reconnected", |l| l.mb.link_status().connected);
    lp.until(3.0, "feedback again", |l| l.all_heard(0.2));
    let up = lp.mb.link_status();
    assert!(up.reconnects >= 1, "{up:?}");
    assert!(up.outages >= 1, "{up:?}");
    let c = lp.mb.counters();
    assert!(c.timeouts >= 6, "every axis went offline once: {c:?}");
    assert!(c.send_errors >= 1, "{c:?}");
    lp.until(1.0, "online again", |l| {
        l.mb.freshness().map(|f| f.online()).iter().all(|o| *o)
    });
    drop(lp);
    server.stop(&rt);
}

#[test]
fn socketcand_server_error_is_reported_clearly() {
    let rt = runtime();
    let cfg = test_cfg();
    let mut server = Server::start(&rt, &cfg, 0);
    match drive::open(&socketcand_iface(server.port, "can9"), &cfg.can, None) {
        Err(DriveError::ServerError { message, .. }) => {
            assert!(message.contains("can9"), "{message}");
            assert!(message.contains("< error"), "{message}");
        }
        Err(e) => panic!("expected the server's error, got {e}"),
        Ok(_) => panic!("can9 should be refused"),
    }
    server.stop(&rt);
    // Nobody listening: a clear connect error, quickly.
    let started = Instant::now();
    match drive::open(&socketcand_iface(server.port, "can0"), &cfg.can, None) {
        Err(DriveError::Socketcand { reason, .. }) => {
            assert!(reason.contains("cannot connect"), "{reason}")
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("connected to nothing"),
    }
    assert!(started.elapsed() < Duration::from_secs(3));
}

#[test]
fn socketcand_frames_from_one_client_reach_the_others_not_itself() {
    let rt = runtime();
    let cfg = test_cfg();
    let mut server = Server::start(&rt, &cfg, 0);
    let connect = || {
        let t = SocketcandTransport::start(SocketcandConfig::new(
            "127.0.0.1",
            server.port,
            "can0",
            &cfg.can,
        ))
        .unwrap();
        t.wait_connected(Duration::from_secs(3)).unwrap();
        t
    };
    let mut a = connect();
    let mut b = connect();
    // Let both settle into raw mode, then mark: node 40 is no drive, command 0x1F unused.
    std::thread::sleep(Duration::from_millis(200));
    let marker = CanFrame::from_raw(codec::can_id(40, 0x1F), &[0xC0, 0xFF, 0xEE]).unwrap();
    a.send(&marker).unwrap();
    let deadline = Instant::now() + Duration::from_secs(3);
    let (mut b_saw, mut b_frames) = (false, 0);
    while Instant::now() < deadline && !b_saw {
        while let Some(f) = b.recv().unwrap() {
            b_frames += 1;
            b_saw |= f == marker;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(b_saw, "b never saw a's frame ({b_frames} other frames)");
    // a hears the drives but not its own frame.
    std::thread::sleep(Duration::from_millis(100));
    let (mut a_frames, mut a_saw) = (0, false);
    while let Some(f) = a.recv().unwrap() {
        a_frames += 1;
        a_saw |= f == marker;
    }
    assert!(a_frames > 0);
    assert!(!a_saw, "a must not receive its own frame");
    drop((a, b));
    server.stop(&rt);
}

/// The whole controller over socketcand: the server goes away → a critical "CAN link … down"
/// event (with the reason) and the axes go offline as silent drives; it comes back → "up again",
/// and the returning axes are configured again (a warning event each). Real clock, bounded
/// waits.
#[test]
fn controller_reports_a_lost_and_restored_socketcand_link_as_events() {
    use hexd::control::api::{Severity, SystemState};
    use hexd::control::controller::Controller;
    let rt = runtime();
    let cfg = test_cfg();
    let mut server = Server::start(&rt, &cfg, 0);
    let port = server.port;
    let t = drive::open(&socketcand_iface(port, "can0"), &cfg.can, None).expect("connect");
    let mut c =
        Controller::new(&valid(&cfg), MotorBus::new(&valid(&cfg), t).unwrap()).expect("controller");
    let t0 = Instant::now();
    let run_until =
        |c: &mut Controller, max_s: f64, what: &str, done: &dyn Fn(&Controller) -> bool| {
            let deadline = Instant::now() + Duration::from_secs_f64(max_s);
            while !done(c) {
                assert!(
                    Instant::now() < deadline,
                    "timed out waiting for {what}: online {:?}, events {:?}",
                    c.snapshot()
                        .legs
                        .iter()
                        .map(|l| l.online)
                        .collect::<Vec<_>>(),
                    c.snapshot()
                        .events
                        .iter()
                        .map(|e| e.text.clone())
                        .collect::<Vec<_>>()
                );
                c.cycle(t0.elapsed().as_secs_f64(), &mut || None);
                std::thread::sleep(Duration::from_millis(5));
            }
        };
    let has = |c: &Controller, sev: Severity, text: &str| {
        c.snapshot()
            .events
            .iter()
            .any(|e| e.severity == sev && e.text.contains(text))
    };
    run_until(&mut c, 5.0, "standby", &|c| {
        c.snapshot().state == SystemState::Standby
    });

    server.stop(&rt);
    run_until(&mut c, 3.0, "link-down event", &|c| {
        has(c, Severity::Critical, "CAN link socketcand://")
    });
    let s = c.snapshot();
    assert!(!s.can.connected);
    assert!(s.can.last_error.is_some(), "{:?}", s.can);
    let down = s
        .events
        .iter()
        .find(|e| e.text.contains(" down: "))
        .expect("down event with its reason");
    assert!(
        down.text.len() > "CAN link  down: ".len() + 10,
        "{}",
        down.text
    );

    // Long enough for every axis to time out (a robot whose gateway restarts loses its drives'
    // feedback for as long): the axes count as gone, and come back through the re-set-up path.
    run_until(&mut c, 3.0, "axes offline", &|c| {
        c.snapshot().legs.iter().all(|l| !l.online)
    });
    let _server = Server::start(&rt, &cfg, port);
    run_until(&mut c, 5.0, "link-up event", &|c| {
        has(c, Severity::Info, "up again")
    });
    run_until(&mut c, 3.0, "axes back and configured", &|c| {
        has(c, Severity::Warning, "back on the bus after an outage")
            && c.snapshot().legs.iter().all(|l| l.online)
    });
    assert!(c.snapshot().can.connected);
}

/// CAN headroom: sim-drive serves one channel per bus the legs name (`< open can0 >`, `< open can1 >`)
/// and hexd reaches them on one socketcand connection each; every axis answers on its own bus,
/// a channel the robot does not have is refused with the list of those it has, and the
/// controller's snapshot reports both buses.
#[test]
fn socketcand_two_buses_against_sim_drive() {
    use hexd::control::api::SystemState;
    use hexd::control::controller::Controller;
    let rt = runtime();
    let mut cfg = test_cfg();
    for leg in &mut cfg.legs[3..] {
        leg.bus = Some("can1".into());
    }
    let mut server = Server::start(&rt, &cfg, 0);
    match drive::open(&socketcand_iface(server.port, "can2"), &cfg.can, None) {
        Err(DriveError::ServerError { message, .. }) => {
            assert!(message.contains("can0 can1"), "{message}");
        }
        Err(e) => panic!("expected the server's error, got {e}"),
        Ok(_) => panic!("can2 should be refused"),
    }
    cfg.can.interface = format!("socketcand://127.0.0.1:{}/can0", server.port);
    let transports = drive::open_buses(&cfg, None).expect("connect both buses");
    let names: Vec<String> = transports.iter().map(|(_, t)| t.name()).collect();
    assert_eq!(
        names,
        vec![
            format!("socketcand://127.0.0.1:{}/can0", server.port),
            format!("socketcand://127.0.0.1:{}/can1", server.port)
        ]
    );
    let mb = MotorBus::on_buses(&valid(&cfg), transports).expect("motor bus");
    let mut c = Controller::new(&valid(&cfg), mb).expect("controller");
    let t0 = Instant::now();
    let deadline = t0 + Duration::from_secs(5);
    while c.snapshot().state != SystemState::Standby {
        assert!(
            Instant::now() < deadline,
            "no standby: {:?}",
            c.snapshot().warnings
        );
        c.cycle(t0.elapsed().as_secs_f64(), &mut || None);
        std::thread::sleep(Duration::from_millis(5));
    }
    // Half a second more of polling: counters on both buses.
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        c.cycle(t0.elapsed().as_secs_f64(), &mut || None);
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = c.snapshot();
    assert!(s.legs.iter().all(|l| l.online), "{:?}", s.warnings);
    assert_eq!(s.can.buses.len(), 2);
    for (b, legs) in s.can.buses.iter().zip([[0usize, 1, 2], [3, 4, 5]]) {
        assert_eq!(b.legs, legs);
        assert!(b.connected, "{b:?}");
        assert!(b.frames_received > 100, "{b:?}");
        assert!(b.interface.ends_with(&b.bus), "{b:?}");
    }
    let per_bus = c.motor_bus().bus_counters();
    assert!(
        per_bus.iter().all(|b| b.counters.unknown_ids == 0),
        "no frame from another bus: {per_bus:?}"
    );
    drop(c);
    server.stop(&rt);
}
