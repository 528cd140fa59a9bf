//! Pure mapping between MAVLink messages and the control API (`Command`, `Snapshot`).
//!
//! No sockets and no clocks here: every function takes what it needs (the snapshot, a time stamp,
//! counters) so the whole wire contract of `api/mavlink.md` is unit-testable.

use ::mavlink::dialects::ardupilotmega::{
    AUTOPILOT_VERSION_DATA, AVAILABLE_MODES_DATA, BATTERY_STATUS_DATA, COMMAND_ACK_DATA,
    COMMAND_INT_DATA, COMMAND_LONG_DATA, CURRENT_MODE_DATA, ESC_INFO_DATA, ESC_STATUS_DATA,
    ESC_TELEMETRY_1_TO_4_DATA, ESC_TELEMETRY_5_TO_8_DATA, EscConnectionType, EscFailureFlags,
    HEARTBEAT_DATA, MANUAL_CONTROL_DATA, MISSION_ACK_DATA, MISSION_COUNT_DATA, MavAutopilot,
    MavBatteryChargeState, MavBatteryFault, MavBatteryFunction, MavBatteryMode, MavBatteryType,
    MavCmd, MavMessage, MavMissionResult, MavMissionType, MavModeFlag, MavModeProperty, MavResult,
    MavSeverity, MavStandardMode, MavState, MavSysStatusSensor, MavSysStatusSensorExtended,
    MavType, NAMED_VALUE_FLOAT_DATA, RC_CHANNELS_OVERRIDE_DATA, STATUSTEXT_DATA, SYS_STATUS_DATA,
};
use ::mavlink::{Dialect, MavlinkVersion, MessageData, error::ParserError};
use hexd_control::control::api::{
    BehaviorKind, Command, CommandOutcome, Refusal, RefusalKind, Severity, Snapshot, SystemState,
};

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

/// Command ids the endpoint implements (everything else is UNSUPPORTED).
pub const CMD_DO_SET_MODE: u16 = MavCmd::MAV_CMD_DO_SET_MODE as u16;
pub const CMD_DO_PAUSE_CONTINUE: u16 = MavCmd::MAV_CMD_DO_PAUSE_CONTINUE as u16;
pub const CMD_COMPONENT_ARM_DISARM: u16 = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
// Superseded by REQUEST_MESSAGE(MESSAGE_INTERVAL), still sent by ground stations.
#[allow(deprecated)]
pub const CMD_GET_MESSAGE_INTERVAL: u16 = MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL as u16;
pub const CMD_SET_MESSAGE_INTERVAL: u16 = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16;
pub const CMD_REQUEST_MESSAGE: u16 = MavCmd::MAV_CMD_REQUEST_MESSAGE as u16;
// Superseded by REQUEST_MESSAGE(AUTOPILOT_VERSION); MAVSDK and QGroundControl still send it.
#[allow(deprecated)]
pub const CMD_REQUEST_AUTOPILOT_CAPABILITIES: u16 =
    MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES as u16;
pub const CMD_DO_CHANGE_SPEED: u16 = MavCmd::MAV_CMD_DO_CHANGE_SPEED as u16;
pub const CMD_NAV_LAND: u16 = MavCmd::MAV_CMD_NAV_LAND as u16;
pub const CMD_DO_FLIGHTTERMINATION: u16 = MavCmd::MAV_CMD_DO_FLIGHTTERMINATION as u16;
pub const CMD_DO_SET_STANDARD_MODE: u16 = MavCmd::MAV_CMD_DO_SET_STANDARD_MODE as u16;
/// Navigation commands stock clients send (MAVSDK's `return_to_launch`/`takeoff`/`goto_location`
/// /`do_orbit`, QGroundControl's RTL, takeoff, "go to location" and start mission): hexd has no
/// position estimate and cannot navigate, so each is refused with the reason.
pub const NAVIGATION_COMMANDS: [(u16, &str); 6] = [
    (
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH as u16,
        "return to launch",
    ),
    (MavCmd::MAV_CMD_NAV_TAKEOFF as u16, "takeoff"),
    (MavCmd::MAV_CMD_DO_REPOSITION as u16, "go to location"),
    (MavCmd::MAV_CMD_MISSION_START as u16, "mission start"),
    (MavCmd::MAV_CMD_DO_ORBIT as u16, "orbit"),
    (MavCmd::MAV_CMD_NAV_WAYPOINT as u16, "waypoint"),
];
/// ARM_DISARM param2: disarm even in flight (MAVSDK's `kill()`, QGroundControl's emergency stop).
const FORCE_MAGIC: f32 = 21196.0;

/// A COMMAND_LONG or COMMAND_INT reduced to what the endpoint needs. The command id is kept as a
/// plain number so ids the compiled dialect does not know can still be answered UNSUPPORTED.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandFrame {
    pub command: u16,
    /// param1..param7 (for COMMAND_INT, 5 and 6 are `x`, `y` as numbers and 7 is `z`).
    pub params: [f32; 7],
    pub target_system: u8,
    pub target_component: u8,
}

impl CommandFrame {
    pub fn from_long(d: &COMMAND_LONG_DATA) -> CommandFrame {
        CommandFrame {
            command: d.command as u16,
            params: [
                d.param1, d.param2, d.param3, d.param4, d.param5, d.param6, d.param7,
            ],
            target_system: d.target_system,
            target_component: d.target_component,
        }
    }

    pub fn from_int(d: &COMMAND_INT_DATA) -> CommandFrame {
        CommandFrame {
            command: d.command as u16,
            params: [
                d.param1, d.param2, d.param3, d.param4, d.x as f32, d.y as f32, d.z,
            ],
            target_system: d.target_system,
            target_component: d.target_component,
        }
    }

    /// Decode a COMMAND_LONG (76) or COMMAND_INT (75) payload by hand, for frames the dialect
    /// parser rejected (an unknown MAV_CMD or MAV_FRAME value). MAVLink 2 drops trailing zero
    /// bytes, so a short payload is zero-extended first. Both layouts put `command` at byte 28
    /// and the targets at 30 and 31.
    pub fn from_raw(msg_id: u32, payload: &[u8]) -> Option<CommandFrame> {
        let full_len = match msg_id {
            COMMAND_LONG_DATA::ID => COMMAND_LONG_DATA::ENCODED_LEN,
            COMMAND_INT_DATA::ID => COMMAND_INT_DATA::ENCODED_LEN,
            _ => return None,
        };
        if payload.is_empty() || payload.len() > full_len {
            return None;
        }
        let mut p = [0u8; 40];
        p[..payload.len()].copy_from_slice(payload);
        let f32_at = |i: usize| f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]);
        let i32_at = |i: usize| i32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]);
        let params = if msg_id == COMMAND_LONG_DATA::ID {
            [
                f32_at(0),
                f32_at(4),
                f32_at(8),
                f32_at(12),
                f32_at(16),
                f32_at(20),
                f32_at(24),
            ]
        } else {
            [
                f32_at(0),
                f32_at(4),
                f32_at(8),
                f32_at(12),
                i32_at(16) as f32,
                i32_at(20) as f32,
                f32_at(24),
            ]
        };
        Some(CommandFrame {
            command: u16::from_le_bytes([p[28], p[29]]),
            params,
            target_system: p[30],
            target_component: p[31],
        })
    }
}

/// What a command asks the endpoint to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Forward to the supervisor; the ACK follows its answer. `what` names it in STATUSTEXTs.
    Supervisor {
        command: Command,
        what: &'static str,
    },
    /// REQUEST_MESSAGE: send this message id once; `param2` selects e.g. the AVAILABLE_MODES
    /// index (0 = all).
    RequestMessage { msg_id: u32, param2: f32 },
    /// SET_MESSAGE_INTERVAL: interval in µs (−1 disables, 0 restores the default).
    SetInterval { msg_id: u32, interval_us: f32 },
    /// GET_MESSAGE_INTERVAL.
    GetInterval(u32),
    /// DO_CHANGE_SPEED: the new walking speed; the endpoint turns it into `Command::Walk`
    /// with the turn it last commanded.
    ChangeSpeed(SpeedRequest),
    /// A known command with a bad parameter: DENIED with this reason, never reaches the loop.
    Invalid(String),
    /// A command hexd knows and will not carry out (navigation, a flight termination with
    /// param1 ≤ 0.5): this result with this reason, never reaches the loop.
    Refuse { result: MavResult, reason: String },
    /// Not implemented: UNSUPPORTED.
    Unsupported,
}

fn as_exact_u32(v: f32) -> Option<u32> {
    (v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= 16_777_215.0).then_some(v as u32)
}

/// The speed a DO_CHANGE_SPEED asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpeedRequest {
    /// param2: ground speed, m/s (≥ 0), scaled by the walk's nominal full speed.
    MetresPerSecond(f64),
    /// param3: throttle, % of full speed (0..=100).
    Percent(f64),
}

/// DO_CHANGE_SPEED as ArduPilot reads it: param1 speed type (ignored: a legged robot has one
/// ground speed), param2 speed m/s, param3 throttle %; −1 means "no change" and −2 "default"
/// for either. param2 wins when both are given.
fn decode_change_speed(p: &[f32; 7]) -> Action {
    let given = |v: f32| v.is_finite() && v != -1.0 && v != -2.0;
    if given(p[1]) {
        return if p[1] >= 0.0 {
            Action::ChangeSpeed(SpeedRequest::MetresPerSecond(p[1] as f64))
        } else {
            Action::Invalid(format!(
                "change speed: param2 must be >= 0 m/s (or -1 for no change), got {}",
                p[1]
            ))
        };
    }
    if given(p[2]) {
        return if (0.0..=100.0).contains(&p[2]) {
            Action::ChangeSpeed(SpeedRequest::Percent(p[2] as f64))
        } else {
            Action::Invalid(format!(
                "change speed: param3 must be a throttle of 0..100 %, got {}",
                p[2]
            ))
        };
    }
    Action::Invalid("change speed: give param2 (m/s) or param3 (throttle %)".into())
}

