//! Compliant leg tracking for the walks (`walk.tracking = "compliant"`, the default).
//!
//! A stiff position servo that follows the Buehler clock through an obstacle drives its leg to
//! the most current it can take and keeps it there: the winding heats at I²R of that (≈ 110 W
//! here: 5.7 A, what the 24 V bus drives through a stalled winding, below the 10 A limit) while
//! the leg makes no progress. RHex-class controllers avoid that with soft, torque-bounded
//! leg tracking: a leg that meets something it cannot move yields and rejoins its clock when it
//! is free. Three mechanisms, each measurable on its own in `hexd bench walk`:
//!
//! 1. **Walking gains of their own** ([`walk_gains`]): the drives' position gain per phase
//!    (`walk.stance_pos_gain`, `walk.flight_pos_gain`, sent with CANSimple Set_Pos_Gain at each
//!    lift-off and touch-down) and no velocity integrator while walking
//!    (`walk.vel_integrator_gain = 0`, Set_Vel_Gains): the clock never holds still, so the
//!    integrator earns nothing while walking and only winds up against an obstacle — with it a
//!    blocked leg ends at its current limit whatever its position error. The stand keeps the
//!    stiff `[drive]` gains (the controller restores them when the walk ends).
//! 2. **Stall detection and yielding** ([`StallGuard`]): a leg whose measured current stays at
//!    ≥ `walk.stall_current_fraction` of the limit, pushing toward a clock target it lags by more
//!    than `walk.stall_error_rad`, for `walk.stall_s`, is stalled: reported (count, leg, current,
//!    lag) and from then on its demand is bounded to `walk.yield_current_fraction` of the limit —
//!    the target is drawn back toward where the leg is, using the drive's own cascade
//!    (τ = vel_gain·(pos_gain·e + v_ff − v), integrator off) — until it is back within half that
//!    lag of its clock. A yielding leg still at its stall current after another `walk.stall_s`
//!    (its drive stiffer than the gains the bound assumes) has the bound tightened until it is
//!    not. While a leg chases its clock so through its recirculation, the clock
//!    runs at `walk.stall_clock_fraction` of its rate (rate-limited); not while the chasing
//!    leg's clock is in stance, where a stall means the body is stuck and the other tripod,
//!    coming round, is what frees it ([`StallGuard::apply`]). A leg more than half a turn behind
//!    skips the turn: it holds still (no demand) until its clock comes round to it and rejoins
//!    there, in phase with its tripod a stride later, instead of sprinting a whole turn. A leg
//!    that yields on and on, stall after stall, is a wedged walk: the walk backs its clock up and
//!    tries again (`walk/backoff.rs`), and [`StallGuard::turn_round`] keeps the waiting legs
//!    waiting through the turn.
//! 3. **Heat as a walking constraint** ([`heat_speed_factor`]): from `walk.heat_slow_fraction`
//!    of T_max the walk's speed scales down linearly to `walk.heat_min_speed` at the warning
//!    level. The clock's inertial copper loss falls steeply with the stride rate, so a small
//!    slowdown holds the hottest winding below the warning level, where the supervisor's
//!    derating and its over-temperature failsafe (the last line) would otherwise step in.

use super::{LegTargets, Observation};
use crate::config::{Config, LEG_COUNT, WalkConfig};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Drive gains for one axis (CANSimple Set_Pos_Gain and Set_Vel_Gains).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriveGains {
    /// (turn/s)/turn.
    pub pos_gain: f64,
    /// N·m/(turn/s) at the motor.
    pub vel_gain: f64,
    /// N·m/turn at the motor.
    pub vel_integrator_gain: f64,
}

impl DriveGains {
    /// The stiff gains of `[drive]` (what the drives are configured with at start-up).
    pub fn of_drive(cfg: &Config) -> DriveGains {
        DriveGains {
            pos_gain: cfg.drive.pos_gain,
            vel_gain: cfg.drive.vel_gain,
            vel_integrator_gain: cfg.drive.vel_integrator_gain,
        }
    }
}

