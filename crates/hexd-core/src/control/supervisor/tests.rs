//! The supervisor's tests: states, transitions, commands and every failsafe through the
//! supervisor's own calls (the table-level tests are in `failsafe_tests.rs`).

use super::*;
use crate::control::api::RefusalKind;
use crate::control::api::{Command, CommandOutcome, CommandSource};
use hexd_drive::drive::codec::axis_error;

/// A supervisor that names errors as the ODrive hardware does.
fn sup(cfg: &ValidConfig) -> Supervisor {
    let mut s = Supervisor::new(cfg);
    s.set_error_names(axis_error::names);
    s
}
use BehaviorKind::*;

const SRC: CommandSource = CommandSource::Http;

fn healthy() -> Health {
    let mut h = Health::nominal(25.0);
    h.closed_loop = [true; LEG_COUNT];
    h
}

fn standby() -> Supervisor {
    let mut s = sup(&ValidConfig::default());
    s.drives_ready(0.0);
    s.check(0.0, &healthy());
    s.take_actions();
    s
}

fn armed() -> Supervisor {
    let mut s = standby();
    s.handle(0.0, &Command::Arm(true), SRC).unwrap();
    s.take_actions();
    s
}

/// `armable` (the snapshot's, SYS_STATUS PREARM_CHECK) is exactly whether an arm command
/// would be accepted, in every state it can be asked in.
#[test]
fn armable_is_what_an_arm_command_meets() {
    let agrees = |s: &Supervisor, what: &str| {
        let outcome = s.clone().handle(s.now_s, &Command::Arm(true), SRC);
        assert_eq!(s.armable(), outcome.is_ok(), "{what}: {outcome:?}");
        s.armable()
    };
    let starting = sup(&ValidConfig::default());
    assert!(!agrees(&starting, "starting"));
    let mut s = standby();
    assert!(agrees(&s, "standby"));
    let mut h = healthy();
    h.online[4] = false;
    s.check(0.1, &h);
    assert!(!agrees(&s, "standby, a drive offline"));
    s.check(0.2, &healthy());
    assert!(agrees(&s, "standby, the drive back"));
    s.handle(0.3, &Command::Estop, SRC).unwrap();
    assert!(!agrees(&s, "fault"));
    s.handle(0.4, &Command::Arm(false), SRC).unwrap();
    assert!(agrees(&s, "the fault cleared by a disarm"));
    assert!(agrees(&in_behavior(Walk), "armed and walking"));
}

/// An armed supervisor in `kind`, reached through allowed transitions.
fn in_behavior(kind: BehaviorKind) -> Supervisor {
    let mut s = armed();
    let path: &[BehaviorKind] = match kind {
        Sit => &[],
        Stand => &[Stand],
        ReactiveStand => &[Stand, ReactiveStand],
        Walk => &[Stand, Walk],
        ReactiveWalk => &[Stand, ReactiveWalk],
    };
    for &b in path {
        s.handle(1.0, &Command::SetBehavior(b), SRC).unwrap();
    }
    s.take_actions();
    assert_eq!(s.behavior(), kind);
    s
}

fn kind(r: CommandOutcome) -> Option<RefusalKind> {
    r.err().map(|e| {
        assert!(!e.reason.is_empty());
        e.kind
    })
}

#[test]
fn calibrate_only_disarmed_with_every_leg_online_and_a_sane_angle() {
    let cal = |a: f64| Command::Calibrate { angle_rad: a };
    // Starting: not yet.
    let mut s = sup(&ValidConfig::default());
    assert_eq!(
        kind(s.handle(0.0, &cal(0.0), SRC)),
        Some(RefusalKind::TemporarilyRejected)
    );
    // Standby, all online: accepted, one action, an event.
    let mut s = standby();
    assert!(s.handle(1.0, &cal(0.0), SRC).is_ok());
    assert_eq!(s.take_actions().calibrate_rad, Some(0.0));
    assert!(
        s.events()
            .iter()
            .any(|e| e.text.contains("legs calibrated"))
    );
    // Arming right after is refused for a moment, then allowed.
    assert_eq!(
        kind(s.handle(1.05, &Command::Arm(true), SRC)),
        Some(RefusalKind::TemporarilyRejected)
    );
    assert!(
        s.handle(1.0 + CALIBRATE_SETTLE_S, &Command::Arm(true), SRC)
            .is_ok()
    );
    // Armed: denied (the legs are not held in a jig).
    assert_eq!(
        kind(s.handle(2.0, &cal(0.0), SRC)),
        Some(RefusalKind::Denied)
    );
    assert!(s.take_actions().calibrate_rad.is_none());
    // Bad angles are invalid values, whatever the state.
    let mut s = standby();
    for a in [f64::NAN, f64::INFINITY, 3.2, -4.0] {
        assert_eq!(
            kind(s.handle(1.0, &cal(a), SRC)),
            Some(RefusalKind::InvalidValue)
        );
    }
    // An offline leg: denied, naming it.
    let mut h = healthy();
    h.online[4] = false;
    s.check(1.0, &h);
    let e = s.handle(1.0, &cal(0.1), SRC).unwrap_err();
    assert_eq!(e.kind, RefusalKind::Denied);
    assert!(e.reason.contains("leg 4"), "{}", e.reason);
    assert!(s.take_actions().calibrate_rad.is_none());
}

#[test]
fn starting_to_standby_and_commands_while_starting() {
    let mut s = sup(&ValidConfig::default());
    assert_eq!(s.state(), SystemState::Starting);
    for c in [
        Command::Arm(true),
        Command::SetBehavior(Stand),
        Command::SetBehavior(Sit),
        Command::Pause,
        Command::Resume,
    ] {
        assert_eq!(
            kind(s.handle(0.0, &c, SRC)),
            Some(RefusalKind::TemporarilyRejected),
            "{c:?}"
        );
    }
    // Informational and presets are fine.
    assert!(
        s.handle(
            0.0,
            &Command::Walk {
                speed: 0.5,
                turn: 0.0
            },
            SRC
        )
        .is_ok()
    );
    assert!(
        s.handle(0.0, &Command::GcsLink(GcsLinkState::default()), SRC)
            .is_ok()
    );
    assert!(s.handle(0.0, &Command::Arm(false), SRC).is_ok());
    s.drives_ready(0.1);
    assert_eq!(s.state(), SystemState::Standby);
    assert!(s.last_event().unwrap().text.contains("standby"));
}

