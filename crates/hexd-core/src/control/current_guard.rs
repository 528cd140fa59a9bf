//! The current guard, pure: what each winding may carry, decided before the heat, not after it.
//!
//! A jammed leg at its drive's limit burns I²R of the most current its motor takes (≈ 110 W
//! here, 5.7 A through 3.38 Ω; 340 W at a 10 A limit on a stiffer bus): the winding, whose own
//! heat capacity is C_w = τ_w/R_wh ≈ 3.7 J/K, gains 30–90 K a second. A derate that follows
//! the temperature acts after the heat; by then the winding is past its warning level and the
//! robot is stuck where it is. Three stages, every cycle and in every armed state (the
//! behaviors, the over-temperature failsafe's reactive stand and sit, the fault hold and its
//! lowering alike):
//!
//! 1. **Thermal current budget.** Each axis's current limit is the largest current that, held
//!    for the next `safety.thermal_horizon_s`, keeps its winding at or below the warning level
//!    (`safety.temp_warn_fraction`·T_max), by the two-node thermal model started from the
//!    hotter of the drive's reading and the estimate
//!    ([`ThermalModel::power_budget_w`]): I_k = √(P*_k/R). Re-evaluated every cycle, the
//!    budget shrinks as the winding warms and reaches the steady-state current
//!    √((T_warn − T_amb)/((R_wh + R_ha)·R)) ≈ 1.6 A for the defaults; a cold winding is
//!    hardly limited (its budget over the default 1 s is ≈ 285 W, 9.2 A, above the 110 W a
//!    stall takes at 24 V; over 2 s it would be 6.6 A, which cut the transient currents a leg
//!    standing a 19° slope up needs, and the body sat down). So a winding
//!    cannot pass the warning level unless the model is wrong; the two stages below are for
//!    when it is.
//! 2. **Stalled legs let go.** A leg whose measured current stays at or above
//!    [`STALL_CURRENT_FRACTION`] of what it can take now (its budget, the drives' derated limit
//!    or the bus voltage's V/R, whichever is lowest) while it does not move
//!    toward its target (θ̇ in the target's direction < [`STALL_SPEED_RAD_S`], 0.1 rad/s; a leg the
//!    load drives backward is stuck too, but not one it drives along its target's own motion:
//!    that leg makes way along its path) short of a target (the behavior's, or the one its drive holds now: the safety stage's
//!    rate limit and joint clamp can keep the two apart) more than [`STALL_ERROR_RAD`] ahead of it for `safety.stall_release_s`
//!    (once counting, the count goes on while the current and the lead stay above
//!    [`STALL_HOLD_FRACTION`] of their thresholds) is stalled: for
//!    `safety.stall_backoff_s` its target is where the leg is, backed off by
//!    `safety.stall_backoff_rad` against the way it pushed, with no feed-forward, and its drive
//!    may take [`BACKOFF_CURRENT_FRACTION`] of that current — the leg yields to its load — and
//!    then the behavior's target and the full budget are let through again (the target
//!    rate-limited by the safety stage) for the next try. RHex's recirculation
//!    is the walks' own way round (their stall guard yields first, at half the stall current,
//!    so this one is the backstop every behavior has).
//! 3. **Limp.** A winding at the critical level (T_max − 5 K) whatever the budget says, or
//!    whose budget has fallen below [`LIMP_BUDGET_FRACTION`] of the drives' limit (it cannot
//!    carry a leg without passing the warning level), goes limp: current limit 0 and its target
//!    where the leg is, so no current flows into it. It takes current again once it has cooled
//!    below the warning level by the hysteresis. This is the last stage and it is absolute: no
//!    state commands current into a winding at or above T_max.
//!
//! The guard decides; the controller sends the limits (CANSimple Set_Limits per axis, on a
//! change only) and the supervisor reports limp legs on both links.

use crate::behavior::LegTargets;
use crate::config::{Config, LEG_COUNT};
use crate::model::thermal::ThermalModel;

use super::supervisor::{TEMP_CRITICAL_MARGIN_K, TEMP_HYSTERESIS_K};

