//! The failsafe table: every failsafe of the supervisor as one row (condition → action, clear
//! condition, cause, event text), in the style of PX4's failsafe framework. The policy is
//! reviewed here, on one page; `docs/failsafes.md` is generated from [`FAILSAFES`] (a test
//! checks that the committed page is what the table renders).
//!
//! # Evaluation
//! [`Supervisor::check`](super::Supervisor::check) evaluates the rows marked
//! [`When::EveryCycle`] in table order, once per control cycle; the rows marked
//! [`When::WalkStatus`] are evaluated when the controller reports the walk's status, and
//! [`Failsafe::GcsLoss`] also when the MAVLink endpoint reports the station lost. A row's
//! evaluator judges its condition and latches what it must remember; carrying out the action
//! is written once, for every row, in the supervisor's `carry_out`.
//!
//! # Precedence
//! [`Action`] is ordered by precedence (its `Ord`): when two rows fire in one evaluation, an
//! action that moves the robot is carried out only if no higher-ranked one was carried out
//! before it in that same evaluation ([`Action::yields_to`]); its event is logged either way.
//! The table's order puts the rows so that a later row may override an earlier one (a fault in
//! the cycle in which a winding went critical holds the axes instead of starting the reactive
//! stand), and the evaluators' own conditions already exclude most clashes (the ground-station
//! failsafe pauses a walk only, and the over-temperature failsafe's reactive stand is no walk).

/// What a failsafe does, lowest precedence first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Action {
    /// A warning (and, where the row says, an event); nothing moves.
    Warn,
    /// Speed and current scaled down ([`Supervisor::derate`](super::Supervisor::derate)).
    Derate,
    /// Stop the walk in place into the reactive stand, remembering the walk for resume.
    PauseAndStand,
    /// Stop the walk (or leave the reactive stand) into the stand, which holds the legs still.
    Stand,
    /// Leave a stand or walk for the reactive stand, the stance with the least copper loss.
    ReactiveStand,
    /// Sit: the body on its belly, hip torques near zero.
    Sit,
    /// Enter `fault`: the axes that still answer hold where they are.
    FaultHold,
    /// In the fault hold, the healthy axes leave the hold and sit.
    LowerInFault,
}

impl Action {
    /// Every action, in precedence order.
    pub const ALL: [Action; 8] = [
        Action::Warn,
        Action::Derate,
        Action::PauseAndStand,
        Action::Stand,
        Action::ReactiveStand,
        Action::Sit,
        Action::FaultHold,
        Action::LowerInFault,
    ];

    /// This action changes what the legs do (a behavior switch or the fault hold).
    pub fn moves(self) -> bool {
        !matches!(self, Action::Warn | Action::Derate)
    }

    /// The one precedence rule: with `taken` already carried out in this evaluation, this
    /// action is left out (it yields) when it moves the robot and ranks below `taken`.
    pub fn yields_to(self, taken: Option<Action>) -> bool {
        self.moves() && taken.is_some_and(|t| self < t)
    }

    /// The action's name in the generated page.
    pub fn name(self) -> &'static str {
        match self {
            Action::Warn => "warn",
            Action::Derate => "derate",
            Action::PauseAndStand => "pause-and-stand",
            Action::Stand => "stand",
            Action::ReactiveStand => "reactive stand",
            Action::Sit => "sit",
            Action::FaultHold => "fault hold",
            Action::LowerInFault => "lower in fault",
        }
    }
}

/// The failsafes, one per row of [`FAILSAFES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Failsafe {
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
}

/// When a row is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum When {
    /// In [`Supervisor::check`](super::Supervisor::check), every control cycle.
    EveryCycle,
    /// When the controller reports the walk's status (`note_behavior_status`).
    WalkStatus,
}

/// One failsafe.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    pub failsafe: Failsafe,
    /// Short name (the generated page's first column).
    pub name: &'static str,
    pub when: When,
    /// When it fires.
    pub condition: &'static str,
    /// What it does ([`Row::action`] is its rank; this says it in words).
    pub action: Action,
    pub does: &'static str,
    /// When it stops applying.
    pub clear: &'static str,
    /// Why this action (the physical reason).
    pub cause: &'static str,
    /// The event or warning text it leaves (placeholders in angle brackets).
    pub event: &'static str,
}