/// The walk's nominal full ground speed, m/s: each tripod's toes sweep `sweep_rad` on legs of
/// `leg_length_m` during the stance (`duty` · `period_s`), moving the body by the chord
/// 2·L·sin(φ_s/2). The real speed depends on the ground (the simulator's flat-ground walk
/// reaches about 85 % of it).
pub fn nominal_walk_speed_m_s(leg_length_m: f64, sweep_rad: f64, duty: f64, period_s: f64) -> f64 {
    2.0 * leg_length_m * (sweep_rad / 2.0).sin() / (duty * period_s).max(1e-6)
}

/// DO_CHANGE_SPEED → the walk's speed fraction (0..=1), given the nominal full speed.
pub fn speed_fraction(req: SpeedRequest, full_speed_m_s: f64) -> f64 {
    match req {
        SpeedRequest::MetresPerSecond(v) => (v / full_speed_m_s.max(1e-6)).clamp(0.0, 1.0),
        SpeedRequest::Percent(p) => (p / 100.0).clamp(0.0, 1.0),
    }
}

/// Decide what a command means. Pure; the endpoint executes the result.
pub fn decode_command(f: &CommandFrame) -> Action {
    let p = &f.params;
    match f.command {
        CMD_DO_SET_MODE => decode_set_mode(p[1], p[2]),
        CMD_COMPONENT_ARM_DISARM => match (p[0], p[1]) {
            (1.0, _) => Action::Supervisor {
                command: Command::Arm(true),
                what: "arm",
            },
            // Disarm is immediate in every state anyway (the axes idle), so the force flag of a
            // kill changes nothing but the name the reason gives.
            (0.0, FORCE_MAGIC) => Action::Supervisor {
                command: Command::Arm(false),
                what: "kill",
            },
            (0.0, _) => Action::Supervisor {
                command: Command::Arm(false),
                what: "disarm",
            },
            (v, _) => Action::Invalid(format!("arm param1 must be 0 or 1, got {v}")),
        },
        // MAVLink: "terminate flight immediately … ignore RC or other input until power-cycled".
        // hexd's emergency stop idles every axis at once and holds the robot in fault until a
        // disarm; param1 ≤ 0.5 means "not activated", answered FAILED as the spec asks.
        CMD_DO_FLIGHTTERMINATION => {
            if p[0] > 0.5 {
                Action::Supervisor {
                    command: Command::Estop,
                    what: "flight termination",
                }
            } else {
                Action::Refuse {
                    result: MavResult::MAV_RESULT_FAILED,
                    reason: format!("flight termination not activated: param1 {} <= 0.5", p[0]),
                }
            }
        }
        // Landing a legged robot is sitting down (refused from a walk like any sit: stop first).
        CMD_NAV_LAND => Action::Supervisor {
            command: Command::SetBehavior(BehaviorKind::Sit),
            what: "land",
        },
        CMD_DO_SET_STANDARD_MODE => decode_standard_mode(p[0]),
        CMD_DO_PAUSE_CONTINUE => match p[0] {
            0.0 => Action::Supervisor {
                command: Command::Pause,
                what: "pause",
            },
            1.0 => Action::Supervisor {
                command: Command::Resume,
                what: "continue",
            },
            v => Action::Invalid(format!("pause/continue param1 must be 0 or 1, got {v}")),
        },
        CMD_REQUEST_MESSAGE => match as_exact_u32(p[0]) {
            Some(msg_id) => Action::RequestMessage {
                msg_id,
                param2: p[1],
            },
            None => Action::Invalid(format!("bad message id {}", p[0])),
        },
        CMD_REQUEST_AUTOPILOT_CAPABILITIES => Action::RequestMessage {
            msg_id: AUTOPILOT_VERSION_DATA::ID,
            param2: 0.0,
        },
        CMD_SET_MESSAGE_INTERVAL => match as_exact_u32(p[0]) {
            Some(id) if p[1].is_finite() && (p[1] >= 0.0 || p[1] == -1.0) => Action::SetInterval {
                msg_id: id,
                interval_us: p[1],
            },
            Some(_) => Action::Invalid(format!("bad interval {} us", p[1])),
            None => Action::Invalid(format!("bad message id {}", p[0])),
        },
        CMD_GET_MESSAGE_INTERVAL => match as_exact_u32(p[0]) {
            Some(id) => Action::GetInterval(id),
            None => Action::Invalid(format!("bad message id {}", p[0])),
        },
        CMD_DO_CHANGE_SPEED => decode_change_speed(p),
        id => match NAVIGATION_COMMANDS.iter().find(|(c, _)| *c == id) {
            Some((_, what)) => Action::Refuse {
                result: MavResult::MAV_RESULT_UNSUPPORTED,
                reason: format!(
                    "{what} refused: hexd cannot navigate (no position estimate); \
                     stop with HOLD (custom mode 4)"
                ),
            },
            None => Action::Unsupported,
        },
    }
}

/// MAV_CMD_DO_SET_STANDARD_MODE. hexd announces no standard mode (AVAILABLE_MODES say
/// NON_STANDARD: the spec keeps POSITION_HOLD for vehicles that hold a position in the air), but
/// a client that asks for position hold means "stop here" and one that asks to land means "get
/// down": those two are hold and sit. Every other standard mode is FAILED, as the spec asks for
/// a mode the vehicle does not support.
fn decode_standard_mode(mode: f32) -> Action {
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

/// MISSION_COUNT for a download (MISSION_REQUEST_LIST): hexd holds no mission, fence or rally
/// point, so every list is empty. Answered at once, a ground station's connect-time downloads
/// (QGroundControl asks for all three) finish instead of timing out.
pub fn empty_mission_count(
    to_system: u8,
    to_component: u8,
    mission_type: MavMissionType,
) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 0,
        target_system: to_system,
        target_component: to_component,
        mission_type,
        opaque_id: 0,
    })
}

/// MISSION_ACK with `result` to the sender of an upload (MISSION_COUNT), a guided goto
/// (MISSION_ITEM with current = 2: QGroundControl's fallback, MAVProxy's `guided`) or a clear.
pub fn mission_ack(
    to_system: u8,
    to_component: u8,
    mission_type: MavMissionType,
    result: MavMissionResult,
) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: to_system,
        target_component: to_component,
        mavtype: result,
        mission_type,
        opaque_id: 0,
    })
}

/// MAV_RESULT for the supervisor's answer (ARCHITECTURE.md §4; `api/mavlink.md` "ACK results").
pub fn ack_result(outcome: &CommandOutcome) -> MavResult {
    match outcome {
        Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
        Err(Refusal { kind, .. }) => match kind {
            RefusalKind::Denied | RefusalKind::InvalidValue => MavResult::MAV_RESULT_DENIED,
            RefusalKind::TemporarilyRejected => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            RefusalKind::Unavailable => MavResult::MAV_RESULT_FAILED,
        },
    }
}

/// STATUSTEXT sent with a refusal, e.g. `mode change refused: not armed`.
pub fn refusal_text(what: &str, refusal: &Refusal) -> String {
    format!("{what} refused: {}", refusal.reason)
}

/// COMMAND_ACK with the command id as a plain number (the dialect's `COMMAND_ACK_DATA` can only
/// hold ids it knows, but an unknown id must be echoed back with UNSUPPORTED).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandAck {
    pub command: u16,
    pub result: MavResult,
    pub target_system: u8,
    pub target_component: u8,
}

/// A one-message dialect that serializes [`CommandAck`] with COMMAND_ACK's id and CRC_EXTRA, so
/// it goes through the mavlink crate's framing and signing like every other message.
pub struct AckDialect;

impl Dialect for AckDialect {
    type Message = CommandAck;
    type EncodeError = std::convert::Infallible;

    fn message_id(&self, _: &CommandAck) -> u32 {
        COMMAND_ACK_DATA::ID
    }

    fn extra_crc(&self, message_id: u32) -> Option<u8> {
        (message_id == COMMAND_ACK_DATA::ID).then_some(COMMAND_ACK_DATA::EXTRA_CRC)
    }

    fn decode(&self, _: MavlinkVersion, id: u32, _: &[u8]) -> Result<CommandAck, ParserError> {
        Err(ParserError::UnknownMessage { id })
    }

    fn encode(
        &self,
        version: MavlinkVersion,
        m: &CommandAck,
        payload: &mut [u8],
    ) -> Result<usize, Self::EncodeError> {
        // command u16, result u8, then the MAVLink 2 extensions progress u8, result_param2 i32,
        // target_system u8, target_component u8 (COMMAND_ACK_DATA::ser's order).
        let mut b = [0u8; COMMAND_ACK_DATA::ENCODED_LEN];
        b[0..2].copy_from_slice(&m.command.to_le_bytes());
        b[2] = m.result as u8;
        b[8] = m.target_system;
        b[9] = m.target_component;
        let len = match version {
            MavlinkVersion::V1 => 3,
            MavlinkVersion::V2 => ::mavlink::utils::remove_trailing_zeroes(&b),
        };
        payload[..len].copy_from_slice(&b[..len]);
        Ok(len)
    }
}

/// HEARTBEAT `type` from the config name (validated in `Config::validate`).
pub fn mav_type(name: &str) -> MavType {
    match name {
        "GENERIC" => MavType::MAV_TYPE_GENERIC,
        "SURFACE_BOAT" => MavType::MAV_TYPE_SURFACE_BOAT,
        "QUADROTOR" => MavType::MAV_TYPE_QUADROTOR,
        _ => MavType::MAV_TYPE_GROUND_ROVER,
    }
}

