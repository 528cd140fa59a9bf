//! The cyclic feedback messages of a simulated axis (heartbeat, errors, encoder estimates, Iq,
//! torques, temperatures, bus voltage and current), with the measurement noise a host sees.

use super::*;

impl SimAxis {
    pub fn heartbeat(&self) -> Message {
        Message::Heartbeat {
            axis_error: self.active_errors,
            axis_state: self.state.as_u32() as u8,
            procedure_result: self.procedure_result,
            trajectory_done: true,
        }
    }

    pub fn error_message(&self) -> Message {
        Message::GetError {
            active_errors: self.active_errors,
            disarm_reason: self.disarm_reason,
        }
    }

    /// Encoder estimates with measurement noise (draws from this axis's RNG).
    pub fn encoder_estimates(&mut self) -> Message {
        let n = if self.encoder_noise_turns > 0.0 {
            self.encoder_noise_turns * gaussian(&mut self.rng)
        } else {
            0.0
        };
        Message::EncoderEstimates {
            pos_turns: (self.encoder_pos_turns() + n) as f32,
            vel_turns_s: self.encoder_vel_turns_s() as f32,
        }
    }

    /// Measured Iq: true Iq + Gaussian noise + injected bias/spike.
    fn measured_iq_a(&mut self, now_s: f64) -> f64 {
        let mut iq = self.iq_a + self.iq_disturbance.bias_a;
        if now_s < self.iq_disturbance.spike_until_s {
            iq += self.iq_disturbance.spike_a;
        }
        if self.iq_noise_a > 0.0 {
            iq += self.iq_noise_a * gaussian(&mut self.rng);
        }
        iq
    }

    /// Get_Iq: one new measured-Iq sample (draws from this axis's RNG).
    pub fn iq(&mut self, now_s: f64) -> Message {
        let measured = self.measured_iq_a(now_s);
        self.last_measured_iq_a = measured;
        let kt = self.electrical.torque_constant_nm_per_a;
        Message::Iq {
            setpoint_a: (self.torque_setpoint_nm / kt) as f32,
            measured_a: measured as f32,
        }
    }

    /// Get_Torques: the torque setpoint and the estimate from the last Get_Iq sample (the
    /// firmware reports the same estimate in both, Kt·Iq), so it draws no new noise.
    pub fn torques(&self) -> Message {
        let kt = self.electrical.torque_constant_nm_per_a;
        Message::Torques {
            target_nm: self.torque_setpoint_nm as f32,
            estimate_nm: (kt * self.last_measured_iq_a) as f32,
        }
    }

    pub fn temperature(&self) -> Message {
        Message::Temperature {
            fet_c: self.fet_temp_c() as f32,
            motor_c: self.thermal.winding_c as f32,
        }
    }

    pub fn bus_voltage_current(&self) -> Message {
        Message::BusVoltageCurrent {
            voltage_v: self.bus_voltage_v as f32,
            current_a: self.bus_current_a() as f32,
        }
    }
}
