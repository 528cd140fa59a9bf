//! The mapping's tests: every message and command of `api/mavlink.md` against the control API.

use ::mavlink::dialects::ardupilotmega::{
    AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA,
    EscConnectionType, EscFailureFlags, MANUAL_CONTROL_DATA, MavAutopilot, MavBatteryChargeState,
    MavBatteryMode, MavCmd, MavMessage, MavModeFlag, MavResult, MavSeverity, MavStandardMode,
    MavState, MavSysStatusSensor, MavType, RC_CHANNELS_OVERRIDE_DATA,
};
use ::mavlink::{MavlinkVersion, MessageData};
use hexd_control::control::api::{
    BehaviorKind, Command, Refusal, RefusalKind, Severity, Snapshot, SystemState,
};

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
        let Action::Refuse { result, reason } = cmd(c, [0.0, 1.0, 0.0, 0.0, 47.0, 8.0, 2.0]) else {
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
        serde_json::from_str(include_str!("../../../../../api/custom_mode_map.json")).unwrap();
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
        let MavMessage::HEARTBEAT(h) = wire(heartbeat(s, MavType::MAV_TYPE_GROUND_ROVER)) else {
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
