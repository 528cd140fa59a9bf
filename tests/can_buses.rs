//! CAN headroom, in lockstep through the real MotorBus, codec and controller:
//! - what the loop reads stays fresh with Get_Torques (and heartbeat, temperature, bus voltage)
//!   at the slow rate;
//! - the robot on two buses (legs 3..6 on `can1`) at 400 Hz: each bus within the 60 % line,
//!   every frame on its own bus, the reactive stand as on one bus;
//! - a bus that goes down takes only its own legs offline, reported with the bus name.
//!
//! Every wait is bounded in simulated time.

use hexd::behavior::BehaviorKind::*;
use hexd::config::Config;
use hexd::control::api::{Command, Severity, SystemState};
use hexd::drive::codec::{self, Message};
use hexd::drive::motor_bus::Freshness;
use hexd::rig::LockstepRig;

/// The default robot with its right legs (3, 4, 5) on a second bus, at `rate_hz`.
fn two_buses(rate_hz: f64) -> Config {
    let mut cfg = Config::default();
    cfg.control.rate_hz = rate_hz;
    for leg in &mut cfg.legs[3..] {
        leg.bus = Some("can1".into());
    }
    cfg.validate().expect("valid two-bus config");
    cfg
}

fn standing(cfg: &Config) -> LockstepRig {
    let mut rig = LockstepRig::standby(cfg).expect("standby");
    rig.command(Command::Arm(true)).expect("arm");
    rig.command(Command::SetBehavior(Stand)).expect("stand");
    rig.run_for(cfg.stand.duration_s + 1.0);
    assert_eq!(
        rig.snapshot().state,
        SystemState::Active,
        "{:?}",
        rig.snapshot().faults
    );
    rig
}

fn has_event(rig: &LockstepRig, severity: Severity, needle: &str) -> bool {
    rig.snapshot()
        .events
        .iter()
        .any(|e| e.severity == severity && e.text.contains(needle))
}

/// The ages of what the supervisor and telemetry read, checked every cycle for 3 s of a
/// reactive stand: encoder and Iq within the stale limit (the loop's torques), heartbeat well
/// within the drive timeout, temperature, bus voltage and torques within one slow period plus a
/// cycle — nothing goes stale, and the snapshot takes its temperatures from the drives.
#[test]
fn nothing_the_loop_reads_goes_stale_with_the_slow_frames_at_the_slow_rate() {
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    rig.command(Command::SetBehavior(ReactiveStand))
        .expect("reactive stand");
    let slow_period_s = 1.0 / cfg.can.slow_feedback_rate_hz;
    let cycle_s = 1.0 / cfg.control.rate_hz;
    let mut worst = [0.0f64; 5]; // encoder, iq, heartbeat, temperature, torques
    for _ in 0..(3.0 / cycle_s) as usize {
        rig.step();
        let now = rig.time_s();
        let mb = rig.controller().motor_bus();
        for k in 0..6 {
            assert_eq!(mb.freshness()[k], Freshness::Fresh, "leg {k} at {now}");
            let fb = mb.feedback(k);
            let age = |t: Option<f64>| now - t.expect("heard at least once");
            let ages = [
                age(fb.encoder_time_s),
                age(fb.iq_time_s),
                age(fb.heartbeat_time_s),
                age(fb.temperature_time_s),
                age(fb.torque_time_s),
            ];
            assert!(ages[0] <= mb.stale_after_s(), "leg {k} encoder {}", ages[0]);
            assert!(ages[1] <= mb.stale_after_s(), "leg {k} Iq {}", ages[1]);
            assert!(
                ages[2] <= 0.5 * mb.drive_timeout_s(),
                "leg {k} heartbeat {}",
                ages[2]
            );
            for (what, a) in [("temperature", ages[3]), ("torques", ages[4])] {
                assert!(a <= slow_period_s + cycle_s + 1e-9, "leg {k} {what} {a}");
            }
            assert!(age(fb.bus_time_s) <= slow_period_s + cycle_s + 1e-9);
            for (w, a) in worst.iter_mut().zip(ages) {
                *w = w.max(a);
            }
        }
        let s = rig.snapshot();
        assert_eq!(s.state, SystemState::Active, "{:?}", s.faults);
        assert!(
            s.warnings.iter().all(|w| !w.contains("stale")),
            "{:?}",
            s.warnings
        );
    }
    assert!(rig.snapshot().legs.iter().all(|l| l.temp_source == "drive"));
    // Get_Torques really is at the slow rate now: its worst age is about a slow period, far
    // above the encoder's.
    assert!(worst[4] > 10.0 * worst[0], "{worst:?}");
    eprintln!(
        "worst ages s: encoder {:.4}, Iq {:.4}, heartbeat {:.4}, temperature {:.4}, torques {:.4}",
        worst[0], worst[1], worst[2], worst[3], worst[4]
    );
}

