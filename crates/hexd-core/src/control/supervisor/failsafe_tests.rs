//! The failsafe table's own tests: the table is whole, the precedence rule, one test per row
//! (its condition fires its action and leaves its event), and the generated page.

use super::checks::Pass;
use super::failsafe::{Action, FAILSAFES, Failsafe, When, markdown, row};
use super::*;
use crate::behavior::WalkStatus;
use crate::control::api::{Command, CommandSource};

const SRC: CommandSource = CommandSource::Http;

fn healthy() -> Health {
    let mut h = Health::nominal(25.0);
    h.closed_loop = [true; LEG_COUNT];
    h
}

/// Armed in `kind` at t = 1 s (through the allowed transitions), actions taken.
fn active(kind: BehaviorKind) -> Supervisor {
    let mut s = Supervisor::new(&ValidConfig::default());
    s.drives_ready(0.0);
    s.check(0.0, &healthy());
    s.handle(0.0, &Command::Arm(true), SRC).unwrap();
    let path: &[BehaviorKind] = match kind {
        BehaviorKind::Sit => &[],
        BehaviorKind::Stand => &[BehaviorKind::Stand],
        BehaviorKind::ReactiveStand => &[BehaviorKind::Stand, BehaviorKind::ReactiveStand],
        k => &[BehaviorKind::Stand, k],
    };
    for &b in path {
        s.handle(1.0, &Command::SetBehavior(b), SRC).unwrap();
    }
    s.check(1.0, &healthy());
    s.take_actions();
    assert_eq!(s.behavior(), kind);
    s
}

fn at_temp(c: f64) -> Health {
    let mut h = healthy();
    h.winding_temp_c[2] = c;
    h
}

fn th() -> Thresholds {
    Thresholds::new(&ValidConfig::default())
}

fn walk_status(f: impl FnOnce(&mut WalkStatus)) -> BehaviorStatus {
    let mut w = WalkStatus {
        stall: None,
        yielding: [false; LEG_COUNT],
        heat_speed_factor: 1.0,
        stall_clock_factor: 1.0,
        off_feet: None,
        tilt_clock_factor: 1.0,
        tilt_stop: None,
    };
    f(&mut w);
    BehaviorStatus {
        walk: Some(w),
        ..BehaviorStatus::default()
    }
}

fn last_text(s: &Supervisor) -> String {
    s.last_event().map(|e| e.text.clone()).unwrap_or_default()
}

fn switch(kind: BehaviorKind, how: SwitchHow) -> Option<Switch> {
    Some(Switch { kind, how })
}

#[test]
fn every_failsafe_has_one_row_and_cycle_rows_come_first() {
    use Failsafe::*;
    let all = [
        OverTemperature,
        OverTemperatureCritical,
        HotStand,
        GcsLoss,
        DriveFault,
        FaultHoldHeat,
        StaleFeedback,
        ThermalLimp,
        UpsideDown,
        TiltGuard,
        WalkHeat,
    ];
    assert_eq!(all.len(), FAILSAFES.len());
    for f in all {
        assert_eq!(
            FAILSAFES.iter().filter(|r| r.failsafe == f).count(),
            1,
            "{f:?}"
        );
        assert_eq!(row(f).failsafe, f);
    }
    let names: std::collections::HashSet<_> = FAILSAFES.iter().map(|r| r.name).collect();
    assert_eq!(names.len(), FAILSAFES.len(), "names are unique");
    let first_walk = FAILSAFES.iter().position(|r| r.when == When::WalkStatus);
    assert!(
        FAILSAFES
            .iter()
            .skip(first_walk.unwrap_or(FAILSAFES.len()))
            .all(|r| r.when == When::WalkStatus)
    );
    // No cell may break the generated table.
    for r in &FAILSAFES {
        for cell in [r.condition, r.does, r.clear, r.cause, r.event] {
            assert!(
                !cell.contains('|') && !cell.contains('\n'),
                "{}: {cell}",
                r.name
            );
        }
    }
}

#[test]
fn precedence_is_the_order_of_the_actions() {
    let mut sorted = Action::ALL;
    sorted.sort();
    assert_eq!(sorted, Action::ALL, "ALL is in precedence order");
    for a in Action::ALL {
        assert!(!a.yields_to(None), "{a:?}: nothing taken yet");
        assert!(
            !a.yields_to(Some(a)),
            "{a:?}: an equal action does not yield"
        );
        for b in Action::ALL {
            let expect = a.moves() && a < b;
            assert_eq!(a.yields_to(Some(b)), expect, "{a:?} after {b:?}");
        }
    }
    assert!(!Action::Warn.moves() && !Action::Derate.moves());
    assert!(Action::FaultHold > Action::ReactiveStand && Action::LowerInFault > Action::FaultHold);
}

