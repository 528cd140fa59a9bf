//! The walks' tilt guard, pure: slow the clock, then hold it, before the body pitches or rolls
//! past its limit, and stop the walk if the body gets there anyway.
//!
//! Over repeated blocks a full-speed walk climbs a block nose up, and a stride that lifts the
//! front further tips the body over backwards onto its back. What decides it is the body's
//! attitude and how fast it changes, which only an IMU knows, so the guard runs only while the
//! attitude is fresh ([`super::Observation::body`]). Each of pitch and roll is extrapolated
//! `walk.tilt_horizon_s` ahead with its rate (a body rotating towards the limit is caught
//! before it gets there; one rotating back is not held up), and the worse of the two, as a
//! fraction of its limit, sets the clock: 1 up to `walk.tilt_slow_fraction`, then linearly down
//! to `walk.tilt_min_clock` at the limit (0 by default: the clock holds, both tripods keep the
//! angles they have, and nothing lifts off). The same factor scales the turn: a body the guard
//! slows is not also steered, since a differential stride on a block's edge loads one side.
//!
//! Only the body itself at a limit (not its extrapolation) asks the walk to stop: the
//! supervisor then pauses it into the reactive stand. Traced tip-overs of the stiff walk over
//! 9.2 cm blocks showed why not earlier: a pause at 55–62° nose up sent the swinging tripod
//! to the stand's pose while the body stood on its rear legs, and the body went over during
//! the pause; a held clock leaves the legs where they hold the body.

use crate::config::WalkConfig;
use crate::model::attitude::ImuSample;

/// What the guard makes of one attitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltVerdict {
    /// Factor on the walk's clock rate, `walk.tilt_min_clock`..=1.
    pub clock_factor: f64,
    /// The worse of pitch and roll (extrapolated) as a fraction of its limit.
    pub fraction: f64,
    /// The body itself at (or past) a limit: the walk should stop.
    pub stop: bool,
}

impl TiltVerdict {
    /// No attitude, or the guard has nothing to say.
    pub const NONE: TiltVerdict = TiltVerdict {
        clock_factor: 1.0,
        fraction: 0.0,
        stop: false,
    };
}

/// How far towards its limit one angle is, now or `horizon_s` ahead at its rate.
fn towards(angle_rad: f64, rate_rad_s: f64, horizon_s: f64, limit_rad: f64) -> f64 {
    let ahead = angle_rad + rate_rad_s * horizon_s;
    // Only the rotation towards the limit counts ahead: a body coming back is where it is.
    let worst = if ahead.abs() > angle_rad.abs() {
        ahead.abs()
    } else {
        angle_rad.abs()
    };
    worst / limit_rad.max(1e-6)
}

/// The guard's verdict on `body` (a fresh attitude) for the walk configuration `cfg`.
pub fn judge(cfg: &WalkConfig, body: &ImuSample) -> TiltVerdict {
    if !body.is_finite() {
        return TiltVerdict::NONE;
    }
    let h = cfg.tilt_horizon_s.max(0.0);
    let pitch = towards(
        body.pitch_rad,
        body.pitch_rate_rad_s,
        h,
        cfg.tilt_pitch_limit_rad,
    );
    let roll = towards(
        body.roll_rad,
        body.roll_rate_rad_s,
        h,
        cfg.tilt_roll_limit_rad,
    );
    let fraction = pitch.max(roll);
    // Where the body is now, without the rates: only the body itself at a limit stops the walk
    // (a rate spike on level ground, a toe striking, slows at most).
    let now = (body.pitch_rad.abs() / cfg.tilt_pitch_limit_rad.max(1e-6))
        .max(body.roll_rad.abs() / cfg.tilt_roll_limit_rad.max(1e-6));
    let slow = cfg.tilt_slow_fraction.clamp(0.0, 0.999);
    let min = cfg.tilt_min_clock.clamp(0.0, 1.0);
    let clock_factor = if fraction <= slow {
        1.0
    } else if fraction >= 1.0 {
        min
    } else {
        1.0 - (1.0 - min) * (fraction - slow) / (1.0 - slow)
    };
    TiltVerdict {
        clock_factor,
        fraction,
        stop: now >= 1.0,
    }
}

/// Time constant of the low-pass on the body rates the guard extrapolates with, s: impacts
/// (a toe striking, a block's edge) spin the body for a few milliseconds at hundreds of °/s,
/// which says nothing about where it is heading.
pub const RATE_FILTER_TAU_S: f64 = 0.1;

/// The body's rates, low-passed ([`RATE_FILTER_TAU_S`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct RateFilter {
    rates: Option<[f64; 2]>,
}

impl RateFilter {
    /// Take this cycle's attitude; returns it with its roll and pitch rates filtered.
    pub fn update(&mut self, body: &ImuSample, dt_s: f64) -> ImuSample {
        let raw = [body.roll_rate_rad_s, body.pitch_rate_rad_s];
        let a = (dt_s.max(0.0) / (RATE_FILTER_TAU_S + dt_s.max(0.0))).clamp(0.0, 1.0);
        let r = match self.rates {
            Some(r) if raw.iter().all(|v| v.is_finite()) => {
                [r[0] + a * (raw[0] - r[0]), r[1] + a * (raw[1] - r[1])]
            }
            Some(r) => r,
            None => raw.map(|v| if v.is_finite() { v } else { 0.0 }),
        };
        self.rates = Some(r);
        ImuSample {
            roll_rate_rad_s: r[0],
            pitch_rate_rad_s: r[1],
            ..*body
        }
    }