/// The frames one 1 s window of walking puts on each bus, by (node, message kind).
#[test]
fn the_robot_on_two_buses_at_400_hz_keeps_each_leg_on_its_own_bus() {
    let cfg = two_buses(400.0);
    let budgets = hexd::drive::budget::check_budget(&cfg).expect("fits");
    assert_eq!(budgets.len(), 2);
    for b in &budgets {
        assert!(b.load <= hexd::drive::budget::LOAD_WARN, "{b:?}");
    }
    let mut rig = standing(&cfg);
    let sniff0 = rig
        .can_buses()
        .get("can0")
        .expect("can0")
        .attach_with_capacity(100_000);
    let sniff1 = rig
        .can_buses()
        .get("can1")
        .expect("can1")
        .attach_with_capacity(100_000);
    rig.command(Command::SetBehavior(ReactiveStand))
        .expect("reactive stand");
    let e0 = rig.snapshot().power.copper_energy_j;
    rig.run_for(1.0);
    let mut f0 = Vec::new();
    let mut f1 = Vec::new();
    sniff0.drain_into(&mut f0);
    sniff1.drain_into(&mut f1);
    let nodes = |frames: &[hexd::drive::CanFrame]| {
        let mut n: Vec<u8> = frames
            .iter()
            .map(|f| codec::split_id(f.raw_id()).0)
            .collect();
        n.sort();
        n.dedup();
        n
    };
    assert_eq!(nodes(&f0), vec![0, 1, 2]);
    assert_eq!(nodes(&f1), vec![3, 4, 5]);
    // Set_Input_Pos at 400 Hz per axis on each bus.
    for (frames, bus) in [(&f0, "can0"), (&f1, "can1")] {
        let targets = frames
            .iter()
            .filter(|f| matches!(codec::decode(f), Ok((_, Message::SetInputPos { .. }))))
            .count();
        assert!(
            (1190..=1210).contains(&targets),
            "{bus}: {targets} targets in 1 s"
        );
        let torques = frames
            .iter()
            .filter(|f| matches!(codec::decode(f), Ok((_, Message::Torques { .. }))))
            .count();
        assert!(
            (27..=33).contains(&torques),
            "{bus}: {torques} Get_Torques in 1 s"
        );
    }
    let s = rig.snapshot();
    assert_eq!(s.state, SystemState::Active, "{:?}", s.faults);
    assert_eq!(s.can.buses.len(), 2);
    for (b, legs) in s.can.buses.iter().zip([[0, 1, 2], [3, 4, 5]]) {
        assert_eq!(b.legs, legs);
        assert!(b.connected);
        assert!(b.bus_load <= 0.6, "{b:?}");
        assert!(b.frames_received > 0 && b.frames_sent > 0, "{b:?}");
        for &k in &legs {
            assert_eq!(s.legs[k].bus, b.bus);
        }
    }
    assert_eq!(s.can.interface, "sim:can0, sim:can1");
    // The reactive stand works as on one bus: the copper loss of the last second is low.
    rig.run_for(2.0);
    let w = (rig.snapshot().power.copper_energy_j - e0) / 3.0;
    assert!(rig.snapshot().reactive.converged, "{w} W");
    assert!(w < 2.0, "{w} W");
}

