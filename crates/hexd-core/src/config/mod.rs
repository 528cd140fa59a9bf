//! Typed configuration: one TOML file is the one place a user tunes the robot.
//!
//! Every struct denies unknown fields so a typo fails at start-up instead of silently using a
//! default, and [`Config::validate`] checks ranges and consistency, naming the key path and the
//! reason for every problem it finds (all of them, not just the first).
//!
//! Defaults are the X-RHex-like values of `config/xrhex.toml`; a file may omit any section.

use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;
use std::path::Path;

/// Number of legs (and hip motors). RHex-class robots have exactly six.
pub const LEG_COUNT: usize = 6;

/// One problem with the configuration: where it is and why it is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigIssue {
    /// Key path, e.g. `legs[3].node_id`.
    pub path: String,
    /// Human-readable reason, e.g. `duplicate of legs[1]`.
    pub reason: String,
}

impl fmt::Display for ConfigIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path, self.reason)
    }
}

/// Errors of the config layer.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema (unknown key, wrong type).
    #[error("{path}: {reason}")]
    Parse { path: String, reason: String },
    /// The file parsed but some values are out of range or inconsistent.
    #[error("invalid configuration:\n{}", .0.iter().map(|i| format!("  {i}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<ConfigIssue>),
}

impl ConfigError {
    /// All issues as `path: reason` lines (one for a parse error).
    pub fn issues(&self) -> Vec<ConfigIssue> {
        match self {
            ConfigError::Io { path, source } => vec![ConfigIssue {
                path: path.clone(),
                reason: source.to_string(),
            }],
            ConfigError::Parse { path, reason } => vec![ConfigIssue {
                path: path.clone(),
                reason: reason.clone(),
            }],
            ConfigError::Invalid(v) => v.clone(),
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub robot: RobotConfig,
    /// Exactly six legs in the order of ARCHITECTURE.md §3 (0 left-front … 5 right-rear).
    pub legs: Vec<LegConfig>,
    pub motor: MotorConfig,
    pub can: CanConfig,
    pub drive: DriveConfig,
    pub control: ControlConfig,
    pub sit: SitConfig,
    pub stand: StandConfig,
    pub reactive_stand: ReactiveStandConfig,
    pub walk: WalkConfig,
    pub reactive_walk: ReactiveWalkConfig,
    pub safety: SafetyConfig,
    pub http: HttpConfig,
    pub mavlink: MavlinkConfig,
    pub record: RecordConfig,
    pub sim: SimConfig,
    pub imu: ImuConfig,
}

/// Rigid-body and leg geometry (X-RHex-like defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Display name.
    pub name: String,
    /// Total mass, kg.
    pub mass_kg: f64,
    /// Body box length along x, m.
    pub body_length_m: f64,
    /// Body box width along y, m.
    pub body_width_m: f64,
    /// Body box height along z, m. Hips sit at the box centre; the belly is half of this below.
    pub body_height_m: f64,
    /// Hip-to-toe length of the unloaded (virtual) leg, m.
    pub leg_length_m: f64,
    /// Radial spring stiffness of one leg, N/m.
    pub leg_stiffness_n_per_m: f64,
    /// Radial damping of one leg, N·s/m.
    pub leg_damping_n_s_per_m: f64,
    /// Bending (tangential) stiffness of one leg at the toe, N/m: compliant legs bend a little.
    pub leg_bending_stiffness_n_per_m: f64,
    /// Leg mass moment of inertia about the hip, kg·m² (adds to the reflected rotor inertia).
    pub leg_inertia_kg_m2: f64,
    /// Standing joint range U = [−limit, +limit], rad (paper: 30°). At most 30°.
    pub joint_limit_rad: f64,
    /// Gravitational acceleration, m/s².
    pub gravity_m_s2: f64,
}

impl RobotConfig {
    /// What the range table cannot say: the legs must reach past the belly.
    fn validate(&self, v: &mut Validator) {
        if self.body_height_m / 2.0 >= self.leg_length_m {
            v.issue(
                "robot.leg_length_m",
                "must exceed half the body height or the robot cannot stand",
            );
        }
    }
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            name: "X-RHex".into(),
            mass_kg: 9.0,
            body_length_m: 0.57,
            body_width_m: 0.39,
            body_height_m: 0.075,
            leg_length_m: 0.17,
            leg_stiffness_n_per_m: 1400.0,
            leg_damping_n_s_per_m: 30.0,
            leg_bending_stiffness_n_per_m: 4000.0,
            leg_inertia_kg_m2: 0.0005,
            joint_limit_rad: 30f64.to_radians(),
            gravity_m_s2: 9.81,
        }
    }
}

/// One leg: where its hip is, which CAN node drives it and which way the motor turns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegConfig {
    /// Name used in telemetry, e.g. `left_front`.
    pub name: String,
    /// Hip position along body x (forward), m.
    pub hip_x_m: f64,
    /// Hip position along body y (left), m.
    pub hip_y_m: f64,
    /// ODrive CANSimple node id, 0..=62, unique.
    pub node_id: u8,
    /// +1 if positive motor turns swing the toe forward, −1 if backward (mirror-mounted motors).
    pub direction: i8,
    /// Name of the CAN bus this leg's drive is on (a channel such as `can1`: the bus is
    /// `can.interface` with its channel replaced, see [`Config::buses`]); `None` = the bus of
    /// `can.interface` itself. Robots with more motors or faster loops split their legs across
    /// buses (one per side is common), each with its own transport, reconnect and budget.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus: Option<String>,
}

impl LegConfig {
    /// One leg on its own (`legs[i]`) and against the body; the ids and names are checked
    /// against each other in [`validate_legs`].
    fn validate(&self, i: usize, robot: &RobotConfig, v: &mut Validator) {
        if self.node_id > 62 {
            v.issue(
                format!("legs[{i}].node_id"),
                format!(
                    "{} is outside 0..=62 (63 is the broadcast id)",
                    self.node_id
                ),
            );
        }
        if self.name.is_empty() {
            v.issue(format!("legs[{i}].name"), "must not be empty");
        }
        if self.direction != 1 && self.direction != -1 {
            v.issue(
                format!("legs[{i}].direction"),
                format!("must be 1 or -1, found {}", self.direction),
            );
        }
        if let Some(bus) = &self.bus
            && let Err(reason) = check_bus_name(bus)
        {
            v.issue(format!("legs[{i}].bus"), reason);
        }
        v.finite(&format!("legs[{i}].hip_x_m"), self.hip_x_m);
        v.finite(&format!("legs[{i}].hip_y_m"), self.hip_y_m);
        if self.hip_x_m.abs() > robot.body_length_m / 2.0 {
            v.issue(
                format!("legs[{i}].hip_x_m"),
                "hip lies outside the body length",
            );
        }
    }
}

/// The `legs` array: six of them, each valid, on the side the leg order says, with distinct
/// node ids and names.
fn validate_legs(legs: &[LegConfig], robot: &RobotConfig, v: &mut Validator) {
    if legs.len() != LEG_COUNT {
        v.issue(
            "legs",
            format!("exactly {LEG_COUNT} legs required, found {}", legs.len()),
        );
    }
    let mut seen_ids: HashMap<u8, usize> = HashMap::new();
    let mut seen_names: HashMap<&str, usize> = HashMap::new();
    for (i, leg) in legs.iter().enumerate() {
        leg.validate(i, robot, v);
        if let Some(j) = seen_ids.insert(leg.node_id, i) {
            v.issue(
                format!("legs[{i}].node_id"),
                format!("duplicate of legs[{j}]"),
            );
            seen_ids.insert(leg.node_id, j);
        }
        if !leg.name.is_empty()
            && let Some(j) = seen_names.insert(leg.name.as_str(), i)
        {
            v.issue(format!("legs[{i}].name"), format!("duplicate of legs[{j}]"));
            seen_names.insert(leg.name.as_str(), j);
        }
        let expect_left = i < 3;
        if legs.len() == LEG_COUNT && (leg.hip_y_m > 0.0) != expect_left {
            v.issue(
                format!("legs[{i}].hip_y_m"),
                format!(
                    "leg {i} must be on the {} side (y {} 0) per the leg order",
                    if expect_left { "left" } else { "right" },
                    if expect_left { ">" } else { "<" }
                ),
            );
        }
    }
}

/// The X-RHex leg layout: hips at x = +0.20/0/−0.20 m, y = ±0.22 m, node ids 0..5 in leg order;
/// right-side motors are mirror-mounted, hence direction −1.
pub fn default_legs() -> Vec<LegConfig> {
    const NAMES: [&str; LEG_COUNT] = [
        "left_front",
        "left_middle",
        "left_rear",
        "right_front",
        "right_middle",
        "right_rear",
    ];
    const XS: [f64; 3] = [0.20, 0.0, -0.20];
    (0..LEG_COUNT)
        .map(|i| LegConfig {
            name: NAMES[i].into(),
            hip_x_m: XS[i % 3],
            hip_y_m: if i < 3 { 0.22 } else { -0.22 },
            node_id: i as u8,
            direction: if i < 3 { 1 } else { -1 },
            bus: None,
        })
        .collect()
}

/// Hip motor and gearbox, like a Maxon EC-45 flat with a 28:1 gearbox.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorConfig {
    /// Motor torque constant Kt, N·m/A (at the motor shaft).
    pub torque_constant_nm_per_a: f64,
    /// Phase resistance R, Ω. Static cost: copper_loss_w = Iq²·R.
    pub phase_resistance_ohm: f64,
    /// Gear ratio N (motor turns per leg turn).
    pub gear_ratio: f64,
    /// Rotor inertia at the motor shaft, kg·m² (reflected to the leg by N²).
    pub rotor_inertia_kg_m2: f64,
    /// Viscous friction at the leg (output side), N·m·s/rad.
    pub viscous_damping_nm_s_per_rad: f64,
    /// Thermal resistance winding → housing, K/W.
    pub winding_to_housing_k_per_w: f64,
    /// Thermal time constant of the winding, s.
    pub winding_time_constant_s: f64,
    /// Thermal resistance housing → ambient, K/W.
    pub housing_to_ambient_k_per_w: f64,
    /// Thermal time constant of the housing, s.
    pub housing_time_constant_s: f64,
    /// Maximum permissible winding temperature, °C.
    pub max_temp_c: f64,
    /// Ambient temperature, °C (thermal-model start and sink).
    pub ambient_temp_c: f64,
    /// Nominal battery bus voltage, V.
    pub bus_voltage_v: f64,
}

impl MotorConfig {
    /// The winding's limit must lie above the air it sheds heat to.
    fn validate(&self, v: &mut Validator) {
        if self.max_temp_c <= self.ambient_temp_c {
            v.issue("motor.max_temp_c", "must be above motor.ambient_temp_c");
        }
    }
}

impl Default for MotorConfig {
    fn default() -> Self {
        Self {
            torque_constant_nm_per_a: 0.0475,
            phase_resistance_ohm: 3.38,
            gear_ratio: 28.0,
            rotor_inertia_kg_m2: 1.81e-5,
            viscous_damping_nm_s_per_rad: 0.02,
            winding_to_housing_k_per_w: 4.5,
            winding_time_constant_s: 16.6,
            housing_to_ambient_k_per_w: 4.25,
            housing_time_constant_s: 212.0,
            max_temp_c: 125.0,
            ambient_temp_c: 25.0,
            bus_voltage_v: 24.0,
        }
    }
}

