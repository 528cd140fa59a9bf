//! One simulated ODrive 0.6 axis driving one hip: the firmware's axis state machine and
//! position → velocity → torque cascade, the motor behind it, and its CANSimple command handling.
//! Pure: messages in, messages out; the robot ([`super::robot`]) owns timing and the bus.
//!
//! Firmware defaults are the ODrive firmware's own (`Firmware/MotorControl/controller.hpp`,
//! `Controller::Config_t`, also listed as the defaults on the 0.6 API reference page
//! docs.odriverobotics.com/v/0.6.x/fibre_types/com_odriverobotics_ODrive.html):
//! control_mode POSITION, input_mode PASSTHROUGH, pos_gain 20 (turn/s)/turn, vel_gain 1/6
//! N·m/(turn/s), vel_integrator_gain 1/3 N·m/turn, vel_limit 2 turn/s, vel_limit_tolerance 1.2,
//! enable_vel_limit, enable_torque_mode_vel_limit and enable_overspeed_error all true. The motor
//! current limit default is 10 A (`motor.config.current_lim` in 0.5, `current_soft_max` in 0.6).
//!
//! The cascade follows `Controller::update()`: vel_des = vel_setpoint + pos_gain·(pos_setpoint −
//! pos) clamped to ±vel_limit; torque = torque_ff + vel_gain·(vel_des − vel) + integrator; torque
//! clamped to Kt·I_lim; the integrator accumulates vel_integrator_gain·v_err·dt unless the output
//! is limited, in which case it decays by 0.99 per firmware cycle (8 kHz) — the firmware's
//! anti-windup. The current loop is ideal (Iq = Iq_setpoint) within the voltage the bus can drive
//! against the back-EMF (`MotorElectrical::voltage_limited_iq_a`): beyond it Iq saturates.
//!
//! Simplifications, documented rather than hidden:
//! - The controller uses the true encoder position (including the hidden homing error) and true
//!   velocity; measurement noise is added to the values *reported* on CAN only (the firmware's
//!   estimates are much less noisy than what a host sees after one-sample reads).
//! - Only input modes PASSTHROUGH and INACTIVE are implemented, and control modes TORQUE,
//!   VELOCITY and POSITION. Requesting another one is accepted on the wire (as the firmware does)
//!   but arming then fails with BAD_CONFIG, and an armed axis disarms with BAD_CONFIG, so a host
//!   relying on, e.g., TRAP_TRAJ finds out instead of getting silently different motion.
//! - The drives are pre-calibrated: Set_Axis_State requests other than IDLE and
//!   CLOSED_LOOP_CONTROL (calibration, homing, …) are ignored; the heartbeat's procedure_result
//!   becomes CANCELLED (2). Arming with an active error is refused (stays IDLE, procedure_result
//!   DISARMED (3)), as the firmware refuses to enter closed loop while errors are active.
//! - The watchdog is modelled as if `enable_watchdog` had been configured and saved on the drive
//!   (its firmware default is off): it is fed by Set_Input_Pos/Vel/Torque and by entering closed
//!   loop, with the timeout `sim.watchdog_timeout_s`.
//! - Motor over-temperature follows the firmware's thermistor limits: the current limit is
//!   derated linearly from `max_temp_c − 20 °C` to zero at `max_temp_c`, where the axis disarms
//!   with MOTOR_OVER_TEMP.
//!
//! # Files
//! This file holds the axis's settings, its state, its accessors and its state machine (arm,
//! disarm, idle, reboot to the saved settings); `commands.rs` the CANSimple commands it handles,
//! `cascade.rs` the firmware's control cascade and the motor's mechanics, electrics and heat
//! each plant step, `feedback.rs` the cyclic feedback messages it sends.

use std::f64::consts::TAU;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::motor::{DRIVE_OVERHEAD_W, HipDynamics, LoadLinearisation, MotorElectrical};
use hexd_core::config::Config;
use hexd_core::model::thermal::ThermalModel;
use hexd_drive::drive::codec::{AxisState, ControlMode, InputMode, Message, axis_error};

mod cascade;
mod commands;
mod feedback;