    pub fn reset(&mut self) {
        self.rates = None;
    }
}

/// The reason a walk stopped for its tilt, for the event.
pub fn stop_reason(cfg: &WalkConfig, body: &ImuSample) -> String {
    format!(
        "body pitch {:+.0}° ({:+.0}°/s), roll {:+.0}° ({:+.0}°/s) at the tilt limit \
         (pitch ±{:.0}°, roll ±{:.0}°)",
        body.pitch_rad.to_degrees(),
        body.pitch_rate_rad_s.to_degrees(),
        body.roll_rad.to_degrees(),
        body.roll_rate_rad_s.to_degrees(),
        cfg.tilt_pitch_limit_rad.to_degrees(),
        cfg.tilt_roll_limit_rad.to_degrees(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body(roll: f64, pitch: f64, roll_rate: f64, pitch_rate: f64) -> ImuSample {
        ImuSample::from_euler([roll, pitch, 0.0], [roll_rate, pitch_rate, 0.0])
    }

    #[test]
    fn level_body_is_left_alone() {
        let c = WalkConfig::default();
        let v = judge(&c, &body(0.02, -0.05, 0.1, 0.1));
        assert_eq!(v.clock_factor, 1.0);
        assert!(!v.stop);
    }

    #[test]
    fn slows_linearly_from_the_slow_fraction_and_stops_at_the_limit() {
        let c = WalkConfig::default();
        let lim = c.tilt_pitch_limit_rad;
        let at = |f: f64| judge(&c, &body(0.0, f * lim, 0.0, 0.0));
        assert_eq!(at(c.tilt_slow_fraction).clock_factor, 1.0);
        let mid = at((c.tilt_slow_fraction + 1.0) / 2.0);
        assert!(
            (mid.clock_factor - (1.0 + c.tilt_min_clock) / 2.0).abs() < 1e-9,
            "{mid:?}"
        );
        assert!(!mid.stop);
        let end = at(1.0);
        assert!(end.stop && end.clock_factor == c.tilt_min_clock);
        // Nose down counts the same as nose up; roll against its own limit.
        assert!(judge(&c, &body(0.0, -lim, 0.0, 0.0)).stop);
        assert!(judge(&c, &body(c.tilt_roll_limit_rad, 0.0, 0.0, 0.0)).stop);
    }

    #[test]
    fn a_body_rotating_towards_the_limit_is_held_early_and_one_coming_back_is_not() {
        let c = WalkConfig::default();
        let lim = c.tilt_pitch_limit_rad;
        // Into the slow band now, at a rate that passes the limit within the horizon: the
        // clock is at its minimum (held), the walk not stopped (the body is not there).
        let rate = 0.6 * lim / c.tilt_horizon_s;
        let up = judge(
            &c,
            &body(0.0, (c.tilt_slow_fraction + 0.05) * lim, 0.0, rate),
        );
        assert!(!up.stop && up.clock_factor == c.tilt_min_clock, "{up:?}");
        // Below the slow band now and heading there: slowed already.
        let early = judge(&c, &body(0.0, 0.4 * lim, 0.0, rate));
        assert!(!early.stop && early.clock_factor < 1.0, "{early:?}");
        let back = judge(&c, &body(0.0, 0.4 * lim, 0.0, -rate));
        assert_eq!(back.clock_factor, 1.0, "{back:?}");
        // The body itself at the limit, whichever way it rotates: stop.
        assert!(judge(&c, &body(0.0, lim, 0.0, -rate)).stop);
    }

    #[test]
    fn a_rate_spike_on_level_ground_slows_but_never_stops() {
        let c = WalkConfig::default();
        // A spike that, extrapolated, passes the limit twice over.
        let spike = -2.0 * c.tilt_pitch_limit_rad / c.tilt_horizon_s;
        let v = judge(&c, &body(0.02, -0.09, 1.0, spike));
        assert!(!v.stop, "{v:?}");
        assert!(v.clock_factor < 1.0);
        // Filtered, a 5 ms spike hardly moves the rate.
        let mut f = RateFilter::default();
        f.update(&body(0.0, 0.0, 0.0, 0.0), 0.005);
        let spiked = f.update(&body(0.0, -0.09, 0.0, -3.7), 0.005);
        assert!(spiked.pitch_rate_rad_s.abs() < 0.2, "{spiked:?}");
        assert_eq!(spiked.pitch_rad, -0.09);
        let mut after = spiked;
        for _ in 0..200 {
            after = f.update(&body(0.0, 0.3, 0.0, 1.0), 0.005);
        }
        assert!(
            (after.pitch_rate_rad_s - 1.0).abs() < 1e-3,
            "a steady rate comes through"
        );
    }

    #[test]
    fn not_a_number_is_no_verdict() {
        let c = WalkConfig::default();
        assert_eq!(judge(&c, &body(f64::NAN, 0.0, 0.0, 0.0)), TiltVerdict::NONE);
        assert!(stop_reason(&c, &body(0.1, 0.7, 0.0, 1.0)).contains("pitch +40°"));
        assert!(stop_reason(&c, &body(0.1, 0.7, 0.0, 1.0)).contains("at the tilt limit"));
    }
}