/// A leg is at its limit when its measured current is at least this fraction of what it can
/// take now.
pub const STALL_CURRENT_FRACTION: f64 = 0.9;
/// … and not moving when slower than this, rad/s. Low: a leg standing the body up a steep
/// slope at its voltage limit creeps at a few tenths of a rad/s and must be let creep.
pub const STALL_SPEED_RAD_S: f64 = 0.1;
/// A leg backing off a stall may take this fraction of what it could take when it stalled:
/// its drive's limit, not only its target, says so, because a target drawn back does not undo
/// a velocity integrator wound up against the obstacle, and a leg that carries the body sinks
/// onto its neighbours for the back-off rather than holding it at the stall current.
pub const BACKOFF_CURRENT_FRACTION: f64 = 0.5;
/// … and blocked when its target is more than this far ahead of it, in the way it pushes, rad
/// (2.9°). A stiff drive saturates at a small error: on a randomised plant with the drive gains
/// ×1.91 a leg gathering into the walk's standing pose over a boulder sat at its current limit,
/// still, 0.07–0.08 rad short of its target for 0.96 s (`bench robust-walk --terrain
/// boulders:1`, trial 2), under the 0.1 rad this was. Within it a leg at its limit is holding
/// (its heat is the budget's business); beyond it the leg is pushing at something.
pub const STALL_ERROR_RAD: f64 = 0.05;
/// Once a leg's stall time is running, it keeps running while the leg stays at
/// [`STALL_HOLD_FRACTION`] of these thresholds (its current of [`STALL_CURRENT_FRACTION`], its
/// lead of [`STALL_ERROR_RAD`]): a blocked leg whose error or current reading dithers about the
/// threshold (current noise, a stiff drive settling a few degrees short) would otherwise restart
/// its count every few cycles and sit at its limit for twice the release time.
pub const STALL_HOLD_FRACTION: f64 = 0.8;
/// Below this fraction of the drives' current limit a budget carries no leg: the axis goes
/// limp rather than sag on a trickle of current.
pub const LIMP_BUDGET_FRACTION: f64 = 0.05;

/// What the guard needs of one cycle (measurements, not commands).
#[derive(Debug, Clone, Copy)]
pub struct GuardInput<'a> {
    /// The thermal estimate of each winding (telemetry's two-node models).
    pub thermal: &'a [ThermalModel; LEG_COUNT],
    /// Each winding's temperature as reported (the drive's thermistor, else the estimate), °C.
    pub winding_temp_c: &'a [f64; LEG_COUNT],
    /// Measured motor current (Iq) of each axis, A.
    pub current_a: &'a [f64; LEG_COUNT],
    /// The motor torque on each leg in its +θ direction, N·m: its sign is the way the leg
    /// pushes (Iq's sign is the motor's, which a mirrored leg turns round).
    pub torque_nm: &'a [f64; LEG_COUNT],
    pub angle_rad: &'a [f64; LEG_COUNT],
    pub velocity_rad_s: &'a [f64; LEG_COUNT],
    /// Fresh feedback (the safety stage holds a stale leg; the guard does not judge it).
    pub fresh: &'a [bool; LEG_COUNT],
    /// The drives' current limit now, thermally derated (`drive.current_limit_a`·derate), A.
    pub drive_limit_a: f64,
    /// What the bus voltage drives through a stalled winding, A.
    pub stall_current_a: f64,
    /// The limit each drive holds now (last sent), A: what "at its limit" is measured against
    /// (a budget that rose by less than the re-send step is not yet the drive's).
    pub held_limit_a: &'a [f64; LEG_COUNT],
    /// The target each drive holds now (the safety stage's last output), rad: what its current
    /// pushes toward. It can differ from the behavior's for long (the safety stage's rate limit
    /// and joint clamp), and a leg held short of it at the limit is as stalled as one short of
    /// the behavior's target.
    pub sent_target_rad: &'a [f64; LEG_COUNT],
}

/// One cycle's decisions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardOutput {
    /// The current limit each axis should hold now, A (0 for a limp axis).
    pub current_limit_a: [f64; LEG_COUNT],
    /// The thermal budget alone, A (before the drives' limit), for status.
    pub budget_a: [f64; LEG_COUNT],
    pub limp: [bool; LEG_COUNT],
    /// Legs backing off after a stall now.
    pub releasing: [bool; LEG_COUNT],
    /// Legs that went limp this cycle, and that stalled this cycle (for events).
    pub went_limp: [bool; LEG_COUNT],
    pub stalled: [bool; LEG_COUNT],
}

/// The guard's own settings (from `[safety]` and `[motor]`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct GuardSettings {
    horizon_s: f64,
    warn_c: f64,
    critical_c: f64,
    max_c: f64,
    resistance_ohm: f64,
    full_limit_a: f64,
    release_s: f64,
    backoff_s: f64,
    backoff_rad: f64,
}

