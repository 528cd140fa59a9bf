//! The codec agrees with the vendor's DBC (`odrive-cansimple-0.6.10.dbc`, copied into
//! `tests/data/` so a clean checkout needs nothing outside the repo).
//!
//! For every message hexd encodes or decodes (every `codec::Message` variant) and every axis
//! 0..=5: the DBC's id (`node << 5 | cmd`), length, and each signal's start bit, length, byte
//! order, sign, scale, offset and value type (integer vs IEEE float) are checked against the
//! codec *behaviourally*: a frame encoded by the codec is decoded by a small generic signal
//! extractor driven only by the parsed DBC, and a frame built from the DBC's description is
//! decoded by the codec. Enum value tables and the axis error bit names are compared too.

use can_dbc::{ByteOrder, Dbc, MessageId, MultiplexIndicator, SignalExtendedValueType, ValueType};
use hexd::drive::CanFrame;
use hexd::drive::codec::{
    self, AxisState, ControlMode, InputMode, Message, axis_error, can_id, decode, encode,
};
use proptest::prelude::*;
use std::collections::BTreeMap;
use std::sync::OnceLock;

const DBC_PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/odrive-cansimple-0.6.10.dbc"
);

fn dbc() -> &'static Dbc {
    static DBC: OnceLock<Dbc> = OnceLock::new();
    DBC.get_or_init(|| {
        let text = std::fs::read_to_string(DBC_PATH).expect("read the vendor DBC");
        Dbc::try_from(text.as_str()).expect("parse the vendor DBC")
    })
}

/// The DBC message name suffix (after `AxisN_`) of a codec message.
fn dbc_name(m: &Message) -> &'static str {
    use Message::*;
    match m {
        Estop => "Estop",
        SetAxisState { .. } => "Set_Axis_State",
        SetControllerMode { .. } => "Set_Controller_Mode",
        SetInputPos { .. } => "Set_Input_Pos",
        SetInputVel { .. } => "Set_Input_Vel",
        SetInputTorque { .. } => "Set_Input_Torque",
        SetLimits { .. } => "Set_Limits",
        Reboot { .. } => "Reboot",
        ClearErrors { .. } => "Clear_Errors",
        SetAbsolutePosition { .. } => "Set_Absolute_Position",
        SetPosGain { .. } => "Set_Pos_Gain",
        SetVelGains { .. } => "Set_Vel_Gains",
        Heartbeat { .. } => "Heartbeat",
        GetError { .. } => "Get_Error",
        EncoderEstimates { .. } => "Get_Encoder_Estimates",
        Iq { .. } => "Get_Iq",
        Temperature { .. } => "Get_Temperature",
        BusVoltageCurrent { .. } => "Get_Bus_Voltage_Current",
        Torques { .. } => "Get_Torques",
    }
}

/// How the codec represents a field: this is what the DBC's value type must match.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Repr {
    Float,
    Int,
}

