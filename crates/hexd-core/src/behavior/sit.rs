//! Sit: fold the legs to `sit.angle_rad` over `sit.duration_s` (minimum-jerk), then hold.
//!
//! From a stand this lowers the body onto its belly: the minimum-jerk ramp starts and ends with
//! zero velocity and acceleration, so the body is set down instead of dropped, and the slow start
//! keeps the toes from skidding while they still carry the weight.

use super::stand::PoseBehavior;

/// The sit behavior: a [`PoseBehavior`] on the `sit.*` pose (build it with
/// [`PoseBehavior::sit`]).
pub type Sit = PoseBehavior;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::behavior::Behavior;
    use crate::behavior::stand::tests::obs_at;
    use crate::config::{Config, LEG_COUNT};

    #[test]
    fn sit_ramps_from_stand_to_folded_at_the_duration() {
        let cfg = Config::default();
        let start = [0.05, -0.02, 0.0, 0.01, 0.03, -0.04];
        let obs = obs_at(start);
        let mut b = Sit::sit(&cfg, &obs);
        let dt = 0.005;
        let n = (cfg.sit.duration_s / dt).round() as usize;
        let mut out = b.step(&obs, dt);
        // Gentle start: after one cycle the legs have hardly moved.
        for k in 0..LEG_COUNT {
            assert!((out.angle_rad[k] - start[k]).abs() < 1e-3);
        }
        let mut peak_v: f64 = 0.0;
        for i in 1..n {
            out = b.step(&obs, dt);
            peak_v = peak_v.max(out.velocity_rad_s[0].abs());
            if i < n - 1 {
                assert!(!b.status().converged);
            }
        }
        for k in 0..LEG_COUNT {
            assert!(
                (out.angle_rad[k] - cfg.sit.angle_rad).abs() < 1e-9,
                "{out:?}"
            );
            assert!(out.velocity_rad_s[k].abs() < 1e-9);
        }
        assert!(b.status().converged);
        // Minimum jerk peaks at 1.875 × the mean rate.
        let mean_rate = (cfg.sit.angle_rad - start[0]) / cfg.sit.duration_s;
        assert!(
            (peak_v - 1.875 * mean_rate).abs() < 0.01 * mean_rate,
            "{peak_v}"
        );
        assert_eq!(b.pose(), [cfg.sit.angle_rad; 6]);
        // Holds.
        let held = b.step(&obs, dt);
        assert_eq!(held.angle_rad, [cfg.sit.angle_rad; 6]);
    }
}
