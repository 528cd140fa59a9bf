use super::*;

/// A test's config, validated as every constructor requires.
fn valid(cfg: &Config) -> ValidConfig {
    ValidConfig::new(cfg.clone()).expect("valid test config")
}
use hexd_drive::drive::codec::{AxisState, axis_error, cmd};

/// A minimal host on the bus: sends commands, collects decoded feedback.
struct Host {
    port: LoopbackPort,
    log: Vec<(u8, Message)>,
}

impl Host {
    fn new(bus: &LoopbackBus) -> Host {
        Host {
            port: bus.attach(),
            log: Vec::new(),
        }
    }
    fn send(&self, node: u8, m: Message) {
        self.port.send(codec::encode(node, &m));
    }
    fn collect(&mut self) {
        let mut v = Vec::new();
        self.port.drain_into(&mut v);
        for f in v {
            if let Ok(x) = codec::decode(&f) {
                self.log.push(x);
            }
        }
    }
    fn last_heartbeat(&self, node: u8) -> Option<(u32, u8)> {
        self.log.iter().rev().find_map(|(n, m)| match m {
            Message::Heartbeat {
                axis_error,
                axis_state,
                ..
            } if *n == node => Some((*axis_error, *axis_state)),
            _ => None,
        })
    }
    fn count(&self, node: u8, cmd_id: u8) -> usize {
        self.log
            .iter()
            .filter(|(n, m)| *n == node && m.cmd_id() == cmd_id)
            .count()
    }
    fn hold(&self, robot: &SimRobot) {
        for a in robot.axes() {
            self.send(
                a.node_id(),
                Message::SetInputPos {
                    input_pos_turns: a.encoder_pos_turns() as f32,
                    vel_ff_turns_s: 0.0,
                    torque_ff_nm: 0.0,
                },
            );
        }
    }
}

fn setup(cfg: &Config) -> (LoopbackBus, SimRobot, Host) {
    let bus = LoopbackBus::new();
    let robot = SimRobot::new(&valid(cfg), &bus).unwrap();
    let host = Host::new(&bus);
    (bus, robot, host)
}

/// `sim.plant_variation.feedback_delay_cycles` holds every feedback frame that long, in
/// order; nothing is lost.
#[test]
fn feedback_delay_holds_frames_in_order() {
    let first_encoder_s = |delay: u32| {
        let mut cfg = Config::default();
        cfg.sim.plant = hexd_core::config::PlantKind::QuasiStatic;
        cfg.sim.plant_variation.feedback_delay_cycles = delay;
        let bus = LoopbackBus::new();
        let mut r = SimRobot::new(&valid(&cfg), &bus).unwrap();
        let mut h = Host::new(&bus);
        let mut count = 0;
        for k in 1..=200 {
            r.step(0.001);
            h.collect();
            let n = h
                .log
                .iter()
                .filter(|(_, m)| matches!(m, Message::EncoderEstimates { .. }))
                .count();
            if n > 0 && count == 0 {
                count = k;
            }
        }
        (count, r.stats().tx_frames)
    };
    let (t0, n0) = first_encoder_s(0);
    let (t2, n2) = first_encoder_s(2);
    // Two 5 ms control cycles later, the same number of frames sent.
    assert_eq!(t2, t0 + 10, "{t0} ms vs {t2} ms");
    assert_eq!(n0, n2);
}

/// The campaign's bus faults: duplication sends every chosen frame twice; reordering
/// delivers an encoder estimate after a newer one; the delay fault holds frames in order.
#[test]
fn duplicated_reordered_and_delayed_frames() {
    let run = |dup: f64, reorder: f64, delay_s: f64| {
        let mut cfg = Config::default();
        cfg.sim.plant = hexd_core::config::PlantKind::QuasiStatic;
        let bus = LoopbackBus::new();
        let mut r = SimRobot::new(&valid(&cfg), &bus).unwrap();
        r.faults().set_duplicate_fraction(dup);
        r.faults().set_reorder_fraction(reorder);
        r.faults().set_extra_delay_s(delay_s);
        let mut h = Host::new(&bus);
        let mut first = None;
        for k in 1..=200 {
            r.step(0.001);
            h.collect();
            if first.is_none() && !h.log.is_empty() {
                first = Some(k);
            }
        }
        (first, h.log.len(), r.stats().clone())
    };
    let (first0, n0, s0) = run(0.0, 0.0, 0.0);
    let (_, n_dup, s_dup) = run(1.0, 0.0, 0.0);
    assert_eq!(s_dup.tx_duplicated, s0.tx_frames);
    assert_eq!(n_dup, 2 * n0);
    let (_, n_re, s_re) = run(0.0, 0.5, 0.0);
    assert!(s_re.tx_reordered > n0 as u64 / 4, "{}", s_re.tx_reordered);
    // Held back, not lost: at most the last step's held frames are still in flight.
    assert!(n_re + 40 >= n0 && n_re <= n0, "{n_re} vs {n0}");
    let (first_d, _, _) = run(0.0, 0.0, 0.02);
    assert_eq!(first_d.unwrap(), first0.unwrap() + 20);
}