#[test]
fn arm_needs_feedback_all_online_and_no_errors() {
    let mut s = sup(&ValidConfig::default());
    s.drives_ready(0.0);
    assert_eq!(
        kind(s.handle(0.0, &Command::Arm(true), SRC)),
        Some(RefusalKind::TemporarilyRejected)
    );
    let mut h = healthy();
    h.online[4] = false;
    h.axis_errors[1] = axis_error::DRV_FAULT;
    s.check(0.0, &h);
    let e = s.handle(0.0, &Command::Arm(true), SRC).unwrap_err();
    assert_eq!(e.kind, RefusalKind::Denied);
    assert!(
        e.reason.contains("leg 4 (right_middle) offline"),
        "{}",
        e.reason
    );
    assert!(e.reason.contains("DRV_FAULT"), "{}", e.reason);
    assert_eq!(s.warnings().len(), 2, "{:?}", s.warnings());
    assert!(!s.armed());
    s.check(0.1, &healthy());
    assert!(s.warnings().is_empty());
    assert!(s.handle(0.1, &Command::Arm(true), SRC).is_ok());
    assert_eq!(s.state(), SystemState::Active);
    let a = s.take_actions();
    assert!(a.arm);
    assert_eq!(a.switch.map(|x| x.kind), Some(Sit));
    // Arm again: idempotent, no action.
    assert!(s.handle(0.2, &Command::Arm(true), SRC).is_ok());
    assert!(s.take_actions().is_empty());
}

/// Every cell of the transition table, allowed and refused, while armed.
#[test]
fn every_transition_in_the_table() {
    let allowed: [(BehaviorKind, [bool; 5]); 5] = [
        //             sit    stand  rstand walk   rwalk
        (Sit, [true, true, false, false, false]),
        (Stand, [true, true, true, true, true]),
        (ReactiveStand, [true, true, true, true, true]),
        (Walk, [false, true, true, true, true]),
        (ReactiveWalk, [false, true, true, true, true]),
    ];
    for (from, row) in allowed {
        for (to, ok) in BehaviorKind::ALL.into_iter().zip(row) {
            assert_eq!(transition_rule(from, to).is_ok(), ok, "{from:?} → {to:?}");
            let mut s = in_behavior(from);
            let before = s.last_event().map(|e| e.id);
            let r = s.handle(2.0, &Command::SetBehavior(to), SRC);
            let a = s.take_actions();
            if ok {
                assert!(r.is_ok(), "{from:?} → {to:?}: {r:?}");
                assert_eq!(s.behavior(), to);
                if from == to {
                    assert!(a.switch.is_none(), "idempotent {from:?}");
                    assert_eq!(s.last_event().map(|e| e.id), before);
                } else {
                    assert_eq!(
                        a.switch,
                        Some(Switch {
                            kind: to,
                            how: if from.is_walk() && to == ReactiveStand {
                                SwitchHow::Pause
                            } else {
                                SwitchHow::Start
                            }
                        })
                    );
                    let ev = s.last_event().unwrap();
                    assert!(ev.text.contains(from.name()) && ev.text.contains(to.name()));
                    assert!(Some(ev.id) > before);
                }
            } else {
                let e = r.unwrap_err();
                assert_eq!(e.kind, RefusalKind::Denied, "{from:?} → {to:?}");
                assert!(e.reason.contains("first"), "{}", e.reason);
                assert_eq!(s.behavior(), from);
                assert!(a.is_empty());
            }
        }
    }
}

#[test]
fn disarmed_only_sit() {
    let mut s = standby();
    assert!(s.handle(0.0, &Command::SetBehavior(Sit), SRC).is_ok());
    for to in [Stand, ReactiveStand, Walk, ReactiveWalk] {
        let e = s.handle(0.0, &Command::SetBehavior(to), SRC).unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied);
        assert!(e.reason.contains("arm"), "{}", e.reason);
    }
    assert!(s.take_actions().is_empty());
}

#[test]
fn disarm_from_sit_and_while_standing_warns() {
    let mut s = in_behavior(Sit);
    assert!(s.handle(1.0, &Command::Arm(false), SRC).is_ok());
    assert_eq!(s.last_event().unwrap().severity, Severity::Info);
    assert!(s.take_actions().disarm);
    assert_eq!(s.state(), SystemState::Standby);
    // The drives report idle after the disarm.
    let mut idle = healthy();
    idle.closed_loop = [false; LEG_COUNT];
    s.check(1.0, &idle);
    s.take_actions();
    // Disarm in standby: idempotent.
    assert!(s.handle(1.0, &Command::Arm(false), SRC).is_ok());
    assert!(s.take_actions().is_empty());
    // … unless a drive latched an error (or stayed in closed loop) after the last disarm,
    // e.g. its IDLE frame was lost and its watchdog tripped: then the disarm is sent again,
    // which clears the error (the fault campaign found this: arming was refused for good).
    let mut h = healthy();
    h.closed_loop = [false; LEG_COUNT];
    h.axis_errors[2] = 0x800; // DC_BUS_OVER_REGEN_CURRENT
    s.check(1.5, &h);
    assert_eq!(s.state(), SystemState::Standby);
    assert!(kind(s.handle(1.6, &Command::Arm(true), SRC)).is_some());
    s.take_actions();
    assert!(s.handle(1.7, &Command::Arm(false), SRC).is_ok());
    assert!(s.take_actions().disarm);
    assert!(s.last_event().unwrap().text.contains("left_rear"));
    let mut h = healthy();
    h.closed_loop = [false; LEG_COUNT];
    h.closed_loop[4] = true;
    s.check(1.8, &h);
    assert!(s.handle(1.9, &Command::Arm(false), SRC).is_ok());
    assert!(
        s.take_actions().disarm,
        "an axis still in closed loop is idled again"
    );

    let mut s = in_behavior(ReactiveStand);
    assert!(s.handle(1.0, &Command::Arm(false), SRC).is_ok());
    let ev = s.last_event().unwrap();
    assert_eq!(ev.severity, Severity::Warning);
    assert!(ev.text.contains("drops"), "{}", ev.text);
    assert_eq!(s.behavior(), Sit);
    assert!(!s.armed());
}