/// The CAN bus to the drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanConfig {
    /// `"sim"`, `"socketcan:can0"` or `"socketcand://HOST:PORT/can0"`: the bus of every leg
    /// that names none (`legs[k].bus`), and the kind and host of the buses the others name.
    pub interface: String,
    /// Bus bitrate, bit/s (for the bus-load budget; the interface itself is set up by the OS).
    pub bitrate: u32,
    /// An axis whose heartbeat is older than this is offline, ms.
    pub drive_timeout_ms: u64,
    /// Rate of the drives' cyclic Get_Encoder_Estimates and Get_Iq messages (what the loop
    /// reads every cycle), Hz; 0 = the control rate.
    pub feedback_rate_hz: f64,
    /// Rate of the drives' Heartbeat, Get_Temperature, Get_Bus_Voltage_Current and Get_Torques
    /// messages, Hz (`drive::budget` says which message feeds what).
    pub slow_feedback_rate_hz: f64,
    /// socketcand: first reconnect delay, ms (doubles up to `reconnect_max_ms`).
    pub reconnect_min_ms: u64,
    /// socketcand: longest reconnect delay, ms.
    pub reconnect_max_ms: u64,
}

impl CanConfig {
    /// The interface must parse; a drive may not be called lost between two of its heartbeats;
    /// the reconnect back-off must grow.
    fn validate(&self, v: &mut Validator) {
        if let Err(reason) = CanInterface::parse(&self.interface) {
            v.issue("can.interface", reason);
        }
        if self.slow_feedback_rate_hz > 0.0
            && self.drive_timeout_ms as f64 <= 1000.0 / self.slow_feedback_rate_hz
        {
            v.issue(
                "can.drive_timeout_ms",
                "must be longer than one heartbeat period (1000 / can.slow_feedback_rate_hz)",
            );
        }
        if self.reconnect_min_ms > self.reconnect_max_ms {
            v.issue(
                "can.reconnect_min_ms",
                "must be > 0 and ≤ can.reconnect_max_ms",
            );
        }
    }
}

impl Default for CanConfig {
    fn default() -> Self {
        Self {
            interface: "sim".into(),
            bitrate: 1_000_000,
            drive_timeout_ms: 250,
            feedback_rate_hz: 0.0,
            slow_feedback_rate_hz: 10.0,
            reconnect_min_ms: 100,
            reconnect_max_ms: 2000,
        }
    }
}

impl CanConfig {
    /// The cyclic feedback rate actually used (0 means "the control rate").
    pub fn effective_feedback_rate_hz(&self, control_rate_hz: f64) -> f64 {
        if self.feedback_rate_hz > 0.0 {
            self.feedback_rate_hz
        } else {
            control_rate_hz
        }
    }
}

/// Drive (ODrive axis) settings that hexd writes at set-up, as on a real robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// Position gain, (turn/s)/turn.
    pub pos_gain: f64,
    /// Velocity gain, N·m/(turn/s) at the motor.
    pub vel_gain: f64,
    /// Velocity integrator gain, N·m/turn at the motor.
    pub vel_integrator_gain: f64,
    /// Velocity limit, motor turns/s. The firmware default (2 turns/s) is far too slow to stand.
    pub vel_limit_turns_s: f64,
    /// Current limit, A.
    pub current_limit_a: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            pos_gain: 20.0,
            vel_gain: 0.02,
            vel_integrator_gain: 0.1,
            vel_limit_turns_s: 120.0,
            current_limit_a: 10.0,
        }
    }
}

/// The control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// Capacity of the operator command queue.
    pub command_queue: usize,
    /// SCHED_FIFO priority of the control thread (1–99), or 0 for the normal scheduler. On the
    /// robot a real-time priority keeps other processes from delaying a cycle; it needs
    /// CAP_SYS_NICE or an `rtprio` limit, and without them hexd warns and runs normally.
    pub realtime_priority: u8,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            rate_hz: 200.0,
            command_queue: 64,
            realtime_priority: 0,
        }
    }
}

/// Sit: body on the ground, legs folded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SitConfig {
    /// Folded leg angle, rad (toes up off the ground, belly down).
    pub angle_rad: f64,
    /// Time to fold the legs from wherever they are, s.
    pub duration_s: f64,
}

impl Default for SitConfig {
    fn default() -> Self {
        Self {
            angle_rad: 1.6,
            duration_s: 1.5,
        }
    }
}

/// Open-loop stand (the paper's "normal" baseline).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StandConfig {
    /// Target leg angle for every leg, rad.
    pub angle_rad: f64,
    /// Time to reach it from the current pose, s.
    pub duration_s: f64,
    /// The ramp slows while a leg lags its target by more than this and stops at twice it, rad
    /// (0: never wait). A leg short of torque (a steep slope, a low battery) then lifts its
    /// corner with the others instead of leaving it behind while they tip the body over it.
    pub wait_lag_rad: f64,
}

impl Default for StandConfig {
    fn default() -> Self {
        Self {
            angle_rad: 0.0,
            duration_s: 1.5,
            wait_lag_rad: 0.15,
        }
    }
}

/// Reactive stand (paper eqs. 32–34).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReactiveStandConfig {
    /// κ_m: mean-torque gain, (rad/s)/(N·m).
    pub k_mean: f64,
    /// κ_d: difference-torque gain, (rad/s)/(N·m). The defaults of κ_m and κ_d sit at no more
    /// than half of the linearised stability limit with two cycles of delay and below the
    /// worst corner of the randomised-plant box at three cycles (`hexd bench analysis`,
    /// `crate::model::stability`): the difference mode pushes against the stiff bending of a
    /// pinned leg and limits κ_d; the mean mode is limited by the servo's error torque.
    pub k_diff: f64,
    /// κ_σ: per-leg rate limit, rad/s.
    pub rate_max_rad_s: f64,
    /// Time constant of the low-pass filter on the measured torques, s.
    pub filter_tau_s: f64,
    /// Converged when every filtered |τ_k| is below this, N·m (at the leg) …
    pub converge_torque_nm: f64,
    /// … for this long, s.
    pub converge_hold_s: f64,
    /// After convergence, re-engage when any filtered |τ_k| exceeds this, N·m.
    pub reengage_torque_nm: f64,
    /// Dead band on the commanded rate: below this the legs hold still, rad/s (prevents dither).
    pub deadband_rad_s: f64,
    /// Guard: time constant of the low-pass filter on the static cost Σ τ_k², s (slower than the
    /// torque filter, so one noisy cycle cannot trip it).
    pub guard_filter_tau_s: f64,
    /// Guard: back off when the filtered cost exceeds its value at engagement by this fraction …
    pub guard_rise_fraction: f64,
    /// … (plus the noise floor n·`converge_torque_nm`²) for this long, s.
    pub guard_hold_s: f64,
}

impl ReactiveStandConfig {
    /// Re-engaging below the convergence threshold would chatter: the two need hysteresis.
    fn validate(&self, v: &mut Validator) {
        if self.reengage_torque_nm <= self.converge_torque_nm {
            v.issue(
                "reactive_stand.reengage_torque_nm",
                "must exceed reactive_stand.converge_torque_nm (hysteresis)",
            );
        }
    }
}

impl Default for ReactiveStandConfig {
    fn default() -> Self {
        Self {
            k_mean: 0.5,
            k_diff: 0.25,
            rate_max_rad_s: 0.35,
            filter_tau_s: 0.05,
            converge_torque_nm: 0.05,
            converge_hold_s: 0.5,
            reengage_torque_nm: 0.2,
            deadband_rad_s: 0.0,
            guard_filter_tau_s: 1.0,
            guard_rise_fraction: 0.1,
            guard_hold_s: 0.25,
        }
    }
}

/// Buehler-clock walk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkConfig {
    /// t_c: stride period at full speed, s.
    pub period_s: f64,
    /// d: fraction of the period a leg is in stance.
    pub duty: f64,
    /// φ_s: stance sweep angle, rad.
    pub sweep_rad: f64,
    /// φ_0: stance centre (offset), rad.
    pub offset_rad: f64,
    /// Longest period used at low speed, s (speed scales the clock between this and `period_s`).
    pub max_period_s: f64,
    /// Sweep change per unit turn command, as a fraction of φ_s (left/right differential).
    pub turn_gain: f64,
    /// Stance sweep while turning in place (speed 0, turn ≠ 0), rad. Narrower than the walk's:
    /// with the walk's 1.1 rad the two sides pushing opposite ways set the belly down.
    pub turn_in_place_sweep_rad: f64,
    /// Ramp time of speed and turn (smooth start and stop), s.
    pub ramp_s: f64,
    /// Fraction of the period over which the leg speed blends linearly between the stance and
    /// flight rates at each lift-off and touch-down (0 = the original piecewise-linear clock,
    /// whose speed steps make the servo saturate its current at every corner). Clamped at run
    /// time to min(duty, 1 − duty).
    pub corner_fraction: f64,
    /// How a walking leg tracks its clock: `"compliant"` (default: walking gains of its own,
    /// stall detection and yielding, heat slows the walk) or `"stiff"` (the stand's drive gains,
    /// no stall handling: the walk as it was before, kept for comparison).
    pub tracking: WalkTracking,
    /// Drive position gain of a walking leg in stance / in flight, (turn/s)/turn (compliant
    /// tracking; sent with Set_Pos_Gain at each lift-off and touch-down).
    pub stance_pos_gain: f64,
    pub flight_pos_gain: f64,
    /// The last `landing_fraction` of each flight is the landing (0 = none): the leg gets
    /// `landing_pos_gain` and `landing_vel_gain_fraction` × `drive.vel_gain`, so a toe that meets
    /// the ground before the clock's touch-down is not driven into it at the current limit.
    pub landing_fraction: f64,
    pub landing_pos_gain: f64,
    pub landing_vel_gain_fraction: f64,
    /// Drive velocity-integrator gain while walking, N·m/turn at the motor (compliant tracking).
    /// 0 by default: the clock never holds still, so the integrator only winds up against an
    /// obstacle and turns a blocked leg into one at its current limit.
    pub vel_integrator_gain: f64,
    /// A walking leg whose current stays ≥ `stall_current_fraction` of its limit while it lags
    /// its clock by more than `stall_error_rad` for `stall_s` is stalled.
    pub stall_s: f64,
    pub stall_current_fraction: f64,
    pub stall_error_rad: f64,
    /// A stalled leg yields: its demand is bounded to this fraction of the current limit until it
    /// is back within `stall_error_rad / 2` of its clock.
    pub yield_current_fraction: f64,
    /// The clock runs at this fraction of its rate while a stalled leg chases it through its
    /// recirculation (its tripod waits); not while the leg's clock is in stance.
    pub stall_clock_fraction: f64,
    /// Heat as a walking constraint: from this fraction of `motor.max_temp_c` the walk slows,
    /// linearly down to `heat_min_speed` of the commanded speed at the warning level
    /// (`safety.temp_warn_fraction`), so the derating and the failsafe need not step in.
    pub heat_slow_fraction: f64,
    pub heat_min_speed: f64,
    /// The tilt guard (needs a fresh IMU, `imu.source`): body pitch and roll, each extrapolated
    /// `tilt_horizon_s` ahead with its rate, are compared with these limits, rad. From
    /// `tilt_slow_fraction` of a limit the walk's clock slows, linearly down to
    /// `tilt_min_clock` of its rate at the limit; at the limit the walk stops into the reactive
    /// stand (a pause: resume walks on). Above what a walk over flat ground or Table IV's
    /// 9.2 cm step ever pitches, below where a body tips over backwards off a block.
    /// The tilt guard is off by default: with the limits below it slowed a full-speed walk on
    /// flat ground 11–37 % of the time and changed Table IV (`hexd bench walk`), so it waits
    /// for limits tuned against both (docs/behaviors.md).
    pub tilt_guard: bool,
    pub tilt_pitch_limit_rad: f64,
    pub tilt_roll_limit_rad: f64,
    pub tilt_slow_fraction: f64,
    pub tilt_horizon_s: f64,
    pub tilt_min_clock: f64,
}