/// Where on its clock a walking leg is, for its gains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GaitPhase {
    Stance,
    Flight,
    /// The last `walk.landing_fraction` of the flight: the toe may meet the ground before the
    /// clock's touch-down (the loaded robot sits lower than the clock assumes, a block is higher),
    /// and a stiff servo then drives the fast recirculation into the ground at its current limit.
    Landing,
}

/// The walking gains of a leg in `phase`.
pub fn walk_gains(cfg: &Config, phase: GaitPhase) -> DriveGains {
    let (pos_gain, vel_gain) = match phase {
        GaitPhase::Stance => (cfg.walk.stance_pos_gain, cfg.drive.vel_gain),
        GaitPhase::Flight => (cfg.walk.flight_pos_gain, cfg.drive.vel_gain),
        GaitPhase::Landing => (
            cfg.walk.landing_pos_gain,
            cfg.drive.vel_gain * cfg.walk.landing_vel_gain_fraction,
        ),
    };
    DriveGains {
        pos_gain,
        vel_gain,
        vel_integrator_gain: cfg.walk.vel_integrator_gain,
    }
}

/// Speed factor for the hottest winding `hottest_c`: 1 below `walk.heat_slow_fraction`·T_max,
/// falling linearly to `walk.heat_min_speed` at the warning level `safety.temp_warn_fraction`·T_max.
pub fn heat_speed_factor(cfg: &Config, hottest_c: f64) -> f64 {
    if !hottest_c.is_finite() {
        return 1.0;
    }
    let t_max = cfg.motor.max_temp_c;
    let slow = cfg.walk.heat_slow_fraction * t_max;
    let warn = (cfg.safety.temp_warn_fraction * t_max).max(slow + 1e-6);
    let x = ((hottest_c - slow) / (warn - slow)).clamp(0.0, 1.0);
    1.0 - x * (1.0 - cfg.walk.heat_min_speed)
}

/// A stall, as reported (the latest one and how many so far).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StallReport {
    pub count: u32,
    pub leg: usize,
    pub reason: String,
}

/// Rate at which the clock factor may change, 1/s (0.5 → 1 in 0.1 s): a step in the clock rate
/// is a step in every leg's velocity feed-forward.
const CLOCK_FACTOR_RATE_PER_S: f64 = 5.0;

/// A yielding leg still at its stall current shrinks its demand bound at this rate, 1/s: the
/// bound is computed from the drive gains hexd configured, and a drive whose real gains are
/// stiffer (×1.91 on a randomised plant) turns the bounded demand into the full stall current
/// all the same, so the bound closes the loop on the measured torque.
const YIELD_SCALE_RATE_PER_S: f64 = 20.0;
/// … down to this fraction of the configured bound.
const YIELD_SCALE_MIN: f64 = 0.1;

/// Stall detection and yielding for the six legs (pure: measurements in, shaped targets out).
#[derive(Debug, Clone)]
pub struct StallGuard {
    cfg: WalkConfig,
    names: Vec<String>,
    /// Leg torque per amp of motor current, N·m/A (Kt·N).
    torque_per_a_nm: f64,
    /// Leg torque per (rad/s) of velocity error in the drive's cascade, N·m/(rad/s):
    /// vel_gain·N²/2π.
    k_vel_nm_per_rad_s: f64,
    /// How long each leg has met the stall condition, s.
    high_s: [f64; LEG_COUNT],
    yielding: [bool; LEG_COUNT],
    /// A yielding leg that skipped a turn and waits for its clock to come round.
    waiting: [bool; LEG_COUNT],
    /// Whole turns added to each leg's clock copy by skips and not yet taken by the walk, rad.
    skips_rad: [f64; LEG_COUNT],
    /// Clock factor now (rate-limited toward its target).
    clock_factor: f64,
    /// Each yielding leg's demand bound, a fraction of the configured one (1 until the leg is
    /// still at its stall current while yielding).
    yield_scale: [f64; LEG_COUNT],
    /// How long each yielding leg has been at its stall current since it began to yield, s
    /// (the bound tightens only after `walk.stall_s` of it: the drive's current answers the
    /// bounded target a few cycles late).
    yield_high_s: [f64; LEG_COUNT],
    report: Option<StallReport>,
}