#[test]
fn pause_and_resume() {
    for walk in [Walk, ReactiveWalk] {
        let mut s = in_behavior(walk);
        assert!(s.handle(3.0, &Command::Pause, SRC).is_ok());
        assert_eq!(s.behavior(), ReactiveStand);
        assert_eq!(s.paused_behavior(), Some(walk));
        assert_eq!(
            s.take_actions().switch,
            Some(Switch {
                kind: ReactiveStand,
                how: SwitchHow::Pause
            })
        );
        // Pause again: idempotent.
        assert!(s.handle(3.1, &Command::Pause, SRC).is_ok());
        assert!(s.take_actions().is_empty());
        assert!(s.handle(4.0, &Command::Resume, SRC).is_ok());
        assert_eq!(s.behavior(), walk);
        assert!(!s.paused());
        assert_eq!(
            s.take_actions().switch,
            Some(Switch {
                kind: walk,
                how: SwitchHow::Resume
            })
        );
        // Resume when not paused.
        let e = s.handle(4.1, &Command::Resume, SRC).unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied);
        assert!(e.reason.contains("not paused"));
    }
}

#[test]
fn pause_refused_unless_walking() {
    for b in [Sit, Stand, ReactiveStand] {
        let mut s = in_behavior(b);
        let e = s.handle(1.0, &Command::Pause, SRC).unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied, "{b:?}");
    }
    let mut s = standby();
    assert_eq!(
        kind(s.handle(1.0, &Command::Pause, SRC)),
        Some(RefusalKind::Denied)
    );
    assert_eq!(
        kind(s.handle(1.0, &Command::Resume, SRC)),
        Some(RefusalKind::Denied)
    );
}

#[test]
fn behavior_change_while_paused_cancels_pause() {
    let mut s = in_behavior(Walk);
    s.handle(1.0, &Command::Pause, SRC).unwrap();
    s.handle(1.0, &Command::SetBehavior(Stand), SRC).unwrap();
    assert!(!s.paused());
    assert_eq!(s.behavior(), Stand);
    assert_eq!(
        kind(s.handle(1.0, &Command::Resume, SRC)),
        Some(RefusalKind::Denied)
    );
    // The other walk is a different mode too: it starts afresh and the pause is gone.
    let mut s = in_behavior(Walk);
    s.handle(1.0, &Command::Pause, SRC).unwrap();
    s.take_actions();
    s.handle(1.0, &Command::SetBehavior(ReactiveWalk), SRC)
        .unwrap();
    assert!(!s.paused());
    assert_eq!(
        s.take_actions().switch,
        Some(Switch {
            kind: ReactiveWalk,
            how: SwitchHow::Start
        })
    );
}

/// A ground station that re-sends the mode its HEARTBEAT shows (reactive stand, Rover's
/// HOLD) while paused must not un-pause the robot; the paused walk's own mode resumes it.
#[test]
fn repeated_mode_while_paused_keeps_the_pause() {
    for walk in [Walk, ReactiveWalk] {
        let mut s = in_behavior(walk);
        s.handle(1.0, &Command::Pause, SRC).unwrap();
        s.take_actions();
        for t in [1.1, 1.2, 1.3] {
            s.handle(t, &Command::SetBehavior(ReactiveStand), SRC)
                .unwrap();
        }
        assert!(s.paused(), "{walk:?}");
        assert_eq!(s.paused_behavior(), Some(walk));
        assert!(s.take_actions().is_empty(), "nothing switches");
        s.handle(2.0, &Command::SetBehavior(walk), SRC).unwrap();
        assert!(!s.paused());
        assert_eq!(s.behavior(), walk);
        assert_eq!(
            s.take_actions().switch,
            Some(Switch {
                kind: walk,
                how: SwitchHow::Resume
            })
        );
        assert!(s.last_event().unwrap().text.starts_with("resumed"));
    }
}

/// Decided (docs/behaviors.md): the walk command is the operator's
/// setting, not a behavior, so no state refuses it; the walks follow it once one runs.
#[test]
fn walk_command_is_accepted_in_every_state() {
    let walk = Command::Walk {
        speed: 0.4,
        turn: -0.2,
    };
    let mut fault = in_behavior(Stand);
    fault.handle(1.0, &Command::Estop, SRC).unwrap();
    // (Starting takes it too: `starting_to_standby_and_commands_while_starting`.)
    let mut states = vec![standby(), fault];
    states.extend(BehaviorKind::ALL.into_iter().map(in_behavior));
    for mut s in states {
        let before = (s.state(), s.behavior());
        s.take_actions();
        assert!(s.handle(2.0, &walk, SRC).is_ok(), "{before:?}");
        assert_eq!(s.walk_command(), (0.4, -0.2));
        assert_eq!(s.take_actions().walk, Some((0.4, -0.2)), "{before:?}");
        assert_eq!((s.state(), s.behavior()), before, "nothing else changes");
    }
}

#[test]
fn walk_command_validation() {
    let mut s = in_behavior(Walk);
    assert!(
        s.handle(
            1.0,
            &Command::Walk {
                speed: -1.0,
                turn: 0.3
            },
            SRC
        )
        .is_ok()
    );
    assert_eq!(s.take_actions().walk, Some((-1.0, 0.3)));
    for (sp, tu) in [
        (1.5, 0.0),
        (0.0, -1.01),
        (f64::NAN, 0.0),
        (0.0, f64::INFINITY),
    ] {
        let e = s
            .handle(
                1.0,
                &Command::Walk {
                    speed: sp,
                    turn: tu,
                },
                SRC,
            )
            .unwrap_err();
        assert_eq!(e.kind, RefusalKind::InvalidValue, "{sp} {tu}");
    }
    assert_eq!(s.walk_command(), (-1.0, 0.3));
}