/// A robot the simulator cannot build is not a [`ValidConfig`]: the checks it once made
/// itself are made once, where the config enters.
#[test]
fn configs_the_simulator_cannot_build_are_not_valid() {
    let refused = |edit: fn(&mut Config), key: &str| {
        let mut c = Config::default();
        edit(&mut c);
        let e = ValidConfig::new(c).expect_err(key);
        assert!(
            e.issues().iter().any(|i| i.path.starts_with(key)),
            "{key}: {e}"
        );
    };
    refused(|c| drop(c.legs.pop()), "legs");
    refused(|c| c.sim.terrain = "moon".into(), "sim.terrain");
    refused(|c| c.legs[1].node_id = 0, "legs[1].node_id");
    refused(|c| c.sim.plant_rate_hz = f64::NAN, "sim.plant_rate_hz");
    refused(|c| c.sim.drive_substeps = 0, "sim.drive_substeps");
}

#[test]
fn cyclic_feedback_rates_and_arming() {
    let cfg = Config::default();
    let (_bus, mut robot, mut host) = setup(&cfg);
    robot.step(1.0);
    host.collect();
    for n in 0..6u8 {
        // 10 Hz slow messages (Get_Torques among them: the loop takes torque from Iq),
        // 200 Hz fast ones (what the loop reads every cycle), over one second.
        assert_eq!(host.count(n, cmd::HEARTBEAT), 10, "node {n}");
        assert_eq!(host.count(n, cmd::GET_TEMPERATURE), 10);
        assert_eq!(host.count(n, cmd::GET_BUS_VOLTAGE_CURRENT), 10);
        assert_eq!(host.count(n, cmd::GET_TORQUES), 10);
        assert_eq!(host.count(n, cmd::GET_ENCODER_ESTIMATES), 200);
        assert_eq!(host.count(n, cmd::GET_IQ), 200);
        assert_eq!(host.count(n, cmd::GET_ERROR), 0);
        assert_eq!(host.last_heartbeat(n), Some((0, 1)), "starts IDLE");
    }
    host.send(2, Message::SetAxisState { requested_state: 8 });
    host.hold(&robot);
    robot.step(0.2);
    host.collect();
    assert_eq!(host.last_heartbeat(2), Some((0, 8)));
    assert_eq!(host.last_heartbeat(1), Some((0, 1)));
    assert_eq!(robot.axis(2).state(), AxisState::ClosedLoopControl);
    // Staggered: in the first 10 ms the nodes' first heartbeats are spread out, not all in
    // one plant step.
    let bus = LoopbackBus::new();
    let mut r = SimRobot::new(&valid(&cfg), &bus).unwrap();
    let mut h = Host::new(&bus);
    let mut first = Vec::new();
    for k in 0..100 {
        r.step(1e-3);
        h.collect();
        for n in 0..6u8 {
            if h.count(n, cmd::HEARTBEAT) == 1 && !first.iter().any(|(m, _)| *m == n) {
                first.push((n, k));
            }
        }
    }
    let steps: std::collections::BTreeSet<_> = first.iter().map(|(_, k)| *k).collect();
    assert_eq!(first.len(), 6);
    assert_eq!(steps.len(), 6, "{first:?}");
}

