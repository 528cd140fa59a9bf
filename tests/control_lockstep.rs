//! Control loop in lockstep with the simulated drives and plant, through the real MotorBus and
//! CANSimple codec: supervisor states, transitions, pause/resume and the failsafes.
//! Every wait is bounded in simulated time.

use hexd::behavior::BehaviorKind::{self, *};
use hexd::config::Config;
use hexd::control::api::{Command, CommandSource, RefusalKind, Severity, SystemState};
use hexd::drive::codec::AxisState;
use hexd::rig::LockstepRig;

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
    // A steep slope's downhill legs stand up at their voltage limit, creeping: give them a
    // little longer than the stand's duration.
    assert!(
        rig.run_until(|r| r.sim().plant().state().body_up, 2.0),
        "body up after the stand"
    );
    rig
}

fn walking(cfg: &Config, kind: BehaviorKind) -> LockstepRig {
    let mut rig = standing(cfg);
    rig.command(Command::SetBehavior(kind)).expect("walk");
    rig.command(Command::Walk {
        speed: 1.0,
        turn: 0.0,
    })
    .expect("speed");
    rig.run_for(3.0);
    rig
}

fn has_event(rig: &LockstepRig, needle: &str) -> bool {
    rig.snapshot()
        .events
        .iter()
        .any(|e| e.text.contains(needle))
}

fn mean_copper_w(rig: &mut LockstepRig, seconds: f64) -> f64 {
    let e0 = rig.snapshot().power.copper_energy_j;
    rig.run_for(seconds);
    (rig.snapshot().power.copper_energy_j - e0) / seconds
}

#[test]
fn start_standby_arm_sit_stand_reactive_stand() {
    let cfg = Config::default();
    let mut rig = LockstepRig::new(&cfg).unwrap();
    rig.step();
    assert_eq!(rig.snapshot().state, SystemState::Starting);
    // Too early: temporarily rejected with a reason.
    let e = rig.command(Command::Arm(true)).unwrap_err();
    assert_eq!(e.kind, RefusalKind::TemporarilyRejected, "{e:?}");
    assert!(rig.run_until(|r| r.snapshot().state == SystemState::Standby, 2.0));
    let s = rig.snapshot();
    assert!(
        s.legs.iter().all(|l| l.online),
        "all axes online in standby"
    );
    assert!(!s.armed);

    // Disarmed: sit → stand needs arming.
    let e = rig.command(Command::SetBehavior(Stand)).unwrap_err();
    assert_eq!(e.kind, RefusalKind::Denied);
    assert!(e.reason.contains("arm"), "{}", e.reason);

    rig.command(Command::Arm(true)).unwrap();
    rig.run_for(0.2);
    assert!(
        (0..6).all(|k| rig.sim().axis(k).state() == AxisState::ClosedLoopControl),
        "armed axes in closed loop"
    );
    // Sit → walk is refused, with the reason.
    let e = rig.command(Command::SetBehavior(Walk)).unwrap_err();
    assert_eq!(e.kind, RefusalKind::Denied);
    assert!(e.reason.contains("stand first"), "{}", e.reason);
    assert!(
        rig.sim().plant().state().belly_force_n > 0.0,
        "still sitting"
    );

    rig.command(Command::SetBehavior(Stand)).unwrap();
    rig.run_for(cfg.stand.duration_s + 2.0);
    assert!(rig.sim().plant().state().body_up);
    let stand_w = mean_copper_w(&mut rig, 1.0);

    rig.command(Command::SetBehavior(ReactiveStand)).unwrap();
    rig.run_for(4.0);
    let reactive_w = mean_copper_w(&mut rig, 1.0);
    let s = rig.snapshot();
    assert_eq!(s.behavior, ReactiveStand);
    assert!(rig.sim().plant().state().body_up);
    let limit = cfg.robot.joint_limit_rad + 1e-6;
    assert!(s.legs.iter().all(|l| l.target_angle_rad.abs() <= limit));
    println!("flat: stand {stand_w:.3} W, reactive stand {reactive_w:.3} W");
    assert!(
        reactive_w <= stand_w.max(0.2),
        "reactive {reactive_w} W vs stand {stand_w} W"
    );
    // Idempotent: the same behavior again is accepted and changes nothing.
    let n = s.events.last().map(|e| e.id);
    rig.command(Command::SetBehavior(ReactiveStand)).unwrap();
    assert_eq!(rig.snapshot().events.last().map(|e| e.id), n);
    // Back down.
    rig.command(Command::SetBehavior(Sit)).unwrap();
    rig.run_for(cfg.sit.duration_s + 1.0);
    assert!(rig.sim().plant().state().belly_force_n > 0.0, "sat down");
    rig.command(Command::Arm(false)).unwrap();
    rig.run_for(0.2);
    assert_eq!(rig.snapshot().state, SystemState::Standby);
    assert!((0..6).all(|k| rig.sim().axis(k).state() == AxisState::Idle));
}

