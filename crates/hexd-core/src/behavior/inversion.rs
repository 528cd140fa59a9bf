//! Is the walking robot on its feet? From gravity while an IMU is fresh ([`FootingWatch::gravity`]),
//! otherwise a pure check on the leg torques the walk already reads.
//!
//! Without an attitude sensor (`imu.source = "none"`, or an IMU that went quiet) a robot that has flipped over (on the simulator,
//! backwards off a 9.2 cm block after climbing it at −47° pitch) walks on: its legs still meet
//! the ground, but the wrong way round. Upright, a leg carries the body in stance (the clock's
//! arc below the hip) and swings nearly free in flight. Upside down, stance points the legs at
//! the sky and flight sweeps them through the ground: the load moves from stance to flight.
//! Over every two strides of the clock this compares the mean |τ| of the legs in flight with
//! that of the legs in stance; flight carrying clearly more is "not on its feet", and the walk
//! reports it (the supervisor then stops it into the stand, which holds the legs still whichever
//! way up the robot is).
//!
//! Why the top sector and not all of flight: a robot hung up on a block's edge on its belly has
//! its stance legs in the air and its flight legs striking the block as they come round to land,
//! which looks like an inverted robot if all of flight counts (a randomised plant of `bench
//! robust-walk` was stopped so, on the block, and cooked a leg). Measured on the dynamic plant
//! over Table IV's blocks (all of flight: upright flight/stance 0.3–0.45, stance 1.7–2.2 N·m;
//! after the flip 1.6–4, flight 2.4–2.8 N·m).

use crate::config::LEG_COUNT;

/// Half-width of the sector about θ = π (the leg pointing straight out of the body's top) whose
/// load counts, rad.
pub const UP_SECTOR_RAD: f64 = 1.0;
/// Strides of the clock per verdict.
pub const WINDOW_STRIDES: f64 = 2.0;
/// "The top sector carries clearly more": its legs' mean |τ| above this multiple of the stance
/// legs' …
pub const FLIGHT_OVER_STANCE: f64 = 1.2;
/// … and above this, N·m, so a robot whose legs carry almost nothing either way (standing by
/// hand, in the air) is not judged.
pub const FLIGHT_LOADED_NM: f64 = 1.0;

/// Accumulates stance and flight |τ| per clock window and keeps the latest verdict.
#[derive(Debug, Clone, Default)]
pub struct FootingWatch {
    start_clock: Option<f64>,
    stance_sum_nm: f64,
    stance_n: u64,
    flight_sum_nm: f64,
    flight_n: u64,
    /// The reason, once a window said the robot is not on its feet (kept until [`Self::reset`]).
    verdict: Option<String>,
}

impl FootingWatch {
    /// Forget everything (the walk stopped, or started again).
    pub fn reset(&mut self) {
        *self = FootingWatch::default();
    }

    /// One cycle of a running clock at `clock` (turns), with the legs' stance flags, measured
    /// angles and torques, and which legs are online.
    pub fn update(
        &mut self,
        clock: f64,
        stance: &[bool; LEG_COUNT],
        angle_rad: &[f64; LEG_COUNT],
        torque_nm: &[f64; LEG_COUNT],
        online: &[bool; LEG_COUNT],
    ) {
        if !clock.is_finite() {
            return;
        }
        let start = *self.start_clock.get_or_insert(clock);
        for k in 0..LEG_COUNT {
            let t = torque_nm[k];
            let a = angle_rad[k];
            if !online[k] || !t.is_finite() || !a.is_finite() {
                continue;
            }
            let from_top = (a.rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI).abs();
            if stance[k] {
                self.stance_sum_nm += t.abs();
                self.stance_n += 1;
            } else if from_top <= UP_SECTOR_RAD {
                self.flight_sum_nm += t.abs();
                self.flight_n += 1;
            }
        }
        if (clock - start).abs() < WINDOW_STRIDES {
            return;
        }
        if self.verdict.is_none() && self.stance_n > 0 && self.flight_n > 0 {
            let stance = self.stance_sum_nm / self.stance_n as f64;
            let flight = self.flight_sum_nm / self.flight_n as f64;
            if flight > FLIGHT_OVER_STANCE * stance && flight > FLIGHT_LOADED_NM {
                self.verdict = Some(format!(
                    "the robot looks upside down: over the last {WINDOW_STRIDES:.0} strides its legs carried {flight:.2} N·m on average pointing out of the body's top and {stance:.2} N·m in stance"
                ));
            }
        }
        let verdict = self.verdict.take();
        self.reset();
        self.verdict = verdict;
    }

    /// Gravity's verdict, when the IMU is fresh: a body whose up axis points below the horizon
    /// is upside down at once (the load check needs two strides, and on a robot with an IMU
    /// it is only the fallback). Kept until [`Self::reset`], as the load verdict.
    pub fn gravity(&mut self, body: &crate::model::attitude::ImuSample) {
        if self.verdict.is_none() && body.upside_down() {
            self.verdict = Some(format!(
                "the IMU says the robot is upside down: body tilt {:.0}° from upright (roll \
                 {:+.0}°, pitch {:+.0}°)",
                body.tilt_rad().to_degrees(),
                body.roll_rad.to_degrees(),
                body.pitch_rad.to_degrees()
            ));
        }
    }

