//! Small pure signal helpers shared by the behaviors: the first-order low-pass filter on the six
//! leg torques (from [`crate::model::filter`], which the telemetry uses as well), minimum-jerk
//! ramps, and angle wrapping helpers for unwrapped leg angles.

use super::LegTargets;
use crate::config::LEG_COUNT;
pub use crate::model::filter::LowPass6;
use std::f64::consts::TAU;

/// Minimum-jerk profile s(u) = 10u³ − 15u⁴ + 6u⁵ on u ∈ [0, 1] and its derivative ds/du.
///
/// Zero velocity and acceleration at both ends: legs start and stop without a kick, which matters
/// when a ramp lifts or lowers the whole body.
pub fn min_jerk(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let u2 = u * u;
    let s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2);
    let ds = 30.0 * u2 * (1.0 - 2.0 * u + u2);
    (s, ds)
}

/// The angle equivalent to `target` (mod 2π) nearest to `from`.
///
/// Why: walking leaves the leg angles unwrapped (many turns); a stand or sit afterwards must go to
/// the nearest copy of its pose instead of unwinding the turns.
pub fn nearest_equivalent(target: f64, from: f64) -> f64 {
    target + TAU * ((from - target) / TAU).round()
}

/// A smooth move of all six legs from `start` to `end` over `duration_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ramp6 {
    pub start: [f64; LEG_COUNT],
    pub end: [f64; LEG_COUNT],
    pub duration_s: f64,
    pub elapsed_s: f64,
}

impl Ramp6 {
    pub fn new(start: [f64; LEG_COUNT], end: [f64; LEG_COUNT], duration_s: f64) -> Ramp6 {
        Ramp6 {
            start,
            end,
            duration_s: duration_s.max(0.0),
            elapsed_s: 0.0,
        }
    }

    /// Advance by `dt_s` and return (angles, velocities).
    pub fn advance(&mut self, dt_s: f64) -> ([f64; LEG_COUNT], [f64; LEG_COUNT]) {
        self.elapsed_s += dt_s.max(0.0);
        self.sample()
    }

    /// [`Ramp6::advance`] as the targets a behavior sends.
    pub fn advance_targets(&mut self, dt_s: f64) -> LegTargets {
        let (angle_rad, velocity_rad_s) = self.advance(dt_s);
        LegTargets {
            angle_rad,
            velocity_rad_s,
        }
    }

    /// Angles and velocities at the current elapsed time.
    pub fn sample(&self) -> ([f64; LEG_COUNT], [f64; LEG_COUNT]) {
        if self.done() {
            return (self.end, [0.0; LEG_COUNT]);
        }
        let (s, ds) = if self.duration_s <= 0.0 || self.done() {
            (1.0, 0.0)
        } else {
            min_jerk(self.elapsed_s / self.duration_s)
        };
        let rate = if self.duration_s > 0.0 && !self.done() {
            ds / self.duration_s
        } else {
            0.0
        };
        let mut a = [0.0; LEG_COUNT];
        let mut v = [0.0; LEG_COUNT];
        for k in 0..LEG_COUNT {
            let d = self.end[k] - self.start[k];
            a[k] = self.start[k] + d * s;
            v[k] = d * rate;
        }
        (a, v)
    }

    pub fn done(&self) -> bool {
        self.elapsed_s >= self.duration_s - 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn low_pass_converges_and_has_unit_dc_gain() {
        let mut f = LowPass6::new(0.05);
        let mut y = f.update(&[0.0; 6], 0.005);
        assert_eq!(y, [0.0; 6]);
        for _ in 0..400 {
            y = f.update(&[1.0; 6], 0.005);
        }
        assert!((y[0] - 1.0).abs() < 1e-9);
        // One time constant after a step: 1 − 1/e.
        let mut f = LowPass6::new(0.05);
        f.update(&[0.0; 6], 0.005);
        for _ in 0..10 {
            y = f.update(&[1.0; 6], 0.005);
        }
        assert!((y[3] - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{y:?}");
        // NaN input is ignored, not propagated.
        let y2 = f.update(&[f64::NAN; 6], 0.005);
        assert_eq!(y2, y);
    }

    #[test]
    fn min_jerk_endpoints() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0));
        let (s, ds) = min_jerk(1.0);
        assert!((s - 1.0).abs() < 1e-12 && ds.abs() < 1e-12);
        let (s, ds) = min_jerk(0.5);
        assert!((s - 0.5).abs() < 1e-12 && (ds - 1.875).abs() < 1e-12);
    }

    #[test]
    fn nearest_equivalent_picks_the_closest_copy() {
        assert!((nearest_equivalent(0.0, -12.3) - (-2.0 * TAU)).abs() < 1e-12);
        assert!((nearest_equivalent(1.6, 0.1) - 1.6).abs() < 1e-12);
        assert!((nearest_equivalent(0.0, 3.0) - 0.0).abs() < 1e-12);
        assert!((nearest_equivalent(0.0, 3.3) - TAU).abs() < 1e-12);
    }

    #[test]
    fn ramp_reaches_end_at_duration() {
        let mut r = Ramp6::new([0.0; 6], [1.0; 6], 1.0);
        let mut last = [0.0; 6];
        for _ in 0..200 {
            let (a, v) = r.advance(0.005);
            assert!(a[0] >= last[0] - 1e-12 && v[0] >= 0.0);
            last = a;
        }
        assert!(r.done());
        let (a, v) = r.sample();
        assert!((a[5] - 1.0).abs() < 1e-12 && v[5] == 0.0);
    }
}
