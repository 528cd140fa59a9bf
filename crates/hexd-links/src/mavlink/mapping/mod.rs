//! Pure mapping between MAVLink messages and the control API (`Command`, `Snapshot`).
//!
//! No sockets and no clocks here: every function takes what it needs (the snapshot, a time stamp,
//! counters) so the whole wire contract of `api/mavlink.md` is unit-testable.
//!
//! Where things are: `modes` holds the behaviors' mode numbers and mode changes, `commands`
//! the command frames, their decoding into actions and the answers (COMMAND_ACK, missions),
//! and `telemetry` the messages built from a snapshot (HEARTBEAT, SYS_STATUS, ESC, attitude,
//! STATUSTEXT).

mod commands;
mod modes;
mod telemetry;

pub use commands::{
    AckDialect, Action, CMD_COMPONENT_ARM_DISARM, CMD_DO_CHANGE_SPEED, CMD_DO_FLIGHTTERMINATION,
    CMD_DO_PAUSE_CONTINUE, CMD_DO_SET_MODE, CMD_DO_SET_STANDARD_MODE, CMD_GET_MESSAGE_INTERVAL,
    CMD_NAV_LAND, CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_REQUEST_MESSAGE,
    CMD_SET_MESSAGE_INTERVAL, CommandAck, CommandFrame, NAVIGATION_COMMANDS, SpeedRequest,
    ack_result, decode_command, empty_mission_count, manual_control_walk, mission_ack,
    nominal_walk_speed_m_s, rc_override_walk, refusal_text, speed_fraction,
};
pub use modes::{
    behavior_of_custom_mode, custom_mode, decode_set_mode, rover_mode_name, set_mode_action,
};
pub use telemetry::{
    EscContext, MotorFacts, ascii, attitude, attitude_quaternion, available_mode, battery_status,
    cu_loss, current_mode, esc_info, esc_status, esc_telemetry, event_severity, heartbeat,
    mav_type, mode_name, motor_change_texts, motor_facts, statustext, sys_status, system_status,
};

#[cfg(test)]
mod tests;