impl GuardSettings {
    fn new(cfg: &Config) -> GuardSettings {
        let max_c = cfg.motor.max_temp_c;
        let warn_c = cfg.safety.temp_warn_fraction * max_c;
        GuardSettings {
            horizon_s: cfg.safety.thermal_horizon_s,
            warn_c,
            critical_c: (max_c - TEMP_CRITICAL_MARGIN_K).max(warn_c),
            max_c,
            resistance_ohm: cfg.motor.phase_resistance_ohm,
            full_limit_a: cfg.drive.current_limit_a,
            release_s: cfg.safety.stall_release_s,
            backoff_s: cfg.safety.stall_backoff_s,
            backoff_rad: cfg.safety.stall_backoff_rad,
        }
    }
}

/// The guard's state: per leg, how long it has been stalled, its back-off, limp or not.
#[derive(Debug, Clone)]
pub struct CurrentGuard {
    settings: GuardSettings,
    stalled_s: [f64; LEG_COUNT],
    /// Time left in each leg's back-off, s (0: not backing off).
    backoff_left_s: [f64; LEG_COUNT],
    backoff_target_rad: [f64; LEG_COUNT],
    /// The current limit of each leg's back-off, A.
    backoff_limit_a: [f64; LEG_COUNT],
    limp: [bool; LEG_COUNT],
    stalls: u32,
}

impl CurrentGuard {
    pub fn new(cfg: &Config) -> CurrentGuard {
        CurrentGuard {
            settings: GuardSettings::new(cfg),
            stalled_s: [0.0; LEG_COUNT],
            backoff_left_s: [0.0; LEG_COUNT],
            backoff_target_rad: [0.0; LEG_COUNT],
            backoff_limit_a: [0.0; LEG_COUNT],
            limp: [false; LEG_COUNT],
            stalls: 0,
        }
    }

    /// Live retuning: the legs' state stays.
    pub fn set_config(&mut self, cfg: &Config) {
        self.settings = GuardSettings::new(cfg);
    }

    /// Forget the stall state (disarmed: no current flows, nothing is stalled). Limp stays:
    /// it belongs to the winding's heat, not to the arming.
    pub fn reset(&mut self) {
        self.stalled_s = [0.0; LEG_COUNT];
        self.backoff_left_s = [0.0; LEG_COUNT];
    }

    /// Stalls let go so far.
    pub fn stalls(&self) -> u32 {
        self.stalls
    }

    pub fn limp(&self) -> [bool; LEG_COUNT] {
        self.limp
    }

    /// Legs backing off a stall now (at [`BACKOFF_CURRENT_FRACTION`] of their current).
    pub fn releasing(&self) -> [bool; LEG_COUNT] {
        std::array::from_fn(|k| self.backoff_left_s[k] > 0.0)
    }

    /// The current each axis may carry for the next horizon, A, from its thermal state.
    pub fn budget_a(&self, thermal: &ThermalModel, winding_temp_c: f64) -> f64 {
        let s = &self.settings;
        let p = thermal
            .with_winding_c(winding_temp_c)
            .power_budget_w(s.warn_c, s.horizon_s);
        (p / s.resistance_ohm).sqrt()
    }

