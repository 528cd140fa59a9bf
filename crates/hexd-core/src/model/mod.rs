//! Robot model, pure: geometry, leg kinematics, unit conversions and the paper's planar grasp
//! analysis (§II and the Appendix).

use std::f64::consts::TAU;

pub mod attitude;
pub(crate) mod filter;
pub mod grasp;
pub mod kinematics;
pub mod motor;
pub mod stability;
pub mod thermal;

pub use crate::config::LEG_COUNT;

/// Tripods of the alternating gait (ARCHITECTURE.md §3).
pub const TRIPODS: [[usize; 3]; 2] = [[0, 2, 4], [1, 3, 5]];

/// True for legs 0..=2 (left side).
pub fn is_left(leg: usize) -> bool {
    leg < 3
}

/// Motor-shaft turns → leg angle, rad: θ = direction · 2π · turns / N (ARCHITECTURE.md §4).
pub fn motor_turns_to_leg_rad(turns: f64, direction: i8, gear_ratio: f64) -> f64 {
    direction as f64 * TAU * turns / gear_ratio
}

/// Leg angle, rad → motor-shaft turns (inverse of [`motor_turns_to_leg_rad`]).
pub fn leg_rad_to_motor_turns(angle_rad: f64, direction: i8, gear_ratio: f64) -> f64 {
    direction as f64 * angle_rad * gear_ratio / TAU
}

/// Motor current → torque on the leg in the +θ direction, N·m: τ = direction · Kt · N · Iq.
pub fn iq_to_leg_torque_nm(iq_a: f64, direction: i8, kt_nm_per_a: f64, gear_ratio: f64) -> f64 {
    direction as f64 * kt_nm_per_a * gear_ratio * iq_a
}

/// Leg torque (+θ direction) → motor current, A (inverse of [`iq_to_leg_torque_nm`]).
pub fn leg_torque_to_iq_a(torque_nm: f64, direction: i8, kt_nm_per_a: f64, gear_ratio: f64) -> f64 {
    direction as f64 * torque_nm / (kt_nm_per_a * gear_ratio)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_invert() {
        for dir in [1i8, -1] {
            let t = leg_rad_to_motor_turns(0.3, dir, 28.0);
            assert!((motor_turns_to_leg_rad(t, dir, 28.0) - 0.3).abs() < 1e-12);
            let i = leg_torque_to_iq_a(1.2, dir, 0.0475, 28.0);
            assert!((iq_to_leg_torque_nm(i, dir, 0.0475, 28.0) - 1.2).abs() < 1e-12);
        }
        // One leg turn is N motor turns.
        assert!((leg_rad_to_motor_turns(TAU, 1, 28.0) - 28.0).abs() < 1e-12);
    }
}