/// HEARTBEAT `system_status`: fault beats over-temperature beats armed.
pub fn system_status(s: &Snapshot) -> MavState {
    match s.state {
        SystemState::Fault => MavState::MAV_STATE_EMERGENCY,
        _ if s.over_temp_warning => MavState::MAV_STATE_CRITICAL,
        SystemState::Starting => MavState::MAV_STATE_BOOT,
        SystemState::Active if s.armed => MavState::MAV_STATE_ACTIVE,
        _ => MavState::MAV_STATE_STANDBY,
    }
}

/// HEARTBEAT. The autopilot is ARDUPILOTMEGA because hexd speaks ArduPilot Rover's dialect of
/// the protocol (its mode numbers, RC override channels, DO_CHANGE_SPEED, FS_GCS failsafe,
/// parameter file): told so, MAVSDK, QGroundControl and MAVProxy all read and send custom modes
/// with Rover's one table, which [`custom_mode`] is safe against. Told GENERIC, MAVSDK took hexd
/// for PX4 (main/sub modes: its `hold()` sent main mode 4) while MAVProxy used Rover's numbers.
pub fn heartbeat(s: &Snapshot, mavtype: MavType) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if s.armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: custom_mode(s.behavior),
        mavtype,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode,
        system_status: system_status(s),
        mavlink_version: 3,
    })
}

fn sat_u16(v: f64) -> u16 {
    if v.is_finite() {
        v.round().clamp(0.0, u16::MAX as f64) as u16
    } else {
        0
    }
}

fn sat_i16(v: f64) -> i16 {
    if v.is_finite() {
        v.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
    } else {
        0
    }
}

fn sat_i32(v: f64) -> i32 {
    if v.is_finite() {
        v.round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
    } else {
        0
    }
}

fn any_leg_online(s: &Snapshot) -> bool {
    s.legs.iter().any(|l| l.online)
}

/// SYS_STATUS: battery from the drives' bus readings (mV, cA; "unknown" values while no drive
/// reports), motor-output bits (present with legs, enabled when armed, healthy when every leg is
/// online and there is no fault), the pre-arm check bit (healthy when an arm would be accepted),
/// control-loop load in per mille, `errors_comm` = malformed datagrams/frames, `errors_count1` =
/// frames rejected by signing.
pub fn sys_status(s: &Snapshot, comm_errors: u64, rejected_unsigned: u64) -> MavMessage {
    let motors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
    let battery = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY;
    let online = any_leg_online(s);
    let present = if s.legs.is_empty() {
        battery
    } else {
        motors | battery
    };
    let mut enabled = MavSysStatusSensor::empty();
    if s.armed {
        enabled |= motors;
    }
    if online {
        enabled |= battery;
    }
    // Health bit set = "no error", as ArduPilot reports it: hexd has no geofence, so none is
    // breached (a clear bit makes MAVProxy say "fence breach" on connect).
    let mut health = MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
    if !s.legs.is_empty() && s.legs.iter().all(|l| l.online) && s.faults.is_empty() {
        health |= motors;
    }
    // Pre-arm check: present and enabled always (hexd always checks before arming), healthy
    // when the supervisor would accept an arm now ("always healthy when armed"). MAVSDK's
    // `health.is_armable` and QGroundControl's "ready to arm" read this bit.
    let prearm = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
    let present = present | prearm;
    enabled |= prearm;
    if s.armable {
        health |= prearm;
    }
    if online {
        health |= battery;
    }
    let load = s.loop_stats.cycle_time_us_p50 * s.loop_stats.rate_hz * 1e-3;
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: enabled,
        onboard_control_sensors_health: health,
        load: sat_u16(load),
        voltage_battery: if online {
            sat_u16(s.power.bus_voltage_v * 1000.0)
        } else {
            u16::MAX
        },
        current_battery: if online {
            sat_i16(s.power.bus_current_a * 100.0)
        } else {
            -1
        },
        battery_remaining: -1,
        // Not measured: UDP has no radio link whose drop rate hexd could know.
        drop_rate_comm: 0,
        errors_comm: comm_errors.min(u16::MAX as u64) as u16,
        errors_count1: rejected_unsigned.min(u16::MAX as u64) as u16,
        errors_count2: 0,
        errors_count3: 0,
        errors_count4: 0,
        // No extended sensors (the crate's DEFAULT for a flags type is its first flag, which
        // would claim a present, healthy "recovery system").
        onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
    })
}

/// BATTERY_STATUS: energy (hJ) and charge (mAh) drawn since start, from the drives' bus readings.
pub fn battery_status(s: &Snapshot) -> MavMessage {
    let online = any_leg_online(s);
    let mut voltages = [u16::MAX; 10];
    if online {
        voltages[0] = sat_u16(s.power.bus_voltage_v * 1000.0).min(u16::MAX - 1);
    }
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        current_consumed: sat_i32(s.power.charge_c / 3.6),
        energy_consumed: sat_i32(s.power.energy_j / 100.0),
        temperature: i16::MAX,
        voltages,
        current_battery: if online {
            sat_i16(s.power.bus_current_a * 100.0)
        } else {
            -1
        },
        id: 0,
        battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: MavBatteryType::MAV_BATTERY_TYPE_UNKNOWN,
        battery_remaining: -1,
        // 0 = not provided.
        time_remaining: 0,
        charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED,
        // 0 = cells 11..14 not provided.
        voltages_ext: [0; 4],
        mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
        // No fault known (the crate's DEFAULT would be DEEP_DISCHARGE).
        fault_bitmask: MavBatteryFault::empty(),
    })
}

/// What per-motor telemetry needs beyond the snapshot.
#[derive(Debug, Clone, PartialEq)]
pub struct EscContext {
    /// Motor turns per leg turn (leg rad/s → motor rpm).
    pub gear_ratio: f64,
    /// Winding temperature that raises OVER_TEMPERATURE, °C (TEMP_WARN_FRAC × T_max).
    pub temp_warn_c: f64,
    /// Per-motor charge, mAh: the endpoint integrates |Iq| over snapshot time, because the
    /// snapshot has no per-drive bus current. It is phase (winding) charge, not battery charge.
    pub phase_charge_mah: Vec<f64>,
    /// Microseconds since the endpoint started (ESC_STATUS/ESC_INFO `time_usec`).
    pub time_usec: u64,
    /// Telemetry packet counter (wraps).
    pub counter: u16,
}

fn motor_rpm(leg_rad_s: f64, gear_ratio: f64) -> f64 {
    leg_rad_s * gear_ratio * 60.0 / std::f64::consts::TAU
}

struct MotorValues {
    online: bool,
    voltage_v: f64,
    current_a: f64,
    rpm: f64,
    temp_c: f64,
    charge_mah: f64,
    failures: EscFailureFlags,
    errors: u32,
}

fn motor(s: &Snapshot, ctx: &EscContext, i: usize) -> Option<MotorValues> {
    let l = s.legs.get(i)?;
    let mut failures = EscFailureFlags::empty();
    if l.winding_temp_c >= ctx.temp_warn_c {
        failures |= EscFailureFlags::ESC_FAILURE_OVER_TEMPERATURE;
    }
    if !l.axis_errors.is_empty() {
        failures |= EscFailureFlags::ESC_FAILURE_GENERIC;
    }
    Some(MotorValues {
        online: l.online,
        voltage_v: if l.online { s.power.bus_voltage_v } else { 0.0 },
        current_a: if l.online { l.current_a } else { 0.0 },
        rpm: if l.online {
            motor_rpm(l.velocity_rad_s, ctx.gear_ratio)
        } else {
            0.0
        },
        temp_c: l.winding_temp_c,
        charge_mah: ctx.phase_charge_mah.get(i).copied().unwrap_or(0.0),
        failures,
        errors: l.axis_errors.len() as u32,
    })
}

/// ESC_TELEMETRY_1_TO_4 (`first` = 0) or ESC_TELEMETRY_5_TO_8 (`first` = 4): °C, cV, cA, mAh,
/// rpm; motors that do not exist are zero.
pub fn esc_telemetry(s: &Snapshot, ctx: &EscContext, first: usize) -> MavMessage {
    let mut temperature = [0u8; 4];
    let mut voltage = [0u16; 4];
    let mut current = [0u16; 4];
    let mut totalcurrent = [0u16; 4];
    let mut rpm = [0u16; 4];
    let mut count = [0u16; 4];
    for k in 0..4 {
        if let Some(m) = motor(s, ctx, first + k) {
            temperature[k] = m.temp_c.round().clamp(0.0, 255.0) as u8;
            voltage[k] = sat_u16(m.voltage_v * 100.0);
            current[k] = sat_u16(m.current_a.abs() * 100.0);
            totalcurrent[k] = sat_u16(m.charge_mah);
            rpm[k] = sat_u16(m.rpm.abs());
            count[k] = ctx.counter;
        }
    }
    if first == 0 {
        MavMessage::ESC_TELEMETRY_1_TO_4(ESC_TELEMETRY_1_TO_4_DATA {
            temperature,
            voltage,
            current,
            totalcurrent,
            rpm,
            count,
        })
    } else {
        MavMessage::ESC_TELEMETRY_5_TO_8(ESC_TELEMETRY_5_TO_8_DATA {
            temperature,
            voltage,
            current,
            totalcurrent,
            rpm,
            count,
        })
    }
}

/// ESC_STATUS for motors `index..index+4` (index 0 and 4): signed rpm, V, signed Iq in A.
pub fn esc_status(s: &Snapshot, ctx: &EscContext, index: u8) -> MavMessage {
    let mut d = ESC_STATUS_DATA {
        time_usec: ctx.time_usec,
        rpm: [0; 4],
        voltage: [0.0; 4],
        current: [0.0; 4],
        index,
    };
    for k in 0..4 {
        if let Some(m) = motor(s, ctx, index as usize + k) {
            d.rpm[k] = sat_i32(m.rpm);
            d.voltage[k] = m.voltage_v as f32;
            d.current[k] = m.current_a as f32;
        }
    }
    MavMessage::ESC_STATUS(d)
}

