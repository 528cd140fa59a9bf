//! Safety stage, pure: every behavior's output passes through here before it reaches the drives
//! (ros2_control's "limits as their own stage").
//!
//! In order:
//! 1. non-finite targets are replaced by the previous target (a behavior bug must not reach a
//!    motor);
//! 2. joint limits: standing behaviors keep |θ − 2πn| ≤ `robot.joint_limit_rad` (paper: the
//!    standing range U, about the nearest whole leg turn n since walking recirculates the legs).
//!    A target already outside the range (standing up from sit) may move in but not further
//!    out: it is never farther from its own nearest whole turn than the previous target was
//!    from that turn. Walking's angle is unbounded; sit folds the legs beyond the standing range by design;
//! 3. rate limit: a target may move at most `safety.max_leg_rate_rad_s · derate · dt` per cycle
//!    and the velocity feed-forward is clamped to the same speed — a behavior cannot ask for a
//!    jump, and a hot motor moves more slowly (less acceleration current);
//! 4. stale feedback → hold: a leg without fresh feedback keeps its previous target with zero
//!    feed-forward, because moving an axis whose position we cannot see is blind.
//!
//! The torque/current limit is enforced by the drives themselves (`drive.current_limit_a`); this
//! stage computes the derated current limit to send them ([`SafetyOutput::current_limit_a`]).

use crate::behavior::{BehaviorKind, LegTargets};
use crate::config::{Config, LEG_COUNT};
use std::f64::consts::TAU;

/// What the safety stage changed this cycle (for telemetry and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SafetyReport {
    /// Legs whose target was clamped to the joint limit.
    pub joint_limited: [bool; LEG_COUNT],
    /// Legs whose target change was rate-limited.
    pub rate_limited: [bool; LEG_COUNT],
    /// Legs held because their feedback is stale.
    pub held: [bool; LEG_COUNT],
    /// Legs whose target was not a finite number.
    pub non_finite: [bool; LEG_COUNT],
}

/// Result of one pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyOutput {
    pub targets: LegTargets,
    /// Current limit the drives should use now, A (`drive.current_limit_a · derate`).
    pub current_limit_a: f64,
    pub report: SafetyReport,
}

/// Limits taken from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    pub joint_limit_rad: f64,
    pub max_rate_rad_s: f64,
    pub current_limit_a: f64,
    pub derate_min_fraction: f64,
}

impl SafetyLimits {
    pub fn from_config(cfg: &Config) -> SafetyLimits {
        SafetyLimits {
            joint_limit_rad: cfg.robot.joint_limit_rad,
            max_rate_rad_s: cfg.safety.max_leg_rate_rad_s,
            current_limit_a: cfg.drive.current_limit_a,
            derate_min_fraction: cfg.safety.derate_min_fraction,
        }
    }
}

/// The stage's state: the last targets it let through.
#[derive(Debug, Clone)]
pub struct SafetyStage {
    limits: SafetyLimits,
    last: Option<[f64; LEG_COUNT]>,
    /// Per leg, the whole turn a standing target outside the range heads for, rad: fixed by
    /// its first step out there, so it only ever comes in toward that one turn.
    heading_turn_rad: [Option<f64>; LEG_COUNT],
}

/// How far past the joint limit a target may sit and still count as on its edge, rad: the
/// clamp's own `centre + limit` read back after many whole turns rounds a few ulps out. Public:
/// whoever checks the stage's output against the range (the fault campaign's standing check)
/// must allow the same tolerance.
pub const EDGE_TOLERANCE_RAD: f64 = 1e-9;

/// Does this behavior live inside the standing joint range?
pub fn joint_limited(kind: BehaviorKind) -> bool {
    kind.is_stand()
}

impl SafetyStage {
    pub fn new(cfg: &Config) -> SafetyStage {
        SafetyStage {
            limits: SafetyLimits::from_config(cfg),
            last: None,
            heading_turn_rad: [None; LEG_COUNT],
        }
    }