/// The codec's fields of a message as (DBC signal name, physical value, representation).
/// Exhaustive over `Message`, so a new variant cannot be added without extending this test.
fn fields(m: &Message) -> Vec<(&'static str, f64, Repr)> {
    use Message::*;
    use Repr::*;
    let f = |x: f32| x as f64;
    match *m {
        Estop => vec![],
        SetAxisState { requested_state } => {
            vec![("Axis_Requested_State", requested_state as f64, Int)]
        }
        SetControllerMode {
            control_mode,
            input_mode,
        } => vec![
            ("Control_Mode", control_mode as f64, Int),
            ("Input_Mode", input_mode as f64, Int),
        ],
        SetInputPos {
            input_pos_turns,
            vel_ff_turns_s,
            torque_ff_nm,
        } => vec![
            ("Input_Pos", f(input_pos_turns), Float),
            ("Vel_FF", f(vel_ff_turns_s), Int),
            ("Torque_FF", f(torque_ff_nm), Int),
        ],
        SetInputVel {
            input_vel_turns_s,
            torque_ff_nm,
        } => vec![
            ("Input_Vel", f(input_vel_turns_s), Float),
            ("Input_Torque_FF", f(torque_ff_nm), Float),
        ],
        SetInputTorque { input_torque_nm } => vec![("Input_Torque", f(input_torque_nm), Float)],
        SetLimits {
            velocity_limit_turns_s,
            current_limit_a,
        } => vec![
            ("Velocity_Limit", f(velocity_limit_turns_s), Float),
            ("Current_Limit", f(current_limit_a), Float),
        ],
        Reboot { action } => vec![("Action", action as f64, Int)],
        ClearErrors { identify } => vec![("Identify", identify as f64, Int)],
        SetAbsolutePosition { position_turns } => vec![("Position", f(position_turns), Float)],
        SetPosGain { pos_gain } => vec![("Pos_Gain", f(pos_gain), Float)],
        SetVelGains {
            vel_gain,
            vel_integrator_gain,
        } => vec![
            ("Vel_Gain", f(vel_gain), Float),
            ("Vel_Integrator_Gain", f(vel_integrator_gain), Float),
        ],
        Heartbeat {
            axis_error,
            axis_state,
            procedure_result,
            trajectory_done,
        } => vec![
            ("Axis_Error", axis_error as f64, Int),
            ("Axis_State", axis_state as f64, Int),
            ("Procedure_Result", procedure_result as f64, Int),
            ("Trajectory_Done_Flag", trajectory_done as u8 as f64, Int),
        ],
        GetError {
            active_errors,
            disarm_reason,
        } => vec![
            ("Active_Errors", active_errors as f64, Int),
            ("Disarm_Reason", disarm_reason as f64, Int),
        ],
        EncoderEstimates {
            pos_turns,
            vel_turns_s,
        } => vec![
            ("Pos_Estimate", f(pos_turns), Float),
            ("Vel_Estimate", f(vel_turns_s), Float),
        ],
        Iq {
            setpoint_a,
            measured_a,
        } => vec![
            ("Iq_Setpoint", f(setpoint_a), Float),
            ("Iq_Measured", f(measured_a), Float),
        ],
        Temperature { fet_c, motor_c } => vec![
            ("FET_Temperature", f(fet_c), Float),
            ("Motor_Temperature", f(motor_c), Float),
        ],
        BusVoltageCurrent {
            voltage_v,
            current_a,
        } => vec![
            ("Bus_Voltage", f(voltage_v), Float),
            ("Bus_Current", f(current_a), Float),
        ],
        Torques {
            target_nm,
            estimate_nm,
        } => vec![
            ("Torque_Target", f(target_nm), Float),
            ("Torque_Estimate", f(estimate_nm), Float),
        ],
    }
}

/// One sample of every message, with distinct, non-trivial values (negative where signed,
/// high bits set where unsigned) so a misplaced or mis-signed field shows.
fn samples() -> Vec<Message> {
    use Message::*;
    vec![
        Estop,
        SetAxisState { requested_state: 8 },
        SetControllerMode {
            control_mode: 3,
            input_mode: 5,
        },
        SetInputPos {
            input_pos_turns: -12.375,
            vel_ff_turns_s: -3.25,
            torque_ff_nm: 1.5,
        },
        SetInputVel {
            input_vel_turns_s: -7.5,
            torque_ff_nm: 0.125,
        },
        SetInputTorque {
            input_torque_nm: -0.75,
        },
        SetLimits {
            velocity_limit_turns_s: 120.0,
            current_limit_a: 10.5,
        },
        Reboot { action: 3 },
        ClearErrors { identify: 1 },
        SetAbsolutePosition {
            position_turns: -3.375,
        },
        SetPosGain { pos_gain: 20.25 },
        SetVelGains {
            vel_gain: 0.015625,
            vel_integrator_gain: 0.5,
        },
        Heartbeat {
            axis_error: axis_error::WATCHDOG_TIMER_EXPIRED | axis_error::CALIBRATION_ERROR,
            axis_state: 8,
            procedure_result: 11,
            trajectory_done: true,
        },
        GetError {
            active_errors: axis_error::MOTOR_OVER_TEMP | axis_error::DRV_FAULT,
            disarm_reason: axis_error::THERMISTOR_DISCONNECTED,
        },
        EncoderEstimates {
            pos_turns: 1234.5,
            vel_turns_s: -56.25,
        },
        Iq {
            setpoint_a: -4.5,
            measured_a: 4.25,
        },
        Temperature {
            fet_c: 41.5,
            motor_c: 88.75,
        },
        BusVoltageCurrent {
            voltage_v: 24.5,
            current_a: -1.25,
        },
        Torques {
            target_nm: 0.0625,
            estimate_nm: -0.03125,
        },
    ]
}