/// ESC_INFO for motors `index..index+4`: cdegC, failure flags, error counts, and the `info`
/// bitmap with bit k set when motor index+k is online (offline motors are marked by a clear bit).
pub fn esc_info(s: &Snapshot, ctx: &EscContext, index: u8) -> MavMessage {
    let mut d = ESC_INFO_DATA {
        time_usec: ctx.time_usec,
        error_count: [0; 4],
        counter: ctx.counter,
        failure_flags: [0; 4],
        temperature: [0; 4],
        index,
        count: s.legs.len().min(u8::MAX as usize) as u8,
        connection_type: EscConnectionType::ESC_CONNECTION_TYPE_CAN,
        info: 0,
    };
    for k in 0..4 {
        if let Some(m) = motor(s, ctx, index as usize + k) {
            d.temperature[k] = sat_i16(m.temp_c * 100.0);
            d.failure_flags[k] = m.failures.bits();
            d.error_count[k] = m.errors;
            if m.online {
                d.info |= 1 << k;
            }
        }
    }
    MavMessage::ESC_INFO(d)
}

/// The snapshot's attitude (the IMU's, while fresh or stale) as one sample with its rates.
fn imu_sample(s: &Snapshot) -> Option<hexd_core::model::attitude::ImuSample> {
    s.attitude.map(|a| {
        hexd_core::model::attitude::ImuSample::from_euler(
            [a.roll_rad, a.pitch_rad, a.yaw_rad],
            [s.imu.roll_rate_rad_s, s.imu.pitch_rate_rad_s, 0.0],
        )
    })
}

/// ATTITUDE from the IMU; none while no attitude is known (no IMU, or it is lost).
pub fn attitude(s: &Snapshot, time_boot_ms: u32) -> Option<MavMessage> {
    let [m, _] = super::imu::attitude_messages(&imu_sample(s)?, time_boot_ms);
    Some(m)
}

/// ATTITUDE_QUATERNION from the IMU, as [`attitude`].
pub fn attitude_quaternion(s: &Snapshot, time_boot_ms: u32) -> Option<MavMessage> {
    let [_, q] = super::imu::attitude_messages(&imu_sample(s)?, time_boot_ms);
    Some(q)
}

/// NAMED_VALUE_FLOAT `cu_loss_w`: total copper loss now, W.
pub fn cu_loss(s: &Snapshot, time_boot_ms: u32) -> MavMessage {
    MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value: s.power.copper_loss_w as f32,
        name: "cu_loss_w".into(),
    })
}

/// The mode name ground stations show (`api/custom_mode_map.json`), e.g. `REACTIVE_STAND`.
pub fn mode_name(b: BehaviorKind) -> String {
    b.name().to_ascii_uppercase()
}

/// AVAILABLE_MODES for the behavior with 1-based `mode_index` (the MAVLink standard-modes
/// protocol: how QGroundControl and other current ground stations learn custom mode names).
pub fn available_mode(mode_index: u8) -> Option<MavMessage> {
    let b = *BehaviorKind::ALL.get((mode_index as usize).checked_sub(1)?)?;
    Some(MavMessage::AVAILABLE_MODES(AVAILABLE_MODES_DATA {
        custom_mode: custom_mode(b),
        properties: MavModeProperty::empty(),
        number_modes: BehaviorKind::ALL.len() as u8,
        mode_index,
        standard_mode: MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
        mode_name: mode_name(b).as_str().into(),
    }))
}

/// CURRENT_MODE: the behavior now.
pub fn current_mode(s: &Snapshot) -> MavMessage {
    MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
        custom_mode: custom_mode(s.behavior),
        intended_custom_mode: custom_mode(s.behavior),
        standard_mode: MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    })
}

pub fn event_severity(s: Severity) -> MavSeverity {
    match s {
        Severity::Info => MavSeverity::MAV_SEVERITY_INFO,
        Severity::Warning => MavSeverity::MAV_SEVERITY_WARNING,
        Severity::Critical => MavSeverity::MAV_SEVERITY_CRITICAL,
        Severity::Emergency => MavSeverity::MAV_SEVERITY_EMERGENCY,
    }
}

/// STATUSTEXT is `char[50]`, which ground stations decode as ASCII: spell out the arrows and
/// symbols the supervisor's texts use, anything else non-ASCII becomes `?` (this also keeps the
/// 50-byte chunk boundaries from splitting a UTF-8 sequence).
pub fn ascii(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            c if c.is_ascii() => out.push(c),
            '→' => out.push_str("->"),
            '←' => out.push_str("<-"),
            '°' => out.push_str("deg"),
            'κ' => out.push_str("kappa"),
            'τ' => out.push_str("tau"),
            'θ' => out.push_str("theta"),
            'ω' => out.push_str("omega"),
            'µ' | 'μ' => out.push('u'),
            '≤' => out.push_str("<="),
            '≥' => out.push_str(">="),
            '±' => out.push_str("+/-"),
            '·' => out.push('*'),
            '−' | '–' | '—' => out.push('-'),
            _ => out.push('?'),
        }
    }
    out
}

/// STATUSTEXT, split into 50-byte chunks (MAVLink 2 `id`/`chunk_seq`) when longer. `id` must be
/// non-zero for a multi-chunk text and differ from the previous long text's: receivers join
/// chunks by id until one ends with a NUL (MAVSDK's mavlink_statustext_handler.cpp appends to
/// the text it has while the id stays the same). A text whose length is a multiple of 50 gets
/// an empty last chunk, its terminator. A single chunk uses id 0 like ArduPilot.
pub fn statustext(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    let text = ascii(text);
    let text = text.as_str();
    let bytes = text.as_bytes();
    if bytes.len() <= 50 {
        return vec![MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: text.into(),
            id: 0,
            chunk_seq: 0,
        })];
    }
    let id = id.max(1);
    let terminator: &[u8] = &[];
    let terminated = bytes.len().is_multiple_of(50).then_some(terminator);
    bytes
        .chunks(50)
        .chain(terminated)
        .take(256)
        .enumerate()
        .map(|(seq, chunk)| {
            let mut data = [0u8; 50];
            data[..chunk.len()].copy_from_slice(chunk);
            MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity,
                text: ::mavlink::types::CharArray::new(data),
                id,
                chunk_seq: seq as u8,
            })
        })
        .collect()
}

/// MANUAL_CONTROL → walk: x (−1000..1000, + forward) → speed; r (+ = yaw clockwise, i.e. to
/// the right, seen from above) → turn with the sign flipped, because the walk's `turn` is
/// positive to the left (counter-clockwise, `behavior::walk`). Both scaled to −1..1 and clamped;
/// y, z and buttons are ignored.
pub fn manual_control_walk(d: &MANUAL_CONTROL_DATA) -> Command {
    let scale = |v: i16| (v as f64 / 1000.0).clamp(-1.0, 1.0);
    Command::Walk {
        speed: scale(d.x),
        turn: -scale(d.r),
    }
}

/// RC_CHANNELS_OVERRIDE as ArduPilot Rover reads it (RCMAP defaults): channel 1 steering,
/// channel 3 throttle, 1000..2000 µs with 1500 neutral (throttle below 1500 walks backward;
/// steering above 1500 turns right, i.e. a negative walk turn). 0 and 65535 leave that
/// channel as it was (`last`, the walk command the endpoint sent before). `None` when neither
/// channel carries a value (e.g. MAVProxy's `rc clear`): nothing to send, and the override's
/// timeout is not refreshed.
pub fn rc_override_walk(d: &RC_CHANNELS_OVERRIDE_DATA, last: (f64, f64)) -> Option<Command> {
    let value = |pwm: u16| {
        (pwm != 0 && pwm != u16::MAX).then(|| ((pwm as f64 - 1500.0) / 500.0).clamp(-1.0, 1.0))
    };
    let throttle = value(d.chan3_raw);
    let steering = value(d.chan1_raw);
    if throttle.is_none() && steering.is_none() {
        return None;
    }
    Some(Command::Walk {
        speed: throttle.unwrap_or(last.0),
        turn: steering.map(|s| -s).unwrap_or(last.1),
    })
}

/// What ESC_INFO says about one motor: online, and its failure flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorFacts {
    pub online: bool,
    pub failures: EscFailureFlags,
}

/// The ESC_INFO facts of every motor (index = leg).
pub fn motor_facts(s: &Snapshot, ctx: &EscContext) -> Vec<MotorFacts> {
    (0..s.legs.len())
        .filter_map(|i| motor(s, ctx, i))
        .map(|m| MotorFacts {
            online: m.online,
            failures: m.failures,
        })
        .collect()
}