#[test]
fn watchdog_estop_and_clear_errors_on_the_wire() {
    let cfg = Config::default();
    let (_bus, mut robot, mut host) = setup(&cfg);
    host.send(0, Message::SetAxisState { requested_state: 8 });
    host.send(1, Message::SetAxisState { requested_state: 8 });
    robot.step(0.3);
    // Only axis 1 gets inputs from now on.
    for _ in 0..50 {
        host.send(
            1,
            Message::SetInputPos {
                input_pos_turns: robot.axis(1).encoder_pos_turns() as f32,
                vel_ff_turns_s: 0.0,
                torque_ff_nm: 0.0,
            },
        );
        robot.step(0.01);
    }
    host.collect();
    assert_eq!(robot.axis(0).state(), AxisState::Idle);
    assert_eq!(robot.axis(1).state(), AxisState::ClosedLoopControl);
    let wd = axis_error::WATCHDOG_TIMER_EXPIRED;
    assert_eq!(host.last_heartbeat(0), Some((wd, 1)));
    assert!(host.log.iter().any(|(n, m)| *n == 0
        && *m
            == Message::GetError {
                active_errors: wd,
                disarm_reason: wd
            }));
    assert_eq!(host.count(0, cmd::GET_ERROR), 1, "reported once, on change");
    host.send(1, Message::Estop);
    robot.step(0.2);
    host.collect();
    assert_eq!(
        host.last_heartbeat(1),
        Some((axis_error::ESTOP_REQUESTED, 1))
    );
    host.send(0, Message::ClearErrors { identify: 0 });
    host.send(1, Message::ClearErrors { identify: 0 });
    robot.step(0.2);
    host.collect();
    assert_eq!(host.last_heartbeat(0), Some((0, 1)));
    assert_eq!(host.last_heartbeat(1), Some((0, 1)));
    assert_eq!(robot.axis(1).active_errors(), 0);
}

#[test]
fn offline_axis_is_silent_and_deaf() {
    let cfg = Config::default();
    let (_bus, mut robot, mut host) = setup(&cfg);
    robot.faults().set_offline(4, true);
    host.send(4, Message::SetAxisState { requested_state: 8 });
    robot.step(1.0);
    host.collect();
    assert_eq!(host.log.iter().filter(|(n, _)| *n == 4).count(), 0);
    assert_eq!(host.count(3, cmd::HEARTBEAT), 10);
    assert_eq!(robot.axis(4).state(), AxisState::Idle);
    assert_eq!(robot.stats().rx_offline, 1);
    robot.faults().set_offline(4, false);
    robot.step(0.5);
    host.collect();
    assert_eq!(host.count(4, cmd::HEARTBEAT), 5);
}

#[test]
fn frame_drop_fraction_is_close_to_requested() {
    let cfg = Config::default();
    let (_bus, mut robot, mut host) = setup(&cfg);
    robot.faults().set_drop_fraction(0.25);
    for _ in 0..40 {
        robot.step(0.1);
        host.collect();
    }
    assert_eq!(host.port.overflow_drops(), 0);
    let s = robot.stats();
    let offered = s.tx_frames + s.tx_dropped;
    // 6 nodes × (2·200 + 4·10) frames/s × 4 s.
    assert_eq!(offered, 6 * 440 * 4);
    let frac = s.tx_dropped as f64 / offered as f64;
    // σ = sqrt(0.25·0.75/10560) ≈ 0.0042; allow ~5σ.
    assert!((frac - 0.25).abs() < 0.021, "{frac}");
    assert_eq!(host.log.len() as u64, s.tx_frames);
    // Incoming frames are dropped too.
    for _ in 0..1000 {
        host.send(
            0,
            Message::SetInputTorque {
                input_torque_nm: 0.0,
            },
        );
    }
    robot.step(0.001);
    let s = robot.stats();
    let f = s.rx_dropped as f64 / 1000.0;
    assert!((f - 0.25).abs() < 0.07, "{f}");
}

#[test]
fn malformed_and_foreign_frames_are_counted_not_fatal() {
    let cfg = Config::default();
    let (_bus, mut robot, host) = setup(&cfg);
    let bad_len = CanFrame::from_raw(codec::can_id(0, cmd::SET_INPUT_POS), &[1, 2]).unwrap();
    let unknown = CanFrame::from_raw(codec::can_id(0, 0x1F), &[]).unwrap();
    let other = codec::encode(40, &Message::Estop);
    let nan = codec::encode(
        1,
        &Message::SetLimits {
            velocity_limit_turns_s: f32::NAN,
            current_limit_a: 1.0,
        },
    );
    for f in [bad_len, unknown, other, nan] {
        host.port.send(f);
    }
    robot.step(0.01);
    let s = robot.stats();
    assert_eq!(s.rx_frames, 4);
    assert_eq!(s.rx_malformed, 2);
    assert_eq!(s.rx_other_node, 1);
    assert_eq!(s.rx_rejected, 1);
    assert_eq!(robot.axis(1).settings().vel_limit_turns_s, 2.0);
}