    pub fn set_config(&mut self, cfg: &Config) {
        self.limits = SafetyLimits::from_config(cfg);
    }

    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Forget the previous targets: the next pass starts from the measured angles (after arming,
    /// a fault hold or any time the drives were not following our targets).
    pub fn reset(&mut self) {
        self.last = None;
        self.heading_turn_rad = [None; LEG_COUNT];
    }

    /// The targets last let through, if any.
    pub fn last_targets(&self) -> Option<&[f64; LEG_COUNT]> {
        self.last.as_ref()
    }

    /// The drives' current limit at this derating factor, A (`drive.current_limit_a`·derate,
    /// the factor floored at `safety.derate_min_fraction`, as [`SafetyStage::apply`] uses it).
    pub fn current_limit_a(&self, derate: f64) -> f64 {
        self.limits.current_limit_a * self.clamp_derate(derate)
    }

    fn clamp_derate(&self, derate: f64) -> f64 {
        if derate.is_finite() {
            derate.clamp(self.limits.derate_min_fraction.max(1e-3), 1.0)
        } else {
            self.limits.derate_min_fraction.max(1e-3)
        }
    }

    /// Filter one cycle's targets.
    ///
    /// `measured_rad` seeds the rate limiter after a reset; `fresh[k]` is false for a leg whose
    /// feedback is stale; `derate` ∈ (0, 1] scales speed and current limit.
    pub fn apply(
        &mut self,
        kind: BehaviorKind,
        wanted: &LegTargets,
        measured_rad: &[f64; LEG_COUNT],
        fresh: &[bool; LEG_COUNT],
        derate: f64,
        dt_s: f64,
    ) -> SafetyOutput {
        let derate = self.clamp_derate(derate);
        let prev = *self.last.get_or_insert(*measured_rad);
        let max_rate = self.limits.max_rate_rad_s * derate;
        let max_step = max_rate * dt_s.max(0.0);
        let lim = self.limits.joint_limit_rad;
        let mut report = SafetyReport::default();
        let mut out = LegTargets::hold(prev);
        for k in 0..LEG_COUNT {
            if !fresh[k] {
                report.held[k] = true;
                out.angle_rad[k] = prev[k];
                out.velocity_rad_s[k] = 0.0;
                continue;
            }
            let mut th = wanted.angle_rad[k];
            let mut vff = wanted.velocity_rad_s[k];
            if !th.is_finite() {
                report.non_finite[k] = true;
                th = prev[k];
            }
            if !vff.is_finite() {
                report.non_finite[k] = true;
                vff = 0.0;
            }
            if joint_limited(kind) {
                // Relative to the nearest whole leg turn (after walking a leg may stand at
                // θ ≈ 2π·n), and never tighter than where the previous target already was:
                // a leg outside the range (sit → stand) may come in but not go further out.
                // The turn is the one nearest the *wanted* target: a leg half a turn from
                // any (limp after a disarm mid-stride) stands toward whichever turn the stand
                // chose from the measured angle, which may be on the other side of the ±π
                // ridge from the previous target. Measured from the previous target's turn,
                // the first step across the ridge looked like moving out and the clamp held
                // the leg there for good (found by the fault campaign).
                // A previous target inside the range of its own turn stays inside it, whatever
                // turn the wanted target is nearest: the current guard's back-off puts a leg's
                // target on the leg, and a leg that a stalled walk left half a turn behind its
                // target (then paused into the stand) is nearer the next turn, so measured from
                // the wanted target's turn the stage let the target walk out of the range
                // toward it (found by a 24-hour fault campaign).
                let prev_centre = TAU * (prev[k] / TAU).round();
                // (A target the clamp put on the edge is inside: its rounding is not a step out.)
                // Outside, the turn is the wanted target's at the first step out there, and it
                // stays that turn until the target is in: a wanted target that changes its turn
                // on the way (a back-off onto a leg left far behind, and back) turned the target
                // round mid-way (found by 12-hour fault campaigns).
                let outside = (prev[k] - prev_centre).abs() > lim + EDGE_TOLERANCE_RAD;
                let centre = if !outside {
                    self.heading_turn_rad[k] = None;
                    prev_centre
                } else {
                    self.heading_turn_rad[k].unwrap_or(TAU * (th / TAU).round())
                };
                let bound = lim.max((prev[k] - centre).abs());
                let rel = th - centre;
                if rel.abs() > bound {
                    report.joint_limited[k] = true;
                    th = centre + rel.clamp(-bound, bound);
                }
                // The first step out there fixes the turn: the next one in its direction.
                if outside && self.heading_turn_rad[k].is_none() && th != prev[k] {
                    let turns = prev[k] / TAU;
                    let turn = if th > prev[k] {
                        turns.ceil()
                    } else {
                        turns.floor()
                    };
                    self.heading_turn_rad[k] = Some(TAU * turn);
                }
            }
            if !joint_limited(kind) {
                self.heading_turn_rad[k] = None;
            }
            let step = th - prev[k];
            if step.abs() > max_step {
                report.rate_limited[k] = true;
                th = prev[k] + max_step.copysign(step);
            }
            out.angle_rad[k] = th;
            out.velocity_rad_s[k] = vff.clamp(-max_rate, max_rate);
        }
        self.last = Some(out.angle_rad);
        SafetyOutput {
            targets: out,
            current_limit_a: self.limits.current_limit_a * derate,
            report,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    fn stage() -> SafetyStage {
        SafetyStage::new(&Config::default())
    }

    #[test]
    fn joint_limit_applies_to_standing_only() {
        let mut s = stage();
        let lim = 30f64.to_radians();
        let zero = [0.0; LEG_COUNT];
        // Start at the limit so the rate limiter is not what clamps.
        let start = [lim; LEG_COUNT];
        let wanted = LegTargets::hold([0.9; LEG_COUNT]);
        let o = s.apply(
            BehaviorKind::ReactiveStand,
            &wanted,
            &start,
            &[true; 6],
            1.0,
            DT,
        );
        assert!(o.targets.angle_rad.iter().all(|&a| (a - lim).abs() < 1e-12));
        assert!(o.report.joint_limited.iter().all(|&b| b));
        // Walking may go past the standing range (rate-limited only).
        let mut s = stage();
        let o = s.apply(
            BehaviorKind::Walk,
            &LegTargets::hold([0.01; 6]),
            &zero,
            &[true; 6],
            1.0,
            DT,
        );
        assert_eq!(o.targets.angle_rad, [0.01; 6]);
        let mut s = stage();
        let o = s.apply(BehaviorKind::Walk, &wanted, &start, &[true; 6], 1.0, DT);
        assert!(o.targets.angle_rad.iter().all(|&a| a > lim));
        assert!(!o.report.joint_limited[0]);
    }

    /// A leg half a turn from both neighbouring whole turns stands toward the one the stand
    /// chose, across the ±π ridge; before, the clamp measured from the previous target's turn
    /// held it just short of the ridge for ever (a campaign finding: a leg left pointing up).
    #[test]
    fn a_leg_near_half_a_turn_may_cross_to_the_other_turn() {
        let mut s = stage();
        let start = [-3.13; LEG_COUNT]; // nearest turn: 0
        let mut prev = start;
        s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold(start),
            &start,
            &[true; 6],
            1.0,
            DT,
        );
        // The stand ramps from −3.15 (nearest turn: −2π) to −2π.
        let mut th = -3.15;
        for _ in 0..400 {
            th = (th - 0.01f64).max(-TAU);
            let o = s.apply(
                BehaviorKind::Stand,
                &LegTargets::hold([th; LEG_COUNT]),
                &prev,
                &[true; 6],
                1.0,
                DT,
            );
            prev = o.targets.angle_rad;
        }
        assert!((prev[0] + TAU).abs() < 1e-9, "stuck at {}", prev[0]);
        // Still: a target may not move away from its own turn.
        let o = s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold([-TAU + 0.9; LEG_COUNT]),
            &prev,
            &[true; 6],
            1.0,
            DT,
        );
        assert!(o.report.joint_limited[0]);
    }

    #[test]
    fn rate_limit_bounds_each_step_and_feed_forward() {
        let mut s = stage(); // 25 rad/s · 5 ms = 0.125 rad per cycle
        let zero = [0.0; LEG_COUNT];
        let mut wanted = LegTargets::hold([2.0; LEG_COUNT]);
        wanted.velocity_rad_s = [100.0; LEG_COUNT];
        let o = s.apply(BehaviorKind::Walk, &wanted, &zero, &[true; 6], 1.0, DT);
        assert!((o.targets.angle_rad[0] - 0.125).abs() < 1e-12);
        assert_eq!(o.targets.velocity_rad_s[0], 25.0);
        assert!(o.report.rate_limited[0]);
        // The limiter integrates from its own last output, not from the measurement.
        let o = s.apply(BehaviorKind::Walk, &wanted, &zero, &[true; 6], 1.0, DT);
        assert!((o.targets.angle_rad[0] - 0.25).abs() < 1e-12);
        // Derated to 0.5: half the step.
        let o = s.apply(BehaviorKind::Walk, &wanted, &zero, &[true; 6], 0.5, DT);
        assert!((o.targets.angle_rad[0] - 0.3125).abs() < 1e-12);
        assert!((o.current_limit_a - 5.0).abs() < 1e-12);
        // Backwards too.
        let o = s.apply(
            BehaviorKind::Walk,
            &LegTargets::hold([-5.0; 6]),
            &zero,
            &[true; 6],
            1.0,
            DT,
        );
        assert!((o.targets.angle_rad[0] - 0.1875).abs() < 1e-12);
    }

    #[test]
    fn derate_is_floored() {
        let mut s = stage();
        let o = s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold([0.0; 6]),
            &[0.0; 6],
            &[true; 6],
            0.0,
            DT,
        );
        assert!((o.current_limit_a - 3.0).abs() < 1e-12, "floor 0.3 · 10 A");
        let o = s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold([0.0; 6]),
            &[0.0; 6],
            &[true; 6],
            f64::NAN,
            DT,
        );
        assert!((o.current_limit_a - 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_target_outside_the_range_keeps_heading_for_its_first_turn() {
        // Out at −0.94 rad from turn 0 and heading in; then the wanted target changes to the
        // turn at −2π (nearer it from there). The target does not turn round.
        let mut s = stage();
        let start = [-0.94; LEG_COUNT];
        let o = s.apply(
            BehaviorKind::ReactiveStand,
            &LegTargets::hold([-0.5; 6]),
            &start,
            &[true; 6],
            1.0,
            DT,
        );
        let mut last = o.targets.angle_rad[0];
        assert!(last > -0.94);
        for _ in 0..400 {
            let o = s.apply(
                BehaviorKind::ReactiveStand,
                &LegTargets::hold([-4.0; 6]),
                &start,
                &[true; 6],
                1.0,
                DT,
            );
            let t = o.targets.angle_rad[0];
            assert!(t.abs() <= last.abs() + 1e-12, "{t} after {last}");
            last = t;
        }
        // A walk in between forgets the heading.
        let _ = s.apply(
            BehaviorKind::Walk,
            &LegTargets::hold([-4.0; 6]),
            &start,
            &[true; 6],
            1.0,
            DT,
        );
        assert_eq!(s.heading_turn_rad, [None; LEG_COUNT]);
    }

    #[test]
    fn a_target_on_the_edge_of_the_range_after_many_turns_stays_on_it() {
        // As the campaign found it: 82 turns back, the clamp puts the target on the edge, and
        // the rounding of the next cycle's check must not read that as outside.
        let lim = 30f64.to_radians();
        let centre = -82.0 * TAU;
        let mut s = stage();
        let start = [centre - lim + 0.01; LEG_COUNT];
        for _ in 0..400 {
            let o = s.apply(
                BehaviorKind::ReactiveStand,
                &LegTargets::hold([centre - 3.4; 6]),
                &start,
                &[true; 6],
                1.0,
                DT,
            );
            let rel = o.targets.angle_rad[0] - centre;
            assert!(rel.abs() <= lim + 1e-9, "{rel}");
        }
    }

    #[test]
    fn a_target_inside_the_range_stays_inside_though_the_wanted_one_is_nearer_another_turn() {
        // The target stands in range of turn 0; the wanted target (a back-off onto a leg left
        // half a turn behind) is nearest the turn at −2π. The target stays within the range
        // of its own turn.
        let lim = 30f64.to_radians();
        let mut s = stage();
        let start = [-0.43; LEG_COUNT];
        let mut last = 0.0;
        for _ in 0..400 {
            let o = s.apply(
                BehaviorKind::ReactiveStand,
                &LegTargets::hold([-3.4; 6]),
                &start,
                &[true; 6],
                1.0,
                DT,
            );
            last = o.targets.angle_rad[0];
            assert!(last.abs() <= lim + 1e-12, "{last}");
        }
        assert!((last + lim).abs() < 1e-12, "{last}");
    }

    #[test]
    fn joint_limit_lets_a_leg_come_in_and_wraps_whole_turns() {
        let lim = 30f64.to_radians();
        // Standing up from sit (1.6 rad): coming in is fine, going further out is not.
        let mut s = stage();
        let sit = [1.6; LEG_COUNT];
        let o = s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold([1.55; 6]),
            &sit,
            &[true; 6],
            1.0,
            DT,
        );
        assert_eq!(o.targets.angle_rad, [1.55; 6]);
        assert!(!o.report.joint_limited[0]);
        let o = s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold([1.7; 6]),
            &sit,
            &[true; 6],
            1.0,
            DT,
        );
        assert!((o.targets.angle_rad[0] - 1.55).abs() < 1e-12);
        assert!(o.report.joint_limited[0]);
        // After walking two turns the range is centred on 4π.
        let mut s = stage();
        let c = 2.0 * TAU;
        let start = [c + 0.4; LEG_COUNT];
        let o = s.apply(
            BehaviorKind::ReactiveStand,
            &LegTargets::hold([c + 0.6; 6]),
            &start,
            &[true; 6],
            1.0,
            DT,
        );
        assert!((o.targets.angle_rad[0] - (c + lim)).abs() < 1e-12);
        let o = s.apply(
            BehaviorKind::ReactiveStand,
            &LegTargets::hold([c + 0.45; 6]),
            &start,
            &[true; 6],
            1.0,
            DT,
        );
        assert!((o.targets.angle_rad[0] - (c + 0.45)).abs() < 1e-12);
    }