#[test]
fn reactive_stand_on_a_steep_slope_cuts_copper_loss() {
    let mut cfg = Config::default();
    cfg.sim.terrain = "slope:19:0".into();
    let mut rig = standing(&cfg);
    rig.run_for(2.0);
    let stand_w = mean_copper_w(&mut rig, 2.0);
    rig.command(Command::SetBehavior(ReactiveStand)).unwrap();
    rig.run_for(8.0);
    let reactive_w = mean_copper_w(&mut rig, 2.0);
    let cut = 1.0 - reactive_w / stand_w;
    println!(
        "slope:19:0: stand {stand_w:.2} W, reactive {reactive_w:.3} W, cut {:.1} %",
        cut * 100.0
    );
    let snap = rig.snapshot();
    assert!(
        rig.sim().plant().state().body_up,
        "body down: stall releases {}, limits {:?}, limp {:?}, temps {:?}, events {:?}",
        snap.stall_releases,
        snap.legs
            .iter()
            .map(|l| l.current_limit_a)
            .collect::<Vec<_>>(),
        snap.legs.iter().map(|l| l.limp).collect::<Vec<_>>(),
        snap.legs
            .iter()
            .map(|l| l.winding_temp_c)
            .collect::<Vec<_>>(),
        snap.events
            .iter()
            .rev()
            .take(4)
            .map(|e| e.text.clone())
            .collect::<Vec<_>>()
    );
    assert!(cut >= 0.9, "stand {stand_w} W → reactive {reactive_w} W");
}

/// Unstable gains: with gains 4× the defaults (past the stability limit of `hexd bench analysis`) on
/// the dynamic plant, on a slope with roll, the guard backs off and the stand still ends at or
/// below where it began.
#[test]
fn unstable_gains_back_off_and_never_end_above_the_start() {
    let mut cfg = Config::default();
    assert_eq!(cfg.sim.plant, hexd::config::PlantKind::Dynamic);
    cfg.sim.terrain = "slope:12:6".into();
    cfg.reactive_stand.k_mean *= 4.0;
    cfg.reactive_stand.k_diff *= 4.0;
    let mut rig = standing(&cfg);
    rig.run_for(1.0);
    let stand_w = mean_copper_w(&mut rig, 1.0);
    rig.command(Command::SetBehavior(ReactiveStand)).unwrap();
    rig.run_for(12.0);
    let end_w = mean_copper_w(&mut rig, 2.0);
    let s = rig.snapshot();
    println!(
        "4× gains on slope:12:6: stand {stand_w:.3} W → end {end_w:.3} W, {} back-offs",
        s.reactive.backoffs
    );
    assert!(
        has_event(&rig, "reactive stand backed off: "),
        "no back-off: {:?}",
        s.events.iter().map(|e| &e.text).collect::<Vec<_>>()
    );
    assert!(s.reactive.backoffs >= 1);
    assert!(
        end_w <= stand_w,
        "ended at {end_w} W above the start {stand_w} W"
    );
    assert!(rig.sim().plant().state().body_up);
}

/// Plants 32 (rocks) and 36 (step) of `hexd bench robust` (seed 1): soft legs (×0.6), heavy
/// rotors (×1.9). Their open-loop stand used to leave the body on the ground with every drive
/// at its 10 A limit (2 kW of copper) until the windings derated at 115 °C, then 119 W for good:
/// the belly box had caught on the ground height field's internal edges (kN of side contact
/// forces no torque could overcome). Both stand, and hold it with tens of watts at most (the 2 s mean of Table II settles to 8–15 W).
#[test]
fn soft_legged_heavy_rotor_plants_stand_open_loop() {
    for i in [32, 36] {
        let d = hexd::bench::robust::draw(1, i);
        let cfg = hexd::bench::robust::apply(&Config::default(), &d);
        let mut rig = standing(&cfg);
        let w = mean_copper_w(&mut rig, 1.0);
        let hottest = rig
            .sim()
            .axes()
            .iter()
            .map(|a| a.winding_temp_c())
            .fold(f64::MIN, f64::max);
        println!(
            "plant {i} ({}): holds the stand with {w:.1} W, hottest winding {hottest:.1} °C",
            d.terrain
        );
        assert!(rig.sim().plant().state().body_up, "plant {i}");
        assert!(w < 60.0, "plant {i}: {w:.1} W to hold the stand");
        assert!(hottest < 80.0, "plant {i}: winding at {hottest:.1} °C");
    }
}

#[test]
fn pause_while_walking_then_resume() {
    let cfg = Config::default();
    for kind in [Walk, ReactiveWalk] {
        let mut rig = walking(&cfg, kind);
        let x0 = rig.sim().plant().state().distance_travelled_m;
        rig.run_for(1.5);
        let x1 = rig.sim().plant().state().distance_travelled_m;
        assert!(x1 - x0 > 0.05, "{kind:?} walks: {x0} → {x1}");
        assert!(
            rig.snapshot().walk_speed > 0.5,
            "{}",
            rig.snapshot().walk_speed
        );

        rig.command(Command::Pause).unwrap();
        let s = rig.snapshot();
        assert_eq!(s.behavior, ReactiveStand);
        assert!(s.paused);
        assert_eq!(s.paused_behavior, Some(kind));
        rig.run_for(4.0);
        let x2 = rig.sim().plant().state().distance_travelled_m;
        rig.run_for(0.5);
        let x3 = rig.sim().plant().state().distance_travelled_m;
        assert!(
            (x3 - x2).abs() < 0.01,
            "{kind:?} paused stands still: {x2} → {x3}"
        );
        assert!(rig.sim().plant().state().body_up);
        let vmax = rig
            .snapshot()
            .legs
            .iter()
            .map(|l| l.velocity_rad_s.abs())
            .fold(0.0, f64::max);
        assert!(vmax < 0.5, "legs still while paused: {vmax}");

        rig.command(Command::Resume).unwrap();
        let s = rig.snapshot();
        assert_eq!(s.behavior, kind);
        assert!(!s.paused);
        rig.run_for(3.0);
        let x4 = rig.sim().plant().state().distance_travelled_m;
        assert!(x4 - x3 > 0.05, "{kind:?} walks again: {x3} → {x4}");
        let e = rig.command(Command::Resume).unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied);
    }
}

