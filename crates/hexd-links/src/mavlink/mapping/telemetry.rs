//! Telemetry: the messages built from a snapshot (HEARTBEAT, SYS_STATUS, BATTERY_STATUS, the ESC
//! messages, attitude, modes, STATUSTEXT) and the motor changes worth a STATUSTEXT.

use super::custom_mode;
use ::mavlink::dialects::ardupilotmega::{
    AVAILABLE_MODES_DATA, BATTERY_STATUS_DATA, CURRENT_MODE_DATA, ESC_INFO_DATA, ESC_STATUS_DATA,
    ESC_TELEMETRY_1_TO_4_DATA, ESC_TELEMETRY_5_TO_8_DATA, EscConnectionType, EscFailureFlags,
    HEARTBEAT_DATA, MavAutopilot, MavBatteryChargeState, MavBatteryFault, MavBatteryFunction,
    MavBatteryMode, MavBatteryType, MavMessage, MavModeFlag, MavModeProperty, MavSeverity,
    MavStandardMode, MavState, MavSysStatusSensor, MavSysStatusSensorExtended, MavType,
    NAMED_VALUE_FLOAT_DATA, STATUSTEXT_DATA, SYS_STATUS_DATA,
};
use hexd_control::control::api::{BehaviorKind, Severity, Snapshot, SystemState};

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
    let [m, _] = crate::mavlink::imu::attitude_messages(&imu_sample(s)?, time_boot_ms);
    Some(m)
}

/// ATTITUDE_QUATERNION from the IMU, as [`attitude`].
pub fn attitude_quaternion(s: &Snapshot, time_boot_ms: u32) -> Option<MavMessage> {
    let [_, q] = crate::mavlink::imu::attitude_messages(&imu_sample(s)?, time_boot_ms);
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