/// How a walking leg tracks its clock (`walk.tracking`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WalkTracking {
    /// Walking gains, stall detection and yielding, heat slows the walk.
    #[default]
    Compliant,
    /// The stand's stiff gains, no stall handling.
    Stiff,
}

impl WalkConfig {
    /// The gait's relations; the slow-before-warning relation needs `safety`, so it is in
    /// [`Config::validate`].
    fn validate(&self, v: &mut Validator) {
        if self.max_period_s < self.period_s {
            v.issue("walk.max_period_s", "must be ≥ walk.period_s");
        }
        // The clock clamps the blend (`corner_fraction`) to min(duty, 1 − duty) itself, so a
        // duty set near its edges at run time (PARAM_SET, PATCH /params) does not collide.
        if self.yield_current_fraction >= self.stall_current_fraction {
            v.issue(
                "walk.yield_current_fraction",
                "must be below walk.stall_current_fraction (a yielding leg must leave the stall)",
            );
        }
    }
}

impl Default for WalkConfig {
    fn default() -> Self {
        Self {
            period_s: 0.7,
            duty: 0.55,
            // 1.1 rad, not 0.7: under tripod load the hips ride ~0.146 m up on 0.17 m legs, so
            // every toe meets flat ground within ±0.55 rad of vertical. With a 0.7 rad sweep the
            // last 0.2 rad of each fast recirculation ran into the ground at the current limit
            // (on the dynamic plant 40–60 % of the peak leg's copper energy over the step, in
            // the touch-down sector); 1.1 rad matches the contact arc (`hexd bench walk`, docs/results.md).
            sweep_rad: 1.1,
            offset_rad: 0.0,
            max_period_s: 3.0,
            turn_gain: 0.5,
            turn_in_place_sweep_rad: 0.7,
            ramp_s: 1.0,
            corner_fraction: 0.1,
            tracking: WalkTracking::Compliant,
            stance_pos_gain: 20.0,
            flight_pos_gain: 20.0,
            landing_fraction: 0.0,
            landing_pos_gain: 20.0,
            landing_vel_gain_fraction: 1.0,
            vel_integrator_gain: 0.0,
            stall_s: 0.05,
            stall_current_fraction: 0.9,
            stall_error_rad: 0.1,
            yield_current_fraction: 0.5,
            stall_clock_fraction: 0.25,
            heat_slow_fraction: 0.6,
            heat_min_speed: 0.3,
            tilt_guard: false,
            tilt_pitch_limit_rad: 0.7,
            tilt_roll_limit_rad: 0.6,
            tilt_slow_fraction: 0.6,
            tilt_horizon_s: 0.25,
            tilt_min_clock: 0.2,
        }
    }
}

/// Reactive walk (paper eq. 35).
///
/// On the dynamic plant (`hexd bench walk`, 1.3 m over `step:0.092`, 10 seeds, with the 1.1 rad
/// sweep): κ_d = 0.4 with the 0.05 rad bound cut the peak leg's copper energy by 16 % against
/// the open-loop walk; a 0.2 rad bound by 19 %, but in the ten-minute thermal run over the step
/// the reactive walk with it hung on the block (486 stalls, 117 °C), so the bound stays 0.05. κ_d = 1.6 made it 8 % *worse* than the open-loop walk (total
/// copper +14 %: the offsets chase each stride's torque transients), so 1.6 is taken as the
/// measured limit and κ_d = 0.4 is a quarter of it. A simple estimate agrees: stance stiffness
/// K ≈ pos_gain·vel_gain ≈ 50 N·m/rad at the leg, the 0.05 s torque filter and ~10 ms of loop
/// delay lose their phase margin at κ_d·K ≈ 100 rad/s, κ_d ≈ 2. With the old 0.7 rad sweep
/// (the quasi-static tuning, 0.05 rad bound) eq. 35 did not help here at all: most of the peak
/// leg's copper was spent landing, before its stance, where eq. 35 does not act. With the
/// narrow sweep a 0.2 rad bound was much worse (on the quasi-static plant, and on the dynamic
/// one with wide corners: +92 %): the shifted footfalls meet the block in flight.
///
/// The `share` law (same bench, 10 seeds, this round's plant): κ_s = 0.25 per stride with the
/// 0.12 cycle bound cut the peak leg 11.3 % against eq. 35's 14.5 % over the step (−2.2 %
/// against −0.4 % on flat ground), so `paper` stays the default. κ_s is below half its limit
/// (0.53 per stride, `hexd bench analysis`) and below the box's worst corner (0.26); κ_h
/// measured worse at 0.1 and is 0 by default (its limit is two orders of magnitude higher).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReactiveWalkConfig {
    /// κ_d: phase-offset adaptation gain, (rad/s)/(N·m).
    pub k_phase: f64,
    /// Bound on each leg's phase-offset adaptation, rad.
    pub max_offset_rad: f64,
    /// A stance leg counts as in contact when its |τ| exceeds this, N·m.
    pub contact_torque_nm: f64,
    /// Time constant of the torque low-pass filter, s.
    pub filter_tau_s: f64,
    /// Which law adapts the walk: `paper` (eq. 35 alone, exactly as the paper writes it) or
    /// `share` (eq. 35 plus the heat-balancing phase term and the per-leg stance extension that
    /// lets a side-mate of the other tripod share a lone leg's side; see
    /// `behavior::reactive_walk`).
    pub law: ReactiveWalkLaw,
    /// `share`: κ_h, the phase-offset rate per unit of a stance leg's heat excess h_k (its
    /// share of the legs' recent copper loss over the mean, plus its winding's excess over the
    /// mean winding in `heat_temp_scale_k`), rad/s.
    pub k_heat: f64,
    /// `share`: κ_s, the stance-extension rate per unit of heat difference between the other
    /// tripod's legs on a leg's side and the leg, cycles of extension per stride.
    pub k_duty: f64,
    /// `share`: bound on each leg's stance extension (added to `walk.duty`, half at each end of
    /// the stance, the sweep widened with it so the stance speed is unchanged), cycles.
    pub max_duty_extension: f64,
    /// `share`: time constant of the low-pass of τ_k² (the copper-loss estimate the heat excess
    /// is computed from), s.
    pub heat_tau_s: f64,
    /// `share`: the winding-temperature excess over the mean winding that counts as much as a
    /// copper-loss share one mean leg above the mean, K.
    pub heat_temp_scale_k: f64,
}

/// The law of the reactive walk (`reactive_walk.law`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReactiveWalkLaw {
    /// Eq. 35: per-leg phase offsets balancing the torques within and between the sides.
    #[default]
    Paper,
    /// Eq. 35, plus heat balancing and per-leg stance extension (load shared between the
    /// tripods as well as within them).
    Share,
}

impl Default for ReactiveWalkConfig {
    fn default() -> Self {
        Self {
            k_phase: 0.4,
            max_offset_rad: 0.05,
            contact_torque_nm: 0.2,
            filter_tau_s: 0.05,
            law: ReactiveWalkLaw::Paper,
            k_heat: 0.0,
            k_duty: 0.25,
            max_duty_extension: 0.12,
            heat_tau_s: 1.0,
            heat_temp_scale_k: 10.0,
        }
    }
}

/// Safety stage and failsafes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Warn (and start derating) at this fraction of `motor.max_temp_c`.
    pub temp_warn_fraction: f64,
    /// Fastest commanded leg motion, rad/s (rate limit on targets).
    pub max_leg_rate_rad_s: f64,
    /// Encoder feedback older than this many control cycles makes an axis stale.
    pub stale_cycles: u32,
    /// Current limit multiplier at T_max when derating (linear from 1 at the warning level).
    pub derate_min_fraction: f64,
    /// The thermal current budget's horizon, s: each axis may carry the current that, held
    /// this long, keeps its winding at or below the warning level (`control::current_guard`).
    pub thermal_horizon_s: f64,
    /// A leg at its current limit that does not move for this long lets go, s.
    pub stall_release_s: f64,
    /// … for this long, s, before it tries again.
    pub stall_backoff_s: f64,
    /// … its target this far back from where it stalled, against its push, rad.
    pub stall_backoff_rad: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            temp_warn_fraction: 0.8,
            max_leg_rate_rad_s: 25.0,
            stale_cycles: 3,
            derate_min_fraction: 0.3,
            thermal_horizon_s: 1.0,
            stall_release_s: 0.15,
            stall_backoff_s: 0.25,
            stall_backoff_rad: 0.05,
        }
    }
}

/// HTTP/JSON API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Listen address; loopback by default.
    pub listen: String,
    /// Optional bearer token; when set every route but `/healthz` requires it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub token: Option<String>,
    /// Largest accepted request body, bytes.
    pub max_body_bytes: usize,
    /// Request timeout, ms (not applied to the SSE stream).
    pub request_timeout_ms: u64,
    /// Most connections open at once; at the limit a new connection closes an idle one (one that
    /// has not sent a request yet first, then the longest-idle keep-alive connection, anonymous
    /// before authorised), or is answered 503 and closed when every one is busy. With a token,
    /// a few places beyond this are kept for requests that present it.
    pub max_connections: usize,
    /// Most connections open at once from one IP address; at the cap a new one from it closes
    /// one of its own idle connections, or is answered 503: one client cannot take every place.
    pub max_connections_per_client: usize,
    /// Time a client has to send a complete request head (request line and headers), from
    /// connecting or from the end of the previous response on a kept-alive connection, ms.
    pub header_read_timeout_ms: u64,
    /// A connection on which no byte moved either way for this long is closed, ms (longer
    /// than `request_timeout_ms`; an open telemetry stream writes at least once a second).
    pub idle_timeout_ms: u64,
}

impl HttpConfig {
    /// The listen address, a token long enough to mean something, and an idle timeout that
    /// does not cut a slow request short.
    fn validate(&self, v: &mut Validator) {
        if self.listen.parse::<std::net::SocketAddr>().is_err() {
            v.issue("http.listen", "must be an IP:PORT socket address");
        }
        if let Some(t) = &self.token {
            if t.len() < 8 {
                v.issue("http.token", "must be at least 8 characters");
            }
            // The header's token is trimmed (RFC 6750 §2.1 allows no spaces in it): a token
            // with white space at an end, or of nothing else, could never be presented.
            if t.trim() != t || t.chars().any(char::is_control) {
                v.issue(
                    "http.token",
                    "must not start or end with white space nor hold control characters (the Authorization header's token is trimmed, so nobody could log in)",
                );
            }
        }
        if self.idle_timeout_ms <= self.request_timeout_ms {
            v.issue(
                "http.idle_timeout_ms",
                format!(
                    "must be longer than http.request_timeout_ms ({} ms): a request may take that long with no byte sent",
                    self.request_timeout_ms
                ),
            );
        }
    }
}

impl Default for HttpConfig {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:8080".into(),
            token: None,
            max_body_bytes: 16 * 1024,
            request_timeout_ms: 5000,
            max_connections: 64,
            max_connections_per_client: 32,
            header_read_timeout_ms: 5000,
            idle_timeout_ms: 60_000,
        }
    }
}