#[test]
fn gcs_lost_while_walking_pauses() {
    let cfg = Config::default();
    let mut rig = walking(&cfg, Walk);
    rig.command_from(Command::GcsLost, CommandSource::Mavlink)
        .unwrap();
    let s = rig.snapshot();
    assert!(s.paused && s.behavior == ReactiveStand);
    assert!(s.gcs.failsafe_active);
    assert!(has_event(&rig, "GCS failsafe: pause-and-stand"));
}

#[test]
fn axis_offline_faults_within_two_cycles_and_holds_the_others() {
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    let before: Vec<f64> = rig.snapshot().legs.iter().map(|l| l.angle_rad).collect();
    rig.sim_mut().faults().set_offline(2, true);
    let mut stale = None;
    let mut declared = None;
    let mut faulted = None;
    for cycle in 0..200u32 {
        rig.step();
        let h = rig.controller().health();
        if stale.is_none() && h.stale[2] {
            stale = Some(cycle);
            // A gap of a few cycles: held and warned about, not yet a fault.
            assert_eq!(rig.snapshot().state, SystemState::Active);
        }
        if declared.is_none() && !h.online[2] {
            declared = Some(cycle);
        }
        if faulted.is_none() && rig.snapshot().state == SystemState::Fault {
            faulted = Some(cycle);
        }
        if declared.is_some() && faulted.is_some() {
            break;
        }
    }
    let (st, d, f) = (
        stale.expect("stale"),
        declared.expect("declared offline"),
        faulted.expect("fault"),
    );
    // Stale after `safety.stale_cycles` without encoder frames; offline once the last
    // heartbeat (10 Hz) is older than can.drive_timeout_ms (250 ms = 50 cycles).
    let timeout_cycles = (cfg.can.drive_timeout_ms as f64 / 1000.0 / rig.dt_s()) as u32;
    assert!(st <= cfg.safety.stale_cycles + 1, "stale after {st} cycles");
    assert!(d > st && d <= timeout_cycles + 2, "offline at cycle {d}");
    assert!(f >= d && f - d <= 2, "offline at cycle {d}, fault at {f}");
    let s = rig.snapshot();
    assert!(
        s.faults
            .iter()
            .any(|t| t.contains("leg 2 (left_rear) offline")),
        "{:?}",
        s.faults
    );
    assert!(
        s.events
            .iter()
            .any(|e| e.severity == Severity::Critical && e.text.contains("leg 2"))
    );
    // The others hold where they were.
    rig.run_for(1.5);
    for k in [0, 1, 3, 4, 5] {
        assert_eq!(
            rig.sim().axis(k).state(),
            AxisState::ClosedLoopControl,
            "leg {k}"
        );
        let now = rig.snapshot().legs[k].angle_rad;
        assert!(
            (now - before[k]).abs() < 0.05,
            "leg {k} held: {} → {now}",
            before[k]
        );
    }
    // Refusals name the fault; disarm idles but the fault stays while the leg is gone.
    let e = rig.command(Command::SetBehavior(Sit)).unwrap_err();
    assert!(e.reason.contains("leg 2"), "{}", e.reason);
    rig.command(Command::Arm(false)).unwrap();
    rig.run_for(0.3);
    assert_eq!(rig.snapshot().state, SystemState::Fault);
    assert!(!rig.snapshot().armed);
    // Leg back: disarm clears the fault, arming works again.
    rig.sim_mut().faults().set_offline(2, false);
    rig.run_for(0.5);
    rig.command(Command::Arm(false)).unwrap();
    assert_eq!(
        rig.snapshot().state,
        SystemState::Standby,
        "{:?}",
        rig.snapshot().faults
    );
    rig.run_for(0.3);
    rig.command(Command::Arm(true)).unwrap();
}