/// Firmware control-loop rate, Hz (the integrator decay constant is per firmware cycle).
pub const FIRMWARE_LOOP_HZ: f64 = 8000.0;
/// Integrator decay per firmware cycle while the output is current-limited.
pub const INTEGRATOR_DECAY_PER_CYCLE: f64 = 0.99;
/// "At its limit" for [`SimAxis::limited_time_s`]: this fraction of the most current the winding
/// can carry at stall (a blocked leg creeps, so its back-EMF keeps it just under V_max/R).
pub const AT_LIMIT_FRACTION: f64 = 0.95;
/// How long a rebooting axis is silent (no frames out, none handled), s.
pub const REBOOT_SILENCE_S: f64 = 0.5;
/// FET temperature rise per watt the drive handles (copper loss + overhead), K/W: a crude
/// stand-in so Get_Temperature carries a plausible, load-dependent FET value.
pub const FET_K_PER_W: f64 = 0.5;

/// Heartbeat `procedure_result` values used (ODrive 0.6 `ProcedureResult`).
pub mod procedure_result {
    pub const SUCCESS: u8 = 0;
    pub const CANCELLED: u8 = 2;
    pub const DISARMED: u8 = 3;
}

/// The controller settings of an axis (what `Set_Controller_Mode`, `Set_Limits`,
/// `Set_*_Gain(s)` change and `Reboot` resets to the last saved values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisSettings {
    /// Raw ControlMode value as received.
    pub control_mode: u32,
    /// Raw InputMode value as received.
    pub input_mode: u32,
    /// (turn/s)/turn.
    pub pos_gain: f64,
    /// N·m/(turn/s) at the motor.
    pub vel_gain: f64,
    /// N·m/turn at the motor.
    pub vel_integrator_gain: f64,
    /// turn/s at the motor.
    pub vel_limit_turns_s: f64,
    /// Overspeed trips at `vel_limit_tolerance · vel_limit`.
    pub vel_limit_tolerance: f64,
    /// A.
    pub current_limit_a: f64,
    pub enable_overspeed_error: bool,
    pub enable_torque_mode_vel_limit: bool,
}

impl AxisSettings {
    /// ODrive firmware defaults (see the module doc for the source).
    pub fn firmware_defaults() -> AxisSettings {
        AxisSettings {
            control_mode: ControlMode::Position as u32,
            input_mode: InputMode::Passthrough as u32,
            pos_gain: 20.0,
            vel_gain: 1.0 / 6.0,
            vel_integrator_gain: 2.0 / 6.0,
            vel_limit_turns_s: 2.0,
            vel_limit_tolerance: 1.2,
            current_limit_a: 10.0,
            enable_overspeed_error: true,
            enable_torque_mode_vel_limit: true,
        }
    }

    fn supported(&self) -> bool {
        matches!(
            ControlMode::from_u32(self.control_mode),
            Some(ControlMode::Torque | ControlMode::Velocity | ControlMode::Position)
        ) && matches!(
            InputMode::from_u32(self.input_mode),
            Some(InputMode::Passthrough | InputMode::Inactive)
        )
    }
}

/// What a command did (for the robot's statistics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handled {
    /// Obeyed.
    Ok,
    /// A well-formed message the axis ignores (feedback from another node, unsupported request).
    Ignored,
    /// Bad values (NaN, negative limits): dropped.
    Rejected,
}

/// Injected measurement disturbances on Iq.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IqDisturbance {
    /// Constant bias, A.
    pub bias_a: f64,
    /// Spike amplitude, A, active until `spike_until_s`.
    pub spike_a: f64,
    pub spike_until_s: f64,
}

/// A simulated ODrive axis with its motor and hip.
#[derive(Debug, Clone)]
pub struct SimAxis {
    leg: usize,
    /// × the gains it was sent (`sim.plant_variation.drive_gain_factor`).
    gain_factor: f64,
    node_id: u8,
    direction: f64,
    gear_ratio: f64,
    electrical: MotorElectrical,
    max_temp_c: f64,
    watchdog_timeout_s: f64,
    bus_voltage_v: f64,
    iq_noise_a: f64,
    encoder_noise_turns: f64,