impl StallGuard {
    pub fn new(cfg: &Config) -> StallGuard {
        let n = cfg.motor.gear_ratio;
        StallGuard {
            cfg: cfg.walk.clone(),
            names: cfg.legs.iter().map(|l| l.name.clone()).collect(),
            torque_per_a_nm: cfg.motor.torque_constant_nm_per_a * n,
            k_vel_nm_per_rad_s: cfg.drive.vel_gain * n * n / TAU,
            high_s: [0.0; LEG_COUNT],
            yielding: [false; LEG_COUNT],
            waiting: [false; LEG_COUNT],
            skips_rad: [0.0; LEG_COUNT],
            clock_factor: 1.0,
            yield_scale: [1.0; LEG_COUNT],
            yield_high_s: [0.0; LEG_COUNT],
            report: None,
        }
    }

    /// Live retuning: thresholds apply from the next cycle; the legs' stall state stays.
    pub fn set_config(&mut self, cfg: &Config) {
        let fresh = StallGuard::new(cfg);
        self.cfg = fresh.cfg;
        self.names = fresh.names;
        self.torque_per_a_nm = fresh.torque_per_a_nm;
        self.k_vel_nm_per_rad_s = fresh.k_vel_nm_per_rad_s;
    }

    /// Legs yielding now.
    pub fn yielding(&self) -> [bool; LEG_COUNT] {
        self.yielding
    }

    /// The latest stall and the count so far.
    pub fn report(&self) -> Option<&StallReport> {
        self.report.as_ref()
    }

    /// Clock-rate factor to use this cycle (1 when no leg yields).
    pub fn clock_factor(&self) -> f64 {
        self.clock_factor
    }

    /// The whole turns (rad) added to each leg's clock copy since the last call: the walk adds
    /// them to its own copy so the leg stays a turn behind from here on.
    pub fn take_skips_rad(&mut self) -> [f64; LEG_COUNT] {
        std::mem::take(&mut self.skips_rad)
    }

    /// The clock turns round (the walk's back-off): each leg's motion along it, `old_motion_sign`
    /// before the turn, reverses. A yielding leg that chased its clock is now ahead of it and
    /// waits for it, as after a skip; a leg that waited after a skip would now be behind by
    /// less than half a turn, and rejoin at once a sprint away, so its clock copy moves a turn
    /// the new way and it goes on waiting. Returns the turns (rad) to add to each leg's clock copy.
    pub fn turn_round(&mut self, old_motion_sign: &[f64; LEG_COUNT]) -> [f64; LEG_COUNT] {
        std::array::from_fn(|k| {
            if self.yielding[k] && self.waiting[k] {
                let s = if old_motion_sign[k] < 0.0 { -1.0 } else { 1.0 };
                s * TAU
            } else {
                0.0
            }
        })
    }

    /// Forget the legs' stall state (the clock stopped, or the walk restarts); keeps the count.
    pub fn reset(&mut self) {
        self.high_s = [0.0; LEG_COUNT];
        self.yielding = [false; LEG_COUNT];
        self.waiting = [false; LEG_COUNT];
        self.clock_factor = 1.0;
        self.yield_scale = [1.0; LEG_COUNT];
        self.yield_high_s = [0.0; LEG_COUNT];
    }