    #[test]
    fn stale_leg_is_held() {
        let mut s = stage();
        let start = [0.1; LEG_COUNT];
        s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold(start),
            &start,
            &[true; 6],
            1.0,
            DT,
        );
        let mut fresh = [true; LEG_COUNT];
        fresh[2] = false;
        let mut wanted = LegTargets::hold([0.15; LEG_COUNT]);
        wanted.velocity_rad_s = [1.0; LEG_COUNT];
        let o = s.apply(BehaviorKind::Stand, &wanted, &start, &fresh, 1.0, DT);
        assert_eq!(o.targets.angle_rad[2], 0.1);
        assert_eq!(o.targets.velocity_rad_s[2], 0.0);
        assert!(o.report.held[2]);
        assert_eq!(o.targets.angle_rad[1], 0.15);
        assert_eq!(o.targets.velocity_rad_s[1], 1.0);
    }

    #[test]
    fn non_finite_targets_never_pass() {
        let mut s = stage();
        let start = [0.2; LEG_COUNT];
        let mut wanted = LegTargets::hold(start);
        wanted.angle_rad[0] = f64::NAN;
        wanted.velocity_rad_s[1] = f64::INFINITY;
        let o = s.apply(BehaviorKind::Walk, &wanted, &start, &[true; 6], 1.0, DT);
        assert_eq!(o.targets.angle_rad[0], 0.2);
        assert_eq!(o.targets.velocity_rad_s[1], 0.0);
        assert!(o.report.non_finite[0] && o.report.non_finite[1]);
    }

    #[test]
    fn reset_reseeds_from_measurement() {
        let mut s = stage();
        s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold([0.0; 6]),
            &[0.0; 6],
            &[true; 6],
            1.0,
            DT,
        );
        s.reset();
        let o = s.apply(
            BehaviorKind::Stand,
            &LegTargets::hold([0.45; 6]),
            &[0.4; 6],
            &[true; 6],
            1.0,
            DT,
        );
        assert_eq!(o.targets.angle_rad, [0.45; 6]);
    }
}