#[test]
fn an_outranked_action_is_left_out_and_its_event_says_so() {
    let mut s = active(BehaviorKind::Walk);
    let mut pass = Pass::default();
    assert!(s.carry_out(&mut pass, Action::Sit));
    assert_eq!(s.behavior(), BehaviorKind::Sit);
    s.take_actions();
    // A pause after a sit in one pass: no switch, the event names the winner.
    s.fire(
        &mut pass,
        Action::PauseAndStand,
        Severity::Warning,
        "x".into(),
    );
    assert!(s.take_actions().is_empty());
    assert!(!s.paused());
    assert_eq!(last_text(&s), "x (overridden by sit)");
    // A higher one still goes through.
    s.fire(&mut pass, Action::FaultHold, Severity::Critical, "y".into());
    assert_eq!(s.state(), SystemState::Fault);
    assert!(s.take_actions().fault_hold);
    assert_eq!(last_text(&s), "y");
}

#[test]
fn a_fault_in_the_cycle_a_winding_goes_critical_holds_instead_of_the_reactive_stand() {
    let mut s = active(BehaviorKind::Stand);
    let mut h = at_temp(th().critical_c + 1.0);
    h.online[4] = false;
    s.check(2.0, &h);
    let a = s.take_actions();
    assert_eq!(s.state(), SystemState::Fault);
    assert!(a.fault_hold);
    assert_eq!(
        a.switch, None,
        "the fault hold overrides the reactive stand"
    );
    // Both rows left their events, in table order; the fault-hold heat row lowers too.
    assert!(a.fault_lower);
    let texts: Vec<String> = s.events().iter().map(|e| e.text.clone()).collect();
    let pos = |p: &str| texts.iter().position(|t| t.starts_with(p));
    assert!(pos("over-temperature failsafe") < pos("fault: leg 4"));
    assert!(pos("fault: leg 4") < pos("over-temperature in fault hold"));
}

#[test]
fn row_over_temperature_derates() {
    let mut s = active(BehaviorKind::Stand);
    let t = th();
    s.check(2.0, &at_temp((t.warn_c + t.critical_c) / 2.0));
    assert!(s.derate() < 1.0 && s.derate() > t.derate_min);
    assert!(
        s.take_actions().is_empty(),
        "{:?}",
        row(Failsafe::OverTemperature).action
    );
    assert!(
        s.warnings()
            .iter()
            .any(|w| w.ends_with("over-temperature warning: derating"))
    );
}

#[test]
fn row_over_temperature_critical_starts_the_reactive_stand() {
    for (kind, how) in [
        (BehaviorKind::Stand, SwitchHow::Start),
        (BehaviorKind::Walk, SwitchHow::Pause),
    ] {
        let mut s = active(kind);
        s.check(2.0, &at_temp(th().critical_c));
        assert_eq!(
            s.take_actions().switch,
            switch(BehaviorKind::ReactiveStand, how)
        );
        assert!(
            last_text(&s).starts_with(&format!(
                "over-temperature failsafe: {} → reactive_stand",
                kind.name()
            )),
            "{}",
            last_text(&s)
        );
    }
}

#[test]
fn row_hot_stand_sits_after_its_time() {
    let mut s = active(BehaviorKind::ReactiveStand);
    let hot = at_temp(th().critical_c + 1.0);
    s.check(2.0, &hot);
    s.check(2.0 + HOT_STAND_SIT_S - 0.01, &hot);
    assert_eq!(s.behavior(), BehaviorKind::ReactiveStand);
    s.take_actions();
    s.check(2.0 + HOT_STAND_SIT_S, &hot);
    assert_eq!(
        s.take_actions().switch,
        switch(BehaviorKind::Sit, SwitchHow::Start)
    );
    assert!(last_text(&s).contains("still critical after 10 s of reactive stand; sitting"));
}

#[test]
fn row_gcs_loss_pauses_a_walk_and_clears_with_a_heartbeat() {
    let mut s = active(BehaviorKind::Walk);
    let heard = |age: f64| GcsLinkState {
        connected: true,
        stations: 1,
        last_heartbeat_age_s: Some(age),
        failsafe_active: false,
    };
    s.handle(1.0, &Command::GcsLink(heard(0.1)), CommandSource::Mavlink)
        .unwrap();
    let timeout = s.config().mavlink.gcs_timeout_s;
    s.check(1.0 + timeout, &healthy());
    assert!(s.gcs().failsafe_active);
    assert!(s.paused());
    assert_eq!(last_text(&s), "GCS failsafe: pause-and-stand");
    s.handle(9.0, &Command::GcsLink(heard(0.1)), CommandSource::Mavlink)
        .unwrap();
    assert!(!s.gcs().failsafe_active, "cleared by a fresh heartbeat");
}