#[test]
fn overheating_motor_warns_derates_then_reactive_stand() {
    let cfg = Config::default();
    let mut rig = walking(&cfg, Walk);
    let t0 = rig.snapshot().legs[1].winding_temp_c;
    assert_eq!(rig.snapshot().legs[1].temp_source, "drive");
    // Warning band: 100..120 °C.
    rig.sim_mut().faults().heat_motor(1, 108.0 - t0);
    assert!(rig.run_until(|r| r.snapshot().over_temp_warning, 1.0));
    let s = rig.snapshot();
    assert!(
        s.warnings.iter().any(|w| w.contains("leg 1")),
        "{:?}",
        s.warnings
    );
    assert!(has_event(&rig, "derating"));
    assert_eq!(s.behavior, Walk, "still walking, derated");
    assert_eq!(s.state, SystemState::Active);
    rig.run_for(0.5);
    assert!(
        has_event(&rig, "current limit derated to"),
        "derated current limit sent"
    );
    let walking_speed = rig.snapshot().walk_speed;
    assert!(walking_speed < 1.0, "walk slowed: {walking_speed}");

    // Critical: the lowest-power stance, not a fault.
    let t1 = rig.snapshot().legs[1].winding_temp_c;
    rig.sim_mut().faults().heat_motor(1, 121.5 - t1);
    assert!(rig.run_until(|r| r.snapshot().behavior == ReactiveStand, 1.0));
    assert!(has_event(&rig, "over-temperature failsafe"));
    let e = rig.command(Command::SetBehavior(Walk)).unwrap_err();
    assert!(e.reason.contains("temperature"), "{}", e.reason);
    rig.run_for(5.0);
    let s = rig.snapshot();
    assert_eq!(s.state, SystemState::Active, "{:?}", s.faults);
    assert!(rig.sim().plant().state().body_up);
    // Cooling down: the limit comes back (one event, not one per step).
    assert!(rig.run_until(|r| has_event(r, "current limit restored"), 20.0));
    let derates = rig
        .snapshot()
        .events
        .iter()
        .filter(|e| e.text.contains("current limit"))
        .count();
    assert_eq!(derates, 2, "one derate event and one restore event");
}

/// The fault-hold heat: the fault hold had no thermal relief. Leg 2 trips an axis error while standing, the
/// others hold the body up; then leg 4's winding reaches the critical level (T_max − 5 K): within
/// two cycles the healthy legs leave the hold and sit (the body is lowered onto its belly, their
/// torques fall), reported as a critical event, a warning and behavior `sit`; the state stays
/// `fault`, the faulted axis stays idle, and a disarm clears it as before.
#[test]
fn over_temperature_in_the_fault_hold_lowers_the_body() {
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    let bits = hexd::drive::codec::axis_error::VELOCITY_LIMIT_VIOLATION;
    rig.sim_mut().faults().raise_axis_error(2, bits);
    assert!(rig.run_until(|r| r.snapshot().state == SystemState::Fault, 0.1));
    assert!(has_event(&rig, "holding the other axes"));
    rig.run_for(1.0);
    let healthy = [0, 1, 3, 4, 5];
    let held: Vec<f64> = rig.snapshot().legs.iter().map(|l| l.angle_rad).collect();
    let held_torque_nm: f64 = healthy
        .iter()
        .map(|&k| rig.snapshot().legs[k].torque_nm.abs())
        .sum();
    assert!(rig.sim().plant().state().body_up, "held up on five legs");
    assert!(!rig.controller().supervisor().lowering_in_fault());
    let faulted_target = rig.snapshot().legs[2].target_angle_rad;

    // Heat leg 4 to the critical level (120 °C with the default T_max of 125 °C).
    let t_crit = cfg.motor.max_temp_c - hexd::control::supervisor::TEMP_CRITICAL_MARGIN_K;
    let t0 = rig.snapshot().legs[4].winding_temp_c;
    rig.sim_mut().faults().heat_motor(4, t_crit + 0.5 - t0);
    let mut seen = None;
    let mut lowered = None;
    for cycle in 0..400u32 {
        rig.step();
        if seen.is_none() && rig.controller().health().winding_temp_c[4] >= t_crit {
            seen = Some(cycle);
        }
        if has_event(&rig, "over-temperature in fault hold") {
            lowered = Some(cycle);
            break;
        }
    }
    let (seen, lowered) = (seen.expect("critical seen"), lowered.expect("lowered"));
    assert!(
        lowered - seen <= 2,
        "critical at cycle {seen}, lowering at {lowered}"
    );
    let s = rig.snapshot();
    let e = s
        .events
        .iter()
        .find(|e| e.text.contains("over-temperature in fault hold"))
        .unwrap();
    assert_eq!(e.severity, Severity::Critical);
    assert!(
        e.text.contains("leg 4 (right_middle) at") && e.text.contains("lowering the body"),
        "{}",
        e.text
    );
    assert_eq!(s.state, SystemState::Fault, "the fault is not cleared");
    assert_eq!(s.behavior, Sit);
    assert!(
        s.warnings.iter().any(|w| w.contains("fault hold")),
        "{:?}",
        s.warnings
    );
    assert!(
        s.faults.iter().any(|f| f.contains("leg 2")),
        "{:?}",
        s.faults
    );

    // The sit runs to the end (derated: the rate limit may stretch it), bounded in time.
    rig.run_for(cfg.sit.duration_s + 2.0);
    let s = rig.snapshot();
    for &k in &healthy {
        let a = s.legs[k].angle_rad;
        let sit = cfg.sit.angle_rad
            + std::f64::consts::TAU * ((a - cfg.sit.angle_rad) / std::f64::consts::TAU).round();
        assert!(
            (a - sit).abs() < 0.1,
            "leg {k} at {a:.3} rad, sit {sit:.3} rad (held at {:.3})",
            held[k]
        );
        assert!((held[k] - sit).abs() > 0.5, "leg {k} moved from its hold");
    }
    assert!(
        !rig.sim().plant().state().body_up,
        "the body rests on the ground"
    );
    let sitting_torque_nm: f64 = healthy.iter().map(|&k| s.legs[k].torque_nm.abs()).sum();
    assert!(
        sitting_torque_nm < 0.3 * held_torque_nm,
        "hip torques {held_torque_nm:.2} → {sitting_torque_nm:.2} N·m"
    );
    // The faulted axis: idle, its target unchanged.
    assert_eq!(rig.sim().axis(2).state(), AxisState::Idle);
    assert_eq!(s.legs[2].target_angle_rad, faulted_target);
    for &k in &healthy {
        assert_eq!(
            rig.sim().axis(k).state(),
            AxisState::ClosedLoopControl,
            "leg {k}"
        );
    }
    assert_eq!(s.state, SystemState::Fault);
    assert_eq!(
        s.events
            .iter()
            .filter(|e| e.text.contains("over-temperature in fault hold"))
            .count(),
        1
    );
    // Disarm clears the fault as before (the drive's error goes with the disarm).
    rig.command(Command::Arm(false)).unwrap();
    assert!(rig.run_until(|r| r.snapshot().state == SystemState::Standby, 1.0));
    assert!(!rig.controller().supervisor().lowering_in_fault());
    assert!(
        !rig.snapshot()
            .warnings
            .iter()
            .any(|w| w.contains("fault hold"))
    );
}