/// MAVLink endpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    /// UDP listen address.
    pub listen: String,
    /// Static UDP outputs that always receive telemetry, `HOST:PORT`.
    pub peers: Vec<String>,
    /// Own MAVLink system id, 1..=255.
    pub system_id: u8,
    /// Own component id.
    pub component_id: u8,
    /// HEARTBEAT `type` (MAV_TYPE name), e.g. `GROUND_ROVER`.
    pub vehicle_type: String,
    /// Optional signing key, 64 hex characters (32 bytes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub signing_key: Option<String>,
    /// FS_GCS_TIMEOUT: ground-station heartbeat loss while walking → pause-and-stand, s.
    pub gcs_timeout_s: f64,
    /// System id of the ground station (ArduPilot's SYSID_MYGCS): only its MAV_TYPE_GCS
    /// HEARTBEATs keep the ground-station failsafe from firing, and its disarm, emergency stop,
    /// pause and sit go ahead of every other peer's commands. Other nodes are listed, nothing
    /// more.
    pub gcs_system_id: u8,
    /// Further ground stations with the same rights as `gcs_system_id` (a second operator's
    /// station, a backup laptop), each a system id 1..=255 other than `system_id`.
    pub extra_gcs_system_ids: Vec<u8>,
    /// A station not heard from for this long no longer receives telemetry, s.
    pub station_expiry_s: f64,
}

impl MavlinkConfig {
    /// Addresses, the vehicle type and the signing key's form.
    fn validate(&self, v: &mut Validator) {
        match self.listen.parse::<std::net::SocketAddr>() {
            Err(_) => v.issue("mavlink.listen", "must be an IP:PORT socket address"),
            Ok(a) if a.ip().is_multicast() => v.issue(
                "mavlink.listen",
                "must be a unicast address (or 0.0.0.0 / ::), not a multicast group: hexd answers from the address it listens on",
            ),
            Ok(std::net::SocketAddr::V4(a)) if a.ip().is_broadcast() => v.issue(
                "mavlink.listen",
                "must be a unicast address (or 0.0.0.0), not the broadcast address",
            ),
            Ok(_) => {}
        }
        for (i, p) in self.peers.iter().enumerate() {
            if p.parse::<std::net::SocketAddr>().is_err() {
                v.issue(
                    format!("mavlink.peers[{i}]"),
                    "must be an IP:PORT socket address",
                );
            }
        }
        if !MAV_TYPES.contains(&self.vehicle_type.as_str()) {
            v.issue(
                "mavlink.vehicle_type",
                format!("unknown MAV_TYPE, use one of {}", MAV_TYPES.join(", ")),
            );
        }
        if self.gcs_system_id == self.system_id {
            v.issue(
                "mavlink.gcs_system_id",
                format!(
                    "is hexd's own mavlink.system_id ({}): the ground station needs an id of its own",
                    self.system_id
                ),
            );
        }
        for (i, id) in self.extra_gcs_system_ids.iter().enumerate() {
            if *id == 0 || *id == self.system_id {
                v.issue(
                    format!("mavlink.extra_gcs_system_ids[{i}]"),
                    format!(
                        "{id} is not a ground station's id (0 is broadcast, {} is hexd's own)",
                        self.system_id
                    ),
                );
            }
        }
        if let Some(k) = &self.signing_key
            && (k.len() != 64 || !k.chars().all(|c| c.is_ascii_hexdigit()))
        {
            v.issue(
                "mavlink.signing_key",
                "must be 64 hex characters (32 bytes)",
            );
        } else if let Some(k) = &self.signing_key
            && k.chars().all(|c| c == '0')
        {
            v.issue(
                "mavlink.signing_key",
                "must not be all zeros (a key anyone can guess signs nothing)",
            );
        }
    }
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            listen: "0.0.0.0:14550".into(),
            peers: Vec::new(),
            system_id: 1,
            component_id: 1,
            vehicle_type: "GROUND_ROVER".into(),
            signing_key: None,
            gcs_timeout_s: 5.0,
            gcs_system_id: 255,
            extra_gcs_system_ids: Vec::new(),
            station_expiry_s: 10.0,
        }
    }
}

/// MCAP recordings (`serve --record`, `POST /api/v1/recording`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Folder for recordings started over the HTTP API (a peer names only a file in it). Empty:
    /// the API cannot start a recording (it may not choose where hexd writes), `serve --record
    /// FILE` still can.
    pub dir: String,
    /// Records queued between the control thread and the writer; when the writer is this far
    /// behind, further records are dropped (and counted) rather than the loop waiting.
    pub queue: usize,
    /// Also record every raw CAN frame (most of a recording's size).
    pub can_frames: bool,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            dir: String::new(),
            queue: 4096,
            can_frames: true,
        }
    }
}

/// Which body plant the built-in simulator runs (`sim.plant`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// Rigid-body dynamics (rapier3d multibody): the legs' angles are the physics engine's and
    /// the drives' torques move them.
    #[default]
    Dynamic,
    /// The body's static equilibrium each step, the hips' mechanics in the drives (the original
    /// plant: cheap, and every quasi-static number in the tests and papers is from it).
    QuasiStatic,
}

/// How the dynamic plant models the legs (`sim.leg_model`; the quasi-static plant's legs are
/// always massless force elements).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LegModel {
    /// Per leg a rapier multibody (mount welded to the body, hip, bending and radial joints,
    /// a 10 g toe ball colliding with the ground): the original dynamic plant, ≈ 5–10× real time.
    Multibody,
    /// Massless compliant legs whose springs and toe contacts are force elements on the rapier
    /// body, and a 1-DOF hip rotor each, integrated by the plant (`hexd_sim::sim::dynamic`).
    #[default]
    Massless,
}

/// Built-in simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Body plant: `"dynamic"` (default) or `"quasi_static"`.
    pub plant: PlantKind,
    /// The dynamic plant's legs: `"massless"` (default) or `"multibody"`.
    pub leg_model: LegModel,
    /// `"flat"`, `"slope:PITCH_DEG:ROLL_DEG"`, `"rocks:SEED"`, `"step:HEIGHT_M"`, `"steps:HEIGHT_M"`, `"rubble:SEED"`, `"boulders:SEED"`.
    pub terrain: String,
    /// Seed of every random draw in the simulator (noise, homing errors).
    pub seed: u64,
    /// Plant rate, Hz: the quasi-static equilibrium rate, or the dynamic plant's physics and
    /// drive-cascade rate.
    pub plant_rate_hz: f64,
    /// Drive cascade sub-steps per plant step (quasi-static plant only: the dynamic plant runs
    /// the cascade once per physics step).
    pub drive_substeps: u32,
    /// Coulomb friction coefficient toe/ground.
    pub friction_mu: f64,
    /// Standard deviation of the per-leg encoder zero (homing) error hidden from hexd, degrees.
    pub homing_error_deg: f64,
    /// Standard deviation of the Iq measurement noise, A.
    pub iq_noise_a: f64,
    /// Standard deviation of the encoder position noise, motor turns.
    pub encoder_noise_turns: f64,
    /// Drive watchdog: an armed axis without new input for this long goes IDLE, s (0 = off).
    pub watchdog_timeout_s: f64,
    /// Height of rocks for `rocks:`/`rubble:`/`boulders:` terrains, m (each rock 0..this).
    pub rock_height_m: f64,
    /// How the simulated robot differs from the one hexd's config describes (robustness
    /// studies, `hexd bench robust`); the defaults make them the same.
    pub plant_variation: PlantVariation,
}

/// A simulated robot that is not quite the configured one: the controller keeps believing the
/// config, the plant and the drives do not. Every factor multiplies the configured value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantVariation {
    /// × `robot.mass_kg`.
    pub mass_factor: f64,
    /// Centre of mass offset from the hips' centre, body x and y, m (the hips are moved by the
    /// opposite amount).
    pub com_offset_m: [f64; 2],
    /// × the legs' radial and bending stiffness.
    pub stiffness_factor: f64,
    /// × `motor.rotor_inertia_kg_m2`.
    pub rotor_inertia_factor: f64,
    /// × the gains the simulated drives apply, whatever hexd configured (a torque constant or
    /// encoder scale off its data sheet).
    pub drive_gain_factor: f64,
    /// Extra latency of the drives' feedback frames, control cycles (0–2).
    pub feedback_delay_cycles: u32,
    /// × `motor.bus_voltage_v`: the battery the robot really has (a charged pack is above
    /// nominal, a nearly flat one well below). The bus voltage bounds the motors' speed and
    /// their current at stall.
    pub bus_voltage_factor: f64,
}

impl Default for PlantVariation {
    fn default() -> Self {
        Self {
            mass_factor: 1.0,
            com_offset_m: [0.0, 0.0],
            stiffness_factor: 1.0,
            rotor_inertia_factor: 1.0,
            drive_gain_factor: 1.0,
            feedback_delay_cycles: 0,
            bus_voltage_factor: 1.0,
        }
    }
}

impl PlantVariation {
    /// The config of the robot the simulator really simulates.
    pub fn plant_config(&self, cfg: &Config) -> Config {
        let mut c = cfg.clone();
        c.robot.mass_kg *= self.mass_factor;
        c.robot.leg_stiffness_n_per_m *= self.stiffness_factor;
        c.robot.leg_bending_stiffness_n_per_m *= self.stiffness_factor;
        c.motor.rotor_inertia_kg_m2 *= self.rotor_inertia_factor;
        c.motor.bus_voltage_v *= self.bus_voltage_factor;
        for leg in &mut c.legs {
            leg.hip_x_m -= self.com_offset_m[0];
            leg.hip_y_m -= self.com_offset_m[1];
        }
        c
    }
}

impl SimConfig {
    /// The terrain spec and the centre-of-mass offset (a vector the range table does not
    /// hold); the plant rate against the control rate is in [`Config::validate`].
    fn validate(&self, v: &mut Validator) {
        if let Err(reason) = TerrainSpec::parse(&self.terrain) {
            v.issue("sim.terrain", reason);
        }
        for (i, c) in self.plant_variation.com_offset_m.iter().enumerate() {
            v.range(
                &format!("sim.plant_variation.com_offset_m[{i}]"),
                *c,
                -0.1,
                0.1,
                "must lie within ±0.1 m",
            );
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            plant: PlantKind::Dynamic,
            leg_model: LegModel::default(),
            terrain: "flat".into(),
            seed: 1,
            plant_rate_hz: 1000.0,
            drive_substeps: 4,
            friction_mu: 0.8,
            homing_error_deg: 1.5,
            iq_noise_a: 0.01,
            encoder_noise_turns: 0.0005,
            watchdog_timeout_s: 0.5,
            rock_height_m: 0.04,
            plant_variation: PlantVariation::default(),
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Self {
            robot: RobotConfig::default(),
            legs: default_legs(),
            motor: MotorConfig::default(),
            can: CanConfig::default(),
            drive: DriveConfig::default(),
            control: ControlConfig::default(),
            sit: SitConfig::default(),
            stand: StandConfig::default(),
            reactive_stand: ReactiveStandConfig::default(),
            walk: WalkConfig::default(),
            reactive_walk: ReactiveWalkConfig::default(),
            safety: SafetyConfig::default(),
            http: HttpConfig::default(),
            mavlink: MavlinkConfig::default(),
            record: RecordConfig::default(),
            sim: SimConfig::default(),
            imu: ImuConfig::default(),
        }
    }
}

/// The attitude source (`imu.source`) and how its freshness is judged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// `"none"` (no attitude sensor: the tilt guard is off and upside down comes from the legs'
    /// load), `"sim"` (the simulator's plant truth with the noise, bias and latency below; needs
    /// `can.interface = "sim"`), or a MAVLink stream from an IMU or autopilot board:
    /// `"mavlink:udp:HOST:PORT"` (listen there) or `"mavlink:serial:/dev/ttyACM0:921600"`,
    /// with ATTITUDE_QUATERNION, ATTITUDE or HIGHRES_IMU.
    pub source: String,
    /// A sample older than this is stale (shown, not acted on), s.
    pub stale_s: f64,
    /// A sample older than this (or none) is lost: a warning on both links, and the walks slow
    /// to `lost_speed`, s.
    pub lost_s: f64,
    /// The most a walk is commanded while the IMU is lost (a configured source that stopped
    /// answering), a fraction of full speed: slow enough that the legs' load check catches a
    /// flip before it repeats.
    pub lost_speed: f64,
    /// `sim` only: white noise on roll and pitch (standard deviation), rad; a constant bias
    /// added to both, rad; and the age of each sample, s. Seeded by `sim.seed`.
    pub noise_rad: f64,
    pub bias_rad: f64,
    pub latency_s: f64,
    /// The rate the simulator's IMU stream (`serve --sim --imu-stream ADDR`) sends
    /// ATTITUDE_QUATERNION and ATTITUDE at, Hz.
    pub stream_rate_hz: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            source: "none".into(),
            stale_s: 0.1,
            lost_s: 0.3,
            lost_speed: 0.3,
            noise_rad: 0.002,
            bias_rad: 0.0,
            latency_s: 0.01,
            stream_rate_hz: 50.0,
        }
    }
}