/// The failsafe table, in evaluation order (see the module doc).
pub const FAILSAFES: [Row; 11] = [
    Row {
        failsafe: Failsafe::OverTemperature,
        name: "over-temperature",
        when: When::EveryCycle,
        condition: "a winding at or above `safety.temp_warn_fraction`·T_max",
        action: Action::Derate,
        does: "speed and current derated: 1 at the warning level, linearly down to `safety.derate_min_fraction` at the critical level",
        clear: "the winding below the warning level by `TEMP_HYSTERESIS_K`",
        cause: "copper loss heats the winding faster than it cools; less current, less heat",
        event: "warning `<leg> over-temperature warning: derating`; events on each level change",
    },
    Row {
        failsafe: Failsafe::OverTemperatureCritical,
        name: "over-temperature, critical",
        when: When::EveryCycle,
        condition: "a winding reaches T_max − `TEMP_CRITICAL_MARGIN_K` while active in stand, walk or reactive walk",
        action: Action::ReactiveStand,
        does: "switch to the reactive stand (a walk is stopped in place); only sit and reactive stand accepted, resume refused",
        clear: "every winding below the critical level by `TEMP_HYSTERESIS_K`",
        cause: "the drives trip at T_max itself; the reactive stand draws the least copper loss",
        event: "`over-temperature failsafe: <from> → reactive_stand (the stance with the least copper loss)`",
    },
    Row {
        failsafe: Failsafe::HotStand,
        name: "hot stand",
        when: When::EveryCycle,
        condition: "a winding still critical `HOT_STAND_SIT_S` (10 s) into a reactive stand, active and armed",
        action: Action::Sit,
        does: "sit",
        clear: "the clock restarts whenever no winding is critical or the behavior changes",
        cause: "a winding that stays critical in the reactive stand is not cooling there; only the sit unloads it before the drive's own trip",
        event: "`over-temperature: <legs> still critical after 10 s of reactive stand; sitting (…)`",
    },
    Row {
        failsafe: Failsafe::GcsLoss,
        name: "ground station lost",
        when: When::EveryCycle,
        condition: "no ground-station heartbeat for `mavlink.gcs_timeout_s` (FS_GCS_TIMEOUT) after the first one, or the endpoint reports the station lost",
        action: Action::PauseAndStand,
        does: "pause-and-stand when walking; otherwise only the event",
        clear: "a heartbeat younger than the timeout; a resume with the station connected",
        cause: "nobody can stop the walk any more (ArduPilot Rover's FS_GCS)",
        event: "`GCS failsafe: pause-and-stand`, or `ground station lost (already paused)` / `(not walking: nothing to pause)`",
    },
    Row {
        failsafe: Failsafe::DriveFault,
        name: "drive fault",
        when: When::EveryCycle,
        condition: "armed, an axis offline (nothing for `can.drive_timeout_ms`), reporting an axis error, or out of closed loop `ARM_GRACE_S` after arming",
        action: Action::FaultHold,
        does: "`fault` in the same cycle: the axes that still answer hold where they are, the faulted ones are left alone",
        clear: "disarm; then each cause clears once it is gone (the axis online and error-free again)",
        cause: "a leg that does not answer cannot be coordinated; holding the others keeps the body up",
        event: "`fault: <leg> offline`, `… axis error <bits>` or `… dropped out of closed-loop control`, then `; holding the other axes`",
    },
    Row {
        failsafe: Failsafe::FaultHoldHeat,
        name: "fault-hold heat",
        when: When::EveryCycle,
        condition: "in the fault hold (armed), a winding at or above the warning level",
        action: Action::LowerInFault,
        does: "the healthy axes leave the hold and sit; the state stays `fault`; once per fault",
        clear: "disarm (or estop)",
        cause: "holding a loaded stance has no thermal relief: the held legs would heat on to the drives' trip and an uncontrolled drop",
        event: "`over-temperature in fault hold: <legs at °C>; lowering the body to the ground`",
    },
    Row {
        failsafe: Failsafe::StaleFeedback,
        name: "stale feedback",
        when: When::EveryCycle,
        condition: "no encoder frame for `safety.stale_cycles` cycles",
        action: Action::Warn,
        does: "the safety stage holds that leg; a warning names it (`fault` comes at `can.drive_timeout_ms`, as a drive fault)",
        clear: "a fresh encoder frame",
        cause: "a few lost frames are not a fault, but a leg must not move on an old position",
        event: "warning `<leg> feedback stale: holding` (`: CAN bus <bus> down, holding` when its link is down)",
    },
    Row {
        failsafe: Failsafe::ThermalLimp,
        name: "thermal limp",
        when: When::EveryCycle,
        condition: "the current guard finds a winding at its thermal limit",
        action: Action::Warn,
        does: "that axis gets no current until it cools (the current guard); a warning names it",
        clear: "the winding cooled (the current guard)",
        cause: "the last layer before the drive's own trip at T_max",
        event: "warning `<leg> limp: winding at its thermal limit, no current until it cools`",
    },
    Row {
        failsafe: Failsafe::UpsideDown,
        name: "off its feet",
        when: When::WalkStatus,
        condition: "active, a walk finds the robot off its feet (upside down)",
        action: Action::Stand,
        does: "stop the walk into the stand, once",
        clear: "right the robot, then walk again",
        cause: "legs that walk a robot on its back only strike the ground and heat",
        event: "`walk stopped: <why>; standing (right the robot, then walk again)`",
    },
    Row {
        failsafe: Failsafe::TiltGuard,
        name: "tilt guard",
        when: When::WalkStatus,
        condition: "active and not paused, the walk's tilt guard stops it (`walk.tilt_guard`, a fresh IMU)",
        action: Action::PauseAndStand,
        does: "pause-and-stand, once",
        clear: "resume",
        cause: "stop before the body passes its tilt limit; the reactive stand holds it where it is",
        event: "`walk paused by the tilt guard: <why>; reactive stand (resume to walk on)`",
    },
    Row {
        failsafe: Failsafe::WalkHeat,
        name: "walk heat",
        when: When::WalkStatus,
        condition: "the hottest winding above `walk.heat_slow_fraction`·T_max while walking",
        action: Action::Derate,
        does: "the walk slows itself; the supervisor logs the change",
        clear: "the windings cooler: back to the commanded speed",
        cause: "a slower stride heats less before the over-temperature failsafe has to stop it",
        event: "`walk slowing: the hottest winding is above <°C> (<%> of T_max)`; `walk back to the commanded speed: windings cooler`",
    },
];

