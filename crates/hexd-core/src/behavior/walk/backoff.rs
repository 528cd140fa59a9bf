//! The wedged walk's back-off (compliant tracking): when pushing on gets nowhere, back up a
//! little and try again.
//!
//! The stall guard ([`super::compliance::StallGuard`]) lets a single blocked leg go: it yields,
//! and a leg more than half a turn behind skips the turn and rejoins its clock a stride later.
//! That frees a leg caught on a rock. It does not free a wedged body: the belly or a shaft hung
//! on a boulder, the landing legs' toes against its face, the stance legs pushing backward at
//! their yield current with no way forward. Every stride the same legs rejoin their clocks at
//! the same angles and stall again, and the walk stands there, heating, for good (on a
//! randomised multibody plant over `boulders:1`: 55 s at x = 0.81–1.03 m, five legs within
//! 0.1 rad of where they stalled).
//!
//! A RHex driver backs up and takes another run at it, and so does this: a leg that has
//! yielded for `walk.backoff_after_s`, counted over stalls that follow each other within a
//! stride (a leg free for a whole `walk.period_s` starts afresh), makes the clock turn round
//! and run backward for `walk.backoff_cycles` clock cycles, then forward again. Backing up
//! lifts the landing toes off the face and draws the stance legs forward under the body, so the
//! next attempt meets the obstacle at another phase of the stride. The turn-round is
//! rate-limited ([`TURN_RATE_PER_S`]): the clock factor passes through 0 and every leg's
//! feed-forward turns round smoothly. While backing up nothing is counted; a walk still
//! wedged after it backs off again.
//!
//! Pure: the stall guard's yielding flags and the clock's rate in, the clock factor out.

use crate::config::{LEG_COUNT, WalkConfig};

/// Rate at which the back-off's clock factor turns round, 1/s: from 1 to −1 in 0.2 s. A
/// sudden reversal of a flying leg at its recirculation speed (≈ 17 rad/s at full speed) would
/// take its drive to the current limit.
pub const TURN_RATE_PER_S: f64 = 10.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Walking on; counting the legs' yielding.
    Forward,
    /// Backing up: this many clock cycles are still to go.
    Backing { left_cycles: f64 },
    /// Turning round to walk forward again.
    Returning,
}

/// The back-off's state (see the module doc).
#[derive(Debug, Clone)]
pub struct BackOff {
    /// Each leg's yielding time, counted over stalls that follow each other within a stride, s.
    stuck_s: [f64; LEG_COUNT],
    /// How long each leg has not yielded, s.
    free_s: [f64; LEG_COUNT],
    phase: Phase,
    /// The clock's direction factor now, −1 (backing up) … 1 (forward).
    factor: f64,
    count: u32,
}

impl Default for BackOff {
    fn default() -> Self {
        BackOff {
            stuck_s: [0.0; LEG_COUNT],
            free_s: [0.0; LEG_COUNT],
            phase: Phase::Forward,
            factor: 1.0,
            count: 0,
        }
    }
}

impl BackOff {
    /// The factor on the clock's rate: 1 walking on, negative backing up.
    pub fn factor(&self) -> f64 {
        self.factor
    }

    /// Back-offs so far.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Backing up or turning round to walk on.
    #[cfg(test)]
    fn active(&self) -> bool {
        self.phase != Phase::Forward
    }

    /// The clock stopped (or the walk restarts): forget the legs' counts and walk forward;
    /// keeps the count.
    pub fn reset(&mut self) {
        *self = BackOff {
            count: self.count,
            ..BackOff::default()
        };
    }

