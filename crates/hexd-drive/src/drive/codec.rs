//! ODrive CANSimple (firmware 0.6) codec: typed messages ↔ CAN frames, pure.
//!
//! `can_id = node_id << 5 | cmd_id`, little-endian payloads, field positions, scales and enum
//! values exactly as the vendor DBC `odrive-cansimple-0.6.10.dbc` (a test in `tests/` checks
//! every message against that file). The simulated drives use the same codec, so the wire format
//! is written once.

use super::frame::CanFrame;

/// CANSimple command ids (the low 5 bits of the CAN id).
pub mod cmd {
    pub const GET_VERSION: u8 = 0x00;
    pub const HEARTBEAT: u8 = 0x01;
    pub const ESTOP: u8 = 0x02;
    pub const GET_ERROR: u8 = 0x03;
    pub const SET_AXIS_STATE: u8 = 0x07;
    pub const GET_ENCODER_ESTIMATES: u8 = 0x09;
    pub const SET_CONTROLLER_MODE: u8 = 0x0B;
    pub const SET_INPUT_POS: u8 = 0x0C;
    pub const SET_INPUT_VEL: u8 = 0x0D;
    pub const SET_INPUT_TORQUE: u8 = 0x0E;
    pub const SET_LIMITS: u8 = 0x0F;
    pub const GET_IQ: u8 = 0x14;
    pub const GET_TEMPERATURE: u8 = 0x15;
    pub const REBOOT: u8 = 0x16;
    pub const GET_BUS_VOLTAGE_CURRENT: u8 = 0x17;
    pub const CLEAR_ERRORS: u8 = 0x18;
    pub const SET_ABSOLUTE_POSITION: u8 = 0x19;
    pub const SET_POS_GAIN: u8 = 0x1A;
    pub const SET_VEL_GAINS: u8 = 0x1B;
    pub const GET_TORQUES: u8 = 0x1C;
}

/// Highest node id (63 is the broadcast id and never assigned to an axis).
pub const MAX_NODE_ID: u8 = 62;

/// Build the CAN id of a message.
pub fn can_id(node_id: u8, cmd_id: u8) -> u16 {
    ((node_id as u16 & 0x3F) << 5) | (cmd_id as u16 & 0x1F)
}

/// Split a CAN id into (node id, command id).
pub fn split_id(id: u16) -> (u8, u8) {
    (((id >> 5) & 0x3F) as u8, (id & 0x1F) as u8)
}

/// ODrive `AxisState` (DBC `Axis_State`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum AxisState {
    Undefined,
    Idle,
    StartupSequence,
    FullCalibrationSequence,
    MotorCalibration,
    SensorlessControl,
    EncoderIndexSearch,
    EncoderOffsetCalibration,
    ClosedLoopControl,
    LockinSpin,
    EncoderDirFind,
    Homing,
    EncoderHallPolarityCalibration,
    EncoderHallPhaseCalibration,
    AnticoggingCalibration,
}

impl AxisState {
    pub fn from_u32(v: u32) -> Option<AxisState> {
        use AxisState::*;
        Some(match v {
            0 => Undefined,
            1 => Idle,
            2 => StartupSequence,
            3 => FullCalibrationSequence,
            4 => MotorCalibration,
            5 => SensorlessControl,
            6 => EncoderIndexSearch,
            7 => EncoderOffsetCalibration,
            8 => ClosedLoopControl,
            9 => LockinSpin,
            10 => EncoderDirFind,
            11 => Homing,
            12 => EncoderHallPolarityCalibration,
            13 => EncoderHallPhaseCalibration,
            14 => AnticoggingCalibration,
            _ => return None,
        })
    }