#[test]
fn reboot_is_silent_then_back_to_defaults() {
    let cfg = Config::default();
    let (_bus, mut robot, mut host) = setup(&cfg);
    host.send(
        5,
        Message::SetLimits {
            velocity_limit_turns_s: 50.0,
            current_limit_a: 8.0,
        },
    );
    host.send(5, Message::Reboot { action: 0 });
    robot.step(0.4);
    host.collect();
    assert_eq!(host.log.iter().filter(|(n, _)| *n == 5).count(), 0);
    robot.step(0.6);
    host.collect();
    assert!(host.count(5, cmd::HEARTBEAT) >= 4);
    assert_eq!(robot.axis(5).settings().vel_limit_turns_s, 2.0);
}

#[test]
fn iq_bias_and_spike_show_in_feedback() {
    let mut cfg = Config::default();
    cfg.sim.iq_noise_a = 0.0;
    let (_bus, mut robot, mut host) = setup(&cfg);
    robot.faults().set_iq_bias(0, 0.5);
    robot.faults().spike_iq(1, 3.0, 0.05);
    robot.step(0.02);
    host.collect();
    let iq_of = |h: &Host, node: u8| {
        h.log.iter().rev().find_map(|(n, m)| match m {
            Message::Iq { measured_a, .. } if *n == node => Some(*measured_a),
            _ => None,
        })
    };
    assert_eq!(iq_of(&host, 0), Some(0.5));
    assert_eq!(iq_of(&host, 1), Some(3.0));
    assert_eq!(
        robot.axis(1).iq_a(),
        0.0,
        "a measurement fault, not a real current"
    );
    robot.step(0.1);
    host.log.clear();
    host.collect();
    assert_eq!(iq_of(&host, 1), Some(0.0));
}

/// Stand up like a host would (configure, arm, ramp, hold) and return the robot.
fn stand(cfg: &Config, robot: &mut SimRobot, host: &mut Host, seconds: f64) {
    let d = &cfg.drive;
    for l in &cfg.legs {
        host.send(
            l.node_id,
            Message::SetLimits {
                velocity_limit_turns_s: d.vel_limit_turns_s as f32,
                current_limit_a: d.current_limit_a as f32,
            },
        );
        host.send(
            l.node_id,
            Message::SetVelGains {
                vel_gain: d.vel_gain as f32,
                vel_integrator_gain: d.vel_integrator_gain as f32,
            },
        );
        host.send(l.node_id, Message::SetAxisState { requested_state: 8 });
    }
    let n = (seconds * 200.0) as usize;
    for k in 0..n {
        let s = (k as f64 / 200.0 / cfg.stand.duration_s).min(1.0);
        let angle = cfg.sit.angle_rad + s * (cfg.stand.angle_rad - cfg.sit.angle_rad);
        for l in &cfg.legs {
            host.send(
                l.node_id,
                Message::SetInputPos {
                    input_pos_turns: leg_rad_to_motor_turns(
                        angle,
                        l.direction,
                        cfg.motor.gear_ratio,
                    ) as f32,
                    vel_ff_turns_s: 0.0,
                    torque_ff_nm: 0.0,
                },
            );
        }
        robot.step(0.005);
        host.collect();
    }
}

#[test]
fn stands_up_and_copper_loss_is_sum_iq_squared_r() {
    // The default plant rate and the cheaper one the benchmark also reports.
    for (rate, sub) in [(1000.0, 4), (500.0, 8)] {
        let mut cfg = Config::default();
        cfg.sim.plant_rate_hz = rate;
        cfg.sim.drive_substeps = sub;
        stand_and_check_copper_loss(&cfg);
    }
}