    /// One cycle of a running clock: `yielding` are the stall guard's yielding legs,
    /// `clock_rate_hz` the clock's rate without this factor (its magnitude is what counts).
    /// Returns the factor for this cycle.
    pub fn update(
        &mut self,
        cfg: &WalkConfig,
        yielding: &[bool; LEG_COUNT],
        clock_rate_hz: f64,
        dt_s: f64,
    ) -> f64 {
        let dt_s = dt_s.max(0.0);
        let step = TURN_RATE_PER_S * dt_s;
        match self.phase {
            Phase::Forward => {
                for k in 0..LEG_COUNT {
                    if yielding[k] {
                        self.stuck_s[k] += dt_s;
                        self.free_s[k] = 0.0;
                    } else {
                        self.free_s[k] += dt_s;
                        if self.free_s[k] >= cfg.period_s {
                            self.stuck_s[k] = 0.0;
                        }
                    }
                }
                let wedged = self
                    .stuck_s
                    .iter()
                    .any(|&s| s >= cfg.backoff_after_s - 1e-9);
                if cfg.backoff_after_s > 0.0 && wedged {
                    self.stuck_s = [0.0; LEG_COUNT];
                    self.free_s = [0.0; LEG_COUNT];
                    self.count += 1;
                    self.phase = Phase::Backing {
                        left_cycles: cfg.backoff_cycles,
                    };
                }
            }
            Phase::Backing { left_cycles } => {
                self.factor = (self.factor - step).max(-1.0);
                let left = left_cycles - clock_rate_hz.abs() * (-self.factor).max(0.0) * dt_s;
                self.phase = if left <= 0.0 {
                    Phase::Returning
                } else {
                    Phase::Backing { left_cycles: left }
                };
            }
            Phase::Returning => {
                self.factor = (self.factor + step).min(1.0);
                if self.factor >= 1.0 {
                    self.phase = Phase::Forward;
                }
            }
        }
        self.factor
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    const DT: f64 = 0.005;

    /// The walk's config with the back-off on, at the setting measured (it is off by default),
    /// its clock rate, a fresh back-off and leg `k` alone yielding.
    fn on(k: usize) -> (WalkConfig, f64, BackOff, [bool; LEG_COUNT]) {
        let mut cfg = Config::default().walk;
        cfg.backoff_after_s = 1.5;
        let rate = 1.0 / cfg.period_s;
        let mut stuck = [false; LEG_COUNT];
        stuck[k] = true;
        (cfg, rate, BackOff::default(), stuck)
    }

    fn run(
        b: &mut BackOff,
        cfg: &WalkConfig,
        yielding: [bool; LEG_COUNT],
        rate_hz: f64,
        s: f64,
    ) -> Vec<f64> {
        (0..(s / DT).round() as usize)
            .map(|_| b.update(cfg, &yielding, rate_hz, DT))
            .collect()
    }

    #[test]
    fn a_leg_yielding_for_backoff_after_s_backs_the_clock_up_backoff_cycles_then_walks_on() {
        let (cfg, rate, mut b, stuck) = on(2);
        let before = run(&mut b, &cfg, stuck, rate, cfg.backoff_after_s - 0.05);
        assert!(
            before.iter().all(|&f| f == 1.0),
            "not before backoff_after_s"
        );
        let mut clock = 0.0;
        let mut min: f64 = 1.0;
        let mut n = 0;
        while n < 100_000 {
            let f = b.update(&cfg, &stuck, rate, DT);
            clock += rate * f * DT;
            min = min.min(f);
            n += 1;
            if min < 0.0 && f == 1.0 {
                break;
            }
        }
        assert_eq!(b.count(), 1);
        assert!(!b.active(), "walking on again");
        assert_eq!(min, -1.0, "backed up at the clock's full rate");
        // Backed up by backoff_cycles, less what the clock ran forward in the 0.05 s before the
        // back-off and while its factor fell from 1 to 0 (0.05 s at the full rate: the ramp's
        // area); the way from −1 back to 1 adds nothing (−0.05 s, then +0.05 s).
        let want = -cfg.backoff_cycles + 0.1 * rate;
        assert!((clock - want).abs() < 0.01, "{clock} vs {want}");
        // The turn-round is rate-limited: no step bigger than TURN_RATE_PER_S·dt.
        let mut b = BackOff::default();
        let fs = run(&mut b, &cfg, stuck, rate, 3.0 * cfg.backoff_after_s);
        for w in fs.windows(2) {
            assert!((w[1] - w[0]).abs() <= TURN_RATE_PER_S * DT + 1e-12);
        }
    }

    #[test]
    fn stalls_a_stride_apart_start_afresh_and_stalls_close_together_add_up() {
        let (cfg, rate, _, stuck) = on(4);
        let free = [false; LEG_COUNT];
        // Short stalls, each followed by a whole stride free: never a back-off.
        let mut b = BackOff::default();
        for _ in 0..20 {
            run(&mut b, &cfg, stuck, rate, 0.5 * cfg.backoff_after_s);
            run(&mut b, &cfg, free, rate, cfg.period_s + 0.01);
        }
        assert_eq!(b.count(), 0);
        // The same stalls with less than a stride between them add up: it backs off.
        let mut b = BackOff::default();
        for _ in 0..3 {
            run(&mut b, &cfg, stuck, rate, 0.5 * cfg.backoff_after_s);
            run(&mut b, &cfg, free, rate, 0.5 * cfg.period_s);
        }
        assert_eq!(b.count(), 1);
        // Off: never.
        let mut off = cfg.clone();
        off.backoff_after_s = 0.0;
        let mut b = BackOff::default();
        run(&mut b, &off, stuck, rate, 10.0);
        assert_eq!((b.count(), b.factor()), (0, 1.0));
    }

    #[test]
    fn a_walk_still_wedged_after_backing_off_backs_off_again() {
        let (cfg, rate, mut b, stuck) = on(0);
        run(&mut b, &cfg, stuck, rate, 4.0 * cfg.backoff_after_s + 2.0);
        assert!(b.count() >= 2, "{}", b.count());
        // A stopped clock forgets the legs' counts but keeps the count.
        let n = b.count();
        b.reset();
        assert_eq!((b.count(), b.factor(), b.active()), (n, 1.0, false));
    }
}