impl ImuConfig {
    /// The parsed source (validation has checked it).
    pub fn spec(&self) -> crate::model::attitude::ImuSourceSpec {
        crate::model::attitude::ImuSourceSpec::parse(&self.source)
            .unwrap_or(crate::model::attitude::ImuSourceSpec::None)
    }

    fn validate(&self, v: &mut Validator) {
        if let Err(e) = crate::model::attitude::ImuSourceSpec::parse(&self.source) {
            v.issue("imu.source", e);
        }
        if self.lost_s <= self.stale_s {
            v.issue("imu.lost_s", "must be above imu.stale_s");
            v.issue("imu.stale_s", "must be below imu.lost_s");
        }
    }
}

/// A configuration that passed [`Config::validate`]: the constructors that rely on the checks
/// (the controller, the drive layer, the simulator, the app) take this, so a config is
/// validated once where it enters — a file, the command line, a parameter change — and never
/// again below. It reads as a [`Config`] (`Deref`); changing it means going back to a
/// [`Config`] and through [`ValidConfig::new`] again.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidConfig(Config);

impl ValidConfig {
    /// Validate `cfg`; every problem is named by its key path.
    pub fn new(cfg: Config) -> Result<ValidConfig, ConfigError> {
        cfg.validate()?;
        Ok(ValidConfig(cfg))
    }

    /// The same configuration on the built-in simulator (`serve --sim`): `can.interface` is
    /// the one key it changes, and `sim` is always a valid interface, so the result is valid
    /// without a second check.
    pub fn on_sim(mut self) -> ValidConfig {
        self.0.can.interface = "sim".into();
        self
    }

    /// The plain configuration, to change and validate again.
    pub fn into_inner(self) -> Config {
        self.0
    }
}

impl std::ops::Deref for ValidConfig {
    type Target = Config;
    fn deref(&self) -> &Config {
        &self.0
    }
}

impl PartialEq<Config> for ValidConfig {
    fn eq(&self, other: &Config) -> bool {
        self.0 == *other
    }
}

impl Default for ValidConfig {
    /// The defaults are valid (`default_is_valid_and_round_trips` checks it).
    fn default() -> Self {
        ValidConfig(Config::default())
    }
}

impl Config {
    /// Parse TOML text (schema errors name the key path) without validating it: for a caller
    /// that changes it (command-line overrides) before [`ValidConfig::new`].
    pub fn parse_toml(text: &str) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::parse(text).map_err(|e| ConfigError::Parse {
            path: "<file>".into(),
            reason: toml_reason(text, &e),
        })?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            ConfigError::Parse {
                path: if path == "." { "<file>".into() } else { path },
                reason: toml_reason(text, &e.into_inner()),
            }
        })?;
        Ok(cfg)
    }

    /// Parse TOML text and validate it.
    pub fn from_toml_str(text: &str) -> Result<ValidConfig, ConfigError> {
        ValidConfig::new(Config::parse_toml(text)?)
    }

    /// Read and parse a file without validating it (see [`Config::parse_toml`]).
    pub fn read(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Config::parse_toml(&text)
    }

    /// Read, parse and validate a file.
    pub fn load(path: &Path) -> Result<ValidConfig, ConfigError> {
        ValidConfig::new(Config::read(path)?)
    }

    /// The resolved configuration as TOML (what `check-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot render: {e}\n"))
    }

    /// Control period, s.
    pub fn control_dt_s(&self) -> f64 {
        1.0 / self.control.rate_hz
    }

    /// Check ranges and consistency; every problem is reported with its key path.
    ///
    /// Every numeric key's range is in one table, [`NUMERIC_KEYS`] (also what `/params` and
    /// PARAM_SET accept); each section checks what a range cannot say (relations between its
    /// keys, addresses, names) next to its struct; the relations between sections are here.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut v = Validator::default();
        let r = &self.robot;
        r.validate(&mut v);
        validate_legs(&self.legs, r, &mut v);
        self.motor.validate(&mut v);
        self.can.validate(&mut v);
        self.reactive_stand.validate(&mut v);
        self.walk.validate(&mut v);
        self.http.validate(&mut v);
        self.mavlink.validate(&mut v);
        self.sim.validate(&mut v);
        self.imu.validate(&mut v);

        // Between sections.
        if self.stand.angle_rad.abs() > r.joint_limit_rad {
            v.issue("stand.angle_rad", "must lie within ±robot.joint_limit_rad");
        }
        if self.walk.offset_rad.abs() > r.joint_limit_rad {
            v.issue("walk.offset_rad", "must lie within ±robot.joint_limit_rad");
        }
        // Only the share law extends a stance; eq. 35 leaves the whole duty range usable.
        if self.reactive_walk.law == ReactiveWalkLaw::Share
            && self.walk.duty + self.reactive_walk.max_duty_extension > 0.9
        {
            v.issue(
                "reactive_walk.max_duty_extension",
                "walk.duty + reactive_walk.max_duty_extension must be ≤ 0.9 (a leg needs a tenth \
                 of the stride to recirculate)",
            );
        }
        if self.walk.heat_slow_fraction >= self.safety.temp_warn_fraction {
            v.issue(
                "walk.heat_slow_fraction",
                "must be below safety.temp_warn_fraction (the walk slows before the warning)",
            );
        }
        if self.sim.watchdog_timeout_s > 0.0
            && 2.0 / self.control.rate_hz > self.sim.watchdog_timeout_s
        {
            v.issue(
                "control.rate_hz",
                format!(
                    "must be at least {} Hz: two control cycles must fit in the drive watchdog (sim.watchdog_timeout_s = {} s), else the axes trip WATCHDOG_TIMER_EXPIRED between two inputs",
                    2.0 / self.sim.watchdog_timeout_s,
                    self.sim.watchdog_timeout_s
                ),
            );
        }
        if self.can.feedback_rate_hz > 0.0
            && 2000.0 / self.can.feedback_rate_hz > self.can.drive_timeout_ms as f64
        {
            v.issue(
                "can.feedback_rate_hz",
                format!(
                    "must be 0 (the control rate) or at least {} Hz: two encoder messages must fit in can.drive_timeout_ms ({} ms), else every axis reads as lost (no feedback)",
                    2000.0 / self.can.drive_timeout_ms as f64,
                    self.can.drive_timeout_ms
                ),
            );
        }
        if self.sim.plant_rate_hz < self.control.rate_hz {
            v.issue(
                "sim.plant_rate_hz",
                format!(
                    "must be ≥ control.rate_hz ({} Hz): the plant steps at least once per cycle",
                    self.control.rate_hz
                ),
            );
        }

        check_ranges(self, &mut v);
        v.finish()
    }
}

/// MAV_TYPE names accepted for `mavlink.vehicle_type`.
pub const MAV_TYPES: [&str; 4] = ["GROUND_ROVER", "GENERIC", "SURFACE_BOAT", "QUADROTOR"];

/// The reason of a TOML error in one line, e.g. "unknown field `bogus_key`, expected one of
/// `rate_hz`, … (line 109, column 1)" (its `Display` starts with the location and puts the
/// reason after a source excerpt).
fn toml_reason(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("{message} (line {line}, column {column})")
        }
        None => message,
    }
}

#[derive(Default)]
struct Validator {
    issues: Vec<ConfigIssue>,
}

impl Validator {
    fn issue(&mut self, path: impl Into<String>, reason: impl Into<String>) {
        self.issues.push(ConfigIssue {
            path: path.into(),
            reason: reason.into(),
        });
    }
    fn finite(&mut self, path: &str, x: f64) -> bool {
        if x.is_finite() {
            true
        } else {
            self.issue(path, "must be a finite number");
            false
        }
    }
    fn range(&mut self, path: &str, x: f64, lo: f64, hi: f64, why: &str) {
        if self.finite(path, x) && !(lo..=hi).contains(&x) {
            self.issue(path, format!("{why}, found {}", fmt_f64(x)));
        }
    }
    fn finish(self) -> Result<(), ConfigError> {
        if self.issues.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid(self.issues))
        }
    }
}

/// The bus of the built-in simulator when `can.interface = "sim"` (and of `hexd sim-drive`'s
/// first channel): the name a socketcand client opens, `< open can0 >`.
pub const SIM_DEFAULT_BUS: &str = "can0";

/// A bus name (`legs[k].bus`) is a CAN channel name: what SocketCAN calls the interface
/// (at most 15 characters, Linux's IFNAMSIZ − 1) and socketcand's `< open NAME >` carries.
pub fn check_bus_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 15 {
        return Err(format!("{name:?} must be 1 to 15 characters"));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
    {
        return Err(format!(
            "{name:?} must be a CAN channel name (letters, digits, '_', '-', '.'), e.g. \"can1\""
        ));
    }
    Ok(())
}

/// One CAN bus the robot uses: a name, the interface it is reached on and the legs on it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusSpec {
    /// The bus (channel) name, e.g. `can1`.
    pub name: String,
    /// `can.interface` with its channel replaced by `name`.
    pub interface: CanInterface,
    /// Indices of the legs on this bus, ascending.
    pub legs: Vec<usize>,
}

impl Config {
    /// The name of the bus `can.interface` names: its channel (`sim` → [`SIM_DEFAULT_BUS`]).
    pub fn default_bus_name(&self) -> String {
        CanInterface::parse(&self.can.interface)
            .map(|i| i.channel().to_string())
            .unwrap_or_else(|_| SIM_DEFAULT_BUS.to_string())
    }

    /// The bus name of leg `k` (`legs[k].bus`, else [`Config::default_bus_name`]).
    pub fn leg_bus_name(&self, k: usize) -> String {
        self.legs
            .get(k)
            .and_then(|l| l.bus.clone())
            .unwrap_or_else(|| self.default_bus_name())
    }

    /// Every bus some leg is on, in the order of their first leg. All buses share the kind
    /// and host of `can.interface` (`socketcan:can0` + `can1` → `socketcan:can1`,
    /// `socketcand://H:P/can0` + `can1` → `socketcand://H:P/can1`, `sim` → one simulated bus
    /// per name); every bus gets the same `can.bitrate` and its own budget.
    pub fn buses(&self) -> Vec<BusSpec> {
        let base = CanInterface::parse(&self.can.interface).unwrap_or(CanInterface::Sim);
        let mut out: Vec<BusSpec> = Vec::new();
        for k in 0..self.legs.len() {
            let name = self.leg_bus_name(k);
            match out.iter_mut().find(|b| b.name == name) {
                Some(b) => b.legs.push(k),
                None => out.push(BusSpec {
                    interface: base.with_channel(&name),
                    name,
                    legs: vec![k],
                }),
            }
        }
        out
    }
}