/// can1 goes down under a standing robot: legs 3..6 are stale at once (held, a warning naming
/// the bus), the link event names the bus and its legs, and after the drive timeout they are
/// offline — a fault that names the bus — while legs 0..3 stay online and fresh, holding. The bus
/// comes back: "up again", the legs return, a disarm clears the fault.
#[test]
fn a_bus_that_goes_down_takes_only_its_own_legs_offline() {
    let cfg = two_buses(200.0);
    let mut rig = standing(&cfg);
    let can1 = rig.can_buses().get("can1").expect("can1").clone();
    can1.set_down(true);
    rig.step();
    rig.step();
    let s = rig.snapshot();
    let mb = rig.controller().motor_bus();
    for k in 0..3 {
        assert_eq!(mb.freshness()[k], Freshness::Fresh, "leg {k}");
    }
    for k in 3..6 {
        assert_eq!(mb.freshness()[k], Freshness::Stale, "leg {k}");
        assert!(
            s.warnings
                .iter()
                .any(|w| w.contains(&format!("leg {k}")) && w.contains("CAN bus can1 down")),
            "{:?}",
            s.warnings
        );
    }
    assert!(
        has_event(
            &rig,
            Severity::Critical,
            "CAN link sim:can1 (bus can1: legs 3 right_front, 4 right_middle, 5 right_rear) down: "
        ),
        "{:?}",
        s.events.iter().map(|e| &e.text).collect::<Vec<_>>()
    );
    assert!(!s.can.buses[1].connected && s.can.buses[0].connected);
    assert!(!s.can.connected);
    assert_eq!(s.state, SystemState::Active, "stale is not yet a fault");

    // Past the drive timeout (+ two cycles): offline, a fault naming the bus; the others hold.
    let held = rig.snapshot().legs[0].angle_rad;
    rig.run_for(cfg.can.drive_timeout_ms as f64 / 1000.0 + 0.02);
    let s = rig.snapshot();
    assert_eq!(s.state, SystemState::Fault);
    for k in 3..6 {
        assert!(!s.legs[k].online, "leg {k}");
        assert!(
            s.faults.iter().any(
                |f| f.contains(&format!("leg {k}")) && f.contains("offline: CAN bus can1 down")
            ),
            "{:?}",
            s.faults
        );
    }
    for k in 0..3 {
        assert!(s.legs[k].online, "leg {k}");
        assert!(!s.faults.iter().any(|f| f.contains(&format!("leg {k}"))));
    }
    rig.run_for(0.5);
    let s = rig.snapshot();
    assert!(s.legs[..3].iter().all(|l| l.online));
    assert!(
        (s.legs[0].angle_rad - held).abs() < 0.02,
        "leg 0 held: {} → {}",
        held,
        s.legs[0].angle_rad
    );

    can1.set_down(false);
    assert!(rig.run_until(
        |r| has_event(r, Severity::Info, "CAN link sim:can1 (bus can1: legs 3 right_front, 4 right_middle, 5 right_rear) up again")
            && r.snapshot().legs.iter().all(|l| l.online),
        2.0
    ));
    rig.command(Command::Arm(false)).expect("disarm");
    assert!(rig.run_until(|r| r.snapshot().state == SystemState::Standby, 1.0));
}

/// The shipped two-bus example is the default robot split by side at 400 Hz, and fits.
#[test]
fn the_shipped_two_bus_config_splits_the_sides_and_fits_under_the_warning_line() {
    let cfg = Config::from_toml_str(include_str!("../config/xrhex-two-buses.toml")).expect("valid");
    assert_eq!(cfg, two_buses(400.0));
    for b in hexd::drive::budget::check_budget(&cfg).expect("fits") {
        assert!((b.load - 0.51336).abs() < 1e-9, "{b:?}");
    }
}
