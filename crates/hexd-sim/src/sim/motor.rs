//! Hip motor models, pure: the reflected mechanics of one hip (rotor through the gearbox plus the
//! leg), the copper loss and electrical power of the motor, and its two-node thermal model.
//!
//! Units are SI at the *leg* (output) side unless a name says `motor`.

use hexd_core::config::{MotorConfig, RobotConfig};
use hexd_core::model::motor::current_range_a;

/// One hip's mechanics at the leg: J θ̈ = τ_motor + τ_load(θ) − b θ̇.
///
/// J = rotor_inertia·N² + leg_inertia (the rotor spins N times faster, so its inertia is seen
/// N² larger at the leg: with a 28:1 gearbox the rotor dominates). The load torque comes from the
/// quasi-static plant, which is solved only once per plant step; between plant steps it is
/// linearised as τ_load(θ) ≈ τ₀ + s·(θ − θ₀) with the plant's slope s = dτ_load/dθ (negative,
/// −k, for a leg pinned to the ground). The stiff terms (viscous damping and the restoring part of
/// the load slope) are integrated implicitly, so a leg pressed into the
/// ground (k of a few hundred N·m/rad) stays stable at any sub-step; the motor torque is explicit
/// because the firmware's controller is itself a discrete-time loop.
#[derive(Debug, Clone, PartialEq)]
pub struct HipDynamics {
    /// Reflected inertia at the leg, kg·m².
    pub inertia_kg_m2: f64,
    /// Viscous damping at the leg, N·m·s/rad.
    pub damping_nm_s_per_rad: f64,
    /// True leg angle θ, rad.
    pub angle_rad: f64,
    /// True leg velocity θ̇, rad/s.
    pub velocity_rad_s: f64,
}

/// The load a hip sees during one plant step, linearised about the angle the plant was solved at.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoadLinearisation {
    /// Ground → leg torque at `angle_rad`, +θ direction, N·m.
    pub torque_nm: f64,
    /// Slope dτ_load/dθ at `angle_rad` holding the body fixed, N·m/rad (the plant's
    /// `hip_load_stiffness_nm_per_rad`): τ_load(θ) ≈ torque_nm + slope·(θ − angle_rad). Negative
    /// (restoring) slopes are integrated implicitly, positive (destabilising) ones explicitly.
    pub slope_nm_per_rad: f64,
    /// Angle the plant was solved at, rad.
    pub angle_rad: f64,
}

impl HipDynamics {
    pub fn new(robot: &RobotConfig, motor: &MotorConfig, angle_rad: f64) -> HipDynamics {
        HipDynamics {
            inertia_kg_m2: motor.rotor_inertia_kg_m2 * motor.gear_ratio * motor.gear_ratio
                + robot.leg_inertia_kg_m2,
            damping_nm_s_per_rad: motor.viscous_damping_nm_s_per_rad,
            angle_rad,
            velocity_rad_s: 0.0,
        }
    }

    /// Advance by `h_s` with the motor torque at the leg held constant (semi-implicit Euler:
    /// damping and load stiffness implicit, position from the new velocity).
    pub fn substep(&mut self, motor_torque_nm: f64, load: &LoadLinearisation, h_s: f64) {
        // Restoring stiffness k = −slope ≥ 0 goes implicit.
        let k_impl = (-load.slope_nm_per_rad).max(0.0);
        let load_now = load.torque_nm + load.slope_nm_per_rad * (self.angle_rad - load.angle_rad);
        let j = self.inertia_kg_m2;
        let num = self.velocity_rad_s + h_s / j * (motor_torque_nm + load_now);
        let den = 1.0 + h_s * self.damping_nm_s_per_rad / j + h_s * h_s * k_impl / j;
        self.velocity_rad_s = num / den;
        self.angle_rad += h_s * self.velocity_rad_s;
    }
}

/// Electrical side of one motor (the paper's static cost model).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorElectrical {
    /// Kt at the motor shaft, N·m/A.
    pub torque_constant_nm_per_a: f64,
    /// Phase resistance, Ω.
    pub phase_resistance_ohm: f64,
    /// Gear ratio N.
    pub gear_ratio: f64,
}