    pub fn as_u32(self) -> u32 {
        use AxisState::*;
        match self {
            Undefined => 0,
            Idle => 1,
            StartupSequence => 2,
            FullCalibrationSequence => 3,
            MotorCalibration => 4,
            SensorlessControl => 5,
            EncoderIndexSearch => 6,
            EncoderOffsetCalibration => 7,
            ClosedLoopControl => 8,
            LockinSpin => 9,
            EncoderDirFind => 10,
            Homing => 11,
            EncoderHallPolarityCalibration => 12,
            EncoderHallPhaseCalibration => 13,
            AnticoggingCalibration => 14,
        }
    }
}

/// ODrive `ControlMode` (DBC `Control_Mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    Voltage = 0,
    Torque = 1,
    Velocity = 2,
    Position = 3,
}

impl ControlMode {
    pub fn from_u32(v: u32) -> Option<ControlMode> {
        Some(match v {
            0 => ControlMode::Voltage,
            1 => ControlMode::Torque,
            2 => ControlMode::Velocity,
            3 => ControlMode::Position,
            _ => return None,
        })
    }
}

/// ODrive `InputMode` (DBC `Input_Mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputMode {
    Inactive = 0,
    Passthrough = 1,
    VelRamp = 2,
    PosFilter = 3,
    MixChannels = 4,
    TrapTraj = 5,
    TorqueRamp = 6,
    Mirror = 7,
    Tuning = 8,
}

impl InputMode {
    pub fn from_u32(v: u32) -> Option<InputMode> {
        use InputMode::*;
        Some(match v {
            0 => Inactive,
            1 => Passthrough,
            2 => VelRamp,
            3 => PosFilter,
            4 => MixChannels,
            5 => TrapTraj,
            6 => TorqueRamp,
            7 => Mirror,
            8 => Tuning,
            _ => return None,
        })
    }
}

/// ODrive axis error bits (DBC `Axis_Error`, `Active_Errors`, `Disarm_Reason`).
pub mod axis_error {
    pub const INITIALIZING: u32 = 1;
    pub const SYSTEM_LEVEL: u32 = 2;
    pub const TIMING_ERROR: u32 = 4;
    pub const MISSING_ESTIMATE: u32 = 8;
    pub const BAD_CONFIG: u32 = 16;
    pub const DRV_FAULT: u32 = 32;
    pub const MISSING_INPUT: u32 = 64;
    pub const DC_BUS_OVER_VOLTAGE: u32 = 256;
    pub const DC_BUS_UNDER_VOLTAGE: u32 = 512;
    pub const DC_BUS_OVER_CURRENT: u32 = 1024;
    pub const DC_BUS_OVER_REGEN_CURRENT: u32 = 2048;
    pub const CURRENT_LIMIT_VIOLATION: u32 = 4096;
    pub const MOTOR_OVER_TEMP: u32 = 8192;
    pub const INVERTER_OVER_TEMP: u32 = 16384;
    pub const VELOCITY_LIMIT_VIOLATION: u32 = 32768;
    pub const POSITION_LIMIT_VIOLATION: u32 = 65536;
    pub const WATCHDOG_TIMER_EXPIRED: u32 = 16_777_216;
    pub const ESTOP_REQUESTED: u32 = 33_554_432;
    pub const SPINOUT_DETECTED: u32 = 67_108_864;
    pub const BRAKE_RESISTOR_DISARMED: u32 = 134_217_728;
    pub const THERMISTOR_DISCONNECTED: u32 = 268_435_456;
    pub const CALIBRATION_ERROR: u32 = 1_073_741_824;