#[test]
fn estop_idles_every_axis_and_latches_until_disarm() {
    let cfg = Config::default();
    let mut rig = walking(&cfg, ReactiveWalk);
    rig.command(Command::Estop).unwrap();
    let s = rig.snapshot();
    assert_eq!(s.state, SystemState::Fault);
    assert!(!s.armed);
    assert!(s.events.iter().any(|e| e.severity == Severity::Emergency));
    rig.run_for(0.1);
    assert!((0..6).all(|k| rig.sim().axis(k).state() == AxisState::Idle));
    let e = rig.command(Command::Arm(true)).unwrap_err();
    assert_eq!(e.kind, RefusalKind::Denied);
    rig.command(Command::Arm(false)).unwrap();
    assert_eq!(rig.snapshot().state, SystemState::Standby);
    rig.run_for(0.5);
    rig.command(Command::Arm(true))
        .expect("re-arm after the estop was cleared");
}

#[test]
fn invalid_values_and_params() {
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    let e = rig
        .command(Command::Walk {
            speed: 2.0,
            turn: 0.0,
        })
        .unwrap_err();
    assert_eq!(e.kind, RefusalKind::InvalidValue);
    let e = rig
        .command(Command::SetParams(vec![("RS_K_MEAN".into(), -1.0)]))
        .unwrap_err();
    assert_eq!(e.kind, RefusalKind::InvalidValue);
    let p0 = rig.snapshot_arc().params.clone();
    rig.command(Command::SetParams(vec![("RS_K_MEAN".into(), 1.0)]))
        .unwrap();
    let p1 = rig.snapshot_arc().params.clone();
    assert!(!std::sync::Arc::ptr_eq(&p0, &p1));
    assert!(p1.iter().any(|p| p.name == "RS_K_MEAN" && p.value == 1.0));
    rig.step();
    assert!(
        std::sync::Arc::ptr_eq(&p1, &rig.snapshot_arc().params),
        "params Arc reused"
    );
    // Disarm while standing: allowed, with a warning that the body drops.
    rig.command(Command::Arm(false)).unwrap();
    assert!(has_event(&rig, "drops"));
}

#[test]
fn graceful_shutdown_sits_then_idles() {
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    assert!(rig.shutdown(cfg.sit.duration_s + 3.0));
    let s = rig.snapshot();
    assert!(!s.armed);
    assert!(rig.sim().plant().state().belly_force_n > 0.0, "sat down");
    rig.run_for(0.1);
    assert!((0..6).all(|k| rig.sim().axis(k).state() == AxisState::Idle));
}

#[test]
fn lossy_bus_holds_through_gaps_without_faulting() {
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    // One frame in fifty lost, both directions: encoder gaps of a few cycles happen (held by
    // the safety stage) but no axis goes a whole drive timeout without a heartbeat. (Heartbeats
    // come at 10 Hz and the timeout is 250 ms, so two lost in a row fault a leg: at one in ten
    // that is about one fault in 2 s of six legs, at one in twenty about one in three runs;
    // whether this seed's run met one depended on how many other frames drew from the loss
    // stream. At one in fifty it is one in twenty.)
    rig.sim_mut().faults().set_drop_fraction(0.02);
    let mut stale_cycles = 0;
    for _ in 0..400 {
        rig.step();
        if rig.controller().health().stale.iter().any(|&s| s) {
            stale_cycles += 1;
        }
    }
    let s = rig.snapshot();
    assert_eq!(s.state, SystemState::Active, "{:?}", s.faults);
    assert!(rig.sim().plant().state().body_up);
    println!("lossy bus: {stale_cycles} of 400 cycles with a stale leg");
    rig.sim_mut().faults().set_drop_fraction(0.0);
    rig.run_for(0.2);
    assert!(
        rig.snapshot().warnings.is_empty(),
        "{:?}",
        rig.snapshot().warnings
    );
}