    /// One cycle: detect stalls from the measured current and tracking error, bound the demand of
    /// a yielding leg in `targets` (its clock targets on entry), and update the clock factor.
    /// `pos_gain` is each drive's position gain now ((turn/s)/turn); `motion_sign` is the sign
    /// of each leg's motion along its clock (per leg: turning in place runs the two sides in
    /// opposite directions). `in_stance` says which legs' clocks are in stance: the clock slows
    /// for a leg that chases it through its recirculation, not for a stance leg that stalls — a
    /// stance leg stalls when the body is stuck (hung on a block's edge), and a slowed clock
    /// keeps it stuck, holding the other tripod, which would lift the body off, in the air.
    pub fn apply(
        &mut self,
        obs: &Observation,
        targets: &mut LegTargets,
        pos_gain: &[f64; LEG_COUNT],
        motion_sign: &[f64; LEG_COUNT],
        in_stance: &[bool; LEG_COUNT],
        dt_s: f64,
    ) {
        let dt_s = dt_s.max(0.0);
        for k in 0..LEG_COUNT {
            let limit_nm = self.torque_per_a_nm * obs.current_limit_a[k].max(0.0);
            if !obs.online[k] {
                self.high_s[k] = 0.0;
                self.yielding[k] = false;
                self.waiting[k] = false;
                continue;
            }
            let e = targets.angle_rad[k] - obs.angle_rad[k];
            let tau = obs.torque_nm[k];
            let pushing_toward = tau * e > 0.0;
            let near_limit = tau.abs() >= self.cfg.stall_current_fraction * limit_nm;
            if near_limit && pushing_toward && e.abs() > self.cfg.stall_error_rad {
                self.high_s[k] += dt_s;
            } else {
                self.high_s[k] = 0.0;
            }
            if !self.yielding[k] && self.high_s[k] >= self.cfg.stall_s - 1e-9 {
                self.yielding[k] = true;
                let count = self.report.as_ref().map_or(0, |r| r.count) + 1;
                let name = self.names.get(k).map_or("leg", String::as_str);
                self.report = Some(StallReport {
                    count,
                    leg: k,
                    reason: format!(
                        "{name} stalled: {:.1} A (≥ {:.0} % of {:.1} A) for {:.2} s, {:.0}° behind its clock; yielding at {:.0} % until it catches up",
                        tau.abs() / self.torque_per_a_nm,
                        self.cfg.stall_current_fraction * 100.0,
                        obs.current_limit_a[k],
                        self.high_s[k],
                        e.abs().to_degrees(),
                        self.cfg.yield_current_fraction * 100.0,
                    ),
                });
            }
            if self.yielding[k] {
                // How far the leg is behind its clock along the direction of motion.
                let motion_sign = if motion_sign[k] < 0.0 { -1.0 } else { 1.0 };
                let mut behind = e * motion_sign;
                if behind > PI {
                    // More than half a turn behind: skip the turn. The leg's clock copy moves
                    // back a turn, the leg is now ahead of it and waits for it to come round —
                    // it rejoins its tripod a stride late instead of sprinting to catch up.
                    let skip = -motion_sign * TAU;
                    targets.angle_rad[k] += skip;
                    self.skips_rad[k] += skip;
                    behind -= TAU;
                }
                if behind < 0.0 {
                    // Ahead of its clock (after a skip): hold still, no demand, and rejoin as
                    // the clock reaches the leg.
                    self.waiting[k] = true;
                    targets.angle_rad[k] = obs.angle_rad[k];
                    targets.velocity_rad_s[k] = 0.0;
                } else if self.waiting[k] || behind < self.cfg.stall_error_rad / 2.0 {
                    // Back on its clock (it caught up, or the clock came round to it).
                    self.yielding[k] = false;
                    self.waiting[k] = false;
                    self.high_s[k] = 0.0;
                    self.yield_scale[k] = 1.0;
                    self.yield_high_s[k] = 0.0;
                } else {
                    // Still at the stall current although yielding: the real drive is stiffer
                    // than the gains the bound assumes; tighten the bound until it is not.
                    if near_limit && pushing_toward {
                        self.yield_high_s[k] += dt_s;
                        if self.yield_high_s[k] > self.cfg.stall_s + 1e-9 {
                            self.yield_scale[k] = (self.yield_scale[k]
                                * (-YIELD_SCALE_RATE_PER_S * dt_s).exp())
                            .max(YIELD_SCALE_MIN);
                        }
                    }
                    // Chase the clock with a bounded demand. The drive's demand, in leg velocity
                    // units: u = pos_gain·e + v_ff − v (pos_gain is the same number in rad/s per
                    // rad as in turn/s per turn).
                    let e = targets.angle_rad[k] - obs.angle_rad[k];
                    let pg = pos_gain[k].max(1e-9);
                    let v = obs.velocity_rad_s[k];
                    let vff = targets.velocity_rad_s[k];
                    let u = pg * e + vff - v;
                    let u_max = self.yield_scale[k] * self.cfg.yield_current_fraction * limit_nm
                        / self.k_vel_nm_per_rad_s.max(1e-12);
                    if u.abs() > u_max {
                        let s = u_max / u.abs();
                        targets.angle_rad[k] = obs.angle_rad[k] + s * e;
                        targets.velocity_rad_s[k] = v + s * (vff - v);
                    }
                }
            }
        }
        // The clock waits for a leg that chases it through the air, not for one that waits for
        // it, and not for a stance leg (see `in_stance` above).
        let chasing = (0..LEG_COUNT).any(|k| self.yielding[k] && !self.waiting[k] && !in_stance[k]);
        let want = if chasing {
            self.cfg.stall_clock_fraction
        } else {
            1.0
        };
        let step = CLOCK_FACTOR_RATE_PER_S * dt_s;
        self.clock_factor += (want - self.clock_factor).clamp(-step, step);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::behavior::stand::tests::obs_at;

    const DT: f64 = 0.005;
    /// Every leg moving forward along its clock (θ decreasing), none of them in stance.
    const FWD: [f64; LEG_COUNT] = [-1.0; LEG_COUNT];
    const NO_STANCE: [bool; LEG_COUNT] = [false; LEG_COUNT];

    fn limit_nm(cfg: &Config) -> f64 {
        cfg.motor.torque_constant_nm_per_a * cfg.motor.gear_ratio * cfg.drive.current_limit_a
    }

    /// A leg at the limit, 0.3 rad behind a target moving away at 20 rad/s.
    fn blocked(cfg: &Config) -> (Observation, LegTargets) {
        let mut obs = obs_at([0.0; LEG_COUNT]);
        obs.current_limit_a = [cfg.drive.current_limit_a; LEG_COUNT];
        obs.torque_nm[2] = -limit_nm(cfg);
        let mut t = LegTargets::hold([0.0; LEG_COUNT]);
        t.angle_rad[2] = -0.3;
        t.velocity_rad_s[2] = -20.0;
        (obs, t)
    }

    #[test]
    fn a_leg_at_its_limit_behind_its_clock_stalls_after_stall_s_and_its_demand_is_bounded() {
        let cfg = Config::default();
        let mut g = StallGuard::new(&cfg);
        let gains = [cfg.walk.flight_pos_gain; LEG_COUNT];
        let n = (cfg.walk.stall_s / DT).round() as usize;
        for i in 0..n + 1 {
            let (obs, mut t) = blocked(&cfg);
            let wanted = t;
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
            if i + 1 < n {
                assert!(!g.yielding()[2], "cycle {i}: too early");
                assert_eq!(t, wanted, "no yielding before the stall");
            }
        }
        assert_eq!(g.yielding(), [false, false, true, false, false, false]);
        let r = g.report().expect("reported");
        assert_eq!((r.count, r.leg), (1, 2));
        assert!(
            r.reason.contains("left_rear") || r.reason.contains("stalled"),
            "{}",
            r.reason
        );
        // The bounded demand, through the drive's cascade, is the yield fraction of the limit.
        let (obs, mut t) = blocked(&cfg);
        g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        let k = g.k_vel_nm_per_rad_s;
        let e = t.angle_rad[2] - obs.angle_rad[2];
        let tau = k * (gains[2] * e + t.velocity_rad_s[2] - obs.velocity_rad_s[2]);
        let want = -cfg.walk.yield_current_fraction * limit_nm(&cfg);
        assert!(
            (tau - want).abs() < 1e-9 * limit_nm(&cfg),
            "{tau} vs {want}"
        );
        // The other legs are untouched and the clock slows (rate-limited).
        assert_eq!(t.angle_rad[0], 0.0);
        assert!(g.clock_factor() < 1.0 && g.clock_factor() >= cfg.walk.stall_clock_fraction);
        for _ in 0..100 {
            let (obs, mut t) = blocked(&cfg);
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        }
        assert!((g.clock_factor() - cfg.walk.stall_clock_fraction).abs() < 1e-9);
    }

    #[test]
    fn a_yielding_leg_still_at_its_stall_current_tightens_its_bound_until_it_is_not() {
        // A drive stiffer than configured: the bounded demand still drives the leg to its limit.
        let cfg = Config::default();
        let mut g = StallGuard::new(&cfg);
        let gains = [cfg.walk.flight_pos_gain; LEG_COUNT];
        let bound = |g: &mut StallGuard, obs: &Observation| {
            let (_, mut t) = blocked(&cfg);
            g.apply(obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
            let e = t.angle_rad[2] - obs.angle_rad[2];
            g.k_vel_nm_per_rad_s * (gains[2] * e + t.velocity_rad_s[2] - obs.velocity_rad_s[2])
        };
        let (obs, _) = blocked(&cfg);
        let n = (cfg.walk.stall_s / DT).round() as usize;
        for _ in 0..2 * n {
            bound(&mut g, &obs);
        }
        assert!(g.yielding()[2]);
        let want = -cfg.walk.yield_current_fraction * limit_nm(&cfg);
        let tau = bound(&mut g, &obs);
        assert!(tau.abs() < 0.95 * want.abs(), "tightened: {tau} vs {want}");
        assert!(tau.abs() > YIELD_SCALE_MIN * want.abs() - 1e-9);
        // Below its stall current (the bound took), the bound holds where it is.
        let mut eased = obs.clone();
        eased.torque_nm[2] = 0.3 * want;
        let held = bound(&mut g, &eased);
        assert!((bound(&mut g, &eased) - held).abs() < 1e-9 * limit_nm(&cfg));
    }

    #[test]
    fn a_yielding_leg_rejoins_its_clock_when_it_catches_up_and_the_clock_recovers() {
        let cfg = Config::default();
        let mut g = StallGuard::new(&cfg);
        let gains = [20.0; LEG_COUNT];
        for _ in 0..40 {
            let (obs, mut t) = blocked(&cfg);
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        }
        assert!(g.yielding()[2]);
        // Free again: the leg is close to its target, at a modest current.
        let mut obs = obs_at([0.0; LEG_COUNT]);
        obs.current_limit_a = [cfg.drive.current_limit_a; LEG_COUNT];
        obs.torque_nm[2] = -2.0;
        let mut t = LegTargets::hold([0.0; LEG_COUNT]);
        t.angle_rad[2] = -0.02;
        let wanted = t;
        g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        assert!(!g.yielding()[2]);
        assert_eq!(t, wanted, "a rejoined leg follows its clock");
        for _ in 0..40 {
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        }
        assert_eq!(g.clock_factor(), 1.0);
        assert_eq!(
            g.report().map(|r| r.count),
            Some(1),
            "one stall, counted once"
        );
    }

    #[test]
    fn a_leg_more_than_half_a_turn_behind_skips_the_turn_waits_and_rejoins_its_clock() {
        let cfg = Config::default();
        let mut g = StallGuard::new(&cfg);
        let gains = [20.0; LEG_COUNT];
        for _ in 0..40 {
            let (obs, mut t) = blocked(&cfg);
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        }
        assert!(g.yielding()[2]);
        // The clock ran on: the leg (at 0) is now 4 rad behind its target, and free.
        let mut obs = obs_at([0.0; LEG_COUNT]);
        obs.current_limit_a = [cfg.drive.current_limit_a; LEG_COUNT];
        let mut t = LegTargets::hold([0.0; LEG_COUNT]);
        t.angle_rad[2] = -4.0;
        t.velocity_rad_s[2] = -2.0;
        g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        // One turn skipped: held where it is, no demand, the turn handed to the walk.
        assert_eq!((t.angle_rad[2], t.velocity_rad_s[2]), (0.0, 0.0));
        assert_eq!(g.take_skips_rad()[2], TAU);
        assert_eq!(g.take_skips_rad()[2], 0.0, "taken once");
        assert!(g.yielding()[2]);
        assert!(g.clock_factor() < 1.0, "still easing back from the chase");
        // The clock (now a turn later) comes round: the leg waits until it arrives.
        let mut clock = -4.0 + TAU;
        while clock > 0.0 {
            let mut t = LegTargets::hold([0.0; LEG_COUNT]);
            t.angle_rad[2] = clock;
            t.velocity_rad_s[2] = -2.0;
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
            assert!(g.yielding()[2]);
            assert_eq!(t.angle_rad[2], 0.0, "waiting at {clock}");
            clock -= 2.0 * DT;
        }
        let mut t = LegTargets::hold([0.0; LEG_COUNT]);
        t.angle_rad[2] = clock;
        let wanted = t;
        g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        assert!(!g.yielding()[2], "rejoined as its clock reached it");
        assert_eq!(t, wanted);
    }

    /// The walk's back-off turns the clock round: a leg that waited for its clock after a
    /// skip goes on waiting (its clock copy moves a turn the new way) instead of rejoining a
    /// clock now behind it in the new direction and sprinting to it; a leg that chased its clock
    /// finds it ahead and waits for it.
    #[test]
    fn when_the_clock_turns_round_a_waiting_leg_keeps_waiting_and_a_chasing_leg_waits() {
        let cfg = Config::default();
        let mut g = StallGuard::new(&cfg);
        let gains = [20.0; LEG_COUNT];
        for _ in 0..40 {
            let (mut obs, mut t) = blocked(&cfg);
            obs.torque_nm[3] = -limit_nm(&cfg);
            t.angle_rad[3] = -0.3;
            t.velocity_rad_s[3] = -20.0;
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        }
        assert!(g.yielding()[2] && g.yielding()[3]);
        // Leg 2 falls more than half a turn behind and skips (it waits); leg 3 chases.
        let mut obs = obs_at([0.0; LEG_COUNT]);
        obs.current_limit_a = [cfg.drive.current_limit_a; LEG_COUNT];
        let mut t = LegTargets::hold([0.0; LEG_COUNT]);
        t.angle_rad[2] = -4.0;
        t.angle_rad[3] = -0.3;
        obs.torque_nm[3] = -limit_nm(&cfg);
        g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        let skip = g.take_skips_rad()[2];
        assert_eq!(skip, TAU);
        // The clock turns round: every leg's motion along it reverses.
        let shifts = g.turn_round(&FWD);
        assert_eq!(
            shifts[2], -TAU,
            "the waiting leg's copy moves a turn the new way"
        );
        assert_eq!(shifts[3], 0.0);
        assert_eq!(shifts[0], 0.0);
        let back = [1.0; LEG_COUNT];
        // The reversed clock, a little later: leg 2's copy (−4 + 2π − 2π, now moving up) and
        // leg 3's (−0.3, now moving up toward the leg). Both hold where they are.
        let mut t = LegTargets::hold([0.0; LEG_COUNT]);
        t.angle_rad[2] = -4.0 + skip + shifts[2] + 0.01;
        t.angle_rad[3] = -0.29;
        t.velocity_rad_s[2] = 2.0;
        t.velocity_rad_s[3] = 2.0;
        g.apply(&obs, &mut t, &gains, &back, &NO_STANCE, DT);
        assert_eq!(
            (t.angle_rad[2], t.velocity_rad_s[2]),
            (0.0, 0.0),
            "leg 2 waits"
        );
        assert_eq!(
            (t.angle_rad[3], t.velocity_rad_s[3]),
            (0.0, 0.0),
            "leg 3 waits"
        );
        assert!(g.yielding()[2] && g.yielding()[3]);
        // Without the shift leg 2 would rejoin at once, its target more than 2 rad away.
        let mut g2 = g.clone();
        let mut t = LegTargets::hold([0.0; LEG_COUNT]);
        t.angle_rad[2] = -4.0 + skip + 0.01;
        g2.apply(&obs, &mut t, &gains, &back, &NO_STANCE, DT);
        assert!(!g2.yielding()[2] && t.angle_rad[2] > 2.0, "{t:?}");
    }

    #[test]
    fn normal_tracking_and_a_loaded_leg_that_follows_its_clock_are_not_stalls() {
        let cfg = Config::default();
        let mut g = StallGuard::new(&cfg);
        let gains = [20.0; LEG_COUNT];
        // At the limit but on target (a stance leg carrying a heavy load): not a stall.
        let mut obs = obs_at([0.0; LEG_COUNT]);
        obs.current_limit_a = [cfg.drive.current_limit_a; LEG_COUNT];
        obs.torque_nm = [limit_nm(&cfg); LEG_COUNT];
        let mut t = LegTargets::hold([0.02; LEG_COUNT]);
        // Far behind but at a low current (a leg catching up in flight): not a stall.
        obs.torque_nm[4] = 0.3 * limit_nm(&cfg);
        t.angle_rad[4] = 0.5;
        // At the limit and behind, but pushing the other way (braking): not a stall.
        obs.torque_nm[5] = -limit_nm(&cfg);
        t.angle_rad[5] = 0.5;
        for _ in 0..200 {
            let mut tt = t;
            g.apply(&obs, &mut tt, &gains, &FWD, &NO_STANCE, DT);
            assert_eq!(tt, t);
        }
        assert!(g.report().is_none());
    }

    #[test]
    fn heat_slows_the_walk_from_its_fraction_to_the_warning_level() {
        let cfg = Config::default();
        let t_max = cfg.motor.max_temp_c;
        let slow = cfg.walk.heat_slow_fraction * t_max;
        let warn = cfg.safety.temp_warn_fraction * t_max;
        assert_eq!(heat_speed_factor(&cfg, 25.0), 1.0);
        assert_eq!(heat_speed_factor(&cfg, slow), 1.0);
        let mid = heat_speed_factor(&cfg, (slow + warn) / 2.0);
        assert!((mid - (1.0 + cfg.walk.heat_min_speed) / 2.0).abs() < 1e-9);
        assert!((heat_speed_factor(&cfg, warn) - cfg.walk.heat_min_speed).abs() < 1e-9);
        assert!((heat_speed_factor(&cfg, t_max) - cfg.walk.heat_min_speed).abs() < 1e-9);
        assert_eq!(heat_speed_factor(&cfg, f64::NAN), 1.0);
    }

    #[test]
    fn walking_gains_are_per_phase_and_the_drive_gains_are_the_stiff_ones() {
        let mut cfg = Config::default();
        cfg.walk.stance_pos_gain = 8.0;
        cfg.walk.flight_pos_gain = 25.0;
        cfg.walk.landing_pos_gain = 5.0;
        cfg.walk.landing_vel_gain_fraction = 0.25;
        assert_eq!(walk_gains(&cfg, GaitPhase::Stance).pos_gain, 8.0);
        assert_eq!(walk_gains(&cfg, GaitPhase::Flight).pos_gain, 25.0);
        assert_eq!(walk_gains(&cfg, GaitPhase::Landing).pos_gain, 5.0);
        assert_eq!(
            walk_gains(&cfg, GaitPhase::Landing).vel_gain,
            0.25 * cfg.drive.vel_gain
        );
        assert_eq!(
            walk_gains(&cfg, GaitPhase::Flight).vel_gain,
            cfg.drive.vel_gain
        );
        assert_eq!(walk_gains(&cfg, GaitPhase::Stance).vel_integrator_gain, 0.0);
        assert_eq!(
            DriveGains::of_drive(&cfg).vel_integrator_gain,
            cfg.drive.vel_integrator_gain
        );
    }

    /// A stance leg that stalls yields like any other, but the clock does not wait for it: the
    /// body is stuck (hung on a block's edge), and the other tripod, coming round at the clock's
    /// rate, is what lifts it off. Once the stalled leg's clock is in flight, the clock waits.
    #[test]
    fn the_clock_waits_for_a_leg_chasing_in_flight_not_for_a_stalled_stance_leg() {
        let cfg = Config::default();
        let mut g = StallGuard::new(&cfg);
        let gains = [cfg.walk.stance_pos_gain; LEG_COUNT];
        let mut stance = [false; LEG_COUNT];
        stance[2] = true;
        for _ in 0..100 {
            let (obs, mut t) = blocked(&cfg);
            g.apply(&obs, &mut t, &gains, &FWD, &stance, DT);
        }
        assert!(g.yielding()[2], "the stance leg yields");
        assert_eq!(g.clock_factor(), 1.0, "the clock runs on");
        for _ in 0..100 {
            let (obs, mut t) = blocked(&cfg);
            g.apply(&obs, &mut t, &gains, &FWD, &NO_STANCE, DT);
        }
        assert!((g.clock_factor() - cfg.walk.stall_clock_fraction).abs() < 1e-9);
    }
}