fn stand_and_check_copper_loss(cfg: &Config) {
    let cfg = cfg.clone();
    let (_bus, mut robot, mut host) = setup(&cfg);
    stand(&cfg, &mut robot, &mut host, cfg.stand.duration_s + 2.0);
    for a in robot.axes() {
        assert_eq!(a.state(), AxisState::ClosedLoopControl, "leg {}", a.leg());
        // The leg sits where the encoder's wrong zero puts it: θ = target − homing error.
        let expect = cfg.stand.angle_rad - a.homing_error_rad();
        assert!(
            (a.true_angle_rad() - expect).abs() < 0.01,
            "leg {}: {} vs {}",
            a.leg(),
            a.true_angle_rad(),
            expect
        );
    }
    let st = robot.plant().state();
    assert!(st.body_up && st.converged, "{st:?}");
    // The motors carry the legs' loads: Σ|τ| clearly non-zero, and the motor torque
    // balances the ground's.
    for (a, l) in robot.axes().iter().zip(robot.hip_loads()) {
        assert!((a.leg_torque_nm() + l.torque_nm).abs() < 0.05 + 0.02 * l.torque_nm.abs());
    }
    // Copper loss: one more plant step at steady state, then compare with Σ Iq²R.
    robot.step(robot.plant_dt_s());
    let sum: f64 = robot.axes().iter().map(|a| a.iq_a().powi(2) * 3.38).sum();
    let cl = robot.copper_loss_w();
    assert!(sum > 0.01, "{sum}");
    assert!((cl - sum).abs() < 1e-3 * sum, "{cl} vs {sum}");
    // Bus current: electrical power (copper + mechanical ≈ 0 at rest) + overhead, over V.
    let i_bus = robot.bus_current_a();
    let expect = (cl + 6.0 * super::super::motor::DRIVE_OVERHEAD_W) / 24.0;
    assert!(
        (i_bus - expect).abs() < 0.01 * expect,
        "{i_bus} vs {expect}"
    );
}

#[test]
fn injected_errors_heat_and_pushes_take_effect() {
    let cfg = Config::default();
    let (_bus, mut robot, mut host) = setup(&cfg);
    stand(&cfg, &mut robot, &mut host, cfg.stand.duration_s + 1.0);
    let before = robot.plant().state().body_position_m;
    robot.faults().raise_axis_error(0, axis_error::DRV_FAULT);
    robot.faults().heat_motor(1, 150.0);
    // 120 N sideways for 0.3 s: more than μ·m·g = 0.8·9·9.81 ≈ 71 N, so the toes slide.
    robot
        .faults()
        .push_body(nalgebra::Vector3::new(0.0, 120.0, 0.0), 0.3);
    stand(&cfg, &mut robot, &mut host, 0.5);
    assert_eq!(robot.axis(0).state(), AxisState::Idle);
    assert_eq!(host.last_heartbeat(0), Some((axis_error::DRV_FAULT, 1)));
    assert_eq!(robot.axis(1).state(), AxisState::Idle);
    assert_ne!(
        robot.axis(1).active_errors() & axis_error::MOTOR_OVER_TEMP,
        0
    );
    let after = robot.plant().state().body_position_m;
    assert!(
        (after.y - before.y).abs() > 0.005,
        "pushed body moved {} m",
        after.y - before.y
    );
    // Friction reaches the plant too: nearly frictionless ground lets a small push slide.
    robot.faults().set_friction(0.05);
    let before = robot.plant().state().body_position_m;
    robot
        .faults()
        .push_body(nalgebra::Vector3::new(30.0, 0.0, 0.0), 0.3);
    stand(&cfg, &mut robot, &mut host, 0.5);
    let after = robot.plant().state().body_position_m;
    assert!((after.x - before.x).abs() > 0.005, "{}", after.x - before.x);
}

#[test]
fn same_seed_same_frames_same_states() {
    let cfg = Config::default();
    let run = || {
        let (_bus, mut robot, mut host) = setup(&cfg);
        stand(&cfg, &mut robot, &mut host, 2.0);
        robot.faults().set_drop_fraction(0.1);
        robot.faults().spike_iq(2, 1.0, 0.1);
        stand(&cfg, &mut robot, &mut host, 0.5);
        let frames: Vec<(u8, Message)> = host.log.clone();
        let states: Vec<(u64, u64, u64)> = robot
            .axes()
            .iter()
            .map(|a| {
                (
                    a.true_angle_rad().to_bits(),
                    a.iq_a().to_bits(),
                    a.winding_temp_c().to_bits(),
                )
            })
            .collect();
        (frames, states, robot.stats().clone())
    };
    let (f1, s1, st1) = run();
    let (f2, s2, st2) = run();
    assert!(f1.len() > 5_000, "{}", f1.len());
    assert_eq!(f1.len(), f2.len());
    // Bitwise: compare the re-encoded frames, not f32 PartialEq.
    for (a, b) in f1.iter().zip(&f2) {
        assert_eq!(codec::encode(a.0, &a.1), codec::encode(b.0, &b.1));
    }
    assert_eq!(s1, s2);
    assert_eq!(st1, st2);
    // A different seed gives a different trace (the seed is really used).
    let mut other = cfg.clone();
    other.sim.seed = 2;
    let (_bus, mut robot, mut host) = setup(&other);
    stand(&other, &mut robot, &mut host, 2.0);
    assert_ne!(robot.axis(0).true_angle_rad().to_bits(), s1[0].0);
}