#[test]
fn row_drive_fault_holds_and_clears_once_gone_after_a_disarm() {
    let mut s = active(BehaviorKind::Stand);
    let mut h = healthy();
    h.axis_errors[1] = 0x800;
    s.check(2.0, &h);
    let a = s.take_actions();
    assert_eq!(s.state(), SystemState::Fault);
    assert!(a.fault_hold && a.switch.is_none());
    assert!(
        last_text(&s).ends_with("; holding the other axes"),
        "{}",
        last_text(&s)
    );
    s.handle(3.0, &Command::Arm(false), SRC).unwrap();
    assert_eq!(s.state(), SystemState::Fault, "the error is still there");
    let mut idle = healthy();
    idle.closed_loop = [false; LEG_COUNT];
    s.check(3.1, &idle);
    assert_eq!(s.state(), SystemState::Standby);
    assert_eq!(last_text(&s), "fault cleared (its cause is gone): standby");
}

#[test]
fn row_fault_hold_heat_lowers_the_body_once() {
    let mut s = active(BehaviorKind::Stand);
    let mut h = healthy();
    h.online[0] = false;
    s.check(2.0, &h);
    s.take_actions();
    h.winding_temp_c[3] = th().warn_c + 0.5;
    s.check(2.1, &h);
    assert!(s.take_actions().fault_lower);
    assert!(s.lowering_in_fault());
    assert_eq!(s.behavior(), BehaviorKind::Sit);
    assert!(last_text(&s).starts_with("over-temperature in fault hold: leg 3"));
    s.check(2.2, &h);
    assert!(s.take_actions().is_empty(), "once per fault");
}

#[test]
fn row_stale_feedback_warns_without_a_fault() {
    let mut s = active(BehaviorKind::Stand);
    let mut h = healthy();
    h.stale[5] = true;
    s.check(2.0, &h);
    assert_eq!(s.state(), SystemState::Active);
    assert!(s.take_actions().is_empty());
    assert!(
        s.warnings()
            .iter()
            .any(|w| w.starts_with("leg 5") && w.ends_with("feedback stale: holding"))
    );
}

#[test]
fn row_thermal_limp_warns() {
    let mut s = active(BehaviorKind::Stand);
    let mut limp = [false; LEG_COUNT];
    limp[2] = true;
    s.set_limp(limp);
    s.check(2.0, &healthy());
    assert!(s.take_actions().is_empty());
    assert!(s.warnings().iter().any(|w| w.starts_with("leg 2")
        && w.ends_with("limp: winding at its thermal limit, no current until it cools")));
}

#[test]
fn row_upside_down_stops_the_walk_into_the_stand() {
    let mut s = active(BehaviorKind::ReactiveWalk);
    s.note_behavior_status(
        2.0,
        &walk_status(|w| w.off_feet = Some("legs loaded in flight".into())),
    );
    assert_eq!(
        s.take_actions().switch,
        switch(BehaviorKind::Stand, SwitchHow::Start)
    );
    assert_eq!(
        last_text(&s),
        "walk stopped: legs loaded in flight; standing (right the robot, then walk again)"
    );
}

#[test]
fn row_tilt_guard_pauses() {
    let mut s = active(BehaviorKind::Walk);
    s.note_behavior_status(2.0, &walk_status(|w| w.tilt_stop = Some("pitch".into())));
    assert_eq!(
        s.take_actions().switch,
        switch(BehaviorKind::ReactiveStand, SwitchHow::Pause)
    );
    assert_eq!(s.paused_behavior(), Some(BehaviorKind::Walk));
    assert!(last_text(&s).starts_with("walk paused by the tilt guard: pitch"));
}

#[test]
fn row_walk_heat_logs_the_slowdown_and_its_end() {
    let mut s = active(BehaviorKind::Walk);
    s.note_behavior_status(2.0, &walk_status(|w| w.heat_speed_factor = 0.7));
    assert!(s.take_actions().is_empty(), "the walk slows itself");
    assert!(last_text(&s).starts_with("walk slowing: the hottest winding is above"));
    s.note_behavior_status(3.0, &walk_status(|_| {}));
    assert_eq!(
        last_text(&s),
        "walk back to the commanded speed: windings cooler"
    );
}

/// `docs/failsafes.md` is the table rendered; `HEXD_WRITE_FAILSAFES=1` writes it.
#[test]
fn failsafe_page_is_generated_from_the_table() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/failsafes.md");
    let page = markdown();
    if std::env::var_os("HEXD_WRITE_FAILSAFES").is_some() {
        std::fs::write(&path, &page).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == page,
        "docs/failsafes.md differs from the table: run `HEXD_WRITE_FAILSAFES=1 cargo test -p hexd-core failsafe`"
    );
}