/// A DBC signal's layout, read from the parsed DBC only.
#[derive(Debug, Clone)]
struct SigLayout {
    start_bit: u64,
    size: u64,
    signed: bool,
    float32: bool,
    factor: f64,
    offset: f64,
}

struct MsgLayout {
    id: u32,
    size: u64,
    signals: BTreeMap<String, SigLayout>,
}

fn layout(node: u8, m: &Message) -> MsgLayout {
    let name = format!("Axis{node}_{}", dbc_name(m));
    let d = dbc();
    let msg = d
        .messages
        .iter()
        .find(|x| x.name == name)
        .unwrap_or_else(|| panic!("{name} not in the DBC"));
    let mut signals = BTreeMap::new();
    for s in &msg.signals {
        assert_eq!(
            s.multiplexer_indicator,
            MultiplexIndicator::Plain,
            "{name}.{}: multiplexed signals are not used by hexd",
            s.name
        );
        assert_eq!(
            s.byte_order,
            ByteOrder::LittleEndian,
            "{name}.{}: the codec is little-endian",
            s.name
        );
        let ext = d.extended_value_type_for_signal(msg.id, &s.name);
        let float32 = matches!(ext, Some(SignalExtendedValueType::IEEEfloat32Bit));
        assert!(
            !matches!(ext, Some(SignalExtendedValueType::IEEEdouble64bit)),
            "{name}.{}: double signals are not used",
            s.name
        );
        if float32 {
            assert_eq!(s.size, 32, "{name}.{}: float32 must be 32 bits", s.name);
        }
        signals.insert(
            s.name.clone(),
            SigLayout {
                start_bit: s.start_bit,
                size: s.size,
                signed: s.value_type == ValueType::Signed,
                float32,
                factor: s.factor,
                offset: s.offset,
            },
        );
    }
    let id = match msg.id {
        MessageId::Standard(id) => id as u32,
        MessageId::Extended(id) => panic!("{name}: extended id {id:#x}"),
    };
    MsgLayout {
        id,
        size: msg.size,
        signals,
    }
}

/// Extract a little-endian (Intel) signal's physical value from a payload, as the DBC says.
fn extract(data: &[u8], s: &SigLayout) -> f64 {
    let mut buf = [0u8; 8];
    buf[..data.len()].copy_from_slice(data);
    let word = u64::from_le_bytes(buf);
    let mask = if s.size == 64 {
        u64::MAX
    } else {
        (1u64 << s.size) - 1
    };
    let raw = (word >> s.start_bit) & mask;
    if s.float32 {
        return f32::from_bits(raw as u32) as f64 * s.factor + s.offset;
    }
    let value = if s.signed && s.size < 64 && raw & (1 << (s.size - 1)) != 0 {
        (raw | !mask) as i64 as f64
    } else {
        raw as f64
    };
    value * s.factor + s.offset
}

/// Insert a physical value into a payload as the DBC says.
fn insert(data: &mut [u8; 8], s: &SigLayout, physical: f64) {
    let mask = if s.size == 64 {
        u64::MAX
    } else {
        (1u64 << s.size) - 1
    };
    let raw = if s.float32 {
        (((physical - s.offset) / s.factor) as f32).to_bits() as u64
    } else {
        (((physical - s.offset) / s.factor).round() as i64 as u64) & mask
    };
    let mut word = u64::from_le_bytes(*data);
    word &= !(mask << s.start_bit);
    word |= raw << s.start_bit;
    *data = word.to_le_bytes();
}

fn close(a: f64, b: f64, factor: f64) -> bool {
    // Integer-scaled signals round to the nearest step; floats must match exactly (as f32).
    (a - b).abs() <= factor * 0.51 + 1e-12 * b.abs().max(1.0)
}