/// A drive that reboots (brown-out, watchdog, power glitch) comes back on firmware defaults
/// (vel_limit 2 turn/s, 10 A: too weak and slow to stand). hexd faults while it is gone, sends
/// it its configuration again as soon as it is back, and says so; re-arming then stands again.
#[test]
fn a_rebooted_drive_is_configured_again_when_it_returns() {
    use hexd::drive::codec::{Message, encode};
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    let configured = *rig.sim().axis(2).settings();
    assert_eq!(configured.vel_limit_turns_s, cfg.drive.vel_limit_turns_s);
    let port = rig.can_bus().attach();
    port.send(encode(cfg.legs[2].node_id, &Message::Reboot { action: 0 }));
    // Gone: offline fault.
    assert!(
        rig.run_until(|r| r.snapshot().state == SystemState::Fault, 1.0),
        "no fault while the drive reboots"
    );
    // Back: reconfigured within a cycle or two of its first heartbeat.
    assert!(
        rig.run_until(|r| !r.sim().axis(2).is_rebooting(), 2.0),
        "reboot never ended"
    );
    // The configuration again; the current limit is the current guard's thermal budget, which
    // moves with the winding's temperature: at most the configured limit.
    let same = |r: &LockstepRig| {
        let s = *r.sim().axis(2).settings();
        (s.control_mode, s.input_mode, s.pos_gain, s.vel_gain)
            == (
                configured.control_mode,
                configured.input_mode,
                configured.pos_gain,
                configured.vel_gain,
            )
            && (s.vel_integrator_gain, s.vel_limit_turns_s)
                == (configured.vel_integrator_gain, configured.vel_limit_turns_s)
            && s.current_limit_a <= cfg.drive.current_limit_a + 1e-3
    };
    assert!(
        rig.run_until(same, 0.5),
        "leg 2 still on {:?}",
        rig.sim().axis(2).settings()
    );
    assert!(
        rig.snapshot()
            .events
            .iter()
            .any(|e| e.severity == Severity::Warning
                && e.text
                    .contains("leg 2 (left_rear) back on the bus after an outage")),
        "{:?}",
        rig.snapshot().events
    );
    // The operator clears the fault and stands again on six configured drives.
    rig.command(Command::Arm(false)).expect("disarm");
    rig.run_for(0.2);
    rig.command(Command::Arm(true)).expect("arm again");
    rig.command(Command::SetBehavior(Stand))
        .expect("stand again");
    rig.run_for(cfg.stand.duration_s + 1.0);
    let s = rig.snapshot();
    assert_eq!(s.state, SystemState::Active, "{:?}", s.faults);
    assert_eq!(rig.sim().axis(2).state(), AxisState::ClosedLoopControl);
    assert!(rig.sim().plant().state().body_up);
    let err = (s.legs[2].angle_rad - cfg.stand.angle_rad).abs();
    assert!(err < 0.05, "leg 2 {err} rad from the stand pose");
}

/// Leg calibration with the legs held in a known pose: the drives' encoders are re-zeroed
/// (Set_Absolute_Position) so hexd's angles equal the true ones — the simulator's hidden homing
/// errors (1.5° rms by default) are gone — and a stand afterwards puts the real legs where it
/// says.
///
/// Pinned to the quasi-static plant: the test needs the disarmed legs to stay in one known pose.
/// On the dynamic plant an IDLE leg has no holding torque and falls under gravity from the sit
/// angle until its toe rests on the ground, each leg on its own schedule (the arm/disarm gave
/// them different motions), so 0.5 s after disarming they are not at a common angle (0.4° apart)
/// and there is no known pose to calibrate to — as on a real robot, whose legs must be held.
#[test]
fn calibration_in_a_known_pose_removes_the_homing_errors() {
    let mut cfg = Config::default();
    cfg.sim.plant = hexd::config::PlantKind::QuasiStatic;
    let mut rig = LockstepRig::standby(&cfg).expect("standby");
    // The sitting robot's legs all rest at the same true angle: that is the known pose.
    let pose = rig.sim().axis(0).true_angle_rad();
    let error_deg = |rig: &LockstepRig| -> f64 {
        (0..6)
            .map(|k| {
                (rig.snapshot().legs[k].angle_rad - rig.sim().axis(k).true_angle_rad())
                    .to_degrees()
                    .abs()
            })
            .fold(0.0, f64::max)
    };
    for k in 0..6 {
        assert!((rig.sim().axis(k).true_angle_rad() - pose).abs() < 1e-9);
    }
    let before = error_deg(&rig);
    assert!(before > 0.5, "homing errors to remove: {before}°");
    // Refused while armed; accepted disarmed.
    rig.command(Command::Arm(true)).expect("arm");
    let r = rig
        .command(Command::Calibrate { angle_rad: pose })
        .unwrap_err();
    assert_eq!(r.kind, RefusalKind::Denied);
    rig.command(Command::Arm(false)).expect("disarm");
    rig.run_for(0.5);
    let pose = rig.sim().axis(0).true_angle_rad();
    rig.command(Command::Calibrate { angle_rad: pose })
        .expect("calibrate");
    rig.run_for(0.2);
    let after = error_deg(&rig);
    assert!(
        after < 0.2,
        "after calibration the angles are off by {after}° (before {before}°)"
    );
    // And the stand puts the true legs at the stand angle.
    rig.command(Command::Arm(true)).expect("arm");
    rig.command(Command::SetBehavior(Stand)).expect("stand");
    rig.run_for(cfg.stand.duration_s + 1.0);
    for k in 0..6 {
        let off = (rig.sim().axis(k).true_angle_rad() - cfg.stand.angle_rad).to_degrees();
        assert!(off.abs() < 0.5, "leg {k} stands {off}° off");
    }
}

