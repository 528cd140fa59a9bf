//! A simulated axis each plant step: the firmware's position → velocity → torque cascade with
//! its limits and anti-windup (module doc), the hip's mechanics under it, and the end-of-step
//! powers, heat, over-temperature and watchdog.

use super::*;

impl SimAxis {
    /// Effective current limit with the thermistor derating, A.
    pub(super) fn effective_current_limit_a(&self) -> f64 {
        hexd_core::model::motor::firmware_derated_limit_a(
            self.settings.current_limit_a,
            self.thermal.winding_c,
            self.max_temp_c,
        )
    }

    /// One cascade sub-step of `h_s` with the axis's OWN hip mechanics ([`HipDynamics`], the
    /// quasi-static plant's coupling): [`Self::control`], then the hip integrates under `load`,
    /// then [`Self::track`] books the step.
    pub fn substep(&mut self, load: &LoadLinearisation, h_s: f64) {
        let leg_torque = self.control(h_s);
        self.hip.substep(leg_torque, load, h_s);
        let (angle, vel) = (self.hip.angle_rad, self.hip.velocity_rad_s);
        self.track(angle, vel, h_s);
    }

    /// The firmware's part of one control sub-step of `h_s`: run the cascade (when armed) on the
    /// encoder reading of the current true leg angle and velocity, and return the motor torque on
    /// the leg for the coming `h_s`, +θ direction, N·m (Kt·Iq·N, signed by the mounting
    /// direction; 0 when IDLE). External mechanics (the dynamic plant) apply this torque for
    /// `h_s`, then hand the new true state back with [`Self::track`].
    pub fn control(&mut self, h_s: f64) -> f64 {
        if self.state == AxisState::ClosedLoopControl {
            self.cascade(h_s);
        }
        self.leg_torque_nm()
    }

    /// The mechanics advanced by `h_s` under the torque [`Self::control`] returned: take the new
    /// true leg angle and velocity (what the encoder reads next) and book the step's copper and
    /// mechanical energy (τ·θ̇ with the new velocity, as the semi-implicit integration does).
    pub fn track(&mut self, angle_rad: f64, velocity_rad_s: f64, h_s: f64) {
        self.hip.angle_rad = angle_rad;
        self.hip.velocity_rad_s = velocity_rad_s;
        let leg_torque = self.leg_torque_nm();
        let copper = self.electrical.copper_loss_w(self.iq_a);
        self.step_copper_j += copper * h_s;
        self.step_mech_j += leg_torque * velocity_rad_s * h_s;
        self.step_time_s += h_s;
    }

    fn cascade(&mut self, h_s: f64) {
        let mut s = self.settings;
        // A drive whose real gain is not the configured one (`sim.plant_variation`).
        s.pos_gain *= self.gain_factor;
        s.vel_gain *= self.gain_factor;
        s.vel_integrator_gain *= self.gain_factor;
        let Some(cm) = ControlMode::from_u32(s.control_mode) else {
            self.disarm_with(axis_error::BAD_CONFIG);
            return;
        };
        match InputMode::from_u32(s.input_mode) {
            Some(InputMode::Passthrough) => {
                self.pos_setpoint_turns = self.input_pos_turns;
                self.vel_setpoint_turns_s = self.input_vel_turns_s;
                self.torque_ff_nm = self.input_torque_nm;
            }
            Some(InputMode::Inactive) => {}
            _ => {
                self.disarm_with(axis_error::BAD_CONFIG);
                return;
            }
        }
        let pos = self.encoder_pos_turns();
        let vel = self.encoder_vel_turns_s();
        let pos_mode = matches!(cm, ControlMode::Position);
        let vel_mode = matches!(cm, ControlMode::Position | ControlMode::Velocity);

        let mut vel_des = self.vel_setpoint_turns_s;
        if pos_mode {
            vel_des += s.pos_gain * (self.pos_setpoint_turns - pos);
        }
        let vlim = s.vel_limit_turns_s;
        vel_des = vel_des.clamp(-vlim, vlim);
        if s.enable_overspeed_error && vel.abs() > s.vel_limit_tolerance * vlim {
            self.disarm_with(axis_error::VELOCITY_LIMIT_VIOLATION);
            return;
        }
        let mut torque = self.torque_ff_nm;
        let mut v_err = 0.0;
        if vel_mode {
            v_err = vel_des - vel;
            torque += s.vel_gain * v_err + self.integrator_nm;
        } else if s.enable_torque_mode_vel_limit {
            torque = torque.clamp((-vlim - vel) * s.vel_gain, (vlim - vel) * s.vel_gain);
        }
        let kt = self.electrical.torque_constant_nm_per_a;
        let t_lim = kt * self.effective_current_limit_a();
        let limited = torque.abs() > t_lim;
        torque = torque.clamp(-t_lim, t_lim);
        if !vel_mode {
            self.integrator_nm = 0.0;
        } else if limited {
            self.integrator_nm *= INTEGRATOR_DECAY_PER_CYCLE.powf(h_s * FIRMWARE_LOOP_HZ);
        } else {
            self.integrator_nm += s.vel_integrator_gain * h_s * v_err;
        }
        self.torque_setpoint_nm = torque;
        // The firmware's setpoint is within its current limit; what the winding carries is also
        // within what the bus voltage can drive against the back-EMF (the integrator above does
        // not see this saturation, as on the drive: its current loop saturates, not the cascade).
        let motor_rad_s = self.direction * self.hip.velocity_rad_s * self.gear_ratio;
        self.iq_a =
            self.electrical
                .voltage_limited_iq_a(torque / kt, motor_rad_s, self.bus_voltage_v);
        if self.iq_a.abs() >= AT_LIMIT_FRACTION * self.most_current_a() {
            self.limited_time_s += h_s;
        }
    }

    /// The most current the winding can carry when the leg does not move, A: the (derated)
    /// current limit, or what the bus voltage drives through the stalled winding (V_max/R),
    /// whichever is lower. A leg held there heats at its highest rate while it makes no way.
    pub fn most_current_a(&self) -> f64 {
        self.effective_current_limit_a()
            .min(hexd_core::model::motor::stall_current_a_of(
                self.electrical.phase_resistance_ohm,
                self.bus_voltage_v,
            ))
    }

    /// End of a plant step at time `now_s` (after the sub-steps): average the powers, update the
    /// thermal model, check over-temperature, the watchdog and a finished reboot.
    pub fn end_plant_step(&mut self, now_s: f64) {
        let dt = self.step_time_s;
        if dt > 0.0 {
            self.copper_loss_w = self.step_copper_j / dt;
            self.electrical_w = (self.step_copper_j + self.step_mech_j) / dt;
            self.copper_energy_j += self.step_copper_j;
            self.electrical_energy_j += self.step_copper_j + self.step_mech_j;
            self.thermal.step(self.copper_loss_w, dt);
        }
        self.step_copper_j = 0.0;
        self.step_mech_j = 0.0;
        self.step_time_s = 0.0;
        if self.thermal.winding_c >= self.max_temp_c
            && self.active_errors & axis_error::MOTOR_OVER_TEMP == 0
        {
            self.disarm_with(axis_error::MOTOR_OVER_TEMP);
        }
        if self.state == AxisState::ClosedLoopControl
            && self.watchdog_timeout_s > 0.0
            && now_s - self.last_input_s > self.watchdog_timeout_s
        {
            self.disarm_with(axis_error::WATCHDOG_TIMER_EXPIRED);
        }
        if let Some(until) = self.reboot_until_s
            && now_s >= until
        {
            self.reboot_until_s = None;
        }
    }
}