    settings: AxisSettings,
    saved: AxisSettings,
    state: AxisState,
    procedure_result: u8,
    active_errors: u32,
    disarm_reason: u32,

    input_pos_turns: f64,
    input_vel_turns_s: f64,
    input_torque_nm: f64,
    pos_setpoint_turns: f64,
    vel_setpoint_turns_s: f64,
    torque_ff_nm: f64,
    integrator_nm: f64,
    torque_setpoint_nm: f64,
    iq_a: f64,
    last_input_s: f64,
    reboot_until_s: Option<f64>,

    hip: HipDynamics,
    thermal: ThermalModel,
    homing_error_rad: f64,
    rng: ChaCha8Rng,

    // Per-plant-step accumulators and running totals (ground truth).
    step_copper_j: f64,
    step_mech_j: f64,
    step_time_s: f64,
    /// Time the cascade spent current-limited since the axis was built, s (monotonic; the bench
    /// differences it per control cycle for "time at the current limit").
    limited_time_s: f64,
    copper_loss_w: f64,
    electrical_w: f64,
    copper_energy_j: f64,
    electrical_energy_j: f64,

    pub(crate) iq_disturbance: IqDisturbance,
    /// The last measured-Iq sample sent in Get_Iq, A (Get_Torques reports the same estimate).
    last_measured_iq_a: f64,
}

/// Standard normal draw (Box–Muller; `rand` 0.9 has no Normal without `rand_distr`).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