/// The full check of one message for one node, both directions.
fn check_message(node: u8, m: &Message) {
    let name = format!("Axis{node}_{}", dbc_name(m));
    let lay = layout(node, m);
    assert_eq!(
        lay.id,
        can_id(node, m.cmd_id()) as u32,
        "{name}: id (node << 5 | cmd)"
    );
    assert_eq!(
        Some(lay.size as usize),
        Message::dlc_of(m.cmd_id()),
        "{name}: DLC"
    );
    let fs = fields(m);
    // Every DBC signal is one of the codec's fields and vice versa.
    let mut ours: Vec<&str> = fs.iter().map(|f| f.0).collect();
    ours.sort();
    let theirs: Vec<&str> = lay.signals.keys().map(|s| s.as_str()).collect();
    assert_eq!(ours, theirs, "{name}: signal set");

    // Value type: the codec's representation must be the DBC's.
    for (sig, _, repr) in &fs {
        let s = &lay.signals[*sig];
        assert_eq!(
            s.float32,
            *repr == Repr::Float,
            "{name}.{sig}: SIG_VALTYPE_ (float vs integer)"
        );
    }

    // Codec → DBC.
    let frame = encode(node, m);
    assert_eq!(frame.raw_id() as u32, lay.id, "{name}: encoded id");
    assert_eq!(
        frame.payload().len() as u64,
        lay.size,
        "{name}: encoded length"
    );
    for (sig, want, _) in &fs {
        let s = &lay.signals[*sig];
        let got = extract(frame.payload(), s);
        assert!(
            close(got, *want, s.factor),
            "{name}.{sig}: codec wrote {want}, DBC reads {got} (start {} len {} signed {} factor {} offset {})",
            s.start_bit,
            s.size,
            s.signed,
            s.factor,
            s.offset
        );
    }

    // DBC → codec.
    let mut data = [0u8; 8];
    for (sig, value, _) in &fs {
        insert(&mut data, &lay.signals[*sig], *value);
    }
    let frame = CanFrame::from_raw(lay.id as u16, &data[..lay.size as usize]).expect("frame");
    let (got_node, back) = decode(&frame).unwrap_or_else(|e| panic!("{name}: codec: {e}"));
    assert_eq!(got_node, node, "{name}: decoded node");
    assert_eq!(back.cmd_id(), m.cmd_id(), "{name}: decoded command");
    for ((sig, want, _), (sig2, got, _)) in fs.iter().zip(fields(&back)) {
        assert_eq!(*sig, sig2);
        let s = &lay.signals[*sig];
        assert!(
            close(got, *want, s.factor),
            "{name}.{sig}: DBC wrote {want}, codec reads {got}"
        );
    }
}

#[test]
fn every_message_agrees_with_the_dbc_for_axes_0_to_5() {
    let all = samples();
    // Every Message variant is sampled (and fields()/dbc_name() are exhaustive matches).
    assert_eq!(all.len(), 19);
    for node in 0..=5u8 {
        for m in &all {
            check_message(node, m);
        }
    }
}

#[test]
fn the_dbc_really_is_what_we_think() {
    // Guard against a silently empty or truncated parse: 8 axes × 28 messages.
    let d = dbc();
    assert_eq!(d.messages.len(), 8 * 28);
    let hb = layout(3, &Message::Estop);
    assert_eq!(hb.id, 3 << 5 | 2);
    let pos = layout(
        0,
        &Message::SetInputPos {
            input_pos_turns: 0.0,
            vel_ff_turns_s: 0.0,
            torque_ff_nm: 0.0,
        },
    );
    let ff = &pos.signals["Vel_FF"];
    assert_eq!(
        (ff.start_bit, ff.size, ff.signed, ff.factor),
        (32, 16, true, 0.001)
    );
}

/// Value descriptions of a signal of the axis-0 message with this command id.
fn val_table(cmd_id: u8, signal: &str) -> Vec<(i64, String)> {
    let d = dbc();
    let v = d
        .value_descriptions_for_signal(MessageId::Standard(cmd_id as u16), signal)
        .unwrap_or_else(|| panic!("no VAL_ for {signal}"));
    let mut out: Vec<(i64, String)> = v.iter().map(|x| (x.id, x.description.clone())).collect();
    out.sort();
    out
}