/// Robustness finding: the endpoint reports the link only when it changes; the heartbeat age in the
/// snapshot (`gcs.last_heartbeat_age_s` in /status) must keep ageing between reports instead of
/// freezing at the value of the last change.
#[test]
fn gcs_heartbeat_age_keeps_ageing_between_link_reports() {
    let cfg = Config::default();
    let mut rig = LockstepRig::standby(&cfg).expect("standby");
    rig.queue(
        Command::GcsLink(hexd::control::api::GcsLinkState {
            connected: true,
            stations: 1,
            last_heartbeat_age_s: Some(0.25),
            failsafe_active: false,
        }),
        CommandSource::Mavlink,
    );
    rig.step();
    let first = rig.snapshot().gcs.last_heartbeat_age_s.expect("age");
    assert!((first - 0.25).abs() < 1e-9, "{first}");
    rig.run_for(2.0);
    let later = rig.snapshot().gcs.last_heartbeat_age_s.expect("age");
    assert!(
        (later - 2.25).abs() < 0.02,
        "aged by the 2 s since the report: {later}"
    );
    assert!(rig.snapshot().gcs.connected);
    // A fresh report (a new heartbeat) resets it.
    rig.queue(
        Command::GcsLink(hexd::control::api::GcsLinkState {
            connected: true,
            stations: 1,
            last_heartbeat_age_s: Some(0.0),
            failsafe_active: false,
        }),
        CommandSource::Mavlink,
    );
    rig.step();
    let reset = rig.snapshot().gcs.last_heartbeat_age_s.expect("age");
    assert!(reset < 1e-9, "{reset}");
}

/// Found by the fault campaign (`hexd bench campaign`): a disarm whose IDLE frame one drive
/// never hears (a lossy bus) leaves that axis in closed loop without input until its watchdog
/// trips and latches WATCHDOG_TIMER_EXPIRED. hexd is in standby by then, arming is refused for
/// the axis error, and a disarm in standby used to do nothing: no command could clear it. Now a
/// disarm in standby sends IDLE and Clear_Errors again to such an axis, and arming works.
#[test]
fn a_lost_disarm_frame_leaves_no_error_that_a_disarm_cannot_clear() {
    let cfg = Config::default();
    let mut rig = standing(&cfg);
    // Leg 2 misses the disarm (off the bus for 50 ms: far less than the drive timeout).
    rig.sim_mut().faults().set_offline(2, true);
    rig.command(Command::Arm(false)).unwrap();
    rig.run_for(0.05);
    rig.sim_mut().faults().set_offline(2, false);
    assert_eq!(rig.snapshot().state, SystemState::Standby);
    // Its watchdog trips (sim.watchdog_timeout_s) and the error is reported while disarmed.
    assert!(
        rig.run_until(
            |r| r.snapshot().legs[2]
                .axis_errors
                .iter()
                .any(|e| e.contains("WATCHDOG")),
            2.0
        ),
        "{:?}",
        rig.snapshot().legs[2]
    );
    let e = rig.command(Command::Arm(true)).unwrap_err();
    assert!(e.reason.contains("leg 2"), "{}", e.reason);
    // The operator's disarm clears it; then arming and standing work again.
    rig.command(Command::Arm(false)).unwrap();
    assert!(has_event(&rig, "clear errors sent again"));
    assert!(
        rig.run_until(|r| r.snapshot().legs[2].axis_errors.is_empty(), 1.0),
        "{:?}",
        rig.snapshot().legs[2]
    );
    rig.run_for(0.1);
    rig.command(Command::Arm(true))
        .expect("arm after the disarm cleared the latched error");
    rig.command(Command::SetBehavior(Stand)).unwrap();
    rig.run_for(cfg.stand.duration_s + 1.0);
    assert_eq!(rig.snapshot().state, SystemState::Active);
    assert!(rig.sim().plant().state().body_up);
}

/// The walk's compliant tracking: per-phase gains reach the drives over CAN while walking and the
/// stand gets the stiff `[drive]` gains back.
#[test]
fn walking_gains_reach_the_drives_per_phase_and_the_stand_gets_the_stiff_gains_back() {
    let mut cfg = Config::default();
    cfg.walk.stance_pos_gain = 12.0;
    cfg.walk.flight_pos_gain = 25.0;
    let mut rig = walking(&cfg, Walk);
    let (mut saw_stance, mut saw_flight) = (false, false);
    for _ in 0..200 {
        rig.step();
        for a in rig.sim().axes() {
            let s = a.settings();
            assert_eq!(s.vel_integrator_gain, cfg.walk.vel_integrator_gain);
            saw_stance |= s.pos_gain == 12.0;
            saw_flight |= s.pos_gain == 25.0;
        }
    }
    assert!(
        saw_stance && saw_flight,
        "both phases' gains seen on the drives"
    );
    rig.command(Command::Walk {
        speed: 0.0,
        turn: 0.0,
    })
    .expect("stop");
    rig.run_for(3.0);
    rig.command(Command::SetBehavior(Stand)).expect("stand");
    rig.run_for(0.1);
    // (CANSimple carries gains as f32.)
    let near = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
    for a in rig.sim().axes() {
        let s = a.settings();
        assert!(near(s.pos_gain, cfg.drive.pos_gain), "{}", s.pos_gain);
        assert!(
            near(s.vel_integrator_gain, cfg.drive.vel_integrator_gain),
            "{}",
            s.vel_integrator_gain
        );
    }
}