/// Constant electronics overhead of one drive (gate driver, MCU, CAN transceiver), W, drawn even
/// when IDLE. Kept separate from the motor's copper loss and mechanical power on purpose: the
/// paper's costs exclude such hotel load, so telemetry can subtract it. 0.5 W is the order of an
/// ODrive S1's idle draw at 24 V (about 20 mA), not a measured value.
pub const DRIVE_OVERHEAD_W: f64 = 0.5;

impl MotorElectrical {
    pub fn new(motor: &MotorConfig) -> MotorElectrical {
        MotorElectrical {
            torque_constant_nm_per_a: motor.torque_constant_nm_per_a,
            phase_resistance_ohm: motor.phase_resistance_ohm,
            gear_ratio: motor.gear_ratio,
        }
    }

    /// Copper loss Iq²·R, W (ARCHITECTURE.md §4: no three-phase factor).
    pub fn copper_loss_w(&self, iq_a: f64) -> f64 {
        iq_a * iq_a * self.phase_resistance_ohm
    }

    /// Motor shaft torque Kt·Iq, N·m.
    pub fn motor_torque_nm(&self, iq_a: f64) -> f64 {
        self.torque_constant_nm_per_a * iq_a
    }

    /// The current the winding really carries when the drive asks for `iq_a` while the motor
    /// turns at `motor_velocity_rad_s`, A: within what the bus voltage can drive against the
    /// back-EMF ([`hexd_core::model::motor::current_range_a`]). At the no-load speed the torque in
    /// the direction of motion is gone, and at stall the current is at most V_max/R (5.7 A for
    /// the defaults, below a 10 A limit): an ideal current loop without this bound would let a
    /// leg swing faster than its motor can turn.
    pub fn voltage_limited_iq_a(
        &self,
        iq_a: f64,
        motor_velocity_rad_s: f64,
        bus_voltage_v: f64,
    ) -> f64 {
        let (lo, hi) = current_range_a(
            self.torque_constant_nm_per_a,
            self.phase_resistance_ohm,
            motor_velocity_rad_s,
            bus_voltage_v,
        );
        iq_a.clamp(lo, hi)
    }

    /// Electrical power the drive takes from the bus for this motor, W: copper loss plus
    /// mechanical power τ·ω (negative when the load drives the motor: regeneration). The gearbox
    /// is lossless here, so τ·ω is the same at the motor and at the leg. Excludes
    /// [`DRIVE_OVERHEAD_W`].
    pub fn electrical_power_w(
        &self,
        iq_a: f64,
        leg_torque_nm: f64,
        leg_velocity_rad_s: f64,
    ) -> f64 {
        self.copper_loss_w(iq_a) + leg_torque_nm * leg_velocity_rad_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copper_loss_is_iq_squared_r() {
        let e = MotorElectrical::new(&MotorConfig::default());
        assert!((e.copper_loss_w(2.0) - 4.0 * 3.38).abs() < 1e-12);
        assert!((e.copper_loss_w(-2.0) - 4.0 * 3.38).abs() < 1e-12);
        // Regeneration: load driving the motor backwards against its torque.
        assert!(e.electrical_power_w(1.0, 1.33, -10.0) < 0.0);
    }

    #[test]
    fn hip_is_stable_against_a_stiff_load() {
        let mut h = HipDynamics::new(&RobotConfig::default(), &MotorConfig::default(), 0.0);
        // A very stiff load (5000 N·m/rad, far stiffer than a leg) at a coarse sub-step.
        let load = LoadLinearisation {
            torque_nm: 10.0,
            slope_nm_per_rad: -5000.0,
            angle_rad: 0.0,
        };
        for _ in 0..20_000 {
            h.substep(0.0, &load, 1e-3);
        }
        // Settles at τ₀/k.
        assert!(
            (h.angle_rad - 10.0 / 5000.0).abs() < 1e-6,
            "{}",
            h.angle_rad
        );
        assert!(h.velocity_rad_s.abs() < 1e-6);
    }

    #[test]
    fn reflected_inertia_uses_gear_ratio_squared() {
        let m = MotorConfig::default();
        let r = RobotConfig::default();
        let h = HipDynamics::new(&r, &m, 0.0);
        let j = m.rotor_inertia_kg_m2 * 28.0 * 28.0 + r.leg_inertia_kg_m2;
        assert!((h.inertia_kg_m2 - j).abs() < 1e-15);
    }
}