    /// Every named bit with its DBC name.
    pub const NAMES: [(u32, &str); 22] = [
        (INITIALIZING, "INITIALIZING"),
        (SYSTEM_LEVEL, "SYSTEM_LEVEL"),
        (TIMING_ERROR, "TIMING_ERROR"),
        (MISSING_ESTIMATE, "MISSING_ESTIMATE"),
        (BAD_CONFIG, "BAD_CONFIG"),
        (DRV_FAULT, "DRV_FAULT"),
        (MISSING_INPUT, "MISSING_INPUT"),
        (DC_BUS_OVER_VOLTAGE, "DC_BUS_OVER_VOLTAGE"),
        (DC_BUS_UNDER_VOLTAGE, "DC_BUS_UNDER_VOLTAGE"),
        (DC_BUS_OVER_CURRENT, "DC_BUS_OVER_CURRENT"),
        (DC_BUS_OVER_REGEN_CURRENT, "DC_BUS_OVER_REGEN_CURRENT"),
        (CURRENT_LIMIT_VIOLATION, "CURRENT_LIMIT_VIOLATION"),
        (MOTOR_OVER_TEMP, "MOTOR_OVER_TEMP"),
        (INVERTER_OVER_TEMP, "INVERTER_OVER_TEMP"),
        (VELOCITY_LIMIT_VIOLATION, "VELOCITY_LIMIT_VIOLATION"),
        (POSITION_LIMIT_VIOLATION, "POSITION_LIMIT_VIOLATION"),
        (WATCHDOG_TIMER_EXPIRED, "WATCHDOG_TIMER_EXPIRED"),
        (ESTOP_REQUESTED, "ESTOP_REQUESTED"),
        (SPINOUT_DETECTED, "SPINOUT_DETECTED"),
        (BRAKE_RESISTOR_DISARMED, "BRAKE_RESISTOR_DISARMED"),
        (THERMISTOR_DISCONNECTED, "THERMISTOR_DISCONNECTED"),
        (CALIBRATION_ERROR, "CALIBRATION_ERROR"),
    ];

    /// Names of the set bits; unknown bits as `UNKNOWN_0x…`.
    pub fn names(bits: u32) -> Vec<String> {
        let mut out = Vec::new();
        let mut rest = bits;
        for (bit, name) in NAMES {
            if bits & bit != 0 {
                out.push(name.to_string());
                rest &= !bit;
            }
        }
        if rest != 0 {
            out.push(format!("UNKNOWN_{rest:#x}"));
        }
        out
    }
}

/// Every CANSimple message hexd sends or reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    // ---- host → drive ----
    /// Estop (0x02), no payload.
    Estop,
    /// Set_Axis_State (0x07).
    SetAxisState { requested_state: u32 },
    /// Set_Controller_Mode (0x0B).
    SetControllerMode { control_mode: u32, input_mode: u32 },
    /// Set_Input_Pos (0x0C): position in motor turns (f32); feed-forwards as int16 × 0.001.
    SetInputPos {
        input_pos_turns: f32,
        vel_ff_turns_s: f32,
        torque_ff_nm: f32,
    },
    /// Set_Input_Vel (0x0D).
    SetInputVel {
        input_vel_turns_s: f32,
        torque_ff_nm: f32,
    },
    /// Set_Input_Torque (0x0E).
    SetInputTorque { input_torque_nm: f32 },
    /// Set_Limits (0x0F).
    SetLimits {
        velocity_limit_turns_s: f32,
        current_limit_a: f32,
    },
    /// Reboot (0x16): action 0 reboot, 1 save, 2 erase, 3 DFU.
    Reboot { action: u8 },
    /// Clear_Errors (0x18).
    ClearErrors { identify: u8 },
    /// Set_Absolute_Position (0x19): the encoder's position estimate becomes this, motor turns
    /// (leg calibration: the legs are held in a known pose).
    SetAbsolutePosition { position_turns: f32 },
    /// Set_Pos_Gain (0x1A).
    SetPosGain { pos_gain: f32 },
    /// Set_Vel_Gains (0x1B).
    SetVelGains {
        vel_gain: f32,
        vel_integrator_gain: f32,
    },
    // ---- drive → host ----
    /// Heartbeat (0x01).
    Heartbeat {
        axis_error: u32,
        axis_state: u8,
        procedure_result: u8,
        trajectory_done: bool,
    },
    /// Get_Error (0x03).
    GetError {
        active_errors: u32,
        disarm_reason: u32,
    },
    /// Get_Encoder_Estimates (0x09), motor turns and turns/s.
    EncoderEstimates { pos_turns: f32, vel_turns_s: f32 },
    /// Get_Iq (0x14), A.
    Iq { setpoint_a: f32, measured_a: f32 },
    /// Get_Temperature (0x15), °C.
    Temperature { fet_c: f32, motor_c: f32 },
    /// Get_Bus_Voltage_Current (0x17).
    BusVoltageCurrent { voltage_v: f32, current_a: f32 },
    /// Get_Torques (0x1C), N·m at the motor.
    Torques { target_nm: f32, estimate_nm: f32 },
}

