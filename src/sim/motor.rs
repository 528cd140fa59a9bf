//! Hip motor models, pure: the reflected mechanics of one hip (rotor through the gearbox plus the
//! leg), the copper loss and electrical power of the motor, and its two-node thermal model.
//!
//! Units are SI at the *leg* (output) side unless a name says `motor`.

use crate::config::{MotorConfig, RobotConfig};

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

/// Two-node (winding, housing) thermal model of a motor, as Maxon datasheets give it:
///
/// C_w dT_w/dt = P − (T_w − T_h)/R_wh,
/// C_h dT_h/dt = (T_w − T_h)/R_wh − (T_h − T_amb)/R_ha,
///
/// with C = τ/R from the datasheet time constants (τ_w = R_wh·C_w, τ_h = R_ha·C_h). Integrated
/// with Heun's method (second order), so a 1 ms plant step is accurate to ~1e-9 relative against
/// time constants of tens of seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalModel {
    pub r_wh_k_per_w: f64,
    pub r_ha_k_per_w: f64,
    pub c_w_j_per_k: f64,
    pub c_h_j_per_k: f64,
    pub ambient_c: f64,
    pub winding_c: f64,
    pub housing_c: f64,
}

impl ThermalModel {
    /// Start at ambient temperature.
    pub fn new(motor: &MotorConfig) -> ThermalModel {
        ThermalModel {
            r_wh_k_per_w: motor.winding_to_housing_k_per_w,
            r_ha_k_per_w: motor.housing_to_ambient_k_per_w,
            c_w_j_per_k: motor.winding_time_constant_s / motor.winding_to_housing_k_per_w,
            c_h_j_per_k: motor.housing_time_constant_s / motor.housing_to_ambient_k_per_w,
            ambient_c: motor.ambient_temp_c,
            winding_c: motor.ambient_temp_c,
            housing_c: motor.ambient_temp_c,
        }
    }

    fn derivative(&self, tw: f64, th: f64, power_w: f64) -> (f64, f64) {
        let q_wh = (tw - th) / self.r_wh_k_per_w;
        let q_ha = (th - self.ambient_c) / self.r_ha_k_per_w;
        (
            (power_w - q_wh) / self.c_w_j_per_k,
            (q_wh - q_ha) / self.c_h_j_per_k,
        )
    }

    /// Advance by `dt_s` with winding heat input `power_w` (the copper loss) held constant.
    pub fn step(&mut self, power_w: f64, dt_s: f64) {
        let (tw, th) = (self.winding_c, self.housing_c);
        let (a1, b1) = self.derivative(tw, th, power_w);
        let (a2, b2) = self.derivative(tw + dt_s * a1, th + dt_s * b1, power_w);
        self.winding_c = tw + 0.5 * dt_s * (a1 + a2);
        self.housing_c = th + 0.5 * dt_s * (b1 + b2);
    }

    /// Steady-state winding temperature for a constant loss, °C: T_amb + P·(R_wh + R_ha).
    pub fn steady_winding_c(&self, power_w: f64) -> f64 {
        self.ambient_c + power_w * (self.r_wh_k_per_w + self.r_ha_k_per_w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Analytic step response of the two-node model from ambient, by eigen-decomposition of the
    /// 2×2 system x' = A x + b P (x = temperatures above ambient).
    fn analytic(m: &ThermalModel, p: f64, t: f64) -> (f64, f64) {
        let a11 = -1.0 / (m.r_wh_k_per_w * m.c_w_j_per_k);
        let a12 = 1.0 / (m.r_wh_k_per_w * m.c_w_j_per_k);
        let a21 = 1.0 / (m.r_wh_k_per_w * m.c_h_j_per_k);
        let a22 = -(1.0 / m.r_wh_k_per_w + 1.0 / m.r_ha_k_per_w) / m.c_h_j_per_k;
        let tr = a11 + a22;
        let det = a11 * a22 - a12 * a21;
        let disc = (tr * tr - 4.0 * det).sqrt();
        let (l1, l2) = ((tr + disc) / 2.0, (tr - disc) / 2.0);
        // Eigenvectors v_i = [a12, λ_i − a11].
        let (v1, v2) = ([a12, l1 - a11], [a12, l2 - a11]);
        // Steady state.
        let xs = [p * (m.r_wh_k_per_w + m.r_ha_k_per_w), p * m.r_ha_k_per_w];
        // x(0) − xs = c1 v1 + c2 v2 with x(0) = 0.
        let d = [-xs[0], -xs[1]];
        let den = v1[0] * v2[1] - v2[0] * v1[1];
        let c1 = (d[0] * v2[1] - v2[0] * d[1]) / den;
        let c2 = (v1[0] * d[1] - d[0] * v1[1]) / den;
        let e1 = (l1 * t).exp();
        let e2 = (l2 * t).exp();
        (
            xs[0] + c1 * v1[0] * e1 + c2 * v2[0] * e2,
            xs[1] + c1 * v1[1] * e1 + c2 * v2[1] * e2,
        )
    }

    #[test]
    fn thermal_matches_analytic_step_response() {
        let cfg = MotorConfig::default();
        let mut m = ThermalModel::new(&cfg);
        let p = 12.0;
        let dt = 1e-3;
        let mut t = 0.0;
        let mut worst: f64 = 0.0;
        for k in 1..=600_000 {
            m.step(p, dt);
            t = k as f64 * dt;
            if k % 5000 == 0 {
                let (aw, ah) = analytic(&m, p, t);
                let rw = ((m.winding_c - cfg.ambient_temp_c) - aw).abs() / aw;
                let rh = ((m.housing_c - cfg.ambient_temp_c) - ah).abs() / ah;
                worst = worst.max(rw).max(rh);
            }
        }
        assert!(worst < 1e-3, "worst relative error {worst}");
        // After 600 s (~3 housing time constants) the winding is well on its way to steady state.
        let ss = m.steady_winding_c(p);
        assert!((ss - (25.0 + 12.0 * 8.75)).abs() < 1e-9);
        let (aw, _) = analytic(&m, p, t);
        assert!(aw > 0.8 * (ss - 25.0) && aw < ss - 25.0, "{aw}");
    }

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