/// `can.interface`, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanInterface {
    /// The built-in simulator's in-process bus.
    Sim,
    /// A Linux SocketCAN interface, e.g. `can0`.
    SocketCan(String),
    /// A socketcand server: host, port and channel.
    Socketcand {
        host: String,
        port: u16,
        channel: String,
    },
}

impl CanInterface {
    /// Parse `sim`, `socketcan:IFACE` or `socketcand://HOST:PORT/CHANNEL`.
    pub fn parse(s: &str) -> Result<CanInterface, String> {
        if s == "sim" {
            return Ok(CanInterface::Sim);
        }
        if let Some(iface) = s.strip_prefix("socketcan:") {
            if iface.is_empty() || iface.len() > 15 || iface.contains('/') {
                return Err(format!("bad SocketCAN interface name {iface:?}"));
            }
            return Ok(CanInterface::SocketCan(iface.into()));
        }
        if let Some(rest) = s.strip_prefix("socketcand://") {
            let (hostport, channel) = rest
                .split_once('/')
                .ok_or("socketcand:// needs HOST:PORT/CHANNEL")?;
            let (host, port) = hostport
                .rsplit_once(':')
                .ok_or("socketcand:// needs HOST:PORT/CHANNEL")?;
            let port: u16 = port
                .parse()
                .map_err(|_| format!("bad socketcand port {port:?}"))?;
            if host.is_empty() || channel.is_empty() {
                return Err("socketcand:// needs HOST:PORT/CHANNEL".into());
            }
            return Ok(CanInterface::Socketcand {
                host: host.into(),
                port,
                channel: channel.into(),
            });
        }
        Err(format!(
            "{s:?} is not \"sim\", \"socketcan:IFACE\" or \"socketcand://HOST:PORT/CHANNEL\""
        ))
    }

    /// The channel (bus name) this interface reaches; `sim` → [`SIM_DEFAULT_BUS`].
    pub fn channel(&self) -> &str {
        match self {
            CanInterface::Sim => SIM_DEFAULT_BUS,
            CanInterface::SocketCan(iface) => iface,
            CanInterface::Socketcand { channel, .. } => channel,
        }
    }

    /// The same kind of interface (and host) on another channel. `sim` stays `sim`: the
    /// simulator keeps one in-process bus per name itself.
    pub fn with_channel(&self, channel: &str) -> CanInterface {
        match self {
            CanInterface::Sim => CanInterface::Sim,
            CanInterface::SocketCan(_) => CanInterface::SocketCan(channel.to_string()),
            CanInterface::Socketcand { host, port, .. } => CanInterface::Socketcand {
                host: host.clone(),
                port: *port,
                channel: channel.to_string(),
            },
        }
    }
}

impl fmt::Display for CanInterface {
    /// The `can.interface` spelling (`parse` reads it back).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanInterface::Sim => write!(f, "sim"),
            CanInterface::SocketCan(iface) => write!(f, "socketcan:{iface}"),
            CanInterface::Socketcand {
                host,
                port,
                channel,
            } => write!(f, "socketcand://{host}:{port}/{channel}"),
        }
    }
}

/// `sim.terrain`, parsed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TerrainSpec {
    Flat,
    /// A plane; pitch positive = nose up when the robot faces +x, roll positive = left side up.
    Slope {
        pitch_deg: f64,
        roll_deg: f64,
    },
    /// Random rocks a few cm high where the toes land.
    Rocks {
        seed: u64,
    },
    /// A block of this height under the left legs' path (the paper's 9.2 cm cinder block).
    Step {
        height_m: f64,
    },
    /// Table IV's block repeated along the walk, one per `hexd_sim::sim::terrain::STEPS_PERIOD_M` (the long thermal
    /// run "over the step": every 1.3 m of it meets the block once, like every Table IV trial).
    Steps {
        height_m: f64,
    },
    /// Rocks plus a slope.
    Rubble {
        seed: u64,
    },
    /// Sharp rocks (tilted boxes, partly buried balls) on flat ground, colliding with the
    /// belly, the toes and the legs' shafts.
    Boulders {
        seed: u64,
    },
}

impl TerrainSpec {
    pub fn parse(s: &str) -> Result<TerrainSpec, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let num = |p: &str, what: &str| -> Result<f64, String> {
            p.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("bad {what} {p:?} in terrain {s:?}"))
        };
        let seed = |p: &str| -> Result<u64, String> {
            p.parse::<u64>()
                .map_err(|_| format!("bad seed {p:?} in terrain {s:?}"))
        };
        match parts.as_slice() {
            ["flat"] => Ok(TerrainSpec::Flat),
            ["slope", p, r] => {
                let pitch_deg = num(p, "pitch")?;
                let roll_deg = num(r, "roll")?;
                if pitch_deg.abs() > 35.0 || roll_deg.abs() > 35.0 {
                    return Err(format!("slope {s:?}: pitch and roll must be within ±35°"));
                }
                Ok(TerrainSpec::Slope {
                    pitch_deg,
                    roll_deg,
                })
            }
            ["rocks", n] => Ok(TerrainSpec::Rocks { seed: seed(n)? }),
            ["rubble", n] => Ok(TerrainSpec::Rubble { seed: seed(n)? }),
            ["boulders", n] => Ok(TerrainSpec::Boulders { seed: seed(n)? }),
            ["step", h] => {
                let height_m = num(h, "height")?;
                if !(0.0..=0.15).contains(&height_m) {
                    return Err(format!("step {s:?}: height must be in [0, 0.15] m"));
                }
                Ok(TerrainSpec::Step { height_m })
            }
            ["steps", h] => {
                let height_m = num(h, "height")?;
                if !(0.0..=0.15).contains(&height_m) {
                    return Err(format!("steps {s:?}: height must be in [0, 0.15] m"));
                }
                Ok(TerrainSpec::Steps { height_m })
            }
            _ => Err(format!(
                "unknown terrain {s:?}: use flat, slope:PITCH_DEG:ROLL_DEG, rocks:SEED, step:HEIGHT_M, steps:HEIGHT_M, rubble:SEED or boulders:SEED"
            )),
        }
    }
}

/// One numeric key's accepted range, in one place: [`Config::validate`] refuses values outside
/// it, `config/xrhex.toml` documents it (a test checks the comment), and a test starts the
/// server stack on every key at both ends. The ranges are what a robot of this class could
/// mean; beyond them lie values that crashed or hung `serve` although `check-config` took them
/// (a 1e300 s station expiry, a 2⁶¹-slot command queue, 4e9 drive substeps per plant step).
pub struct NumericKey {
    pub path: &'static str,
    pub min: f64,
    pub max: f64,
    pub get: fn(&Config) -> f64,
    pub set: fn(&mut Config, f64),
    /// The value as its field's type prints it (an integer never goes through `f64`).
    pub show: fn(&Config) -> String,
}