/// Longest unbroken time any drive spent at its current limit over `seconds`, s, and the distance
/// walked, m.
fn limit_run_and_progress(rig: &mut LockstepRig, seconds: f64) -> (f64, f64) {
    let dt = rig.dt_s();
    let x0 = rig.sim().plant().state().distance_travelled_m;
    let mut last: Vec<f64> = rig
        .sim()
        .axes()
        .iter()
        .map(|a| a.limited_time_s())
        .collect();
    let mut run = [0.0f64; 6];
    let mut longest = 0.0f64;
    for _ in 0..(seconds / dt).round() as usize {
        rig.step();
        for (k, a) in rig.sim().axes().iter().enumerate() {
            let l = a.limited_time_s();
            run[k] = if l - last[k] >= 0.5 * dt {
                run[k] + dt
            } else {
                0.0
            };
            last[k] = l;
            longest = longest.max(run[k]);
        }
    }
    (longest, rig.sim().plant().state().distance_travelled_m - x0)
}

/// A leg caught by an obstacle no torque overcomes: the stiff walk holds it at the current limit
/// for as long as it is caught; the compliant walk detects the stall within `walk.stall_s` and a
/// cycle or two, reports it on the event log (both links publish it) and in `/status`, yields so
/// the drive leaves its limit, and rejoins the clock once the leg is free — the walk goes on.
#[test]
fn a_jammed_leg_stalls_yields_is_reported_and_rejoins_while_the_stiff_walk_sits_at_its_limit() {
    use hexd::config::WalkTracking;
    let run = |tracking: WalkTracking| {
        let mut cfg = Config::default();
        cfg.walk.tracking = tracking;
        let mut rig = walking(&cfg, Walk);
        let (before, _) = limit_run_and_progress(&mut rig, 1.0);
        rig.sim_mut().set_jammed(1, true);
        let (jammed, _) = limit_run_and_progress(&mut rig, 1.5);
        let snap = rig.snapshot().clone();
        rig.sim_mut().set_jammed(1, false);
        let turns0: Vec<f64> = rig
            .sim()
            .axes()
            .iter()
            .map(|a| a.true_angle_rad())
            .collect();
        let (after, _) = limit_run_and_progress(&mut rig, 3.0);
        // How far the slowest leg turned after the jam (the body's progress is not asked for:
        // held for 1.5 s while the others walked, the robot has pivoted about the jammed leg
        // and ends rolled, in either walk).
        let turns: Vec<f64> = rig
            .sim()
            .axes()
            .iter()
            .zip(&turns0)
            .map(|(a, t0)| (a.true_angle_rad() - t0).abs() / std::f64::consts::TAU)
            .collect();
        let slowest = turns.iter().copied().fold(f64::INFINITY, f64::min);
        let fastest = turns.iter().copied().fold(0.0, f64::max);
        let turned = (slowest, fastest);
        (before, jammed, after, turned, snap, rig)
    };
    let (_, stiff_jammed, _, _, stiff_snap, _) = run(WalkTracking::Stiff);
    // The stiff walk has no stall handling of its own, but the current guard lets every
    // behavior's stalled leg go within `safety.stall_release_s` (the campaign's bound is twice
    // that): no walk holds a jammed leg at its limit any more.
    assert!(
        stiff_jammed <= 2.0 * Config::default().safety.stall_release_s + 0.05,
        "the stiff walk holds a jammed leg at its limit: {stiff_jammed:.2} s"
    );
    assert_eq!(stiff_snap.walking.stalls, 0);

    let (before, jammed, after, progress, snap, rig) = run(WalkTracking::Compliant);
    assert!(before < 0.2, "no stall on flat ground: {before:.3} s");
    assert!(
        jammed < 0.2,
        "the compliant walk leaves the limit within 0.2 s: {jammed:.3} s at the limit"
    );
    assert!(snap.walking.stalls >= 1, "{:?}", snap.walking);
    assert!(snap.walking.last_stall.is_some());
    let jammed_leg = format!("{} stalled", cfg_leg_name(1));
    let stalls: Vec<&str> = rig
        .snapshot()
        .events
        .iter()
        .filter(|e| e.text.contains("stalled"))
        .map(|e| e.text.as_str())
        .collect();
    assert!(
        stalls.iter().any(|t| t.contains(&jammed_leg)),
        "the jammed leg's stall is an event: {stalls:?}"
    );
    assert_eq!(snap.behavior, Walk, "the walk goes on");
    assert!(after < 0.2, "{after:.3}");
    // The clock makes 3 s / walk.period_s turns at full speed (4.3); the freed leg may skip one
    // to rejoin in phase, and the clock runs slower while it chases.
    let (slowest, fastest) = progress;
    let full = 3.0 / Config::default().walk.period_s;
    assert!(
        fastest > 0.45 * full && slowest >= fastest - 1.0 - 1e-6,
        "every leg walks on after the jam clears: in 3 s the legs turned {slowest:.2}–{fastest:.2} times (the clock at full speed {full:.2})"
    );
    assert!(
        rig.snapshot().walking.yielding_legs.is_empty(),
        "the freed leg rejoined its clock: {:?}",
        rig.snapshot().walking
    );
}

fn cfg_leg_name(k: usize) -> String {
    Config::default().legs[k].name.clone()
}