/// `VelRamp` → `VEL_RAMP`.
fn screaming(debug_name: &str) -> String {
    let mut out = String::new();
    for (i, c) in debug_name.chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

#[test]
fn axis_state_values_match() {
    for (cmd_id, sig) in [
        (codec::cmd::HEARTBEAT, "Axis_State"),
        (codec::cmd::SET_AXIS_STATE, "Axis_Requested_State"),
    ] {
        let table = val_table(cmd_id, sig);
        assert_eq!(table.len(), 15, "{sig}");
        for (v, name) in &table {
            let st = AxisState::from_u32(*v as u32).unwrap_or_else(|| panic!("{sig} {v} {name}"));
            assert_eq!(st.as_u32() as i64, *v);
            let ours = serde_json::to_string(&st).unwrap();
            assert_eq!(ours.trim_matches('"'), name, "{sig} value {v}");
            assert_eq!(screaming(&format!("{st:?}")), *name, "{sig} value {v}");
        }
        // And nothing beyond the table decodes.
        assert!(AxisState::from_u32(table.len() as u32).is_none());
    }
}

#[test]
fn control_and_input_mode_values_match() {
    let table = val_table(codec::cmd::SET_CONTROLLER_MODE, "Control_Mode");
    assert_eq!(table.len(), 4);
    for (v, name) in &table {
        let m = ControlMode::from_u32(*v as u32).unwrap_or_else(|| panic!("{v} {name}"));
        assert_eq!(m as i64, *v);
        assert_eq!(format!("{}_CONTROL", screaming(&format!("{m:?}"))), *name);
    }
    assert!(ControlMode::from_u32(4).is_none());

    let table = val_table(codec::cmd::SET_CONTROLLER_MODE, "Input_Mode");
    assert_eq!(table.len(), 9);
    for (v, name) in &table {
        let m = InputMode::from_u32(*v as u32).unwrap_or_else(|| panic!("{v} {name}"));
        assert_eq!(m as i64, *v);
        assert_eq!(screaming(&format!("{m:?}")), *name);
    }
    assert!(InputMode::from_u32(9).is_none());
}

#[test]
fn axis_error_bits_and_names_match() {
    for (cmd_id, sig) in [
        (codec::cmd::HEARTBEAT, "Axis_Error"),
        (codec::cmd::GET_ERROR, "Active_Errors"),
        (codec::cmd::GET_ERROR, "Disarm_Reason"),
    ] {
        let theirs: Vec<(u32, String)> = val_table(cmd_id, sig)
            .into_iter()
            .filter(|(v, _)| *v != 0)
            .map(|(v, n)| (v as u32, n))
            .collect();
        let mut ours: Vec<(u32, String)> = axis_error::NAMES
            .iter()
            .map(|(b, n)| (*b, n.to_string()))
            .collect();
        ours.sort();
        assert_eq!(ours, theirs, "{sig}");
        for (bit, name) in &theirs {
            assert_eq!(bit.count_ones(), 1, "{name} is one bit");
            assert_eq!(axis_error::names(*bit), vec![name.clone()]);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Random values through codec → DBC extractor agree (float fields bit-exact as f32,
    /// int16 × 0.001 feed-forwards within half a step, inside the representable range).
    #[test]
    fn random_values_agree(node in 0u8..=5, a in -1.0e4f32..1.0e4, b in -1.0e4f32..1.0e4,
                           ff in -32.0f32..32.0, tf in -32.0f32..32.0, bits in any::<u32>(),
                           st in 0u8..=14) {
        use Message::*;
        let msgs = [
            SetInputPos { input_pos_turns: a, vel_ff_turns_s: ff, torque_ff_nm: tf },
            EncoderEstimates { pos_turns: a, vel_turns_s: b },
            Iq { setpoint_a: a, measured_a: b },
            Torques { target_nm: a, estimate_nm: b },
            SetLimits { velocity_limit_turns_s: a, current_limit_a: b },
            GetError { active_errors: bits, disarm_reason: !bits },
            Heartbeat { axis_error: bits, axis_state: st, procedure_result: st, trajectory_done: bits & 1 == 1 },
        ];
        for m in &msgs {
            check_message(node, m);
        }
    }
}