#[test]
fn set_params_through_the_table() {
    let mut s = armed();
    assert!(
        s.handle(
            1.0,
            &Command::SetParams(vec![("RS_K_MEAN".into(), 1.5)]),
            SRC
        )
        .is_ok()
    );
    let a = s.take_actions();
    assert_eq!(a.config.unwrap().reactive_stand.k_mean, 1.5);
    assert_eq!(s.config().reactive_stand.k_mean, 1.5);
    let e = s
        .handle(
            1.0,
            &Command::SetParams(vec![("RS_K_MEAN".into(), 99.0)]),
            SRC,
        )
        .unwrap_err();
    assert_eq!(e.kind, RefusalKind::InvalidValue);
    assert!(e.reason.contains("RS_K_MEAN"), "{}", e.reason);
    let e = s
        .handle(1.0, &Command::SetParams(vec![("NOPE".into(), 1.0)]), SRC)
        .unwrap_err();
    assert!(e.reason.contains("unknown parameter NOPE"));
    assert_eq!(
        kind(s.handle(1.0, &Command::SetParams(vec![]), SRC)),
        Some(RefusalKind::InvalidValue)
    );
    assert_eq!(s.config().reactive_stand.k_mean, 1.5, "all or nothing");
}

/// Legs 3..6 on `can1`, whose link goes down: stale first (a warning naming the bus, no
/// fault), then offline — a fault per leg that names the bus; legs 0..3 are not faulted.
#[test]
fn a_bus_down_is_named_in_the_warnings_and_faults_of_its_legs_only() {
    let mut cfg = Config::default();
    for leg in &mut cfg.legs[3..] {
        leg.bus = Some("can1".into());
    }
    let mut s = sup(&ValidConfig::new(cfg).unwrap());
    s.drives_ready(0.0);
    s.check(0.0, &healthy());
    s.handle(0.1, &Command::Arm(true), SRC).unwrap();
    s.take_actions();
    let mut h = healthy();
    for k in 3..6 {
        h.stale[k] = true;
        h.link_down[k] = true;
    }
    s.check(1.0, &h);
    assert_eq!(s.state(), SystemState::Active, "stale is not a fault");
    for k in 3..6 {
        assert!(
            s.warnings()
                .iter()
                .any(|w| w.starts_with(&format!("leg {k} (")) && w.contains("CAN bus can1 down")),
            "{:?}",
            s.warnings()
        );
    }
    for k in 3..6 {
        h.online[k] = false;
    }
    s.check(1.3, &h);
    assert_eq!(s.state(), SystemState::Fault);
    assert_eq!(s.faults().len(), 3, "{:?}", s.faults());
    assert!(
        s.faults()
            .iter()
            .all(|f| f.contains("offline: CAN bus can1 down")),
        "{:?}",
        s.faults()
    );
    assert!(s.faults()[0].starts_with("leg 3 (right_front)"));
}

#[test]
fn offline_axis_faults_names_leg_and_clears_on_disarm() {
    let mut s = in_behavior(Stand);
    let mut h = healthy();
    h.online[2] = false;
    s.check(2.0, &h);
    assert_eq!(s.state(), SystemState::Fault);
    let a = s.take_actions();
    assert!(a.fault_hold);
    assert!(
        s.faults()[0].contains("leg 2 (left_rear) offline"),
        "{:?}",
        s.faults()
    );
    assert_eq!(s.last_event().unwrap().severity, Severity::Critical);
    // Same cause again: no duplicate.
    let n = s.last_event().unwrap().id;
    s.check(2.005, &h);
    assert_eq!(s.last_event().unwrap().id, n);
    // Refusals in fault.
    for c in [
        Command::SetBehavior(Sit),
        Command::Arm(true),
        Command::Pause,
    ] {
        let e = s.handle(2.1, &c, SRC).unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied, "{c:?}");
    }
    // Disarm while the leg is still offline: axes idle, fault stays.
    assert!(s.handle(2.2, &Command::Arm(false), SRC).is_ok());
    assert!(s.take_actions().disarm);
    assert_eq!(s.state(), SystemState::Fault);
    // Leg back: the fault clears by itself (no second disarm), and arming works.
    let mut back = healthy();
    back.closed_loop = [false; LEG_COUNT];
    s.check(3.0, &back);
    assert_eq!(s.state(), SystemState::Standby);
    assert!(
        s.take_actions().disarm,
        "the drives' latched errors are cleared"
    );
    assert!(s.faults().is_empty());
    assert!(s.last_event().unwrap().text.contains("fault cleared"));
    assert!(s.handle(3.1, &Command::Arm(true), SRC).is_ok());
}

#[test]
fn one_disarm_clears_an_axis_error_once_the_drive_cleared_it() {
    let mut s = in_behavior(Stand);
    let mut h = healthy();
    h.axis_errors[1] = axis_error::MOTOR_OVER_TEMP;
    s.check(2.0, &h);
    assert_eq!(s.state(), SystemState::Fault);
    // The disarm asks the drives to clear their errors; this cycle's feedback still has it.
    s.handle(2.1, &Command::Arm(false), SRC).unwrap();
    assert!(s.take_actions().disarm);
    assert_eq!(s.state(), SystemState::Fault);
    assert!(s.last_event().unwrap().text.contains("the fault remains"));
    // Still reported: stays.
    s.check(2.105, &h);
    assert_eq!(s.state(), SystemState::Fault);
    // The drive cleared it (and is idle): standby at once, arm accepted.
    let mut idle = healthy();
    idle.closed_loop = [false; LEG_COUNT];
    s.check(2.11, &idle);
    assert_eq!(s.state(), SystemState::Standby);
    assert!(s.faults().is_empty());
    assert!(s.handle(2.2, &Command::Arm(true), SRC).is_ok());
    assert_eq!(s.state(), SystemState::Active);
}