    /// One cycle: the limits for the drives and, in `targets` (the behavior's, before the
    /// safety stage), the targets of limp and backing-off legs replaced.
    pub fn step(&mut self, inp: &GuardInput, targets: &mut LegTargets, dt_s: f64) -> GuardOutput {
        let s = self.settings;
        let dt = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        let mut out = GuardOutput {
            current_limit_a: [0.0; LEG_COUNT],
            budget_a: [0.0; LEG_COUNT],
            limp: [false; LEG_COUNT],
            releasing: [false; LEG_COUNT],
            went_limp: [false; LEG_COUNT],
            stalled: [false; LEG_COUNT],
        };
        let drive_limit = if inp.drive_limit_a.is_finite() {
            inp.drive_limit_a.clamp(0.0, s.full_limit_a)
        } else {
            0.0
        };
        for k in 0..LEG_COUNT {
            // A reading that is not a number is the hottest case, not the coolest.
            let t = inp.winding_temp_c[k];
            let t = if t.is_finite() { t } else { f64::INFINITY };
            let budget = if t.is_finite() {
                self.budget_a(&inp.thermal[k], t)
            } else {
                0.0
            };
            out.budget_a[k] = budget;
            let was = self.limp[k];
            let limp_now = t >= s.critical_c
                || budget < LIMP_BUDGET_FRACTION * s.full_limit_a
                || (was && t > s.warn_c - TEMP_HYSTERESIS_K);
            self.limp[k] = limp_now;
            out.went_limp[k] = limp_now && !was;
            if limp_now {
                out.limp[k] = true;
                self.stalled_s[k] = 0.0;
                self.backoff_left_s[k] = 0.0;
                targets.angle_rad[k] = inp.angle_rad[k];
                targets.velocity_rad_s[k] = 0.0;
                continue;
            }
            let limit = budget.min(drive_limit);
            out.current_limit_a[k] = limit;
            if !inp.fresh[k] {
                self.stalled_s[k] = 0.0;
                continue;
            }
            if self.backoff_left_s[k] > 0.0 {
                self.backoff_left_s[k] -= dt;
                out.releasing[k] = true;
                out.current_limit_a[k] = limit.min(self.backoff_limit_a[k]);
                targets.angle_rad[k] = self.backoff_target_rad[k];
                targets.velocity_rad_s[k] = 0.0;
                continue;
            }
            let held = inp.held_limit_a[k];
            let held = if held.is_finite() { held } else { limit };
            // The drive's firmware derates a hot winding on its own (its thermistor limits), below
            // what it was sent: a leg held there is at its limit all the same.
            let firmware = crate::model::motor::firmware_derated_limit_a(held, t, s.max_c);
            let can_take = held
                .min(firmware)
                .min(limit)
                .min(inp.stall_current_a.max(0.0));
            let i = inp.current_a[k];
            let hold = if self.stalled_s[k] > 0.0 {
                STALL_HOLD_FRACTION
            } else {
                1.0
            };
            let at_limit = i.is_finite() && i.abs() >= hold * STALL_CURRENT_FRACTION * can_take;
            // Stalled means pushing toward a target it cannot reach; a leg holding the body at
            // its limit within a few degrees of its target is holding, and its heat is the
            // budget's business.
            // "Not moving" is not making way toward the target: a leg at its limit that the
            // load drives backward (a toe against a face the body leans on) is as stuck as one
            // that stands still, and heats as fast. Judged against the behavior's target and
            // against the one the drive holds now: either may be the one it cannot reach.
            // A leg that moves with its target's own motion is making way along its path even
            // when its load drives it ahead of the target (braking at its limit while the body
            // it lowers comes down faster than the sit's ramp): it is not stuck, and backing it
            // off would only let the load drop faster.
            let v = inp.velocity_rad_s[k];
            let path_v = targets.velocity_rad_s[k];
            let riding =
                path_v.is_finite() && path_v != 0.0 && v * path_v.signum() >= STALL_SPEED_RAD_S;
            let stuck_short_of = |target: f64| {
                let error = target - inp.angle_rad[k];
                let still = v * error.signum() < STALL_SPEED_RAD_S && !riding;
                still && error.abs() > hold * STALL_ERROR_RAD && error * inp.torque_nm[k] > 0.0
            };
            let blocked =
                stuck_short_of(targets.angle_rad[k]) || stuck_short_of(inp.sent_target_rad[k]);
            if at_limit && blocked && can_take > 0.0 {
                self.stalled_s[k] += dt;
            } else {
                self.stalled_s[k] = 0.0;
            }
            if self.stalled_s[k] >= s.release_s {
                // Back off against the leg's push (its torque's sign in θ, not Iq's).
                let push = inp.torque_nm[k];
                let push = if push.is_finite() && push != 0.0 {
                    push
                } else {
                    i
                };
                self.stalled_s[k] = 0.0;
                self.backoff_left_s[k] = s.backoff_s;
                self.backoff_target_rad[k] = inp.angle_rad[k] - s.backoff_rad.copysign(push);
                self.backoff_limit_a[k] = BACKOFF_CURRENT_FRACTION * can_take;
                self.stalls = self.stalls.saturating_add(1);
                out.stalled[k] = true;
                out.releasing[k] = true;
                out.current_limit_a[k] = self.backoff_limit_a[k];
                targets.angle_rad[k] = self.backoff_target_rad[k];
                targets.velocity_rad_s[k] = 0.0;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    struct Legs {
        thermal: [ThermalModel; LEG_COUNT],
        temp: [f64; LEG_COUNT],
        current: [f64; LEG_COUNT],
        torque: [f64; LEG_COUNT],
        angle: [f64; LEG_COUNT],
        vel: [f64; LEG_COUNT],
        fresh: [bool; LEG_COUNT],
        /// The drives' own targets (NaN: none apart from the behavior's).
        sent: [f64; LEG_COUNT],
    }

    impl Legs {
        fn cold(cfg: &Config) -> Legs {
            Legs {
                thermal: std::array::from_fn(|_| ThermalModel::new(&cfg.motor)),
                temp: [cfg.motor.ambient_temp_c; LEG_COUNT],
                current: [0.0; LEG_COUNT],
                torque: [0.0; LEG_COUNT],
                angle: [0.3; LEG_COUNT],
                vel: [0.0; LEG_COUNT],
                fresh: [true; LEG_COUNT],
                sent: [f64::NAN; LEG_COUNT],
            }
        }

        fn input(&self) -> GuardInput<'_> {
            GuardInput {
                thermal: &self.thermal,
                winding_temp_c: &self.temp,
                current_a: &self.current,
                torque_nm: &self.torque,
                angle_rad: &self.angle,
                velocity_rad_s: &self.vel,
                fresh: &self.fresh,
                drive_limit_a: 10.0,
                stall_current_a: 5.7,
                held_limit_a: &[10.0; LEG_COUNT],
                sent_target_rad: &self.sent,
            }
        }
    }

    #[test]
    fn a_cold_winding_keeps_the_drives_limit_and_a_warm_one_gets_less() {
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        legs.thermal[2].winding_c = 85.0;
        legs.thermal[2].housing_c = 50.0;
        legs.temp[2] = 85.0;
        let mut t = LegTargets::hold([0.5; LEG_COUNT]);
        let o = g.step(&legs.input(), &mut t, DT);
        assert!(o.current_limit_a[0] > 5.7, "cold: {:?}", o.current_limit_a);
        assert!(
            o.current_limit_a[2] < 5.0 && o.current_limit_a[2] > 0.5,
            "{o:?}"
        );
        assert_eq!(o.limp, [false; LEG_COUNT]);
        assert_eq!(t.angle_rad, [0.5; LEG_COUNT], "nothing replaced");
    }

    /// A stalled winding fed its budget from the guard every cycle never passes the warning
    /// level, on the model the budget comes from.
    #[test]
    fn a_winding_held_at_its_budget_never_passes_the_warning_level() {
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        let warn = cfg.safety.temp_warn_fraction * cfg.motor.max_temp_c;
        let r = cfg.motor.phase_resistance_ohm;
        let mut hottest: f64 = 0.0;
        for _ in 0..(600.0 / DT) as usize {
            let mut t = LegTargets::hold([0.5; LEG_COUNT]);
            let o = g.step(&legs.input(), &mut t, DT);
            for k in 0..LEG_COUNT {
                // The worst case: the motor takes all it may (stall at the limit).
                let i = o.current_limit_a[k].min(5.7);
                legs.thermal[k].step(i * i * r, DT);
                legs.temp[k] = legs.thermal[k].winding_c;
                legs.current[k] = 0.0;
            }
            hottest = hottest.max(legs.temp[0]);
        }
        assert!(hottest <= warn + 1e-6, "hottest {hottest} °C, warn {warn}");
        assert!(
            hottest > warn - 1.0,
            "the budget uses the headroom: {hottest}"
        );
        assert_eq!(g.limp(), [false; LEG_COUNT]);
    }

    #[test]
    fn a_stalled_leg_backs_off_within_the_release_time_then_tries_again() {
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        legs.current[1] = 5.6; // at the 5.7 A stall current, not moving
        legs.torque[1] = 7.4; // pushing forward, toward its target 1.0 rad ahead
        // A mirrored leg: its motor's current negative while it pushes forward.
        legs.current[4] = -5.6;
        legs.torque[4] = 7.4;
        let mut released_at = None;
        for n in 0..200 {
            let mut t = LegTargets::hold([1.0; LEG_COUNT]);
            let o = g.step(&legs.input(), &mut t, DT);
            if o.stalled[1] {
                released_at = Some(n as f64 * DT);
                assert!((t.angle_rad[1] - (0.3 - cfg.safety.stall_backoff_rad)).abs() < 1e-12);
                assert!(o.stalled[4], "the mirrored leg stalls in the same cycle");
                assert!((t.angle_rad[4] - (0.3 - cfg.safety.stall_backoff_rad)).abs() < 1e-12);
                assert_eq!(t.angle_rad[0], 1.0, "other legs untouched");
                break;
            }
        }
        let at = released_at.expect("released");
        assert!(at <= cfg.safety.stall_release_s + DT && at <= 0.2, "{at}");
        // Backing off: held back for the back-off time, then the behavior's target again.
        legs.current[1] = 0.5;
        legs.current[4] = 0.5;
        let n_back = (cfg.safety.stall_backoff_s / DT).ceil() as usize;
        for _ in 0..n_back - 1 {
            let mut t = LegTargets::hold([1.0; LEG_COUNT]);
            let o = g.step(&legs.input(), &mut t, DT);
            assert!(o.releasing[1]);
            assert!(t.angle_rad[1] < 0.3);
            assert!((o.current_limit_a[1] - BACKOFF_CURRENT_FRACTION * 5.7).abs() < 1e-9);
            assert!(o.current_limit_a[0] > 5.7);
        }
        let mut t = LegTargets::hold([1.0; LEG_COUNT]);
        g.step(&legs.input(), &mut t, DT);
        let mut t = LegTargets::hold([1.0; LEG_COUNT]);
        let o = g.step(&legs.input(), &mut t, DT);
        assert!(!o.releasing[1]);
        assert_eq!(t.angle_rad[1], 1.0);
        assert_eq!(g.stalls(), 2, "leg 1 and the mirrored leg 4");
    }

    #[test]
    fn a_moving_leg_or_one_below_its_limit_is_not_stalled() {
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        legs.current[0] = 5.6;
        legs.torque[0] = 7.4;
        legs.vel[0] = 0.3; // at the limit but creeping (a stand-up on a steep slope)
        legs.current[1] = 4.0; // carrying load below the limit
        legs.torque[1] = 5.3;
        legs.current[2] = 5.6; // at the limit holding, 0.03 rad short of its target
        legs.torque[2] = 7.4;
        legs.angle[2] = 0.97;
        for _ in 0..400 {
            let mut t = LegTargets::hold([1.0; LEG_COUNT]);
            let o = g.step(&legs.input(), &mut t, DT);
            assert_eq!(o.releasing, [false; LEG_COUNT]);
        }
    }

    #[test]
    fn a_stiff_drive_at_its_limit_a_few_degrees_short_is_stalled() {
        // A stiff drive reaches its limit 0.075 rad (4.3°) short of its target: still and
        // pushing there, the leg is blocked, not holding.
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        legs.current[1] = 5.6;
        legs.torque[1] = -7.4;
        legs.angle[1] = 1.075;
        let mut released_at = None;
        for n in 0..200 {
            let mut t = LegTargets::hold([1.0; LEG_COUNT]);
            let o = g.step(&legs.input(), &mut t, DT);
            if o.stalled[1] {
                released_at = Some(n as f64 * DT);
                // Backed off against its push (negative torque): forward of where it is.
                assert!((t.angle_rad[1] - (1.075 + cfg.safety.stall_backoff_rad)).abs() < 1e-12);
                break;
            }
        }
        let at = released_at.expect("released");
        assert!(at <= cfg.safety.stall_release_s + DT, "{at}");
    }

    #[test]
    fn a_leg_at_its_limit_driven_backward_by_its_load_is_stalled() {
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        // Pushing forward at the stall current toward a target 0.7 rad ahead while the load
        // drives it backward at 0.4 rad/s: fast, but no way made.
        legs.current[3] = 5.6;
        legs.torque[3] = 7.4;
        legs.vel[3] = -0.4;
        // The same speed toward its target is a leg that moves (a stand-up creeping up a slope).
        legs.current[0] = 5.6;
        legs.torque[0] = 7.4;
        legs.vel[0] = 0.4;
        let mut released_at = None;
        for n in 0..200 {
            let mut t = LegTargets::hold([1.0; LEG_COUNT]);
            let o = g.step(&legs.input(), &mut t, DT);
            assert!(!o.releasing[0], "a leg making way is not stalled");
            if o.stalled[3] {
                released_at = Some(n as f64 * DT);
                assert!(
                    t.angle_rad[3] < legs.angle[3],
                    "backed off against its push"
                );
                break;
            }
        }
        let at = released_at.expect("released");
        assert!(at <= cfg.safety.stall_release_s + DT, "{at}");
    }

    #[test]
    fn a_leg_its_load_drives_along_its_targets_motion_is_not_stalled() {
        // The sit lowering the body: the ramp moves forward at 1 rad/s, the body's weight drives
        // leg 5 forward faster, 0.1 rad ahead of its target, and the leg brakes at its limit. It
        // makes way along its path: not stuck, and no back-off (which would drop the body).
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        legs.angle[5] = 1.1;
        legs.vel[5] = 1.5;
        legs.current[5] = -5.6;
        legs.torque[5] = -7.4;
        // The same leg held still at that point (a hold, no motion of its target) is stalled.
        legs.angle[4] = 1.1;
        legs.current[4] = -5.6;
        legs.torque[4] = -7.4;
        let mut stalled4 = false;
        for _ in 0..200 {
            let mut t = LegTargets::hold([1.0; LEG_COUNT]);
            t.velocity_rad_s[5] = 1.0;
            let o = g.step(&legs.input(), &mut t, DT);
            assert!(!o.releasing[5], "a leg riding its path is not stalled");
            stalled4 |= o.stalled[4];
        }
        assert!(stalled4, "the still leg is");
    }

    #[test]
    fn a_leg_held_short_of_the_drives_target_is_stalled_though_the_behaviors_is_on_it() {
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        // The reactive stand wants leg 3 where it is (1.89 rad); the drive still holds the
        // safety stage's 1.6 and pushes the blocked leg back at the stall current.
        legs.angle[3] = 1.89;
        legs.sent = legs.angle;
        legs.sent[3] = 1.6;
        legs.current[3] = -5.6;
        legs.torque[3] = -7.4;
        let mut released_at = None;
        for n in 0..200 {
            let mut t = LegTargets::hold(legs.angle);
            let o = g.step(&legs.input(), &mut t, DT);
            if o.stalled[3] {
                released_at = Some(n as f64 * DT);
                assert!(o.current_limit_a[3] <= BACKOFF_CURRENT_FRACTION * 5.7 + 1e-9);
                break;
            }
            assert_eq!(o.stalled, [false; LEG_COUNT]);
        }
        let at = released_at.expect("released");
        assert!(at <= cfg.safety.stall_release_s + DT, "{at}");
    }

    #[test]
    fn a_critical_winding_goes_limp_in_every_case_and_recovers_only_when_cool() {
        let cfg = Config::default();
        let mut g = CurrentGuard::new(&cfg);
        let mut legs = Legs::cold(&cfg);
        let crit = cfg.motor.max_temp_c - TEMP_CRITICAL_MARGIN_K;
        // The drive reads the winding critical although the estimate is cool (a model that is
        // wrong): the reading wins.
        legs.temp[4] = crit + 0.1;
        legs.current[4] = 3.0;
        let mut t = LegTargets::hold([1.0; LEG_COUNT]);
        let o = g.step(&legs.input(), &mut t, DT);
        assert!(o.limp[4] && o.went_limp[4]);
        assert_eq!(o.current_limit_a[4], 0.0);
        assert_eq!(t.angle_rad[4], legs.angle[4], "target where the leg is");
        assert_eq!(t.velocity_rad_s[4], 0.0);
        // A reading that is not a number is limp too.
        legs.temp[5] = f64::NAN;
        let o = g.step(&legs.input(), &mut t, DT);
        assert!(o.limp[5] && o.current_limit_a[5] == 0.0);
        legs.temp[5] = 25.0;
        // Cooling below critical is not enough: below the warning level less the hysteresis.
        let warn = cfg.safety.temp_warn_fraction * cfg.motor.max_temp_c;
        legs.temp[4] = warn;
        legs.thermal[4].winding_c = warn - 10.0;
        legs.thermal[4].housing_c = 40.0;
        let o = g.step(&legs.input(), &mut t, DT);
        assert!(o.limp[4] && !o.went_limp[4]);
        legs.temp[4] = warn - TEMP_HYSTERESIS_K - 5.0;
        let o = g.step(&legs.input(), &mut t, DT);
        assert!(!o.limp[4], "{o:?}");
        assert!(o.current_limit_a[4] > 0.0);
        // Disarming keeps the limp state of a hot winding.
        legs.temp[3] = crit + 1.0;
        g.step(&legs.input(), &mut t, DT);
        g.reset();
        assert!(g.limp()[3]);
    }
}