/// A number for a message: integral values up to 2⁵³ without a fraction, others in `{}` form
/// unless very large or very small, which take `{:e}` (`1e300`, not 301 digits).
pub fn fmt_f64(x: f64) -> String {
    let a = x.abs();
    if x.is_finite() && a != 0.0 && !(1e-4..1e16).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// How a config field's number is shown in a message, as typed.
pub trait ShowNumber {
    fn show(&self) -> String;
}

macro_rules! show_integer {
    ($($t:ty),*) => {$(
        impl ShowNumber for $t {
            fn show(&self) -> String {
                self.to_string()
            }
        }
    )*};
}
show_integer!(u8, u16, u32, u64, usize, i8, i16, i32, i64);

impl ShowNumber for f64 {
    fn show(&self) -> String {
        fmt_f64(*self)
    }
}

impl ShowNumber for f32 {
    fn show(&self) -> String {
        fmt_f64(f64::from(*self))
    }
}

macro_rules! key {
    ($path:literal, $min:expr, $max:expr, $($field:ident).+) => {
        NumericKey {
            path: $path,
            min: $min as f64,
            max: $max as f64,
            get: |c: &Config| c.$($field).+ as f64,
            set: |c: &mut Config, v: f64| c.$($field).+ = v as _,
            show: |c: &Config| ShowNumber::show(&c.$($field).+),
        }
    };
}

/// Every numeric key but the per-leg ones (`legs[i].*`, checked against the body and each
/// other) and `sim.seed` (any u64 is a seed).
// The bounds are decimals as the config file documents them (3.1415, 0.5236), not π or π/6.
#[allow(clippy::approx_constant)]
pub static NUMERIC_KEYS: &[NumericKey] = &[
    key!("robot.mass_kg", 0.5, 100.0, robot.mass_kg),
    key!("robot.body_length_m", 0.05, 3.0, robot.body_length_m),
    key!("robot.body_width_m", 0.05, 3.0, robot.body_width_m),
    key!("robot.body_height_m", 0.01, 1.0, robot.body_height_m),
    key!("robot.leg_length_m", 0.02, 1.0, robot.leg_length_m),
    key!(
        "robot.leg_stiffness_n_per_m",
        10.0,
        1e6,
        robot.leg_stiffness_n_per_m
    ),
    key!(
        "robot.leg_damping_n_s_per_m",
        0.0,
        1e4,
        robot.leg_damping_n_s_per_m
    ),
    key!(
        "robot.leg_bending_stiffness_n_per_m",
        10.0,
        1e6,
        robot.leg_bending_stiffness_n_per_m
    ),
    key!("robot.leg_inertia_kg_m2", 0.0, 1.0, robot.leg_inertia_kg_m2),
    key!(
        "robot.joint_limit_rad",
        1e-3,
        0.52359878,
        robot.joint_limit_rad
    ),
    key!("robot.gravity_m_s2", 1.0, 30.0, robot.gravity_m_s2),
    key!(
        "motor.torque_constant_nm_per_a",
        0.001,
        10.0,
        motor.torque_constant_nm_per_a
    ),
    key!(
        "motor.phase_resistance_ohm",
        0.001,
        100.0,
        motor.phase_resistance_ohm
    ),
    key!("motor.gear_ratio", 1.0, 1000.0, motor.gear_ratio),
    key!(
        "motor.rotor_inertia_kg_m2",
        1e-9,
        0.01,
        motor.rotor_inertia_kg_m2
    ),
    key!(
        "motor.viscous_damping_nm_s_per_rad",
        0.0,
        10.0,
        motor.viscous_damping_nm_s_per_rad
    ),
    key!(
        "motor.winding_to_housing_k_per_w",
        0.01,
        100.0,
        motor.winding_to_housing_k_per_w
    ),
    key!(
        "motor.winding_time_constant_s",
        0.1,
        1e4,
        motor.winding_time_constant_s
    ),
    key!(
        "motor.housing_to_ambient_k_per_w",
        0.01,
        100.0,
        motor.housing_to_ambient_k_per_w
    ),
    key!(
        "motor.housing_time_constant_s",
        1.0,
        1e5,
        motor.housing_time_constant_s
    ),
    key!("motor.max_temp_c", 40.0, 200.0, motor.max_temp_c),
    key!("motor.ambient_temp_c", -60.0, 80.0, motor.ambient_temp_c),
    key!("motor.bus_voltage_v", 1.0, 100.0, motor.bus_voltage_v),
    key!("can.bitrate", 10_000, 1_000_000, can.bitrate),
    key!("can.drive_timeout_ms", 1, 60_000, can.drive_timeout_ms),
    key!("can.feedback_rate_hz", 0.0, 2000.0, can.feedback_rate_hz),
    key!(
        "can.slow_feedback_rate_hz",
        0.5,
        100.0,
        can.slow_feedback_rate_hz
    ),
    key!("can.reconnect_min_ms", 1, 60_000, can.reconnect_min_ms),
    key!("can.reconnect_max_ms", 1, 600_000, can.reconnect_max_ms),
    key!("drive.pos_gain", 0.01, 1000.0, drive.pos_gain),
    key!("drive.vel_gain", 1e-5, 10.0, drive.vel_gain),
    key!(
        "drive.vel_integrator_gain",
        0.0,
        100.0,
        drive.vel_integrator_gain
    ),
    key!(
        "drive.vel_limit_turns_s",
        0.1,
        1000.0,
        drive.vel_limit_turns_s
    ),
    key!("drive.current_limit_a", 0.1, 60.0, drive.current_limit_a),
    key!("control.rate_hz", 1.0, 2000.0, control.rate_hz),
    key!("control.command_queue", 1, 4096, control.command_queue),
    key!(
        "control.realtime_priority",
        0,
        99,
        control.realtime_priority
    ),
    key!("sit.angle_rad", -3.1415, 3.1415, sit.angle_rad),
    key!("sit.duration_s", 0.05, 60.0, sit.duration_s),
    key!("stand.angle_rad", -0.5236, 0.5236, stand.angle_rad),
    key!("stand.duration_s", 0.05, 60.0, stand.duration_s),
    key!("stand.wait_lag_rad", 0.0, 1.0, stand.wait_lag_rad),
    key!("reactive_stand.k_mean", 0.0, 10.0, reactive_stand.k_mean),
    key!("reactive_stand.k_diff", 0.0, 10.0, reactive_stand.k_diff),
    key!(
        "reactive_stand.rate_max_rad_s",
        0.001,
        10.0,
        reactive_stand.rate_max_rad_s
    ),
    key!(
        "reactive_stand.filter_tau_s",
        0.001,
        10.0,
        reactive_stand.filter_tau_s
    ),
    key!(
        "reactive_stand.converge_torque_nm",
        0.001,
        10.0,
        reactive_stand.converge_torque_nm
    ),
    key!(
        "reactive_stand.converge_hold_s",
        0.0,
        60.0,
        reactive_stand.converge_hold_s
    ),
    key!(
        "reactive_stand.reengage_torque_nm",
        0.002,
        20.0,
        reactive_stand.reengage_torque_nm
    ),
    key!(
        "reactive_stand.deadband_rad_s",
        0.0,
        1.0,
        reactive_stand.deadband_rad_s
    ),
    key!(
        "reactive_stand.guard_filter_tau_s",
        0.001,
        10.0,
        reactive_stand.guard_filter_tau_s
    ),
    key!(
        "reactive_stand.guard_rise_fraction",
        0.0,
        10.0,
        reactive_stand.guard_rise_fraction
    ),
    key!(
        "reactive_stand.guard_hold_s",
        0.0,
        10.0,
        reactive_stand.guard_hold_s
    ),
    key!("walk.period_s", 0.1, 10.0, walk.period_s),
    key!("walk.duty", 0.05, 0.95, walk.duty),
    key!("walk.sweep_rad", 0.0, 3.1415, walk.sweep_rad),
    key!("walk.offset_rad", -0.5236, 0.5236, walk.offset_rad),
    key!("walk.max_period_s", 0.1, 60.0, walk.max_period_s),
    key!("walk.turn_gain", 0.0, 1.0, walk.turn_gain),
    key!(
        "walk.turn_in_place_sweep_rad",
        0.0,
        3.1415,
        walk.turn_in_place_sweep_rad
    ),
    key!("walk.ramp_s", 0.01, 60.0, walk.ramp_s),
    key!("walk.corner_fraction", 0.0, 0.5, walk.corner_fraction),
    key!("walk.stance_pos_gain", 0.01, 1000.0, walk.stance_pos_gain),
    key!("walk.flight_pos_gain", 0.01, 1000.0, walk.flight_pos_gain),
    key!("walk.landing_fraction", 0.0, 0.9, walk.landing_fraction),
    key!("walk.landing_pos_gain", 0.01, 1000.0, walk.landing_pos_gain),
    key!(
        "walk.landing_vel_gain_fraction",
        0.01,
        1.0,
        walk.landing_vel_gain_fraction
    ),
    key!(
        "walk.vel_integrator_gain",
        0.0,
        100.0,
        walk.vel_integrator_gain
    ),
    key!("walk.stall_s", 0.005, 2.0, walk.stall_s),
    key!(
        "walk.stall_current_fraction",
        0.3,
        1.0,
        walk.stall_current_fraction
    ),
    key!("walk.stall_error_rad", 0.01, 1.0, walk.stall_error_rad),
    key!(
        "walk.yield_current_fraction",
        0.05,
        0.95,
        walk.yield_current_fraction
    ),
    key!(
        "walk.stall_clock_fraction",
        0.1,
        1.0,
        walk.stall_clock_fraction
    ),
    key!(
        "walk.heat_slow_fraction",
        0.1,
        0.99,
        walk.heat_slow_fraction
    ),
    key!("walk.heat_min_speed", 0.05, 1.0, walk.heat_min_speed),
    key!(
        "walk.tilt_pitch_limit_rad",
        0.05,
        1.5,
        walk.tilt_pitch_limit_rad
    ),
    key!(
        "walk.tilt_roll_limit_rad",
        0.05,
        1.5,
        walk.tilt_roll_limit_rad
    ),
    key!("walk.tilt_slow_fraction", 0.1, 1.0, walk.tilt_slow_fraction),
    key!("walk.tilt_horizon_s", 0.0, 2.0, walk.tilt_horizon_s),
    key!("walk.tilt_min_clock", 0.0, 1.0, walk.tilt_min_clock),
    key!("imu.stale_s", 0.001, 10.0, imu.stale_s),
    key!("imu.lost_s", 0.002, 10.0, imu.lost_s),
    key!("imu.lost_speed", 0.0, 1.0, imu.lost_speed),
    key!("imu.noise_rad", 0.0, 0.5, imu.noise_rad),
    key!("imu.bias_rad", -0.5, 0.5, imu.bias_rad),
    key!("imu.latency_s", 0.0, 1.0, imu.latency_s),
    key!("imu.stream_rate_hz", 1.0, 1000.0, imu.stream_rate_hz),
    key!("reactive_walk.k_phase", 0.0, 10.0, reactive_walk.k_phase),
    key!(
        "reactive_walk.max_offset_rad",
        0.0,
        1.0,
        reactive_walk.max_offset_rad
    ),
    key!(
        "reactive_walk.contact_torque_nm",
        0.0,
        10.0,
        reactive_walk.contact_torque_nm
    ),
    key!(
        "reactive_walk.filter_tau_s",
        0.001,
        10.0,
        reactive_walk.filter_tau_s
    ),
    key!("reactive_walk.k_heat", 0.0, 10.0, reactive_walk.k_heat),
    key!("reactive_walk.k_duty", 0.0, 10.0, reactive_walk.k_duty),
    key!(
        "reactive_walk.max_duty_extension",
        0.0,
        0.3,
        reactive_walk.max_duty_extension
    ),
    key!(
        "reactive_walk.heat_tau_s",
        0.05,
        600.0,
        reactive_walk.heat_tau_s
    ),
    key!(
        "reactive_walk.heat_temp_scale_k",
        0.1,
        200.0,
        reactive_walk.heat_temp_scale_k
    ),
    key!(
        "safety.temp_warn_fraction",
        0.1,
        0.99,
        safety.temp_warn_fraction
    ),
    key!(
        "safety.max_leg_rate_rad_s",
        0.1,
        100.0,
        safety.max_leg_rate_rad_s
    ),
    key!("safety.stale_cycles", 1, 1000, safety.stale_cycles),
    key!(
        "safety.derate_min_fraction",
        0.0,
        1.0,
        safety.derate_min_fraction
    ),
    key!(
        "safety.thermal_horizon_s",
        0.1,
        60.0,
        safety.thermal_horizon_s
    ),
    key!("safety.stall_release_s", 0.01, 2.0, safety.stall_release_s),
    key!("safety.stall_backoff_s", 0.01, 5.0, safety.stall_backoff_s),
    key!(
        "safety.stall_backoff_rad",
        0.0,
        1.0,
        safety.stall_backoff_rad
    ),
    key!("http.max_body_bytes", 64, 1_048_576, http.max_body_bytes),
    key!(
        "http.request_timeout_ms",
        100,
        600_000,
        http.request_timeout_ms
    ),
    key!("http.max_connections", 1, 65_536, http.max_connections),
    key!(
        "http.max_connections_per_client",
        1,
        65_536,
        http.max_connections_per_client
    ),
    key!(
        "http.header_read_timeout_ms",
        100,
        600_000,
        http.header_read_timeout_ms
    ),
    key!(
        "http.idle_timeout_ms",
        1_000,
        3_600_000,
        http.idle_timeout_ms
    ),
    key!("mavlink.system_id", 1, 255, mavlink.system_id),
    key!("mavlink.component_id", 1, 255, mavlink.component_id),
    key!("mavlink.gcs_timeout_s", 0.5, 600.0, mavlink.gcs_timeout_s),
    key!("mavlink.gcs_system_id", 1, 255, mavlink.gcs_system_id),
    key!(
        "mavlink.station_expiry_s",
        0.5,
        3600.0,
        mavlink.station_expiry_s
    ),
    key!("record.queue", 16, 1_048_576, record.queue),
    key!("sim.plant_rate_hz", 1.0, 20_000.0, sim.plant_rate_hz),
    key!("sim.drive_substeps", 1, 64, sim.drive_substeps),
    key!("sim.friction_mu", 0.01, 5.0, sim.friction_mu),
    key!("sim.homing_error_deg", 0.0, 10.0, sim.homing_error_deg),
    key!("sim.iq_noise_a", 0.0, 1.0, sim.iq_noise_a),
    key!("sim.encoder_noise_turns", 0.0, 0.1, sim.encoder_noise_turns),
    key!("sim.watchdog_timeout_s", 0.0, 60.0, sim.watchdog_timeout_s),
    key!("sim.rock_height_m", 0.0, 0.15, sim.rock_height_m),
    key!(
        "sim.plant_variation.mass_factor",
        0.25,
        4.0,
        sim.plant_variation.mass_factor
    ),
    key!(
        "sim.plant_variation.stiffness_factor",
        0.1,
        10.0,
        sim.plant_variation.stiffness_factor
    ),
    key!(
        "sim.plant_variation.rotor_inertia_factor",
        0.1,
        10.0,
        sim.plant_variation.rotor_inertia_factor
    ),
    key!(
        "sim.plant_variation.drive_gain_factor",
        0.1,
        10.0,
        sim.plant_variation.drive_gain_factor
    ),
    key!(
        "sim.plant_variation.bus_voltage_factor",
        0.5,
        1.5,
        sim.plant_variation.bus_voltage_factor
    ),
    key!(
        "sim.plant_variation.feedback_delay_cycles",
        0,
        10,
        sim.plant_variation.feedback_delay_cycles
    ),
];

/// The [`NUMERIC_KEYS`] entry of one key path (`walk.duty`), if it has one.
pub fn numeric_key(path: &str) -> Option<&'static NumericKey> {
    NUMERIC_KEYS.iter().find(|k| k.path == path)
}

/// The range of one key, as the config file's comments write it.
pub fn range_text(k: &NumericKey) -> String {
    format!("[range {}..={}]", k.min, k.max)
}

