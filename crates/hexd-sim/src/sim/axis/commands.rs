//! The CANSimple commands a simulated axis handles (the firmware's checks on each: a value out
//! of range or not finite is rejected, a frame that is no command ignored).

use super::*;

impl SimAxis {
    /// Handle one command addressed to this axis at time `now_s`.
    pub fn handle(&mut self, msg: &Message, now_s: f64) -> Handled {
        if self.reboot_until_s.is_some() {
            return Handled::Ignored;
        }
        match *msg {
            Message::Estop => {
                self.disarm_with(axis_error::ESTOP_REQUESTED);
            }
            Message::SetAxisState { requested_state } => {
                match AxisState::from_u32(requested_state) {
                    Some(AxisState::Idle) => {
                        self.go_idle();
                        self.procedure_result = procedure_result::SUCCESS;
                    }
                    Some(AxisState::ClosedLoopControl) => self.arm(now_s),
                    _ => {
                        self.procedure_result = procedure_result::CANCELLED;
                        return Handled::Ignored;
                    }
                }
            }
            Message::SetInputPos { .. }
            | Message::SetInputVel { .. }
            | Message::SetInputTorque { .. } => return self.set_input(msg, now_s),
            Message::SetControllerMode { .. }
            | Message::SetLimits { .. }
            | Message::SetPosGain { .. }
            | Message::SetVelGains { .. } => return self.configure(msg),
            Message::SetAbsolutePosition { position_turns } => {
                if !position_turns.is_finite() {
                    return Handled::Rejected;
                }
                // The encoder now reads `position_turns` where the leg really is: the hidden
                // zero error becomes whatever makes that true (zero if the legs really are
                // in the pose the operator calibrated at).
                let reads_rad = position_turns as f64 * TAU / (self.direction * self.gear_ratio);
                self.homing_error_rad = reads_rad - self.hip.angle_rad;
            }
            Message::ClearErrors { .. } => {
                self.active_errors = 0;
                self.disarm_reason = 0;
                self.procedure_result = procedure_result::SUCCESS;
            }
            Message::Reboot { action } => match action {
                // 0 reboot; 1 save configuration (the 0.6 firmware reboots after saving);
                // 2 erase configuration (back to firmware defaults, then reboot).
                0..=2 => {
                    if action == 1 {
                        self.saved = self.settings;
                    } else if action == 2 {
                        self.saved = AxisSettings::firmware_defaults();
                    }
                    self.reset_to_saved();
                    self.reboot_until_s = Some(now_s + REBOOT_SILENCE_S);
                }
                // 3 = enter DFU: not simulated.
                _ => return Handled::Ignored,
            },
            // Feedback frames (another node's, or our own kind) are not commands.
            _ => return Handled::Ignored,
        }
        Handled::Ok
    }

    /// Set_Input_Pos, Set_Input_Vel, Set_Input_Torque: the new input (finite values only), which
    /// also feeds the watchdog.
    fn set_input(&mut self, msg: &Message, now_s: f64) -> Handled {
        let finite = |x: f32| x.is_finite();
        match *msg {
            Message::SetInputPos {
                input_pos_turns,
                vel_ff_turns_s,
                torque_ff_nm,
            } => {
                if !(finite(input_pos_turns) && finite(vel_ff_turns_s) && finite(torque_ff_nm)) {
                    return Handled::Rejected;
                }
                self.input_pos_turns = input_pos_turns as f64;
                self.input_vel_turns_s = vel_ff_turns_s as f64;
                self.input_torque_nm = torque_ff_nm as f64;
                self.last_input_s = now_s;
            }
            Message::SetInputVel {
                input_vel_turns_s,
                torque_ff_nm,
            } => {
                if !(finite(input_vel_turns_s) && finite(torque_ff_nm)) {
                    return Handled::Rejected;
                }
                self.input_vel_turns_s = input_vel_turns_s as f64;
                self.input_torque_nm = torque_ff_nm as f64;
                self.last_input_s = now_s;
            }
            Message::SetInputTorque { input_torque_nm } => {
                if !finite(input_torque_nm) {
                    return Handled::Rejected;
                }
                self.input_torque_nm = input_torque_nm as f64;
                self.last_input_s = now_s;
            }
            _ => return Handled::Ignored,
        }
        Handled::Ok
    }

    /// Set_Controller_Mode, Set_Limits, Set_Pos_Gain, Set_Vel_Gains: the new settings (known
    /// modes, finite and non-negative values only). An armed axis whose new mode is not
    /// simulated disarms with BAD_CONFIG (module doc).
    fn configure(&mut self, msg: &Message) -> Handled {
        let finite = |x: f32| x.is_finite();
        match *msg {
            Message::SetControllerMode {
                control_mode,
                input_mode,
            } => {
                if ControlMode::from_u32(control_mode).is_none()
                    || InputMode::from_u32(input_mode).is_none()
                {
                    return Handled::Rejected;
                }
                self.settings.control_mode = control_mode;
                self.settings.input_mode = input_mode;
                if self.state == AxisState::ClosedLoopControl && !self.settings.supported() {
                    self.disarm_with(axis_error::BAD_CONFIG);
                }
            }
            Message::SetLimits {
                velocity_limit_turns_s,
                current_limit_a,
            } => {
                if !(finite(velocity_limit_turns_s)
                    && finite(current_limit_a)
                    && velocity_limit_turns_s >= 0.0
                    && current_limit_a >= 0.0)
                {
                    return Handled::Rejected;
                }
                self.settings.vel_limit_turns_s = velocity_limit_turns_s as f64;
                self.settings.current_limit_a = current_limit_a as f64;
            }
            Message::SetPosGain { pos_gain } => {
                if !finite(pos_gain) || pos_gain < 0.0 {
                    return Handled::Rejected;
                }
                self.settings.pos_gain = pos_gain as f64;
            }
            Message::SetVelGains {
                vel_gain,
                vel_integrator_gain,
            } => {
                if !(finite(vel_gain)
                    && finite(vel_integrator_gain)
                    && vel_gain >= 0.0
                    && vel_integrator_gain >= 0.0)
                {
                    return Handled::Rejected;
                }
                self.settings.vel_gain = vel_gain as f64;
                self.settings.vel_integrator_gain = vel_integrator_gain as f64;
            }
            _ => return Handled::Ignored,
        }
        Handled::Ok
    }
}