    /// The verdict, if a window found the robot off its feet.
    pub fn verdict(&self) -> Option<&String> {
        self.verdict.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Run `strides` strides of a tripod clock from `*clock0`, 200 cycles per stride; `leg(i,
    /// in_stance)` gives a leg's (angle, torque) on cycle i.
    fn walk_with(
        w: &mut FootingWatch,
        clock0: &mut f64,
        strides: f64,
        leg: impl Fn(usize, bool) -> (f64, f64),
    ) {
        let n = (strides * 200.0) as usize;
        for i in 0..n {
            let clock = *clock0 + i as f64 / 200.0;
            let f = clock.fract();
            let a = f < 0.55;
            let b = (f + 0.5).fract() < 0.55;
            let stance = [a, b, a, b, a, b];
            let angle = stance.map(|s| leg(i, s).0);
            let tau = stance.map(|s| leg(i, s).1);
            w.update(clock, &stance, &angle, &tau, &[true; LEG_COUNT]);
        }
        *clock0 += n as f64 / 200.0;
    }

    /// [`walk_with`] with stance legs straight down and flight legs pointing out of the top.
    fn walk(w: &mut FootingWatch, clock0: &mut f64, strides: f64, stance_nm: f64, flight_nm: f64) {
        walk_with(w, clock0, strides, |_, s| {
            if s {
                (0.0, -stance_nm)
            } else {
                (-3.0, flight_nm)
            }
        });
    }

    #[test]
    fn upright_walking_is_on_its_feet() {
        let mut w = FootingWatch::default();
        let mut c = 0.0;
        walk(&mut w, &mut c, 10.0, 1.8, 0.5);
        assert!(w.verdict().is_none());
        // Rough ground: stance light at times, flight busy, still far from the line.
        walk(&mut w, &mut c, 10.0, 1.7, 0.9);
        assert!(w.verdict().is_none());
        // Almost nothing loaded either way (held up by hand): not judged.
        walk(&mut w, &mut c, 10.0, 0.1, 0.5);
        assert!(w.verdict().is_none());
    }

    #[test]
    fn gravity_says_upside_down_at_once() {
        use crate::model::attitude::ImuSample;
        let mut w = FootingWatch::default();
        w.gravity(&ImuSample::from_euler([0.4, -0.6, 0.0], [0.0; 3]));
        assert!(w.verdict().is_none(), "tilted, not upside down");
        w.gravity(&ImuSample::from_euler([0.0, -2.0, 0.0], [0.0; 3]));
        let v = w.verdict().expect("on its back").clone();
        assert!(v.contains("IMU says the robot is upside down"), "{v}");
        w.reset();
        assert!(w.verdict().is_none());
    }

    #[test]
    fn load_moved_from_stance_to_flight_is_upside_down() {
        let mut w = FootingWatch::default();
        let mut c = 0.0;
        walk(&mut w, &mut c, 1.5, 1.2, 2.5);
        assert!(w.verdict().is_none(), "not before two strides");
        walk(&mut w, &mut c, 0.6, 1.2, 2.5);
        let v = w.verdict().expect("verdict");
        assert!(v.contains("upside down"), "{v}");
        // Kept until the walk resets it.
        walk(&mut w, &mut c, 4.0, 1.8, 0.5);
        assert!(w.verdict().is_some());
        w.reset();
        assert!(w.verdict().is_none());
        // One window that flips the other way round from the start of a fresh walk.
        walk(&mut w, &mut c, 2.1, 1.2, 2.5);
        assert!(w.verdict().is_some());
    }

    #[test]
    fn a_robot_hung_up_on_its_belly_is_not_upside_down() {
        // Stance legs in the air, flight legs striking a block as they come round to land
        // (θ ≈ +1.2 rad, far from the top), swinging free through the top.
        let mut w = FootingWatch::default();
        walk_with(&mut w, &mut 0.0, 10.0, |i, s| match (s, i % 2 == 0) {
            (true, _) => (0.0, 0.2),
            (false, true) => (1.2, 4.0),
            (false, false) => (3.1, 0.5),
        });
        assert!(w.verdict().is_none(), "{:?}", w.verdict());
    }

    #[test]
    fn offline_legs_and_bad_numbers_are_ignored() {
        let mut w = FootingWatch::default();
        for i in 0..1000 {
            let clock = i as f64 / 200.0;
            w.update(clock, &[true; 6], &[0.0; 6], &[f64::NAN; 6], &[true; 6]);
            w.update(clock, &[false; 6], &[3.1; 6], &[5.0; 6], &[false; 6]);
            w.update(clock, &[false; 6], &[f64::NAN; 6], &[5.0; 6], &[true; 6]);
            w.update(f64::NAN, &[true; 6], &[0.0; 6], &[0.0; 6], &[true; 6]);
        }
        assert!(w.verdict().is_none());
    }
}