/// Refuse every numeric key outside its [`NUMERIC_KEYS`] range, unless an earlier check already
/// named that key (one reason per key is clearer than two).
fn check_ranges(cfg: &Config, v: &mut Validator) {
    for k in NUMERIC_KEYS {
        let x = (k.get)(cfg);
        if v.issues.iter().any(|i| i.path == k.path) {
            continue;
        }
        if !x.is_finite() {
            v.issue(k.path, "must be a finite number");
        } else if !(k.min..=k.max).contains(&x) {
            v.issue(
                k.path,
                format!(
                    "must be in {}..={}, found {}",
                    fmt_f64(k.min),
                    fmt_f64(k.max),
                    (k.show)(cfg)
                ),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn issues_of(text: &str) -> Vec<String> {
        match Config::from_toml_str(text) {
            Ok(_) => vec![],
            Err(e) => e.issues().iter().map(|i| i.to_string()).collect(),
        }
    }

    #[test]
    fn imu_keys_name_themselves() {
        let i = issues_of("[imu]\nsource = \"mavlink:udp:nowhere\"\n");
        assert!(
            i.iter()
                .any(|t| t.contains("imu.source") && t.contains("HOST:PORT")),
            "{i:?}"
        );
        let i = issues_of("[imu]\nstale_s = 0.5\nlost_s = 0.3\n");
        assert!(i.iter().any(|t| t.contains("imu.lost_s")), "{i:?}");
        assert!(i.iter().any(|t| t.contains("imu.stale_s")), "{i:?}");
        assert!(issues_of("[imu]\nsource = \"mavlink:serial:/dev/ttyACM0:921600\"\n").is_empty());
    }

    #[test]
    fn default_is_valid_and_round_trips() {
        let cfg = Config::default();
        cfg.validate().unwrap();
        let again = Config::from_toml_str(&cfg.to_toml()).unwrap();
        assert_eq!(cfg, *again);
        assert_eq!(*ValidConfig::default(), cfg);
    }

    #[test]
    fn legs_name_their_bus_on_the_kind_and_host_of_can_interface() {
        let cfg = Config::default();
        assert_eq!(cfg.default_bus_name(), SIM_DEFAULT_BUS);
        let one = cfg.buses();
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].legs, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(one[0].interface, CanInterface::Sim);

        let text = "[can]\ninterface = \"socketcand://10.0.0.2:29536/can0\"\n";
        let mut cfg = Config::from_toml_str(text).unwrap().into_inner();
        for leg in &mut cfg.legs[3..] {
            leg.bus = Some("can1".into());
        }
        cfg.validate().unwrap();
        let two = cfg.buses();
        assert_eq!(two.len(), 2);
        assert_eq!(
            (two[0].name.as_str(), &two[0].legs[..]),
            ("can0", &[0, 1, 2][..])
        );
        assert_eq!(
            (two[1].name.as_str(), &two[1].legs[..]),
            ("can1", &[3, 4, 5][..])
        );
        assert_eq!(
            two[1].interface.to_string(),
            "socketcand://10.0.0.2:29536/can1"
        );
        assert_eq!(cfg.leg_bus_name(4), "can1");
        // Written out and read back: the same buses.
        let again = Config::from_toml_str(&cfg.to_toml()).unwrap();
        assert_eq!(*again, cfg);
        let sc = CanInterface::parse("socketcan:vcan0").unwrap();
        assert_eq!(sc.with_channel("vcan1").to_string(), "socketcan:vcan1");
        assert_eq!(sc.channel(), "vcan0");
        for s in ["sim", "socketcan:can0", "socketcand://h:1/can0"] {
            assert_eq!(CanInterface::parse(s).unwrap().to_string(), s);
        }
    }

    #[test]
    fn a_bad_bus_name_is_refused_by_its_key() {
        for bad in ["", "can 1", "socketcan:can1", "a_name_longer_than_15"] {
            let mut cfg = Config::default();
            cfg.legs[2].bus = Some(bad.into());
            let e = cfg.validate().unwrap_err();
            let issues = e.issues();
            assert_eq!(issues.len(), 1, "{bad:?}: {issues:?}");
            assert_eq!(issues[0].path, "legs[2].bus", "{bad:?}");
        }
    }

    /// The ground station's ids: never hexd's own id (its own looped-back frames would be the
    /// ground station) nor 0 (broadcast).
    #[test]
    fn ground_station_ids_are_not_hexds_own() {
        let got = issues_of("[mavlink]\nsystem_id = 255\n");
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].starts_with("mavlink.gcs_system_id"), "{got:?}");
        let got = issues_of("[mavlink]\nextra_gcs_system_ids = [245, 0, 1]\n");
        assert_eq!(got.len(), 2, "{got:?}");
        assert!(
            got[0].starts_with("mavlink.extra_gcs_system_ids[1]"),
            "{got:?}"
        );
        assert!(
            got[1].starts_with("mavlink.extra_gcs_system_ids[2]"),
            "{got:?}"
        );
        assert!(issues_of("[mavlink]\nsystem_id = 255\ngcs_system_id = 254\n").is_empty());
        assert!(issues_of("[mavlink]\nextra_gcs_system_ids = [245]\n").is_empty());
    }

    #[test]
    fn shipped_file_is_valid_and_equals_defaults() {
        let text = include_str!("../../../config/xrhex.toml");
        let cfg = Config::from_toml_str(text).unwrap();
        assert_eq!(*cfg, Config::default());
    }

    #[test]
    fn realtime_priority_is_a_sched_fifo_priority() {
        let got = issues_of("[control]\nrealtime_priority = 100\n");
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].starts_with("control.realtime_priority"), "{got:?}");
        assert!(issues_of("[control]\nrealtime_priority = 99\n").is_empty());
    }

    #[test]
    fn sim_plant_is_dynamic_or_quasi_static() {
        assert_eq!(Config::default().sim.plant, PlantKind::Dynamic);
        let cfg = Config::from_toml_str("[sim]\nplant = \"quasi_static\"\n").unwrap();
        assert_eq!(cfg.sim.plant, PlantKind::QuasiStatic);
        let got = issues_of("[sim]\nplant = \"rigid\"\n");
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].contains("sim"), "{got:?}");
    }

    #[test]
    fn sim_leg_model_is_massless_or_multibody() {
        assert_eq!(Config::default().sim.leg_model, LegModel::default());
        for (name, model) in [
            ("massless", LegModel::Massless),
            ("multibody", LegModel::Multibody),
        ] {
            let cfg = Config::from_toml_str(&format!("[sim]\nleg_model = \"{name}\"\n")).unwrap();
            assert_eq!(cfg.sim.leg_model, model);
        }
        let got = issues_of("[sim]\nleg_model = \"rigid\"\n");
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].contains("sim"), "{got:?}");
    }

    #[test]
    fn unknown_key_is_named() {
        let got = issues_of("[robot]\nmass_kgs = 3.0\n");
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].starts_with("robot"), "{got:?}");
        assert!(got[0].contains("mass_kgs"), "{got:?}");
    }

    #[test]
    fn wrong_type_is_named() {
        let got = issues_of("[control]\nrate_hz = \"fast\"\n");
        assert!(got[0].starts_with("control.rate_hz"), "{got:?}");
        assert!(
            got[0].contains("invalid type: string \"fast\""),
            "the reason: {got:?}"
        );
        assert!(got[0].contains("(line 2, column 11)"), "{got:?}");
    }

    #[test]
    fn unknown_key_gives_the_reason_and_the_keys_allowed() {
        let got = issues_of("[control]\nrate_hz = 200.0\nbogus_key = 1\n");
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].starts_with("control"), "{got:?}");
        assert!(
            got[0].contains("unknown field `bogus_key`, expected one of"),
            "{got:?}"
        );
        assert!(got[0].contains("`rate_hz`"), "{got:?}");
        assert!(got[0].contains("(line 3, column 1)"), "{got:?}");
        let got = issues_of("[control\n");
        assert!(got[0].starts_with("<file>: "), "{got:?}");
        assert!(!got[0].contains("TOML parse error"), "{got:?}");
    }

    #[test]
    fn negative_mass_is_named() {
        let got = issues_of("[robot]\nmass_kg = -9.0\n");
        assert_eq!(
            got,
            vec!["robot.mass_kg: must be in 0.5..=100, found -9".to_string()]
        );
    }

    #[test]
    fn duplicate_node_id_is_named() {
        let mut cfg = Config::default();
        cfg.legs[3].node_id = 1;
        let text = cfg.to_toml();
        let got = issues_of(&text);
        assert!(
            got.contains(&"legs[3].node_id: duplicate of legs[1]".to_string()),
            "{got:?}"
        );
    }

    #[test]
    fn many_problems_all_reported() {
        let mut cfg = Config::default();
        cfg.legs[0].direction = 0;
        cfg.legs[5].node_id = 63;
        cfg.robot.joint_limit_rad = 1.0;
        cfg.control.rate_hz = 0.0;
        cfg.can.interface = "vcan0".into();
        cfg.sim.terrain = "lava".into();
        cfg.mavlink.signing_key = Some("abc".into());
        let paths: Vec<String> = match cfg.validate() {
            Err(ConfigError::Invalid(v)) => v.into_iter().map(|i| i.path).collect(),
            other => panic!("{other:?}"),
        };
        for p in [
            "legs[0].direction",
            "legs[5].node_id",
            "robot.joint_limit_rad",
            "control.rate_hz",
            "can.interface",
            "sim.terrain",
            "mavlink.signing_key",
        ] {
            assert!(paths.iter().any(|x| x == p), "{p} missing from {paths:?}");
        }
    }

    #[test]
    fn wrong_leg_count() {
        let mut cfg = Config::default();
        cfg.legs.pop();
        assert!(matches!(cfg.validate(), Err(ConfigError::Invalid(v)) if v[0].path == "legs"));
    }

    #[test]
    fn interfaces_parse() {
        assert_eq!(CanInterface::parse("sim"), Ok(CanInterface::Sim));
        assert_eq!(
            CanInterface::parse("socketcan:can0"),
            Ok(CanInterface::SocketCan("can0".into()))
        );
        assert_eq!(
            CanInterface::parse("socketcand://127.0.0.1:29536/can0"),
            Ok(CanInterface::Socketcand {
                host: "127.0.0.1".into(),
                port: 29536,
                channel: "can0".into()
            })
        );
        assert!(CanInterface::parse("socketcand://host/can0").is_err());
        assert!(CanInterface::parse("can0").is_err());
    }

    #[test]
    fn terrains_parse() {
        assert_eq!(TerrainSpec::parse("flat"), Ok(TerrainSpec::Flat));
        assert_eq!(
            TerrainSpec::parse("slope:-14:11"),
            Ok(TerrainSpec::Slope {
                pitch_deg: -14.0,
                roll_deg: 11.0
            })
        );
        assert_eq!(
            TerrainSpec::parse("rocks:2"),
            Ok(TerrainSpec::Rocks { seed: 2 })
        );
        assert_eq!(
            TerrainSpec::parse("step:0.092"),
            Ok(TerrainSpec::Step { height_m: 0.092 })
        );
        assert_eq!(
            TerrainSpec::parse("steps:0.092"),
            Ok(TerrainSpec::Steps { height_m: 0.092 })
        );
        assert!(TerrainSpec::parse("steps:0.5").is_err());
        assert!(TerrainSpec::parse("slope:1").is_err());
        assert!(TerrainSpec::parse("rocks:x").is_err());
        assert_eq!(
            TerrainSpec::parse("boulders:3"),
            Ok(TerrainSpec::Boulders { seed: 3 })
        );
        assert!(TerrainSpec::parse("boulders:-1").is_err());
        assert!(TerrainSpec::parse("boulders").is_err());
        assert!(TerrainSpec::parse("boulder:1").is_err_and(|e| e.contains("boulders:SEED")));
        assert!(TerrainSpec::parse("step:1").is_err());
    }
}