#[test]
fn an_armed_fault_never_clears_by_itself() {
    let mut s = in_behavior(Stand);
    let mut h = healthy();
    h.online[3] = false;
    s.check(2.0, &h);
    assert_eq!(s.state(), SystemState::Fault);
    s.check(2.5, &healthy());
    assert_eq!(s.state(), SystemState::Fault, "armed: only a disarm clears");
    s.handle(2.6, &Command::Arm(false), SRC).unwrap();
    assert_eq!(s.state(), SystemState::Standby);
}

#[test]
fn axis_error_and_closed_loop_loss_fault() {
    let mut s = in_behavior(Walk);
    let mut h = healthy();
    h.axis_errors[5] = axis_error::MOTOR_OVER_TEMP;
    s.check(2.0, &h);
    assert_eq!(s.state(), SystemState::Fault);
    assert!(s.faults()[0].contains("leg 5 (right_rear) axis error MOTOR_OVER_TEMP"));

    let mut s = armed();
    let mut h = healthy();
    h.closed_loop[0] = false;
    s.check(0.1, &h); // within the arming grace period
    assert_eq!(s.state(), SystemState::Active);
    s.check(0.6, &h);
    assert_eq!(s.state(), SystemState::Fault);
    assert!(s.faults()[0].contains("closed-loop"));
}

#[test]
fn estop_always_faults_and_disarm_clears() {
    for b in [Sit, Stand, Walk] {
        let mut s = in_behavior(b);
        assert!(s.handle(1.0, &Command::Estop, SRC).is_ok());
        let a = s.take_actions();
        assert!(a.estop);
        assert_eq!(s.state(), SystemState::Fault);
        assert!(!s.armed());
        assert_eq!(s.last_event().unwrap().severity, Severity::Emergency);
        assert_eq!(
            kind(s.handle(1.0, &Command::Arm(true), SRC)),
            Some(RefusalKind::Denied)
        );
        s.handle(1.1, &Command::Arm(false), SRC).unwrap();
        assert_eq!(s.state(), SystemState::Standby);
    }
    let mut s = standby();
    s.handle(0.0, &Command::Estop, SRC).unwrap();
    assert_eq!(s.state(), SystemState::Fault);
}

#[test]
fn over_temperature_warns_derates_then_reactive_stand() {
    let mut s = in_behavior(Walk);
    let mut h = healthy();
    // Warning at 80 % of 125 °C = 100 °C, critical at 125 − 5 = 120 °C.
    h.winding_temp_c[1] = 99.0;
    s.check(1.0, &h);
    assert!(!s.over_temp_warning());
    assert_eq!(s.derate(), 1.0);
    h.winding_temp_c[1] = 110.0; // halfway: 1 − 0.5·0.7 = 0.65
    s.check(1.1, &h);
    assert!(s.over_temp_warning());
    assert!((s.derate() - 0.65).abs() < 1e-9, "{}", s.derate());
    assert_eq!(s.last_event().unwrap().severity, Severity::Warning);
    assert!(s.warnings()[0].contains("leg 1"));
    assert_eq!(s.behavior(), Walk);
    h.winding_temp_c[1] = 119.9;
    s.check(1.15, &h);
    assert_eq!(s.behavior(), Walk, "below the critical level");
    h.winding_temp_c[1] = 120.0;
    s.check(1.2, &h);
    assert!((s.derate() - 0.3).abs() < 1e-9);
    assert_eq!(s.behavior(), ReactiveStand);
    assert_eq!(s.take_actions().switch.map(|x| x.kind), Some(ReactiveStand));
    assert_eq!(s.state(), SystemState::Active);
    // While hot: walking and stand refused, sit allowed.
    let e = s.handle(1.3, &Command::SetBehavior(Walk), SRC).unwrap_err();
    assert!(
        e.reason.contains("maximum winding temperature"),
        "{}",
        e.reason
    );
    assert_eq!(
        kind(s.handle(1.3, &Command::SetBehavior(Stand), SRC)),
        Some(RefusalKind::Denied)
    );
    // Hysteresis: 119 °C is still critical, 117 °C is not.
    h.winding_temp_c[1] = 119.0;
    s.check(1.4, &h);
    assert!(s.over_temp_critical());
    h.winding_temp_c[1] = 117.0;
    s.check(1.5, &h);
    assert!(!s.over_temp_critical() && s.over_temp_warning());
    assert!(s.handle(1.6, &Command::SetBehavior(Walk), SRC).is_ok());
    h.winding_temp_c[1] = 60.0;
    s.check(1.7, &h);
    assert!(!s.over_temp_warning());
    assert_eq!(s.derate(), 1.0);
}

#[test]
fn over_temperature_while_sitting_stays_sitting() {
    let mut s = in_behavior(Sit);
    let mut h = healthy();
    h.winding_temp_c[0] = 130.0;
    s.check(1.0, &h);
    assert_eq!(s.behavior(), Sit);
    assert!(s.take_actions().switch.is_none());
}

