//! Modes: the behaviors' MAVLink custom mode numbers (read through ArduPilot Rover's table),
//! DO_SET_MODE, SET_MODE and DO_SET_STANDARD_MODE.

use super::Action;
use super::commands::as_exact_u32;
use ::mavlink::dialects::ardupilotmega::{MavResult, MavStandardMode};
use hexd_control::control::api::{BehaviorKind, Command};

/// The MAVLink HEARTBEAT `custom_mode` of a behavior: 0 sit, 1 stand, 4 reactive_stand,
/// 100 walk, 101 reactive_walk (`api/mavlink.md` "Modes").
///
/// hexd says it is an ArduPilot Rover (HEARTBEAT autopilot ARDUPILOTMEGA, type GROUND_ROVER), so
/// every stock ground station reads these numbers with Rover's mode table and sends Rover's
/// numbers to hexd. The numbering is chosen against that table: Rover's HOLD (4, what MAVSDK's
/// `hold()`, QGroundControl's Pause and MAVProxy's `mode HOLD` send) is the reactive stand, the
/// stand-still modes MANUAL (0) and ACRO (1) are sit and stand, and the walks sit on numbers no
/// ArduPilot vehicle uses (its tables end at 29, 30 is reserved), so that no number a stock
/// client sends to stop can start a walk.
pub fn custom_mode(b: BehaviorKind) -> u32 {
    match b {
        BehaviorKind::Sit => 0,
        BehaviorKind::Stand => 1,
        BehaviorKind::ReactiveStand => 4,
        BehaviorKind::Walk => 100,
        BehaviorKind::ReactiveWalk => 101,
    }
}

/// The behavior of a `custom_mode` number, if it names one.
pub fn behavior_of_custom_mode(mode: u32) -> Option<BehaviorKind> {
    BehaviorKind::ALL
        .into_iter()
        .find(|b| custom_mode(*b) == mode)
}

/// ArduPilot Rover's name of a custom mode number (Rover/mode.h `Mode::Number`, plus the retired
/// LEARNING that pymavlink and QGroundControl still list), for the reason a refused mode change
/// gives.
pub fn rover_mode_name(mode: u32) -> Option<&'static str> {
    Some(match mode {
        0 => "MANUAL",
        1 => "ACRO",
        2 => "LEARNING",
        3 => "STEERING",
        4 => "HOLD",
        5 => "LOITER",
        6 => "FOLLOW",
        7 => "SIMPLE",
        8 => "DOCK",
        9 => "CIRCLE",
        10 => "AUTO",
        11 => "RTL",
        12 => "SMART_RTL",
        15 => "GUIDED",
        16 => "INITIALISING",
        _ => return None,
    })
}

/// PX4's custom main mode AUTO and its sub mode LOITER: what MAVSDK sends as DO_SET_MODE
/// param2/param3 for `hold()` when it takes a vehicle for PX4 or for a generic autopilot.
const PX4_MAIN_AUTO: f32 = 4.0;
const PX4_SUB_AUTO_LOITER: f32 = 3.0;

/// A mode change to a behavior.
fn mode_change(b: BehaviorKind) -> Action {
    Action::Supervisor {
        command: Command::SetBehavior(b),
        what: "mode change",
    }
}

/// The reason a custom mode that is not hexd's is refused, naming Rover's mode of that number.
fn unknown_mode(mode: impl std::fmt::Display, rover: Option<&str>) -> Action {
    let theirs = rover
        .map(|n| format!(" (ArduPilot Rover {n})"))
        .unwrap_or_default();
    Action::Invalid(format!(
        "custom mode {mode}{theirs} is not a hexd mode: SIT 0, STAND 1, REACTIVE_STAND 4, \
         WALK 100, REACTIVE_WALK 101"
    ))
}

/// DO_SET_MODE (param2 custom mode, param3 custom sub mode) and the SET_MODE message (no sub
/// mode). hexd's modes have no sub modes, so a sub mode other than 0 (or NaN, "not given") comes
/// from a client that took hexd for PX4: PX4's AUTO.LOITER (MAVSDK's `hold()`) is hexd's hold,
/// every other PX4 mode (AUTO.RTL, AUTO.MISSION, …) is refused rather than read as Rover's
/// number.
pub fn decode_set_mode(custom: f32, sub: f32) -> Action {
    if sub.is_finite() && sub != 0.0 {
        return if custom == PX4_MAIN_AUTO && sub == PX4_SUB_AUTO_LOITER {
            mode_change(BehaviorKind::ReactiveStand)
        } else {
            Action::Invalid(format!(
                "custom mode {custom} with sub mode {sub} (a PX4 mode) is not a hexd mode: \
                 hexd's modes have no sub modes"
            ))
        };
    }
    match as_exact_u32(custom) {
        Some(m) => match behavior_of_custom_mode(m) {
            Some(b) => mode_change(b),
            None => unknown_mode(m, rover_mode_name(m)),
        },
        None => unknown_mode(custom, None),
    }
}

/// MAV_CMD_DO_SET_STANDARD_MODE. hexd announces no standard mode (AVAILABLE_MODES say
/// NON_STANDARD: the spec keeps POSITION_HOLD for vehicles that hold a position in the air), but
/// a client that asks for position hold means "stop here" and one that asks to land means "get
/// down": those two are hold and sit. Every other standard mode is FAILED, as the spec asks for
/// a mode the vehicle does not support.
pub(super) fn decode_standard_mode(mode: f32) -> Action {
    const POSITION_HOLD: f32 = MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD as u32 as f32;
    const LAND: f32 = MavStandardMode::MAV_STANDARD_MODE_LAND as u32 as f32;
    match mode {
        POSITION_HOLD => Action::Supervisor {
            command: Command::SetBehavior(BehaviorKind::ReactiveStand),
            what: "standard mode position hold",
        },
        LAND => Action::Supervisor {
            command: Command::SetBehavior(BehaviorKind::Sit),
            what: "standard mode land",
        },
        m => Action::Refuse {
            result: MavResult::MAV_RESULT_FAILED,
            reason: format!(
                "standard mode {m} refused: hexd offers only position hold (1, its reactive \
                 stand) and land (7, sit)"
            ),
        },
    }
}

/// The SET_MODE message means the same as DO_SET_MODE with its custom mode (and no sub mode).
pub fn set_mode_action(custom_mode: u32) -> Action {
    match behavior_of_custom_mode(custom_mode) {
        Some(b) => mode_change(b),
        None => unknown_mode(custom_mode, rover_mode_name(custom_mode)),
    }
}