/// STATUSTEXT for a change of one motor's ESC_INFO facts, so that a ground station that does
/// not know ESC_INFO (pymavlink 2.4.50 shows it as UNKNOWN_290) learns them too: offline /
/// online again, and each failure flag raised or cleared. `old` = `None`: the first look
/// (nothing to say about a nominal motor).
pub fn motor_change_texts(
    motor: usize,
    leg_name: &str,
    old: Option<MotorFacts>,
    new: MotorFacts,
) -> Vec<(MavSeverity, String)> {
    let nominal = MotorFacts {
        online: true,
        failures: EscFailureFlags::empty(),
    };
    let old = old.unwrap_or(nominal);
    let mut out = Vec::new();
    let who = format!("motor {} ({leg_name})", motor + 1);
    if old.online != new.online {
        out.push(if new.online {
            (MavSeverity::MAV_SEVERITY_INFO, format!("{who} online"))
        } else {
            (MavSeverity::MAV_SEVERITY_CRITICAL, format!("{who} offline"))
        });
    }
    for (flag, what) in [
        (
            EscFailureFlags::ESC_FAILURE_OVER_TEMPERATURE,
            "over-temperature",
        ),
        (EscFailureFlags::ESC_FAILURE_GENERIC, "failure (axis error)"),
    ] {
        match (old.failures.contains(flag), new.failures.contains(flag)) {
            (false, true) => out.push((MavSeverity::MAV_SEVERITY_WARNING, format!("{who} {what}"))),
            (true, false) => out.push((
                MavSeverity::MAV_SEVERITY_INFO,
                format!("{who} {what} cleared"),
            )),
            _ => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::{MAVLinkV2MessageRaw, MavHeader, Message};
    use hexd_control::control::api::{Attitude, Event};
    use hexd_core::config::Config;

    fn snap() -> Snapshot {
        Snapshot::initial(&Config::default())
    }

    fn long(command: MavCmd, params: [f32; 7]) -> CommandFrame {
        CommandFrame::from_long(&COMMAND_LONG_DATA {
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        })
    }

    #[test]
    fn every_ack_result() {
        assert_eq!(ack_result(&Ok(())), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(
            ack_result(&Err(Refusal::denied("x"))),
            MavResult::MAV_RESULT_DENIED
        );
        assert_eq!(
            ack_result(&Err(Refusal::invalid("x"))),
            MavResult::MAV_RESULT_DENIED
        );
        assert_eq!(
            ack_result(&Err(Refusal::temporarily("x"))),
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        );
        let unavailable = Refusal {
            kind: RefusalKind::Unavailable,
            reason: "loop stopped".into(),
        };
        assert_eq!(
            ack_result(&Err(unavailable.clone())),
            MavResult::MAV_RESULT_FAILED
        );
        assert_eq!(
            refusal_text("arm", &unavailable),
            "arm refused: loop stopped"
        );
    }

    #[test]
    fn commands_map_to_supervisor_commands() {
        let mut p = [0.0; 7];
        p[0] = 1.0;
        for b in BehaviorKind::ALL {
            p[1] = custom_mode(b) as f32;
            assert_eq!(
                decode_command(&long(MavCmd::MAV_CMD_DO_SET_MODE, p)),
                Action::Supervisor {
                    command: Command::SetBehavior(b),
                    what: "mode change"
                }
            );
        }
        p[1] = 5.0;
        assert!(matches!(
            decode_command(&long(MavCmd::MAV_CMD_DO_SET_MODE, p)),
            Action::Invalid(_)
        ));
        p[1] = 1.5;
        assert!(matches!(
            decode_command(&long(MavCmd::MAV_CMD_DO_SET_MODE, p)),
            Action::Invalid(_)
        ));
        let arm = |v: f32| {
            decode_command(&long(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ))
        };
        assert!(matches!(
            arm(1.0),
            Action::Supervisor {
                command: Command::Arm(true),
                ..
            }
        ));
        assert!(matches!(
            arm(0.0),
            Action::Supervisor {
                command: Command::Arm(false),
                ..
            }
        ));
        assert!(matches!(arm(2.0), Action::Invalid(_)));
        let pause = |v: f32| {
            decode_command(&long(
                MavCmd::MAV_CMD_DO_PAUSE_CONTINUE,
                [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ))
        };
        assert!(matches!(
            pause(0.0),
            Action::Supervisor {
                command: Command::Pause,
                ..
            }
        ));
        assert!(matches!(
            pause(1.0),
            Action::Supervisor {
                command: Command::Resume,
                ..
            }
        ));
        assert!(matches!(pause(7.0), Action::Invalid(_)));
        assert_eq!(
            decode_command(&long(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            )),
            Action::RequestMessage {
                msg_id: 1,
                param2: 0.0
            }
        );
        assert_eq!(
            decode_command(&long(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [30.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            )),
            Action::SetInterval {
                msg_id: 30,
                interval_us: -1.0
            }
        );
        assert!(matches!(
            decode_command(&long(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [30.0, -5.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            )),
            Action::Invalid(_)
        ));
        assert_eq!(
            decode_command(&long(MavCmd::MAV_CMD_DO_SET_SERVO, [0.0; 7])),
            Action::Unsupported
        );
        assert_eq!(
            set_mode_action(4),
            Action::Supervisor {
                command: Command::SetBehavior(BehaviorKind::ReactiveStand),
                what: "mode change"
            }
        );
        assert!(matches!(set_mode_action(99), Action::Invalid(_)));
        assert!(matches!(set_mode_action(2), Action::Invalid(_)));
    }

    /// What a mode number lands on: `Some(behavior)` when accepted, `None` when refused.
    fn lands_on(a: &Action) -> Option<BehaviorKind> {
        match a {
            Action::Supervisor {
                command: Command::SetBehavior(b),
                ..
            } => Some(*b),
            Action::Invalid(_) => None,
            other => panic!("a mode change became {other:?}"),
        }
    }

    /// Every number a stock ArduPilot-Rover client sends (ArduPilot Rover's Mode::Number, as
    /// MAVSDK's ardupilot_custom_mode.hpp, QGroundControl's ArduRoverFirmwarePlugin and
    /// pymavlink's mode_mapping_rover list them), through DO_SET_MODE and SET_MODE.
    #[test]
    fn no_rover_mode_number_starts_a_walk() {
        use BehaviorKind::*;
        let expect: [(u32, &str, Option<BehaviorKind>); 15] = [
            (0, "MANUAL", Some(Sit)),
            (1, "ACRO", Some(Stand)),
            (2, "LEARNING", None),
            (3, "STEERING", None),
            (4, "HOLD", Some(ReactiveStand)),
            (5, "LOITER", None),
            (6, "FOLLOW", None),
            (7, "SIMPLE", None),
            (8, "DOCK", None),
            (9, "CIRCLE", None),
            (10, "AUTO", None),
            (11, "RTL", None),
            (12, "SMART_RTL", None),
            (15, "GUIDED", None),
            (16, "INITIALISING", None),
        ];
        for (n, name, want) in expect {
            assert_eq!(rover_mode_name(n), Some(name));
            let long_ = decode_command(&long(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, n as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
            ));
            assert_eq!(lands_on(&long_), want, "DO_SET_MODE {n} ({name})");
            assert_eq!(lands_on(&set_mode_action(n)), want, "SET_MODE {n} ({name})");
            if want.is_none() {
                let Action::Invalid(why) = long_ else {
                    unreachable!()
                };
                assert!(why.contains(&format!("ArduPilot Rover {name}")), "{why}");
            }
        }
        // Nothing below the walks' numbers is a walk, whatever table a client uses (every
        // ArduPilot vehicle's modes are 0..=29, 30 is reserved for external control).
        for n in 0..100 {
            assert!(
                !lands_on(&set_mode_action(n)).is_some_and(BehaviorKind::is_walk),
                "custom mode {n}"
            );
        }
        assert!(custom_mode(Walk) > 30 && custom_mode(ReactiveWalk) > 30);
        assert_eq!(lands_on(&set_mode_action(100)), Some(Walk));
        assert_eq!(lands_on(&set_mode_action(101)), Some(ReactiveWalk));
        assert_eq!(rover_mode_name(100), None);
    }

    /// MAVSDK takes a vehicle that is not ArduPilot for PX4 and sends PX4's main/sub modes
    /// (DO_SET_MODE param2 main, param3 sub): its hold is AUTO.LOITER (4, 3), its return to
    /// launch AUTO.RTL (4, 5). None of them may walk; hold is hexd's hold.
    #[test]
    fn px4_main_and_sub_modes_never_walk() {
        let set = |main: f32, sub: f32| {
            decode_command(&long(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [129.0, main, sub, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
            ))
        };
        assert_eq!(lands_on(&set(4.0, 3.0)), Some(BehaviorKind::ReactiveStand));
        for sub in [1.0, 2.0, 4.0, 5.0, 6.0, 8.0] {
            assert_eq!(lands_on(&set(4.0, sub)), None, "AUTO sub mode {sub}");
        }
        for main in 0..=8 {
            for sub in 0..=10 {
                assert!(
                    !lands_on(&set(main as f32, sub as f32)).is_some_and(BehaviorKind::is_walk),
                    "PX4 main {main} sub {sub}"
                );
            }
        }
        // "Not given" sub modes read the number alone.
        assert_eq!(
            lands_on(&set(4.0, f32::NAN)),
            Some(BehaviorKind::ReactiveStand)
        );
        assert_eq!(lands_on(&set(100.0, 0.0)), Some(BehaviorKind::Walk));
    }

    /// One row per stock client action of `api/mavlink.md` "What stock clients send".
    #[test]
    fn stock_client_actions_do_the_expected_thing_or_are_refused() {
        let cmd = |c: MavCmd, p: [f32; 7]| decode_command(&long(c, p));
        let nan = f32::NAN;
        let sup = |command: Command, what: &'static str| Action::Supervisor { command, what };
        // arm / disarm / kill (MAVSDK kill() and arm_force() both send param1 0 with 21196;
        // QGroundControl's emergency stop too).
        let arm = |p1: f32, p2: f32| {
            cmd(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [p1, p2, nan, nan, nan, nan, nan],
            )
        };
        assert_eq!(arm(1.0, nan), sup(Command::Arm(true), "arm"));
        assert_eq!(arm(1.0, 21196.0), sup(Command::Arm(true), "arm"));
        assert_eq!(arm(0.0, nan), sup(Command::Arm(false), "disarm"));
        assert_eq!(arm(0.0, 21196.0), sup(Command::Arm(false), "kill"));
        // Flight termination: the emergency stop; "not activated" is FAILED.
        let term = |p1: f32| {
            cmd(
                MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
                [p1, nan, nan, nan, nan, nan, nan],
            )
        };
        assert_eq!(term(1.0), sup(Command::Estop, "flight termination"));
        assert!(matches!(
            term(0.0),
            Action::Refuse {
                result: MavResult::MAV_RESULT_FAILED,
                ..
            }
        ));
        // Land: sit.
        assert_eq!(
            cmd(
                MavCmd::MAV_CMD_NAV_LAND,
                [nan, nan, nan, nan, nan, nan, nan]
            ),
            sup(Command::SetBehavior(BehaviorKind::Sit), "land")
        );
        // Hold: MAVSDK hold() for an ArduPilot Rover, QGroundControl's Pause, MAVProxy's
        // `mode HOLD`: Rover's HOLD.
        assert_eq!(
            cmd(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [129.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            ),
            sup(
                Command::SetBehavior(BehaviorKind::ReactiveStand),
                "mode change"
            )
        );
        // Navigation: refused with the reason, never a behavior.
        for c in [
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            MavCmd::MAV_CMD_DO_REPOSITION,
            MavCmd::MAV_CMD_MISSION_START,
            MavCmd::MAV_CMD_DO_ORBIT,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
        ] {
            let Action::Refuse { result, reason } = cmd(c, [0.0, 1.0, 0.0, 0.0, 47.0, 8.0, 2.0])
            else {
                panic!("{c:?} not refused")
            };
            assert_eq!(result, MavResult::MAV_RESULT_UNSUPPORTED, "{c:?}");
            assert!(reason.contains("cannot navigate"), "{reason}");
        }
        // MAVSDK set_current_speed(0.3): a speed, never a behavior.
        assert_eq!(
            cmd(
                MavCmd::MAV_CMD_DO_CHANGE_SPEED,
                [1.0, 0.3, -1.0, 0.0, nan, nan, nan]
            ),
            Action::ChangeSpeed(SpeedRequest::MetresPerSecond(0.3f32 as f64))
        );
        // Standard modes: position hold is hold, land is sit, the rest FAILED.
        let std_mode = |m: f32| {
            cmd(
                MavCmd::MAV_CMD_DO_SET_STANDARD_MODE,
                [m, 0.0, 0.0, 0.0, 0.0, 0.0, nan],
            )
        };
        assert_eq!(
            lands_on_std(&std_mode(1.0)),
            Some(BehaviorKind::ReactiveStand)
        );
        assert_eq!(lands_on_std(&std_mode(7.0)), Some(BehaviorKind::Sit));
        for m in [0.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 9.0] {
            assert!(
                matches!(
                    std_mode(m),
                    Action::Refuse {
                        result: MavResult::MAV_RESULT_FAILED,
                        ..
                    }
                ),
                "standard mode {m}"
            );
        }
        // MAVSDK asks for AUTOPILOT_VERSION with the old command.
        #[allow(deprecated)]
        let caps = MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES;
        assert_eq!(
            cmd(caps, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            Action::RequestMessage {
                msg_id: AUTOPILOT_VERSION_DATA::ID,
                param2: 0.0
            }
        );
    }

    fn lands_on_std(a: &Action) -> Option<BehaviorKind> {
        match a {
            Action::Supervisor {
                command: Command::SetBehavior(b),
                ..
            } => Some(*b),
            _ => None,
        }
    }

    #[test]
    fn prearm_check_bit_follows_armable() {
        let (mut s, _) = powered();
        let prearm = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
        for armable in [true, false] {
            s.armable = armable;
            let MavMessage::SYS_STATUS(d) = sys_status(&s, 0, 0) else {
                panic!()
            };
            assert!(d.onboard_control_sensors_present.contains(prearm));
            assert!(d.onboard_control_sensors_enabled.contains(prearm));
            assert_eq!(d.onboard_control_sensors_health.contains(prearm), armable);
        }
    }

    #[test]
    fn command_int_maps_like_command_long() {
        let d = COMMAND_INT_DATA {
            param2: 100.0,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            ..COMMAND_INT_DATA::DEFAULT
        };
        assert_eq!(
            decode_command(&CommandFrame::from_int(&d)),
            Action::Supervisor {
                command: Command::SetBehavior(BehaviorKind::Walk),
                what: "mode change"
            }
        );
    }

    /// Build the payload a sender would put on the wire (MAVLink 2 truncation included).
    fn wire_payload(msg: &MavMessage) -> (u32, Vec<u8>) {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(MavHeader::default(), msg);
        (raw.message_id(), raw.payload().to_vec())
    }

    #[test]
    fn raw_command_decoding_matches_the_parser_and_handles_unknown_ids() {
        let d = COMMAND_LONG_DATA {
            param1: 1.0,
            param2: 2.0,
            param7: 7.0,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 0,
            ..COMMAND_LONG_DATA::DEFAULT
        };
        let (id, payload) = wire_payload(&MavMessage::COMMAND_LONG(d.clone()));
        assert!(payload.len() < COMMAND_LONG_DATA::ENCODED_LEN, "truncated");
        assert_eq!(
            CommandFrame::from_raw(id, &payload),
            Some(CommandFrame::from_long(&d))
        );
        // An id the dialect does not know: the parser refuses, the raw path reads it.
        let mut p = payload.clone();
        p.resize(COMMAND_LONG_DATA::ENCODED_LEN, 0);
        p[28..30].copy_from_slice(&31999u16.to_le_bytes());
        let len = ::mavlink::utils::remove_trailing_zeroes(&p);
        assert!(MavMessage::parse(MavlinkVersion::V2, id, &p[..len]).is_err());
        let f = CommandFrame::from_raw(id, &p[..len]).unwrap();
        assert_eq!(
            (f.command, f.target_system, f.target_component),
            (31999, 1, 0)
        );
        assert_eq!(decode_command(&f), Action::Unsupported);

        let di = COMMAND_INT_DATA {
            param1: 4.0,
            x: 123,
            y: -5,
            z: 2.5,
            command: MavCmd::MAV_CMD_DO_PAUSE_CONTINUE,
            target_system: 9,
            target_component: 1,
            ..COMMAND_INT_DATA::DEFAULT
        };
        let (id, payload) = wire_payload(&MavMessage::COMMAND_INT(di.clone()));
        assert_eq!(
            CommandFrame::from_raw(id, &payload),
            Some(CommandFrame::from_int(&di))
        );
        assert_eq!(CommandFrame::from_raw(0, &payload), None);
        assert_eq!(CommandFrame::from_raw(76, &[]), None);
        assert_eq!(CommandFrame::from_raw(76, &[0; 34]), None);
    }

    #[test]
    fn raw_ack_encodes_like_the_dialect() {
        for (command, result) in [
            (CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
            (CMD_COMPONENT_ARM_DISARM, MavResult::MAV_RESULT_DENIED),
        ] {
            let ack = CommandAck {
                command,
                result,
                target_system: 255,
                target_component: 190,
            };
            let mut ours = Vec::new();
            ::mavlink::write_versioned_msg_with_dialect(
                &mut ours,
                MavlinkVersion::V2,
                MavHeader::default(),
                &AckDialect,
                &ack,
            )
            .unwrap();
            let mut reference = Vec::new();
            let cmd = if command == CMD_DO_SET_MODE {
                MavCmd::MAV_CMD_DO_SET_MODE
            } else {
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
            };
            ::mavlink::write_v2_msg(
                &mut reference,
                MavHeader::default(),
                &MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: cmd,
                    result,
                    progress: 0,
                    result_param2: 0,
                    target_system: 255,
                    target_component: 190,
                }),
            )
            .unwrap();
            assert_eq!(ours, reference);
        }
        // Unknown id: still a CRC-valid COMMAND_ACK frame.
        let mut out = Vec::new();
        ::mavlink::write_versioned_msg_with_dialect(
            &mut out,
            MavlinkVersion::V2,
            MavHeader::default(),
            &AckDialect,
            &CommandAck {
                command: 31999,
                result: MavResult::MAV_RESULT_UNSUPPORTED,
                target_system: 255,
                target_component: 0,
            },
        )
        .unwrap();
        let mut r = ::mavlink::MavlinkReader::new(&out[..]);
        let raw = r.read_any_raw_message::<MavMessage>().unwrap();
        assert_eq!(raw.message_id(), 77);
        assert_eq!(&raw.payload()[..3], &[0xff, 0x7c, 3]);
    }

    #[test]
    fn heartbeat_follows_the_snapshot() {
        let mut s = snap();
        let MavMessage::HEARTBEAT(h) = heartbeat(&s, MavType::MAV_TYPE_GROUND_ROVER) else {
            panic!()
        };
        assert_eq!(h.custom_mode, 0);
        assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert_eq!(h.base_mode, MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED);
        assert_eq!(h.system_status, MavState::MAV_STATE_BOOT);
        s.state = SystemState::Standby;
        assert_eq!(system_status(&s), MavState::MAV_STATE_STANDBY);
        s.state = SystemState::Active;
        s.armed = true;
        s.behavior = BehaviorKind::ReactiveWalk;
        let MavMessage::HEARTBEAT(h) = heartbeat(&s, mav_type("GENERIC")) else {
            panic!()
        };
        assert_eq!(h.custom_mode, 101);
        assert_eq!(h.mavtype, MavType::MAV_TYPE_GENERIC);
        assert!(
            h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        );
        assert_eq!(h.system_status, MavState::MAV_STATE_ACTIVE);
        s.over_temp_warning = true;
        assert_eq!(system_status(&s), MavState::MAV_STATE_CRITICAL);
        s.state = SystemState::Fault;
        assert_eq!(system_status(&s), MavState::MAV_STATE_EMERGENCY);
    }

    fn powered() -> (Snapshot, EscContext) {
        let mut s = snap();
        s.state = SystemState::Active;
        s.armed = true;
        s.power.bus_voltage_v = 24.5;
        s.power.bus_current_a = 3.21;
        s.power.charge_c = 36.0;
        s.power.energy_j = 12_345.0;
        s.power.copper_loss_w = 7.5;
        for (i, l) in s.legs.iter_mut().enumerate() {
            l.online = true;
            l.winding_temp_c = 30.0 + i as f64;
            l.current_a = -1.5;
            l.velocity_rad_s = std::f64::consts::TAU / 28.0; // 1 motor rev/s = 60 rpm
        }
        let ctx = EscContext {
            gear_ratio: 28.0,
            temp_warn_c: 100.0,
            phase_charge_mah: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            time_usec: 42,
            counter: 7,
        };
        (s, ctx)
    }

    #[test]
    fn power_messages_carry_units() {
        let (mut s, _) = powered();
        let MavMessage::SYS_STATUS(d) = sys_status(&s, 3, 70_000) else {
            panic!()
        };
        assert_eq!(d.errors_count1, u16::MAX, "saturates");
        assert_eq!(d.voltage_battery, 24_500);
        assert_eq!(d.current_battery, 321);
        assert_eq!(d.errors_comm, 3);
        let m = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
        assert!(d.onboard_control_sensors_present.contains(m));
        assert!(d.onboard_control_sensors_enabled.contains(m));
        assert!(d.onboard_control_sensors_health.contains(m));
        s.legs[3].online = false;
        let MavMessage::SYS_STATUS(d) = sys_status(&s, 0, 0) else {
            panic!()
        };
        assert!(!d.onboard_control_sensors_health.contains(m));
        let MavMessage::BATTERY_STATUS(b) = battery_status(&s) else {
            panic!()
        };
        assert_eq!(b.current_consumed, 10); // 36 C = 10 mAh
        assert_eq!(b.energy_consumed, 123); // hJ
        assert_eq!(b.voltages[0], 24_500);
        assert_eq!(b.voltages[1], u16::MAX);
        // Nothing online: unknown markers.
        let s0 = snap();
        let MavMessage::SYS_STATUS(d) = sys_status(&s0, 0, 0) else {
            panic!()
        };
        assert_eq!((d.voltage_battery, d.current_battery), (u16::MAX, -1));
        let MavMessage::NAMED_VALUE_FLOAT(n) = cu_loss(&s, 5) else {
            panic!()
        };
        assert_eq!(n.name.to_str().unwrap(), "cu_loss_w");
        assert_eq!(n.value, 7.5);
    }

    #[test]
    fn esc_messages_carry_six_motors() {
        let (mut s, ctx) = powered();
        s.legs[5].winding_temp_c = 101.0;
        s.legs[4].online = false;
        s.legs[4].axis_errors = vec!["MOTOR_ERROR".into()];
        let MavMessage::ESC_TELEMETRY_1_TO_4(a) = esc_telemetry(&s, &ctx, 0) else {
            panic!()
        };
        assert_eq!(a.temperature, [30, 31, 32, 33]);
        assert_eq!(a.voltage, [2450; 4]);
        assert_eq!(a.current, [150; 4]);
        assert_eq!(a.totalcurrent, [1, 2, 3, 4]);
        assert_eq!(a.rpm, [60; 4]);
        let MavMessage::ESC_TELEMETRY_5_TO_8(b) = esc_telemetry(&s, &ctx, 4) else {
            panic!()
        };
        assert_eq!(b.temperature, [34, 101, 0, 0]);
        assert_eq!(b.voltage, [0, 2450, 0, 0]);
        let MavMessage::ESC_STATUS(st) = esc_status(&s, &ctx, 0) else {
            panic!()
        };
        assert_eq!((st.index, st.rpm[0], st.current[0]), (0, 60, -1.5));
        let MavMessage::ESC_INFO(i0) = esc_info(&s, &ctx, 0) else {
            panic!()
        };
        assert_eq!((i0.index, i0.count, i0.info), (0, 6, 0b1111));
        assert_eq!(i0.temperature, [3000, 3100, 3200, 3300]);
        assert_eq!(
            i0.connection_type,
            EscConnectionType::ESC_CONNECTION_TYPE_CAN
        );
        let MavMessage::ESC_INFO(i4) = esc_info(&s, &ctx, 4) else {
            panic!()
        };
        assert_eq!(i4.info, 0b10, "motor 4 offline, 5 online");
        assert_eq!(
            i4.failure_flags[0],
            EscFailureFlags::ESC_FAILURE_GENERIC.bits()
        );
        assert_eq!(
            i4.failure_flags[1],
            EscFailureFlags::ESC_FAILURE_OVER_TEMPERATURE.bits()
        );
        assert_eq!(i4.error_count[0], 1);
        assert_eq!(i4.temperature[2], 0);
    }

    #[test]
    fn attitude_only_when_known() {
        let mut s = snap();
        assert!(attitude(&s, 0).is_none());
        s.attitude = Some(Attitude {
            roll_rad: 0.1,
            pitch_rad: -0.2,
            yaw_rad: 0.0,
        });
        let Some(MavMessage::ATTITUDE(a)) = attitude(&s, 9) else {
            panic!()
        };
        assert_eq!((a.roll, a.pitch, a.time_boot_ms), (0.1, -0.2, 9));
        assert!(attitude_quaternion(&snap(), 0).is_none());
        let Some(MavMessage::ATTITUDE_QUATERNION(q)) = attitude_quaternion(&s, 9) else {
            panic!()
        };
        let back = hexd_core::model::attitude::ImuSample::from_quaternion(
            [q.q1, q.q2, q.q3, q.q4].map(f64::from),
            [0.0; 3],
        )
        .unwrap();
        assert!((back.roll_rad - 0.1).abs() < 1e-6 && (back.pitch_rad + 0.2).abs() < 1e-6);
    }

    #[test]
    fn statustext_severity_and_chunks() {
        let e = Event {
            id: 3,
            time_s: 1.0,
            severity: Severity::Critical,
            text: "fault".into(),
        };
        let m = statustext(event_severity(e.severity), &e.text, 3);
        assert_eq!(m.len(), 1);
        let MavMessage::STATUSTEXT(t) = &m[0] else {
            panic!()
        };
        assert_eq!(t.severity, MavSeverity::MAV_SEVERITY_CRITICAL);
        assert_eq!(t.text.to_str().unwrap(), "fault");
        assert_eq!(
            event_severity(Severity::Info),
            MavSeverity::MAV_SEVERITY_INFO
        );
        assert_eq!(
            event_severity(Severity::Warning),
            MavSeverity::MAV_SEVERITY_WARNING
        );
        assert_eq!(
            event_severity(Severity::Emergency),
            MavSeverity::MAV_SEVERITY_EMERGENCY
        );
        let long_text = "x".repeat(120);
        let m = statustext(MavSeverity::MAV_SEVERITY_INFO, &long_text, 0);
        assert_eq!(m.len(), 3);
        let MavMessage::STATUSTEXT(last) = &m[2] else {
            panic!()
        };
        assert_eq!((last.id, last.chunk_seq), (1, 2));
        assert_eq!(last.text.to_str().unwrap().len(), 20);
        // A multiple of 50: an empty chunk ends it (receivers wait for a chunk with a NUL).
        let m = statustext(MavSeverity::MAV_SEVERITY_INFO, &"y".repeat(100), 9);
        assert_eq!(m.len(), 3);
        let MavMessage::STATUSTEXT(last) = &m[2] else {
            panic!()
        };
        assert_eq!((last.id, last.chunk_seq), (9, 2));
        assert_eq!(last.text.to_str().unwrap(), "");
        // Non-ASCII is spelled out, so every chunk is valid text.
        let m = statustext(
            MavSeverity::MAV_SEVERITY_INFO,
            &format!("behavior sit → stand at 80 °C {}", "é".repeat(40)),
            5,
        );
        let joined: String = m
            .iter()
            .map(|m| match m {
                MavMessage::STATUSTEXT(t) => t.text.to_str().unwrap().to_string(),
                _ => panic!(),
            })
            .collect();
        assert!(
            joined.starts_with("behavior sit -> stand at 80 degC ???"),
            "{joined}"
        );
    }

    #[test]
    fn available_modes_match_the_custom_mode_map() {
        let map: std::collections::BTreeMap<String, String> =
            serde_json::from_str(include_str!("../../../../api/custom_mode_map.json")).unwrap();
        assert_eq!(map.len(), BehaviorKind::ALL.len());
        for i in 1..=5u8 {
            let Some(MavMessage::AVAILABLE_MODES(m)) = available_mode(i) else {
                panic!()
            };
            assert_eq!((m.mode_index, m.number_modes), (i, 5));
            assert_eq!(
                map[&m.custom_mode.to_string()],
                m.mode_name.to_str().unwrap()
            );
        }
        assert!(available_mode(0).is_none());
        assert!(available_mode(6).is_none());
        let mut s = snap();
        s.behavior = BehaviorKind::Walk;
        let MavMessage::CURRENT_MODE(c) = current_mode(&s) else {
            panic!()
        };
        assert_eq!(c.custom_mode, 100);
    }

    proptest::proptest! {
        /// Whatever arrives, decoding never panics and stays within its contract.
        #[test]
        fn raw_decoding_never_panics(
            id in 0u32..300,
            payload in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..64),
        ) {
            if let Some(f) = CommandFrame::from_raw(id, &payload) {
                proptest::prop_assert!(id == 75 || id == 76);
                let _ = decode_command(&f);
            }
            let _ = MavMessage::parse(MavlinkVersion::V2, id, &payload);
            let _ = MavMessage::parse(MavlinkVersion::V1, id, &payload);
        }

        #[test]
        fn statustext_chunks_are_ascii(text in ".{0,200}") {
            for m in statustext(MavSeverity::MAV_SEVERITY_INFO, &text, 9) {
                let MavMessage::STATUSTEXT(t) = m else { panic!() };
                proptest::prop_assert!(t.text.to_str().is_ok_and(|s| s.is_ascii()));
            }
        }
    }

    #[test]
    fn manual_control_scales_and_clamps() {
        let d = MANUAL_CONTROL_DATA {
            x: 500,
            r: -2000,
            ..MANUAL_CONTROL_DATA::DEFAULT
        };
        assert_eq!(
            manual_control_walk(&d),
            Command::Walk {
                speed: 0.5,
                turn: 1.0
            },
            "r < 0 (yaw left) turns left (+)"
        );
    }

    /// Every flags field of every telemetry message holds only what hexd means: built from
    /// snapshots from idle to faulty, serialized and parsed back (what a ground station sees).
    #[test]
    fn no_flag_is_set_that_hexd_does_not_mean() {
        let wire = |m: MavMessage| -> MavMessage {
            let (id, payload) = wire_payload(&m);
            MavMessage::parse(MavlinkVersion::V2, id, &payload).unwrap()
        };
        let (mut hot, ctx) = powered();
        hot.legs[2].winding_temp_c = 120.0;
        hot.legs[4].axis_errors = vec!["MOTOR_ERROR".into()];
        hot.legs[5].online = false;
        for (i, s) in [snap(), powered().0, hot].iter().enumerate() {
            let MavMessage::SYS_STATUS(d) = wire(sys_status(s, 0, 0)) else {
                panic!()
            };
            let ours = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
                | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
            for f in [
                d.onboard_control_sensors_present,
                d.onboard_control_sensors_enabled,
            ] {
                assert!(ours.contains(f), "case {i}: {f:?}");
            }
            let fence = MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
            assert!((ours | fence).contains(d.onboard_control_sensors_health));
            assert!(
                d.onboard_control_sensors_health.contains(fence),
                "no fence, so never breached"
            );
            assert!(d.onboard_control_sensors_present_extended.is_empty());
            assert!(d.onboard_control_sensors_enabled_extended.is_empty());
            assert!(d.onboard_control_sensors_health_extended.is_empty());
            assert_eq!(
                (
                    d.drop_rate_comm,
                    d.errors_count2,
                    d.errors_count3,
                    d.errors_count4
                ),
                (0, 0, 0, 0)
            );
            let MavMessage::BATTERY_STATUS(b) = wire(battery_status(s)) else {
                panic!()
            };
            assert!(
                b.fault_bitmask.is_empty(),
                "case {i}: {:?}",
                b.fault_bitmask
            );
            assert_eq!(b.mode, MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN);
            assert_eq!(
                b.charge_state,
                MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_UNDEFINED
            );
            assert_eq!((b.time_remaining, b.voltages_ext), (0, [0; 4]));
            let MavMessage::HEARTBEAT(h) = wire(heartbeat(s, MavType::MAV_TYPE_GROUND_ROVER))
            else {
                panic!()
            };
            let mut meant = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if s.armed {
                meant |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            assert_eq!(h.base_mode, meant);
            for first in [0u8, 4] {
                let MavMessage::ESC_INFO(e) = wire(esc_info(s, &ctx, first)) else {
                    panic!()
                };
                let known = EscFailureFlags::ESC_FAILURE_OVER_TEMPERATURE
                    | EscFailureFlags::ESC_FAILURE_GENERIC;
                for k in 0..4 {
                    let leg = s.legs.get(first as usize + k);
                    let f = EscFailureFlags::from_bits_retain(e.failure_flags[k]);
                    assert!(known.contains(f), "case {i} motor {k}: {f:?}");
                    let over = leg.is_some_and(|l| l.winding_temp_c >= ctx.temp_warn_c);
                    let generic = leg.is_some_and(|l| !l.axis_errors.is_empty());
                    assert_eq!(
                        f.contains(EscFailureFlags::ESC_FAILURE_OVER_TEMPERATURE),
                        over
                    );
                    assert_eq!(f.contains(EscFailureFlags::ESC_FAILURE_GENERIC), generic);
                    assert_eq!(e.info & (1 << k) != 0, leg.is_some_and(|l| l.online));
                }
                assert_eq!(e.info & 0xf0, 0, "no bits for motors that do not exist");
            }
            let MavMessage::CURRENT_MODE(c) = wire(current_mode(s)) else {
                panic!()
            };
            assert_eq!(
                c.standard_mode,
                MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD
            );
        }
        for i in 1..=5 {
            let MavMessage::AVAILABLE_MODES(m) = wire(available_mode(i).unwrap()) else {
                panic!()
            };
            assert!(m.properties.is_empty());
        }
    }

    #[test]
    fn change_speed_reads_metres_per_second_or_throttle() {
        let cs = |p2: f32, p3: f32| {
            decode_command(&long(
                MavCmd::MAV_CMD_DO_CHANGE_SPEED,
                [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
            ))
        };
        // MAVProxy's `setspeed 0.1`: param2 = 0.1, param3 = 0.
        assert_eq!(
            cs(0.1, 0.0),
            Action::ChangeSpeed(SpeedRequest::MetresPerSecond(0.1f32 as f64))
        );
        assert_eq!(
            cs(-1.0, 50.0),
            Action::ChangeSpeed(SpeedRequest::Percent(50.0))
        );
        assert!(
            matches!(cs(-1.0, -1.0), Action::Invalid(_)),
            "nothing to change"
        );
        assert!(matches!(cs(-3.0, 0.0), Action::Invalid(_)));
        assert!(matches!(cs(-1.0, 150.0), Action::Invalid(_)));
        assert!(matches!(cs(f32::NAN, f32::NAN), Action::Invalid(_)));
        // Nominal full speed of the default walk: chord 2·0.17·sin(0.55) over the stance time
        // d·t_c = 0.55·0.7 s.
        let cfg = Config::default();
        let v = nominal_walk_speed_m_s(
            cfg.robot.leg_length_m,
            cfg.walk.sweep_rad,
            cfg.walk.duty,
            cfg.walk.period_s,
        );
        assert!((v - 0.4614).abs() < 0.001, "{v}");
        assert_eq!(
            speed_fraction(SpeedRequest::MetresPerSecond(v / 2.0), v),
            0.5
        );
        assert_eq!(speed_fraction(SpeedRequest::MetresPerSecond(9.0), v), 1.0);
        assert_eq!(speed_fraction(SpeedRequest::Percent(25.0), v), 0.25);
    }

    #[test]
    fn rc_override_throttle_and_steering_like_rover() {
        let rc = |c1: u16, c3: u16| RC_CHANNELS_OVERRIDE_DATA {
            chan1_raw: c1,
            chan3_raw: c3,
            chan2_raw: 1234, // not ours: ignored
            ..RC_CHANNELS_OVERRIDE_DATA::DEFAULT
        };
        let walk = |speed: f64, turn: f64| Some(Command::Walk { speed, turn });
        assert_eq!(
            rc_override_walk(&rc(1500, 2000), (0.0, 0.0)),
            walk(1.0, 0.0)
        );
        assert_eq!(
            rc_override_walk(&rc(1500, 1750), (0.0, 0.0)),
            walk(0.5, 0.0)
        );
        assert_eq!(
            rc_override_walk(&rc(1500, 1000), (0.0, 0.0)),
            walk(-1.0, 0.0)
        );
        // Steering right (> 1500) is a negative (clockwise) walk turn.
        assert_eq!(
            rc_override_walk(&rc(2000, 1500), (0.3, 0.0)),
            walk(0.0, -1.0)
        );
        // 0 and 65535: that channel keeps the last command.
        assert_eq!(rc_override_walk(&rc(0, 1750), (0.2, 0.4)), walk(0.5, 0.4));
        assert_eq!(
            rc_override_walk(&rc(1250, u16::MAX), (0.2, 0.0)),
            walk(0.2, 0.5)
        );
        assert_eq!(rc_override_walk(&rc(0, 0), (0.2, 0.4)), None);
        assert_eq!(rc_override_walk(&rc(u16::MAX, u16::MAX), (0.2, 0.4)), None);
        // Out of range is clamped.
        assert_eq!(rc_override_walk(&rc(900, 2500), (0.0, 0.0)), walk(1.0, 1.0));
    }

    #[test]
    fn motor_facts_become_statustexts() {
        let (mut s, ctx) = powered();
        let before = motor_facts(&s, &ctx);
        assert!(before.iter().all(|f| f.online && f.failures.is_empty()));
        assert!(motor_change_texts(0, "left_front", None, before[0]).is_empty());
        s.legs[1].online = false;
        s.legs[2].winding_temp_c = 100.0;
        s.legs[3].axis_errors = vec!["MOTOR_ERROR".into()];
        let after = motor_facts(&s, &ctx);
        let texts = |i: usize, old: MotorFacts, new: MotorFacts| -> Vec<String> {
            motor_change_texts(i, &s.legs[i].name, Some(old), new)
                .into_iter()
                .map(|(_, t)| t)
                .collect()
        };
        assert_eq!(
            texts(1, before[1], after[1]),
            ["motor 2 (left_middle) offline"]
        );
        assert_eq!(
            texts(1, after[1], before[1]),
            ["motor 2 (left_middle) online"]
        );
        assert_eq!(
            texts(2, before[2], after[2]),
            ["motor 3 (left_rear) over-temperature"]
        );
        assert_eq!(
            texts(3, before[3], after[3]),
            ["motor 4 (right_front) failure (axis error)"]
        );
        assert_eq!(
            texts(3, after[3], before[3]),
            ["motor 4 (right_front) failure (axis error) cleared"]
        );
        // A new station hears what is not nominal.
        let (sev, _) = motor_change_texts(1, "left_middle", None, after[1])[0].clone();
        assert_eq!(sev, MavSeverity::MAV_SEVERITY_CRITICAL);
    }
}