/// A standing robot whose leg 2 trips an axis error holds the others; when a held winding
/// reaches the critical level the healthy axes sit (once, with a critical event, a warning,
/// behavior `sit` on the links), the state stays `fault`, a second critical winding does not
/// restart it, and a disarm clears it as it clears the hold.
#[test]
fn a_winding_still_critical_in_the_reactive_stand_sits_the_robot() {
    // The over-temperature failsafe's reactive stand, from a walk.
    let mut s = in_behavior(Walk);
    let mut h = healthy();
    h.winding_temp_c[1] = 121.0;
    s.check(1.0, &h);
    assert_eq!(s.take_actions().switch.map(|w| w.kind), Some(ReactiveStand));
    assert_eq!(s.behavior(), ReactiveStand);
    // Still critical, but not yet for HOT_STAND_SIT_S: the stand stays.
    s.check(1.0 + HOT_STAND_SIT_S - 0.01, &h);
    assert!(s.take_actions().switch.is_none());
    assert_eq!(s.behavior(), ReactiveStand);
    s.check(1.0 + HOT_STAND_SIT_S, &h);
    let a = s.take_actions();
    assert_eq!(
        a.switch.map(|w| (w.kind, w.how)),
        Some((Sit, SwitchHow::Start))
    );
    assert_eq!(s.behavior(), Sit);
    let e = s.last_event().unwrap();
    assert_eq!(e.severity, Severity::Critical);
    assert!(
        e.text
            .starts_with("over-temperature: leg 1 (left_middle) still critical after 10 s"),
        "{}",
        e.text
    );
    // Sitting, nothing more happens.
    s.check(1.0 + 3.0 * HOT_STAND_SIT_S, &h);
    assert!(s.take_actions().is_empty());
    // A winding that cools below critical in the stand restarts the clock.
    let mut s = in_behavior(ReactiveStand);
    let _ = s.take_actions();
    s.check(0.0, &h);
    h.winding_temp_c[1] = 110.0;
    s.check(HOT_STAND_SIT_S * 0.9, &h);
    h.winding_temp_c[1] = 121.0;
    s.check(HOT_STAND_SIT_S * 1.1, &h);
    assert!(s.take_actions().switch.is_none(), "the clock restarted");
    s.check(HOT_STAND_SIT_S * 2.1, &h);
    assert_eq!(s.take_actions().switch.map(|w| w.kind), Some(Sit));
    // Only the reactive stand: a plain stand goes through the failsafe first, and a
    // disarmed robot does nothing.
    let mut s = in_behavior(Sit);
    let _ = s.take_actions();
    s.check(0.0, &h);
    s.check(2.0 * HOT_STAND_SIT_S, &h);
    assert!(s.take_actions().switch.is_none());
}

#[test]
fn over_temperature_in_the_fault_hold_lowers_the_body_once() {
    let mut s = in_behavior(Stand);
    let mut h = healthy();
    h.axis_errors[2] = axis_error::VELOCITY_LIMIT_VIOLATION;
    s.check(2.0, &h);
    assert_eq!(s.state(), SystemState::Fault);
    let a = s.take_actions();
    assert!(a.fault_hold && !a.fault_lower);
    assert_eq!(s.faulted_legs(), [false, false, true, false, false, false]);
    // Warm but below the warning level (100 °C): still holding.
    h.winding_temp_c[4] = 99.9;
    s.check(2.1, &h);
    assert!(!s.take_actions().fault_lower);
    assert!(!s.lowering_in_fault());
    // At the warning level (where the derating starts, which could balance the held leg's
    // heat just below critical): lower the body, in this cycle.
    h.winding_temp_c[4] = 100.4;
    s.check(2.2, &h);
    let a = s.take_actions();
    assert!(a.fault_lower, "{a:?}");
    assert!(!a.fault_hold && a.switch.is_none() && !a.disarm);
    assert!(s.lowering_in_fault());
    assert_eq!(s.state(), SystemState::Fault, "the fault is not cleared");
    assert!(s.armed());
    assert_eq!(
        s.behavior(),
        Sit,
        "the links report what the healthy axes run"
    );
    let e = s.last_event().unwrap();
    assert_eq!(e.severity, Severity::Critical);
    assert_eq!(
        e.text,
        "over-temperature in fault hold: leg 4 (right_middle) at 100.4 °C; lowering the body to the ground"
    );
    assert!(
        s.warnings()
            .iter()
            .any(|w| w.contains("over-temperature in fault hold")),
        "{:?}",
        s.warnings()
    );
    assert!(s.faults()[0].contains("leg 2"), "the fault stays listed");
    // Not repeated: the next cycles, and a second critical winding.
    let n = s.last_event().unwrap().id;
    s.check(2.205, &h);
    assert!(s.take_actions().is_empty());
    assert_eq!(s.last_event().unwrap().id, n);
    h.winding_temp_c[0] = 121.0;
    s.check(2.21, &h);
    assert!(
        !s.take_actions().fault_lower,
        "a second winding: no restart"
    );
    let lowering_events = s
        .events()
        .iter()
        .filter(|e| e.text.contains("fault hold"))
        .count();
    assert_eq!(lowering_events, 1);
    assert!(
        s.last_event().unwrap().text.contains("leg 0"),
        "its level change is still said"
    );
    // Cooling below the hysteresis and heating again: still no restart.
    h.winding_temp_c = [60.0; LEG_COUNT];
    s.check(2.3, &h);
    h.winding_temp_c[4] = 121.0;
    s.check(2.4, &h);
    assert!(!s.take_actions().fault_lower);
    assert!(s.lowering_in_fault());
    // A further fault while lowering: named, no new hold or lowering.
    h.online[5] = false;
    s.check(2.5, &h);
    let a = s.take_actions();
    assert!(!a.fault_hold && !a.fault_lower);
    assert!(
        s.last_event()
            .unwrap()
            .text
            .contains("the other axes go on lowering the body")
    );
    assert_eq!(s.faulted_legs(), [false, false, true, false, false, true]);
    // Commands in fault are refused as before.
    for c in [Command::SetBehavior(Stand), Command::Arm(true)] {
        assert_eq!(kind(s.handle(2.6, &c, SRC)), Some(RefusalKind::Denied));
    }
    // Disarm: clears as before (the causes are still there: the fault stays), and nothing of
    // the lowering lingers, however hot.
    s.handle(2.7, &Command::Arm(false), SRC).unwrap();
    assert!(s.take_actions().disarm);
    assert!(!s.lowering_in_fault());
    s.check(2.8, &h);
    assert_eq!(s.state(), SystemState::Fault);
    assert!(!s.take_actions().fault_lower, "disarmed: nothing to lower");
    assert!(
        !s.warnings().iter().any(|w| w.contains("fault hold")),
        "{:?}",
        s.warnings()
    );
    // Causes gone and cool: standby, then arm again.
    let mut ok = healthy();
    ok.closed_loop = [false; LEG_COUNT];
    s.check(3.0, &ok);
    assert_eq!(s.state(), SystemState::Standby);
    assert!(s.handle(3.1, &Command::Arm(true), SRC).is_ok());
}