/// Codec errors: a frame that is not a valid CANSimple message hexd understands.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("unknown command id {cmd_id:#04x} from node {node_id}")]
    UnknownCommand { node_id: u8, cmd_id: u8 },
    #[error("command {cmd_id:#04x}: expected {expected} data bytes, got {got}")]
    BadLength {
        cmd_id: u8,
        expected: usize,
        got: usize,
    },
}

impl Message {
    /// The command id of this message.
    pub fn cmd_id(&self) -> u8 {
        use Message::*;
        match self {
            Estop => cmd::ESTOP,
            SetAxisState { .. } => cmd::SET_AXIS_STATE,
            SetControllerMode { .. } => cmd::SET_CONTROLLER_MODE,
            SetInputPos { .. } => cmd::SET_INPUT_POS,
            SetInputVel { .. } => cmd::SET_INPUT_VEL,
            SetInputTorque { .. } => cmd::SET_INPUT_TORQUE,
            SetLimits { .. } => cmd::SET_LIMITS,
            Reboot { .. } => cmd::REBOOT,
            ClearErrors { .. } => cmd::CLEAR_ERRORS,
            SetAbsolutePosition { .. } => cmd::SET_ABSOLUTE_POSITION,
            SetPosGain { .. } => cmd::SET_POS_GAIN,
            SetVelGains { .. } => cmd::SET_VEL_GAINS,
            Heartbeat { .. } => cmd::HEARTBEAT,
            GetError { .. } => cmd::GET_ERROR,
            EncoderEstimates { .. } => cmd::GET_ENCODER_ESTIMATES,
            Iq { .. } => cmd::GET_IQ,
            Temperature { .. } => cmd::GET_TEMPERATURE,
            BusVoltageCurrent { .. } => cmd::GET_BUS_VOLTAGE_CURRENT,
            Torques { .. } => cmd::GET_TORQUES,
        }
    }

    /// Payload length in bytes, as the DBC declares it.
    pub fn dlc_of(cmd_id: u8) -> Option<usize> {
        Some(match cmd_id {
            cmd::ESTOP => 0,
            cmd::REBOOT | cmd::CLEAR_ERRORS => 1,
            cmd::HEARTBEAT
            | cmd::GET_ERROR
            | cmd::SET_AXIS_STATE
            | cmd::GET_ENCODER_ESTIMATES
            | cmd::SET_CONTROLLER_MODE
            | cmd::SET_INPUT_POS
            | cmd::SET_INPUT_VEL
            | cmd::SET_INPUT_TORQUE
            | cmd::SET_LIMITS
            | cmd::GET_IQ
            | cmd::GET_TEMPERATURE
            | cmd::GET_BUS_VOLTAGE_CURRENT
            | cmd::SET_ABSOLUTE_POSITION
            | cmd::SET_POS_GAIN
            | cmd::SET_VEL_GAINS
            | cmd::GET_TORQUES => 8,
            _ => return None,
        })
    }

    /// True for messages a drive sends (feedback); false for commands from the host.
    pub fn is_feedback(&self) -> bool {
        matches!(
            self,
            Message::Heartbeat { .. }
                | Message::GetError { .. }
                | Message::EncoderEstimates { .. }
                | Message::Iq { .. }
                | Message::Temperature { .. }
                | Message::BusVoltageCurrent { .. }
                | Message::Torques { .. }
        )
    }
}

