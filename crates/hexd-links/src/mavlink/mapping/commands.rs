//! Commands: COMMAND_LONG and COMMAND_INT as one frame, decoded into what the endpoint does
//! ([`Action`]), the walk streams (MANUAL_CONTROL, RC override), and the answers (COMMAND_ACK,
//! the mission protocol's empty lists).

use super::decode_set_mode;
use super::modes::decode_standard_mode;
use ::mavlink::dialects::ardupilotmega::{
    AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA,
    MANUAL_CONTROL_DATA, MISSION_ACK_DATA, MISSION_COUNT_DATA, MavCmd, MavMessage,
    MavMissionResult, MavMissionType, MavResult, RC_CHANNELS_OVERRIDE_DATA,
};
use ::mavlink::{Dialect, MavlinkVersion, MessageData, error::ParserError};
use hexd_control::control::api::{BehaviorKind, Command, CommandOutcome, Refusal, RefusalKind};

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

pub(super) fn as_exact_u32(v: f32) -> Option<u32> {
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