/// The lowering is for the armed fault hold only: an active robot gets the reactive stand,
/// a disarmed one nothing, an estop (every axis idle) nothing; a winding already critical
/// when the fault comes lowers the body in that same cycle, after the hold.
#[test]
fn the_fault_hold_lowering_needs_an_armed_fault() {
    let hot = |mut h: Health| {
        h.winding_temp_c[1] = 122.0;
        h
    };
    // Active, standing: the over-temperature failsafe, not the lowering.
    let mut s = in_behavior(Stand);
    s.check(2.0, &hot(healthy()));
    let a = s.take_actions();
    assert!(!a.fault_lower);
    assert_eq!(a.switch.map(|x| x.kind), Some(ReactiveStand));
    // ... then the fault: hold and lower at once.
    let mut h = hot(healthy());
    h.online[3] = false;
    s.check(2.1, &h);
    let a = s.take_actions();
    assert!(a.fault_hold && a.fault_lower, "{a:?}");
    assert!(a.switch.is_none());
    assert_eq!(s.state(), SystemState::Fault);
    assert!(
        s.last_event()
            .unwrap()
            .text
            .starts_with("over-temperature in fault hold: leg 1 (left_middle) at 122.0 °C")
    );
    // Standby: nothing.
    let mut s = standby();
    s.check(1.0, &hot(Health::nominal(25.0)));
    assert!(!s.take_actions().fault_lower);
    assert!(!s.lowering_in_fault());
    // Estop: a fault, but disarmed.
    let mut s = in_behavior(Stand);
    s.handle(1.0, &Command::Estop, SRC).unwrap();
    s.take_actions();
    s.check(1.1, &hot(healthy()));
    assert!(!s.take_actions().fault_lower);
    assert!(!s.lowering_in_fault());
    assert_eq!(s.faulted_legs(), [false; LEG_COUNT]);
    // Estop while lowering: idle, and the lowering is over.
    let mut s = in_behavior(Walk);
    let mut h = hot(healthy());
    h.axis_errors[0] = axis_error::VELOCITY_LIMIT_VIOLATION;
    s.check(2.0, &h);
    assert!(s.take_actions().fault_lower);
    s.handle(2.1, &Command::Estop, SRC).unwrap();
    let a = s.take_actions();
    assert!(a.estop && !a.fault_lower);
    assert!(!s.lowering_in_fault());
}

/// The failsafe is timed here, in loop time, from the heartbeats the endpoint reports: once
/// FS_GCS_TIMEOUT after the last one, not before, once only; a report without a new
/// heartbeat (a station leaving the table) does not clear it, the next heartbeat does.
#[test]
fn the_gcs_failsafe_is_timed_in_loop_time_from_reported_heartbeats() {
    let heard = |age_s: f64, stations: u32| GcsLinkState {
        connected: stations > 0,
        stations,
        last_heartbeat_age_s: Some(age_s),
        failsafe_active: false,
    };
    let mut s = in_behavior(Walk);
    // No ground station ever: no failsafe however long.
    s.check(100.0, &healthy());
    assert!(!s.gcs().failsafe_active && !s.paused());
    s.handle(
        100.0,
        &Command::GcsLink(heard(0.0, 1)),
        CommandSource::Mavlink,
    )
    .unwrap();
    s.check(104.99, &healthy());
    assert!(
        !s.gcs().failsafe_active && !s.paused(),
        "before the timeout"
    );
    s.check(105.0, &healthy());
    assert!(s.gcs().failsafe_active);
    assert!(s.paused(), "a walk pauses the cycle the failsafe fires");
    assert_eq!(
        s.last_event().unwrap().text,
        "GCS failsafe: pause-and-stand"
    );
    let events = s.events().len();
    s.check(106.0, &healthy());
    assert_eq!(s.events().len(), events, "fires once");
    // The station leaves the table: a report, but no heartbeat.
    s.handle(
        110.0,
        &Command::GcsLink(heard(10.0, 0)),
        CommandSource::Mavlink,
    )
    .unwrap();
    s.check(110.0, &healthy());
    assert!(s.gcs().failsafe_active, "no heartbeat, no clearing");
    assert_eq!(s.events().len(), events);
    // A new heartbeat clears it; losing it again fires again.
    s.handle(
        111.0,
        &Command::GcsLink(heard(0.0, 1)),
        CommandSource::Mavlink,
    )
    .unwrap();
    s.check(111.0, &healthy());
    assert!(!s.gcs().failsafe_active);
    s.check(116.0, &healthy());
    assert!(s.gcs().failsafe_active);
    // FS_GCS_TIMEOUT is a live parameter: a longer one holds off the next firing.
    s.handle(
        117.0,
        &Command::GcsLink(heard(0.0, 1)),
        CommandSource::Mavlink,
    )
    .unwrap();
    s.handle(
        117.0,
        &Command::SetParams(vec![("FS_GCS_TIMEOUT".into(), 20.0)]),
        CommandSource::Mavlink,
    )
    .unwrap();
    s.check(130.0, &healthy());
    assert!(!s.gcs().failsafe_active);
    s.check(137.0, &healthy());
    assert!(s.gcs().failsafe_active);
}

#[test]
fn gcs_lost_pauses_walk_only() {
    let mut s = in_behavior(ReactiveWalk);
    s.handle(1.0, &Command::GcsLost, CommandSource::Mavlink)
        .unwrap();
    assert!(s.paused());
    assert_eq!(s.paused_behavior(), Some(ReactiveWalk));
    assert_eq!(
        s.last_event().unwrap().text,
        "GCS failsafe: pause-and-stand"
    );
    assert!(s.gcs().failsafe_active);
    let mut s = in_behavior(Stand);
    s.handle(1.0, &Command::GcsLost, CommandSource::Mavlink)
        .unwrap();
    assert!(!s.paused());
    assert_eq!(s.behavior(), Stand);
    // GcsLink is stored.
    let link = GcsLinkState {
        connected: true,
        stations: 2,
        last_heartbeat_age_s: Some(0.3),
        failsafe_active: false,
    };
    s.handle(1.0, &Command::GcsLink(link.clone()), CommandSource::Mavlink)
        .unwrap();
    assert_eq!(s.gcs(), &link);
}

