//! The hip motor's electrical envelope, pure: what a drive on a given bus voltage can push through
//! the winding. The simulator's motor obeys it (`hexd_sim::sim`), and the walk's stall detection
//! uses it to know what "at its limit" means for a blocked leg.

use crate::config::MotorConfig;

/// Largest terminal voltage the drive applies, as a fraction of the bus voltage. The ODrive's
/// field-oriented controller limits its modulation to 80 % of the linear space-vector range
/// (`0.8·√3/2` of the bus in its dq frame), a line-to-line peak of 0.8·V_bus: the voltage that
/// drives current through the winding against the back-EMF.
pub const MAX_MODULATION: f64 = 0.8;

/// Largest voltage across the winding, V.
pub fn max_winding_voltage_v(bus_voltage_v: f64) -> f64 {
    if bus_voltage_v.is_finite() {
        MAX_MODULATION * bus_voltage_v.max(0.0)
    } else {
        0.0
    }
}

/// The current range the winding can carry while the motor turns at `motor_velocity_rad_s`, A:
/// [(−V_max − Kt·ω)/R, (V_max − Kt·ω)/R]. Kt in N·m/A equals the back-EMF constant in V·s/rad,
/// so this is the motor's speed–torque line: the torque available in the direction of motion
/// falls to zero at the no-load speed V_max/Kt.
pub fn current_range_a(
    torque_constant_nm_per_a: f64,
    phase_resistance_ohm: f64,
    motor_velocity_rad_s: f64,
    bus_voltage_v: f64,
) -> (f64, f64) {
    let v_max = max_winding_voltage_v(bus_voltage_v);
    let emf_v = torque_constant_nm_per_a * motor_velocity_rad_s;
    let r = phase_resistance_ohm;
    ((-v_max - emf_v) / r, (v_max - emf_v) / r)
}

/// The most current a stalled motor takes, A: V_max/R (5.7 A for the defaults at 24 V, below a
/// 10 A current limit).
pub fn stall_current_a(motor: &MotorConfig, bus_voltage_v: f64) -> f64 {
    stall_current_a_of(motor.phase_resistance_ohm, bus_voltage_v)
}

/// [`stall_current_a`] for a winding of `phase_resistance_ohm`, A.
pub fn stall_current_a_of(phase_resistance_ohm: f64, bus_voltage_v: f64) -> f64 {
    max_winding_voltage_v(bus_voltage_v) / phase_resistance_ohm
}

/// The no-load speed at the leg, rad/s: V_max/(Kt·N) (14.4 rad/s for the defaults at 24 V). A
/// leg cannot be swung faster than this, whatever the current limit.
pub fn no_load_leg_rate_rad_s(motor: &MotorConfig, bus_voltage_v: f64) -> f64 {
    max_winding_voltage_v(bus_voltage_v) / (motor.torque_constant_nm_per_a * motor.gear_ratio)
}

/// The span below T_max over which a drive's firmware derates its current limit on its motor
/// thermistor (ODrive's `motor_thermistor` lower/upper limits), K: full limit up to
/// T_max − span, then linearly down to 0 at T_max.
pub const FIRMWARE_DERATE_SPAN_K: f64 = 20.0;

/// What a drive's firmware lets a winding at `winding_c` carry of `limit_a`, A.
pub fn firmware_derated_limit_a(limit_a: f64, winding_c: f64, max_temp_c: f64) -> f64 {
    let frac = ((max_temp_c - winding_c) / FIRMWARE_DERATE_SPAN_K).clamp(0.0, 1.0);
    limit_a * frac
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_motor_on_24_v() {
        let m = MotorConfig::default();
        assert!((stall_current_a(&m, 24.0) - 19.2 / 3.38).abs() < 1e-9);
        assert!((no_load_leg_rate_rad_s(&m, 24.0) - 19.2 / (0.0475 * 28.0)).abs() < 1e-9);
        // At the no-load speed nothing is left to drive the motor faster; braking gets it all.
        let w = 19.2 / 0.0475;
        let (lo, hi) = current_range_a(m.torque_constant_nm_per_a, m.phase_resistance_ohm, w, 24.0);
        assert!(hi.abs() < 1e-9);
        assert!((lo + 2.0 * 19.2 / 3.38).abs() < 1e-9);
        // Turning backward, the back-EMF adds to the drive's voltage against the motion.
        let (lo, hi) = current_range_a(
            m.torque_constant_nm_per_a,
            m.phase_resistance_ohm,
            -100.0,
            24.0,
        );
        assert!(hi > stall_current_a(&m, 24.0) && lo < 0.0);
    }

    #[test]
    fn a_bad_bus_reading_gives_no_current_not_nan() {
        let m = MotorConfig::default();
        assert_eq!(stall_current_a(&m, f64::NAN), 0.0);
        assert_eq!(stall_current_a(&m, -5.0), 0.0);
    }
}