fn f32_pair(a: f32, b: f32) -> [u8; 8] {
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&a.to_le_bytes());
    d[4..].copy_from_slice(&b.to_le_bytes());
    d
}

fn u32_pair(a: u32, b: u32) -> [u8; 8] {
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&a.to_le_bytes());
    d[4..].copy_from_slice(&b.to_le_bytes());
    d
}

/// Scale to int16 with the DBC's factor 0.001, saturating rather than wrapping.
fn to_milli_i16(x: f32) -> i16 {
    let v = (x * 1000.0).round();
    if v.is_nan() {
        0
    } else {
        v.clamp(i16::MIN as f32, i16::MAX as f32) as i16
    }
}

fn rd_u32(d: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

fn rd_f32(d: &[u8], at: usize) -> f32 {
    f32::from_bits(rd_u32(d, at))
}

fn rd_i16(d: &[u8], at: usize) -> i16 {
    i16::from_le_bytes([d[at], d[at + 1]])
}

/// Encode a message for a node into a frame.
pub fn encode(node_id: u8, msg: &Message) -> CanFrame {
    use Message::*;
    let data: Vec<u8> = match *msg {
        Estop => vec![],
        SetAxisState { requested_state } => u32_pair(requested_state, 0).to_vec(),
        SetControllerMode {
            control_mode,
            input_mode,
        } => u32_pair(control_mode, input_mode).to_vec(),
        SetInputPos {
            input_pos_turns,
            vel_ff_turns_s,
            torque_ff_nm,
        } => {
            let mut d = [0u8; 8];
            d[..4].copy_from_slice(&input_pos_turns.to_le_bytes());
            d[4..6].copy_from_slice(&to_milli_i16(vel_ff_turns_s).to_le_bytes());
            d[6..8].copy_from_slice(&to_milli_i16(torque_ff_nm).to_le_bytes());
            d.to_vec()
        }
        SetInputVel {
            input_vel_turns_s,
            torque_ff_nm,
        } => f32_pair(input_vel_turns_s, torque_ff_nm).to_vec(),
        SetInputTorque { input_torque_nm } => f32_pair(input_torque_nm, 0.0).to_vec(),
        SetLimits {
            velocity_limit_turns_s,
            current_limit_a,
        } => f32_pair(velocity_limit_turns_s, current_limit_a).to_vec(),
        Reboot { action } => vec![action],
        ClearErrors { identify } => vec![identify],
        SetAbsolutePosition { position_turns } => f32_pair(position_turns, 0.0).to_vec(),
        SetPosGain { pos_gain } => f32_pair(pos_gain, 0.0).to_vec(),
        SetVelGains {
            vel_gain,
            vel_integrator_gain,
        } => f32_pair(vel_gain, vel_integrator_gain).to_vec(),
        Heartbeat {
            axis_error,
            axis_state,
            procedure_result,
            trajectory_done,
        } => {
            let mut d = [0u8; 8];
            d[..4].copy_from_slice(&axis_error.to_le_bytes());
            d[4] = axis_state;
            d[5] = procedure_result;
            d[6] = trajectory_done as u8;
            d.to_vec()
        }
        GetError {
            active_errors,
            disarm_reason,
        } => u32_pair(active_errors, disarm_reason).to_vec(),
        EncoderEstimates {
            pos_turns,
            vel_turns_s,
        } => f32_pair(pos_turns, vel_turns_s).to_vec(),
        Iq {
            setpoint_a,
            measured_a,
        } => f32_pair(setpoint_a, measured_a).to_vec(),
        Temperature { fet_c, motor_c } => f32_pair(fet_c, motor_c).to_vec(),
        BusVoltageCurrent {
            voltage_v,
            current_a,
        } => f32_pair(voltage_v, current_a).to_vec(),
        Torques {
            target_nm,
            estimate_nm,
        } => f32_pair(target_nm, estimate_nm).to_vec(),
    };
    // Ids are masked to 11 bits and payloads are ≤ 8 bytes, so this cannot fail.
    CanFrame::from_raw(can_id(node_id, msg.cmd_id()), &data)
        .expect("CANSimple ids are 11-bit and payloads ≤ 8 bytes")
}

/// Decode a frame into (node id, message). Unknown command ids and wrong lengths are errors the
/// caller counts and drops.
pub fn decode(frame: &CanFrame) -> Result<(u8, Message), CodecError> {
    use Message::*;
    let (node_id, cmd_id) = split_id(frame.raw_id());
    let d = frame.payload();
    let expected = Message::dlc_of(cmd_id).ok_or(CodecError::UnknownCommand { node_id, cmd_id })?;
    // The DBC fixes lengths; accept longer frames for 8-byte messages only when exact.
    if d.len() != expected {
        return Err(CodecError::BadLength {
            cmd_id,
            expected,
            got: d.len(),
        });
    }
    let msg = match cmd_id {
        cmd::ESTOP => Estop,
        cmd::SET_AXIS_STATE => SetAxisState {
            requested_state: rd_u32(d, 0),
        },
        cmd::SET_CONTROLLER_MODE => SetControllerMode {
            control_mode: rd_u32(d, 0),
            input_mode: rd_u32(d, 4),
        },
        cmd::SET_INPUT_POS => SetInputPos {
            input_pos_turns: rd_f32(d, 0),
            vel_ff_turns_s: rd_i16(d, 4) as f32 * 0.001,
            torque_ff_nm: rd_i16(d, 6) as f32 * 0.001,
        },
        cmd::SET_INPUT_VEL => SetInputVel {
            input_vel_turns_s: rd_f32(d, 0),
            torque_ff_nm: rd_f32(d, 4),
        },
        cmd::SET_INPUT_TORQUE => SetInputTorque {
            input_torque_nm: rd_f32(d, 0),
        },
        cmd::SET_LIMITS => SetLimits {
            velocity_limit_turns_s: rd_f32(d, 0),
            current_limit_a: rd_f32(d, 4),
        },
        cmd::REBOOT => Reboot { action: d[0] },
        cmd::CLEAR_ERRORS => ClearErrors { identify: d[0] },
        cmd::SET_ABSOLUTE_POSITION => SetAbsolutePosition {
            position_turns: rd_f32(d, 0),
        },
        cmd::SET_POS_GAIN => SetPosGain {
            pos_gain: rd_f32(d, 0),
        },
        cmd::SET_VEL_GAINS => SetVelGains {
            vel_gain: rd_f32(d, 0),
            vel_integrator_gain: rd_f32(d, 4),
        },
        cmd::HEARTBEAT => Heartbeat {
            axis_error: rd_u32(d, 0),
            axis_state: d[4],
            procedure_result: d[5],
            trajectory_done: d[6] & 1 != 0,
        },
        cmd::GET_ERROR => GetError {
            active_errors: rd_u32(d, 0),
            disarm_reason: rd_u32(d, 4),
        },
        cmd::GET_ENCODER_ESTIMATES => EncoderEstimates {
            pos_turns: rd_f32(d, 0),
            vel_turns_s: rd_f32(d, 4),
        },
        cmd::GET_IQ => Iq {
            setpoint_a: rd_f32(d, 0),
            measured_a: rd_f32(d, 4),
        },
        cmd::GET_TEMPERATURE => Temperature {
            fet_c: rd_f32(d, 0),
            motor_c: rd_f32(d, 4),
        },
        cmd::GET_BUS_VOLTAGE_CURRENT => BusVoltageCurrent {
            voltage_v: rd_f32(d, 0),
            current_a: rd_f32(d, 4),
        },
        cmd::GET_TORQUES => Torques {
            target_nm: rd_f32(d, 0),
            estimate_nm: rd_f32(d, 4),
        },
        _ => return Err(CodecError::UnknownCommand { node_id, cmd_id }),
    };
    Ok((node_id, msg))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_messages() -> Vec<Message> {
        use Message::*;
        vec![
            Estop,
            SetAxisState { requested_state: 8 },
            SetControllerMode {
                control_mode: 3,
                input_mode: 1,
            },
            SetInputPos {
                input_pos_turns: -1.25,
                vel_ff_turns_s: 2.5,
                torque_ff_nm: -0.125,
            },
            SetInputVel {
                input_vel_turns_s: 3.0,
                torque_ff_nm: 0.5,
            },
            SetInputTorque {
                input_torque_nm: 0.75,
            },
            SetLimits {
                velocity_limit_turns_s: 100.0,
                current_limit_a: 10.0,
            },
            Reboot { action: 0 },
            ClearErrors { identify: 0 },
            SetAbsolutePosition {
                position_turns: 7.25,
            },
            SetPosGain { pos_gain: 20.0 },
            SetVelGains {
                vel_gain: 0.02,
                vel_integrator_gain: 0.1,
            },
            Heartbeat {
                axis_error: axis_error::WATCHDOG_TIMER_EXPIRED,
                axis_state: 8,
                procedure_result: 0,
                trajectory_done: true,
            },
            GetError {
                active_errors: 5,
                disarm_reason: 64,
            },
            EncoderEstimates {
                pos_turns: 1.5,
                vel_turns_s: -0.5,
            },
            Iq {
                setpoint_a: 1.0,
                measured_a: 0.9,
            },
            Temperature {
                fet_c: 40.0,
                motor_c: 55.5,
            },
            BusVoltageCurrent {
                voltage_v: 24.0,
                current_a: 1.5,
            },
            Torques {
                target_nm: 0.1,
                estimate_nm: 0.09,
            },
        ]
    }

    #[test]
    fn round_trip_every_message() {
        for m in all_messages() {
            let f = encode(5, &m);
            assert_eq!(split_id(f.raw_id()), (5, m.cmd_id()));
            assert_eq!(Some(f.payload().len()), Message::dlc_of(m.cmd_id()));
            let (node, back) = decode(&f).unwrap();
            assert_eq!(node, 5);
            assert_eq!(back, m);
        }
    }

    #[test]
    fn ids() {
        assert_eq!(can_id(3, cmd::SET_INPUT_POS), 3 << 5 | 0x0C);
        assert_eq!(split_id(0x7FF), (63, 31));
    }

    #[test]
    fn bad_frames_are_errors_not_panics() {
        let f = CanFrame::from_raw(can_id(1, cmd::HEARTBEAT), &[1, 2, 3]).unwrap();
        assert!(matches!(decode(&f), Err(CodecError::BadLength { .. })));
        let f = CanFrame::from_raw(can_id(1, 0x1F), &[]).unwrap();
        assert!(matches!(decode(&f), Err(CodecError::UnknownCommand { .. })));
    }

    #[test]
    fn feedforward_saturates() {
        let f = encode(
            0,
            &Message::SetInputPos {
                input_pos_turns: 0.0,
                vel_ff_turns_s: 1e6,
                torque_ff_nm: f32::NAN,
            },
        );
        let (_, m) = decode(&f).unwrap();
        let Message::SetInputPos {
            vel_ff_turns_s,
            torque_ff_nm,
            ..
        } = m
        else {
            panic!("{m:?}")
        };
        assert!((vel_ff_turns_s - 32.767).abs() < 1e-4);
        assert_eq!(torque_ff_nm, 0.0);
    }

    #[test]
    fn error_names() {
        assert_eq!(
            axis_error::names(axis_error::WATCHDOG_TIMER_EXPIRED | 1 << 7),
            vec![
                "WATCHDOG_TIMER_EXPIRED".to_string(),
                "UNKNOWN_0x80".to_string()
            ]
        );
    }
}