#[test]
fn event_ids_increase_and_arc_changes_only_with_events() {
    let mut s = standby();
    let a = s.events();
    let b = s.events();
    assert!(Arc::ptr_eq(&a, &b));
    s.handle(0.0, &Command::Arm(true), SRC).unwrap();
    s.handle(0.0, &Command::SetBehavior(Stand), SRC).unwrap();
    let c = s.events();
    assert!(!Arc::ptr_eq(&a, &c));
    let ids: Vec<u64> = c.iter().map(|e| e.id).collect();
    assert!(ids.windows(2).all(|w| w[1] == w[0] + 1), "{ids:?}");
    for i in 0..(MAX_EVENTS + 10) {
        s.handle(
            i as f64,
            &Command::SetBehavior(if i % 2 == 0 { Sit } else { Stand }),
            SRC,
        )
        .unwrap();
    }
    assert_eq!(s.events().len(), MAX_EVENTS);
}

#[test]
fn the_tilt_guard_pauses_the_walk_once() {
    for kind in [Walk, ReactiveWalk] {
        let mut s = in_behavior(kind);
        let status = |why: Option<&str>| BehaviorStatus {
            walk: Some(crate::behavior::WalkStatus {
                stall: None,
                yielding: [false; LEG_COUNT],
                heat_speed_factor: 1.0,
                stall_clock_factor: 1.0,
                off_feet: None,
                tilt_clock_factor: 0.2,
                tilt_stop: why.map(String::from),
            }),
            ..BehaviorStatus::default()
        };
        s.note_behavior_status(2.0, &status(None));
        assert!(s.take_actions().is_empty());
        s.note_behavior_status(3.0, &status(Some("body pitch +41°")));
        assert!(s.paused(), "{kind:?}");
        assert_eq!(s.paused_behavior(), Some(kind));
        assert_eq!(
            s.take_actions().switch,
            Some(Switch {
                kind: ReactiveStand,
                how: SwitchHow::Pause
            })
        );
        let ev = s.last_event().unwrap();
        assert_eq!(ev.severity, Severity::Warning);
        assert!(
            ev.text.starts_with("walk paused by the tilt guard"),
            "{}",
            ev.text
        );
        // Resume walks on.
        s.handle(4.0, &Command::Resume, SRC).unwrap();
        assert_eq!(s.behavior(), kind);
    }
}

#[test]
fn a_walk_that_finds_the_robot_upside_down_stops_into_the_stand_once() {
    use crate::behavior::WalkStatus;
    let walk = |off_feet: Option<&str>| BehaviorStatus {
        walk: Some(WalkStatus {
            stall: None,
            yielding: [false; LEG_COUNT],
            heat_speed_factor: 1.0,
            stall_clock_factor: 1.0,
            off_feet: off_feet.map(String::from),
            tilt_clock_factor: 1.0,
            tilt_stop: None,
        }),
        ..BehaviorStatus::default()
    };
    for kind in [Walk, ReactiveWalk] {
        let mut s = in_behavior(kind);
        s.note_behavior_status(2.0, &walk(None));
        assert_eq!(s.behavior(), kind);
        assert!(s.take_actions().switch.is_none());
        s.note_behavior_status(3.0, &walk(Some("the robot looks upside down: …")));
        assert_eq!(s.behavior(), Stand);
        assert_eq!(s.state(), SystemState::Active);
        let sw = s.take_actions().switch.expect("a switch");
        assert_eq!(sw.kind, Stand);
        let e = s.last_event().unwrap();
        assert_eq!(e.severity, Severity::Critical);
        assert!(
            e.text
                .starts_with("walk stopped: the robot looks upside down"),
            "{}",
            e.text
        );
        // Once: the walk is over, nothing more is switched or reported.
        let n = e.id;
        s.note_behavior_status(3.1, &walk(Some("the robot looks upside down: …")));
        assert!(s.take_actions().switch.is_none());
        assert_eq!(s.last_event().unwrap().id, n);
    }
}

#[test]
fn reactive_convergence_events() {
    let mut s = in_behavior(ReactiveStand);
    let n = s.last_event().unwrap().id;
    s.note_behavior_status(2.0, &BehaviorStatus::default());
    assert_eq!(s.last_event().unwrap().id, n);
    s.note_behavior_status(
        3.0,
        &BehaviorStatus {
            converged: true,
            converge_time_s: Some(1.25),
            reengagements: 0,
            backoff: None,
            walk: None,
            body_tilt: Some(crate::behavior::BodyTilt {
                start_roll_rad: 0.0,
                start_pitch_rad: 10f64.to_radians(),
                roll_rad: 0.5f64.to_radians(),
                pitch_rad: 4f64.to_radians(),
            }),
        },
    );
    assert_eq!(
        s.last_event().unwrap().text,
        "reactive stand converged in 1.25 s: body pitch +10.0° → +4.0°, roll +0.0° → +0.5°"
    );
    s.note_behavior_status(
        4.0,
        &BehaviorStatus {
            converged: false,
            converge_time_s: None,
            reengagements: 1,
            backoff: None,
            walk: None,
            body_tilt: None,
        },
    );
    assert!(s.last_event().unwrap().text.contains("re-engaged"));
    let backed = |count: u32| BehaviorStatus {
        reengagements: 1,
        backoff: Some(crate::behavior::reactive_stand::Backoff {
            count,
            reason: "static cost rose".into(),
        }),
        ..BehaviorStatus::default()
    };
    s.note_behavior_status(5.0, &backed(1));
    let e = s.last_event().unwrap();
    assert_eq!(e.text, "reactive stand backed off: static cost rose");
    assert_eq!(e.severity, Severity::Warning);
    let n = e.id;
    // Reported once per back-off, not every cycle.
    s.note_behavior_status(5.1, &backed(1));
    assert_eq!(s.last_event().unwrap().id, n);
}