impl SimAxis {
    /// Axis for `leg` of `cfg`, starting IDLE with firmware defaults at the true leg angle
    /// `angle_rad`. Its RNG stream is (seed, leg), so draws do not depend on other axes.
    pub fn new(cfg: &Config, leg: usize, angle_rad: f64) -> SimAxis {
        let lc = &cfg.legs[leg];
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.sim.seed);
        rng.set_stream(leg as u64 + 1);
        let homing_error_rad = cfg.sim.homing_error_deg.to_radians() * gaussian(&mut rng);
        SimAxis {
            leg,
            gain_factor: cfg.sim.plant_variation.drive_gain_factor,
            node_id: lc.node_id,
            direction: if lc.direction < 0 { -1.0 } else { 1.0 },
            gear_ratio: cfg.motor.gear_ratio,
            electrical: MotorElectrical::new(&cfg.motor),
            max_temp_c: cfg.motor.max_temp_c,
            watchdog_timeout_s: cfg.sim.watchdog_timeout_s,
            bus_voltage_v: cfg.motor.bus_voltage_v,
            iq_noise_a: cfg.sim.iq_noise_a,
            encoder_noise_turns: cfg.sim.encoder_noise_turns,
            settings: AxisSettings::firmware_defaults(),
            saved: AxisSettings::firmware_defaults(),
            state: AxisState::Idle,
            procedure_result: procedure_result::SUCCESS,
            active_errors: 0,
            disarm_reason: 0,
            input_pos_turns: 0.0,
            input_vel_turns_s: 0.0,
            input_torque_nm: 0.0,
            pos_setpoint_turns: 0.0,
            vel_setpoint_turns_s: 0.0,
            torque_ff_nm: 0.0,
            integrator_nm: 0.0,
            torque_setpoint_nm: 0.0,
            iq_a: 0.0,
            last_input_s: 0.0,
            reboot_until_s: None,
            hip: HipDynamics::new(&cfg.robot, &cfg.motor, angle_rad),
            thermal: ThermalModel::new(&cfg.motor),
            homing_error_rad,
            rng,
            step_copper_j: 0.0,
            step_mech_j: 0.0,
            step_time_s: 0.0,
            limited_time_s: 0.0,
            copper_loss_w: 0.0,
            electrical_w: 0.0,
            copper_energy_j: 0.0,
            electrical_energy_j: 0.0,
            iq_disturbance: IqDisturbance::default(),
            last_measured_iq_a: 0.0,
        }
    }

    // ---------------------------------------------------------------- ground truth (tests)

    pub fn leg(&self) -> usize {
        self.leg
    }
    pub fn node_id(&self) -> u8 {
        self.node_id
    }
    /// True leg angle θ, rad.
    pub fn true_angle_rad(&self) -> f64 {
        self.hip.angle_rad
    }
    /// True leg velocity, rad/s.
    pub fn velocity_rad_s(&self) -> f64 {
        self.hip.velocity_rad_s
    }
    /// Hidden encoder zero error, rad at the leg: the encoder reads θ + this.
    pub fn homing_error_rad(&self) -> f64 {
        self.homing_error_rad
    }
    /// Encoder position the firmware uses (noise-free), motor turns.
    pub fn encoder_pos_turns(&self) -> f64 {
        self.direction * (self.hip.angle_rad + self.homing_error_rad) * self.gear_ratio / TAU
    }
    /// Encoder velocity, motor turns/s.
    pub fn encoder_vel_turns_s(&self) -> f64 {
        self.direction * self.hip.velocity_rad_s * self.gear_ratio / TAU
    }
    /// True motor current, A.
    pub fn iq_a(&self) -> f64 {
        self.iq_a
    }
    /// Motor torque on the leg, +θ direction, N·m.
    pub fn leg_torque_nm(&self) -> f64 {
        self.direction * self.electrical.motor_torque_nm(self.iq_a) * self.gear_ratio
    }
    /// Mean copper loss over the last plant step, W.
    pub fn copper_loss_w(&self) -> f64 {
        self.copper_loss_w
    }
    /// Mean electrical power over the last plant step (copper + mechanical, without the drive
    /// overhead), W.
    pub fn electrical_w(&self) -> f64 {
        self.electrical_w
    }
    /// Copper energy since start, J.
    pub fn copper_energy_j(&self) -> f64 {
        self.copper_energy_j
    }
    /// Electrical energy since start (copper + mechanical, no overhead), J.
    pub fn electrical_energy_j(&self) -> f64 {
        self.electrical_energy_j
    }
    /// Time the winding has carried at least [`AT_LIMIT_FRACTION`] of the most current it can
    /// take at stall (the derated current limit or V_max/R, whichever is lower) since the axis
    /// was built, s. Counted on the real current, not the cascade's setpoint: a leg swinging
    /// near its no-load speed has its setpoint at the limit but little current, and no heat.
    pub fn limited_time_s(&self) -> f64 {
        self.limited_time_s
    }
    /// The current limit the cascade clamps to now (the configured one, thermally derated), A.
    pub fn current_limit_a(&self) -> f64 {
        self.effective_current_limit_a()
    }
    pub fn winding_temp_c(&self) -> f64 {
        self.thermal.winding_c
    }
    pub fn housing_temp_c(&self) -> f64 {
        self.thermal.housing_c
    }
    /// FET temperature model, °C.
    pub fn fet_temp_c(&self) -> f64 {
        self.thermal.ambient_c + FET_K_PER_W * (self.copper_loss_w + DRIVE_OVERHEAD_W)
    }
    pub fn state(&self) -> AxisState {
        self.state
    }
    pub fn active_errors(&self) -> u32 {
        self.active_errors
    }
    pub fn disarm_reason(&self) -> u32 {
        self.disarm_reason
    }
    pub fn settings(&self) -> &AxisSettings {
        &self.settings
    }
    pub fn procedure_result(&self) -> u8 {
        self.procedure_result
    }
    pub fn is_rebooting(&self) -> bool {
        self.reboot_until_s.is_some()
    }
    /// Bus current this drive draws, A (electrical power incl. overhead / bus voltage; negative
    /// when regenerating).
    pub fn bus_current_a(&self) -> f64 {
        (self.electrical_w + DRIVE_OVERHEAD_W) / self.bus_voltage_v
    }
    pub fn bus_voltage_v(&self) -> f64 {
        self.bus_voltage_v
    }

    // ---------------------------------------------------------------- fault hooks

    /// Raise error bits: disarms like a firmware fault.
    pub fn raise_error(&mut self, bits: u32) {
        if bits != 0 {
            self.disarm_with(bits);
        }
    }

    /// Add heat to the winding (+ΔT, K).
    pub fn heat_winding(&mut self, delta_k: f64) {
        if delta_k.is_finite() {
            self.thermal.winding_c += delta_k;
        }
    }

    // ---------------------------------------------------------------- firmware

    fn disarm_with(&mut self, bits: u32) {
        self.active_errors |= bits;
        if self.state == AxisState::ClosedLoopControl {
            self.disarm_reason |= bits;
        } else if self.disarm_reason == 0 {
            self.disarm_reason = bits;
        }
        self.go_idle();
    }

    fn go_idle(&mut self) {
        self.state = AxisState::Idle;
        self.integrator_nm = 0.0;
        self.torque_setpoint_nm = 0.0;
        self.iq_a = 0.0;
    }

    fn arm(&mut self, now_s: f64) {
        if self.active_errors != 0 {
            self.procedure_result = procedure_result::DISARMED;
            return;
        }
        if !self.settings.supported() {
            self.procedure_result = procedure_result::DISARMED;
            self.disarm_with(axis_error::BAD_CONFIG);
            return;
        }
        if self.state != AxisState::ClosedLoopControl {
            // As the 0.6 firmware: take over at the current position, no jump.
            let pos = self.encoder_pos_turns();
            self.input_pos_turns = pos;
            self.pos_setpoint_turns = pos;
            self.input_vel_turns_s = 0.0;
            self.vel_setpoint_turns_s = 0.0;
            self.input_torque_nm = 0.0;
            self.torque_ff_nm = 0.0;
            self.integrator_nm = 0.0;
        }
        self.state = AxisState::ClosedLoopControl;
        self.procedure_result = procedure_result::SUCCESS;
        self.last_input_s = now_s;
    }

    fn reset_to_saved(&mut self) {
        self.settings = self.saved;
        self.go_idle();
        self.active_errors = 0;
        self.disarm_reason = 0;
        self.procedure_result = procedure_result::SUCCESS;
        self.input_pos_turns = 0.0;
        self.input_vel_turns_s = 0.0;
        self.input_torque_nm = 0.0;
        self.pos_setpoint_turns = 0.0;
        self.vel_setpoint_turns_s = 0.0;
        self.torque_ff_nm = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet_cfg() -> Config {
        let mut c = Config::default();
        c.sim.iq_noise_a = 0.0;
        c.sim.encoder_noise_turns = 0.0;
        c.sim.homing_error_deg = 0.0;
        c
    }

    fn run(ax: &mut SimAxis, t: &mut f64, seconds: f64, load: &LoadLinearisation) {
        let h = 0.25e-3;
        let steps = (seconds / 1e-3).round() as usize;
        for _ in 0..steps {
            for _ in 0..4 {
                ax.substep(load, h);
            }
            *t += 1e-3;
            ax.end_plant_step(*t);
        }
    }

    #[test]
    fn starts_idle_with_firmware_defaults() {
        let ax = SimAxis::new(&quiet_cfg(), 0, 0.0);
        assert_eq!(ax.state(), AxisState::Idle);
        assert_eq!(ax.settings().vel_limit_turns_s, 2.0);
        assert_eq!(ax.settings().current_limit_a, 10.0);
        assert_eq!(ax.settings().control_mode, 3);
        assert_eq!(ax.settings().input_mode, 1);
        assert_eq!(ax.iq_a(), 0.0);
    }

    #[test]
    fn default_vel_limit_makes_a_one_turn_step_slow_and_set_limits_fast() {
        let cfg = quiet_cfg();
        let free = LoadLinearisation::default();
        // Time for the motor to come within 2 % of a 1-turn step.
        let time_to_settle = |limits: Option<(f32, f32)>| {
            let mut ax = SimAxis::new(&cfg, 0, 0.0);
            let mut t = 0.0;
            if let Some((v, i)) = limits {
                ax.handle(
                    &Message::SetLimits {
                        velocity_limit_turns_s: v,
                        current_limit_a: i,
                    },
                    t,
                );
            }
            ax.handle(&Message::SetAxisState { requested_state: 8 }, t);
            assert_eq!(ax.state(), AxisState::ClosedLoopControl);
            let target = ax.encoder_pos_turns() + 1.0;
            ax.handle(
                &Message::SetInputPos {
                    input_pos_turns: target as f32,
                    vel_ff_turns_s: 0.0,
                    torque_ff_nm: 0.0,
                },
                t,
            );
            while (ax.encoder_pos_turns() - target).abs() > 0.02 && t < 5.0 {
                run(&mut ax, &mut t, 1e-3, &free);
                ax.handle(
                    &Message::SetInputPos {
                        input_pos_turns: target as f32,
                        vel_ff_turns_s: 0.0,
                        torque_ff_nm: 0.0,
                    },
                    t,
                );
            }
            assert_eq!(
                ax.state(),
                AxisState::ClosedLoopControl,
                "{:?}",
                ax.active_errors()
            );
            t
        };
        let slow = time_to_settle(None);
        let fast = time_to_settle(Some((120.0, 10.0)));
        assert!(slow >= 0.5, "default limits: {slow} s");
        assert!(fast < 0.3, "after Set_Limits: {fast} s");
    }

    /// Arm with the fast limits hexd sends (120 turns/s, 10 A) and ask for a position far ahead.
    fn armed_chasing(cfg: &Config, turns_ahead: f64) -> (SimAxis, f64) {
        let mut ax = SimAxis::new(cfg, 0, 0.0);
        let t = 0.0;
        ax.handle(
            &Message::SetLimits {
                velocity_limit_turns_s: 120.0,
                current_limit_a: 10.0,
            },
            t,
        );
        ax.handle(&Message::SetAxisState { requested_state: 8 }, t);
        let target = ax.encoder_pos_turns() + turns_ahead;
        ax.handle(
            &Message::SetInputPos {
                input_pos_turns: target as f32,
                vel_ff_turns_s: 0.0,
                torque_ff_nm: 0.0,
            },
            t,
        );
        (ax, t)
    }

    #[test]
    fn a_free_leg_cannot_outrun_its_motor() {
        let cfg = quiet_cfg();
        let (mut ax, mut t) = armed_chasing(&cfg, 1000.0);
        run(&mut ax, &mut t, 0.2, &LoadLinearisation::default());
        assert_eq!(ax.state(), AxisState::ClosedLoopControl);
        // The cascade asks for 120 turns/s and the full 10 A, but the 24 V bus turns this motor at
        // most at V_max/Kt: the leg settles where the motor's torque, falling along its
        // speed–torque line, meets the viscous friction, just under the no-load rate.
        let no_load = hexd_core::model::motor::no_load_leg_rate_rad_s(&cfg.motor, 24.0);
        let v = ax.hip.velocity_rad_s;
        assert!(
            v <= no_load && v > 0.9 * no_load,
            "{v} rad/s, no-load {no_load}"
        );
        assert!((ax.torque_setpoint_nm / 0.0475 - 10.0).abs() < 1e-9);
        assert!(ax.iq_a() < 1.0, "{} A", ax.iq_a());
        // A setpoint at the limit with little current is not heat: not "at the limit".
        let before = ax.limited_time_s();
        run(&mut ax, &mut t, 0.1, &LoadLinearisation::default());
        assert_eq!(ax.limited_time_s(), before);
    }

    #[test]
    fn a_blocked_leg_takes_what_the_bus_drives_through_its_winding() {
        let cfg = quiet_cfg();
        let (mut ax, mut t) = armed_chasing(&cfg, 1.0);
        // A wall: a very stiff restoring load at the start angle.
        let wall = LoadLinearisation {
            torque_nm: 0.0,
            slope_nm_per_rad: -1.0e5,
            angle_rad: 0.0,
        };
        run(&mut ax, &mut t, 0.2, &wall);
        let stall = hexd_core::model::motor::stall_current_a(&cfg.motor, 24.0);
        assert!((stall - 19.2 / 3.38).abs() < 1e-9);
        let iq = ax.iq_a();
        assert!(
            iq <= stall + 1e-9 && iq > 0.99 * stall,
            "{iq} A, stall {stall} A"
        );
        assert!((ax.copper_loss_w() - iq * iq * 3.38).abs() < 1e-6);
        let before = ax.limited_time_s();
        run(&mut ax, &mut t, 0.1, &wall);
        assert!((ax.limited_time_s() - before - 0.1).abs() < 1e-6);
    }

    #[test]
    fn holds_a_load_with_the_integrator() {
        let cfg = quiet_cfg();
        let mut ax = SimAxis::new(&cfg, 0, 0.0);
        let mut t = 0.0;
        ax.handle(&Message::SetAxisState { requested_state: 8 }, t);
        let target = ax.encoder_pos_turns();
        // A constant 2 N·m load on the leg (e.g. gravity through a leg), no stiffness.
        let load = LoadLinearisation {
            torque_nm: 2.0,
            slope_nm_per_rad: 0.0,
            angle_rad: 0.0,
        };
        for _ in 0..30 {
            ax.handle(
                &Message::SetInputPos {
                    input_pos_turns: target as f32,
                    vel_ff_turns_s: 0.0,
                    torque_ff_nm: 0.0,
                },
                t,
            );
            run(&mut ax, &mut t, 0.1, &load);
        }
        // The motor cancels the load: τ_leg = −2 N·m, Iq = τ/(Kt·N), position error → 0.
        assert!(
            (ax.leg_torque_nm() + 2.0).abs() < 1e-3,
            "{}",
            ax.leg_torque_nm()
        );
        let iq = 2.0 / (0.0475 * 28.0);
        assert!((ax.iq_a().abs() - iq).abs() < 1e-3);
        assert!((ax.encoder_pos_turns() - target).abs() < 1e-3);
        // Copper loss equals Iq²R.
        assert!((ax.copper_loss_w() - ax.iq_a().powi(2) * 3.38).abs() < 1e-6);
    }

    #[test]
    fn watchdog_estop_clear_errors() {
        let cfg = quiet_cfg();
        let mut ax = SimAxis::new(&cfg, 1, 0.0);
        let mut t = 0.0;
        let free = LoadLinearisation::default();
        ax.handle(&Message::SetAxisState { requested_state: 8 }, t);
        run(&mut ax, &mut t, 0.45, &free);
        assert_eq!(ax.state(), AxisState::ClosedLoopControl);
        run(&mut ax, &mut t, 0.1, &free);
        assert_eq!(ax.state(), AxisState::Idle);
        assert_eq!(ax.active_errors(), axis_error::WATCHDOG_TIMER_EXPIRED);
        assert_eq!(ax.disarm_reason(), axis_error::WATCHDOG_TIMER_EXPIRED);
        // Arming with an active error is refused.
        ax.handle(&Message::SetAxisState { requested_state: 8 }, t);
        assert_eq!(ax.state(), AxisState::Idle);
        assert_eq!(ax.procedure_result(), procedure_result::DISARMED);
        ax.handle(&Message::ClearErrors { identify: 0 }, t);
        assert_eq!(ax.active_errors(), 0);
        ax.handle(&Message::SetAxisState { requested_state: 8 }, t);
        assert_eq!(ax.state(), AxisState::ClosedLoopControl);
        ax.handle(&Message::Estop, t);
        assert_eq!(ax.state(), AxisState::Idle);
        assert_eq!(ax.active_errors(), axis_error::ESTOP_REQUESTED);
        assert_eq!(ax.iq_a(), 0.0);
    }

    #[test]
    fn reboot_restores_saved_settings() {
        let cfg = quiet_cfg();
        let mut ax = SimAxis::new(&cfg, 0, 0.0);
        ax.handle(&Message::SetPosGain { pos_gain: 50.0 }, 0.0);
        ax.handle(&Message::Reboot { action: 0 }, 0.0);
        assert!(ax.is_rebooting());
        assert_eq!(ax.settings().pos_gain, 20.0);
        // Ignores commands while rebooting.
        assert_eq!(
            ax.handle(&Message::SetPosGain { pos_gain: 50.0 }, 0.1),
            Handled::Ignored
        );
        ax.end_plant_step(REBOOT_SILENCE_S);
        assert!(!ax.is_rebooting());
        ax.handle(&Message::SetPosGain { pos_gain: 50.0 }, 0.6);
        ax.handle(&Message::Reboot { action: 1 }, 0.6);
        ax.end_plant_step(1.2);
        assert_eq!(ax.settings().pos_gain, 50.0);
        ax.handle(&Message::Reboot { action: 2 }, 1.2);
        assert_eq!(ax.settings().pos_gain, 20.0);
    }

    #[test]
    fn bad_values_are_rejected() {
        let mut ax = SimAxis::new(&quiet_cfg(), 0, 0.0);
        let r = ax.handle(
            &Message::SetLimits {
                velocity_limit_turns_s: f32::NAN,
                current_limit_a: 5.0,
            },
            0.0,
        );
        assert_eq!(r, Handled::Rejected);
        assert_eq!(ax.settings().vel_limit_turns_s, 2.0);
        let r = ax.handle(
            &Message::SetControllerMode {
                control_mode: 9,
                input_mode: 1,
            },
            0.0,
        );
        assert_eq!(r, Handled::Rejected);
        // A valid but unsimulated input mode: accepted, but arming fails with BAD_CONFIG.
        ax.handle(
            &Message::SetControllerMode {
                control_mode: 3,
                input_mode: 5,
            },
            0.0,
        );
        ax.handle(&Message::SetAxisState { requested_state: 8 }, 0.0);
        assert_eq!(ax.state(), AxisState::Idle);
        assert_eq!(ax.active_errors(), axis_error::BAD_CONFIG);
    }

    #[test]
    fn over_temperature_disarms() {
        let mut ax = SimAxis::new(&quiet_cfg(), 0, 0.0);
        ax.handle(&Message::SetAxisState { requested_state: 8 }, 0.0);
        ax.heat_winding(101.0);
        ax.end_plant_step(0.001);
        assert_eq!(ax.state(), AxisState::Idle);
        assert_ne!(ax.active_errors() & axis_error::MOTOR_OVER_TEMP, 0);
    }

    #[test]
    fn homing_error_is_hidden_in_the_encoder() {
        let mut cfg = quiet_cfg();
        cfg.sim.homing_error_deg = 1.5;
        let ax = SimAxis::new(&cfg, 3, 0.0);
        let e = ax.homing_error_rad();
        assert!(e != 0.0 && e.abs() < 6.0 * 1.5f64.to_radians());
        // Leg 3 has direction −1: reported = −(θ + e)·N/2π.
        let expect = -(0.0 + e) * 28.0 / TAU;
        assert!((ax.encoder_pos_turns() - expect).abs() < 1e-12);
        // Same seed, same draw; another leg, another draw.
        assert_eq!(SimAxis::new(&cfg, 3, 0.0).homing_error_rad(), e);
        assert_ne!(SimAxis::new(&cfg, 2, 0.0).homing_error_rad(), e);
    }

    #[test]
    fn set_absolute_position_re_zeroes_the_encoder() {
        let mut cfg = quiet_cfg();
        cfg.sim.homing_error_deg = 1.5;
        // Leg 3 (direction −1) truly at 0.3 rad.
        let mut ax = SimAxis::new(&cfg, 3, 0.3);
        assert!(ax.homing_error_rad() != 0.0);
        // Calibrated at its true angle: the error is gone.
        let turns = -0.3 * 28.0 / TAU;
        assert_eq!(
            ax.handle(
                &Message::SetAbsolutePosition {
                    position_turns: turns as f32
                },
                0.0
            ),
            Handled::Ok
        );
        assert!(
            ax.homing_error_rad().abs() < 1e-6,
            "{}",
            ax.homing_error_rad()
        );
        assert!((ax.encoder_pos_turns() - turns).abs() < 1e-6);
        // Calibrated at a wrong angle (0 instead of 0.3): the encoder now lies by 0.3 rad.
        ax.handle(
            &Message::SetAbsolutePosition {
                position_turns: 0.0,
            },
            0.0,
        );
        assert!((ax.homing_error_rad() + 0.3).abs() < 1e-6);
        assert_eq!(
            ax.handle(
                &Message::SetAbsolutePosition {
                    position_turns: f32::NAN
                },
                0.0
            ),
            Handled::Rejected
        );
    }
}