/// The row of `failsafe`.
pub fn row(failsafe: Failsafe) -> &'static Row {
    // Every variant has a row (a test checks it), so the fallback is never taken.
    FAILSAFES
        .iter()
        .find(|r| r.failsafe == failsafe)
        .unwrap_or(&FAILSAFES[0])
}

/// The table as the Markdown page `docs/failsafes.md`.
pub fn markdown() -> String {
    let mut s = String::from(
        "# Failsafes\n\n\
         <!-- Generated from the table in crates/hexd-core/src/control/supervisor/failsafe.rs; \
         `cargo test -p hexd-core failsafe` checks it. Edit the table, then run \
         `HEXD_WRITE_FAILSAFES=1 cargo test -p hexd-core failsafe`. -->\n\n\
         Every failsafe of the supervisor, as one row. The rows are evaluated in this order: the \
         first eight every control cycle, the last three when the walk reports its status. When \
         two fire at once, the action of higher precedence wins (an action that moves the robot \
         is left out when one of higher rank was carried out first; its event is still logged). \
         The emergency stop is a command, not a failsafe: it idles every axis and enters `fault` \
         whatever else holds ([behaviors.md](behaviors.md#failsafes)).\n\n\
         Precedence, lowest first: ",
    );
    let names: Vec<String> = Action::ALL.iter().map(|a| a.name().to_string()).collect();
    s.push_str(&names.join(" < "));
    s.push_str(".\n\n| failsafe | condition | action | does | clears when | why |\n|---|---|---|---|---|---|\n");
    for r in &FAILSAFES {
        s.push_str(&format!(
            "| **{}** | {} | {} | {} | {} | {} |\n",
            r.name,
            r.condition,
            r.action.name(),
            r.does,
            r.clear,
            r.cause
        ));
    }
    s.push_str("\n## Event and warning texts\n\n| failsafe | text |\n|---|---|\n");
    for r in &FAILSAFES {
        s.push_str(&format!("| {} | {} |\n", r.name, r.event));
    }
    s.push_str(OUTSIDE_THE_TABLE);
    s
}

/// The page's last section: the one failsafe-like reaction that is no row, and why.
const OUTSIDE_THE_TABLE: &str = "\n## Outside the table\n\n\
    **IMU lost**: while a configured attitude source (`imu.source`) is lost (no sample for \
    `imu.lost_s`, or none since start), the walks are commanded at most `imu.lost_speed` and \
    the tilt guard, which needs a fresh IMU, is off. A warning `IMU lost (<source>): <why>; walks \
    slowed to <%> and the tilt guard is off (upside down from the legs' load)` says so (once \
    the IMU was heard, or `STARTUP_TIMEOUT_S` after start), and `IMU fresh again (<source>)` \
    when a fresh sample arrives. It lives in the controller \
    (`crates/hexd-control/src/control/controller/observe.rs`, `observe_imu` and \
    `imu_speed_cap`), not in this table: the supervisor never sees the attitude source (its rows \
    judge the drives' health and the walk's status), the IMU's freshness is judged where its \
    samples arrive, and the reaction is none of the table's actions (a cap on the walk's \
    commanded speed, applied where the controller hands the walk its command; the derate \
    lowers the current as well, and no behavior is switched).\n";
