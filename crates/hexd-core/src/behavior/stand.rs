//! Open-loop stand: the paper's "normal" stand and the baseline every result is compared against.
//!
//! Every leg goes from where it is to `stand.angle_rad` along a minimum-jerk ramp lasting
//! `stand.duration_s`, then holds that angle forever. The ramp waits for its slowest leg
//! (`stand.wait_lag_rad`): a leg whose motor cannot lift its corner as fast as the ramp (on a
//! steep slope the downhill legs carry most of the weight, and a motor at stall gives what the
//! bus voltage drives through it) would otherwise be left behind while the others raise their
//! end of the body, and the body tips over the lagging corner. Nothing is measured: whatever the terrain
//! does to the leg torques, the position servos fight it — which is exactly the cost the reactive
//! stand removes.

use super::filter::{Ramp6, nearest_equivalent};
use super::{Behavior, BehaviorKind, BehaviorStatus, LegTargets, Observation};
use crate::config::{Config, LEG_COUNT};

/// A minimum-jerk move of all legs to one common pose, then a hold (shared by sit and stand).
#[derive(Debug, Clone)]
pub struct PoseRamp {
    pose_rad: f64,
    duration_s: f64,
    ramp: Ramp6,
}

impl PoseRamp {
    /// Start from the measured angles. Each leg goes to the copy of `pose_rad` (mod 2π) nearest
    /// to it, so a stand after walking (unwrapped angles, many turns) does not unwind the turns.
    pub fn new(pose_rad: f64, duration_s: f64, start: &[f64; LEG_COUNT]) -> PoseRamp {
        let end = std::array::from_fn(|k| nearest_equivalent(pose_rad, start[k]));
        PoseRamp {
            pose_rad,
            duration_s,
            ramp: Ramp6::new(*start, end, duration_s),
        }
    }

    /// Change pose or duration live: a changed pose starts a new ramp from the current target
    /// (so a PARAM_SET never makes a leg jump).
    pub fn retarget(&mut self, pose_rad: f64, duration_s: f64) {
        if pose_rad == self.pose_rad && duration_s == self.duration_s {
            return;
        }
        let (now, _) = self.ramp.sample();
        let end = std::array::from_fn(|k| nearest_equivalent(pose_rad, now[k]));
        self.pose_rad = pose_rad;
        self.duration_s = duration_s;
        self.ramp = Ramp6::new(now, end, duration_s);
    }

    /// The final pose of each leg.
    pub fn end(&self) -> [f64; LEG_COUNT] {
        self.ramp.end
    }

    /// The ramp has reached its end.
    pub fn done(&self) -> bool {
        self.ramp.done()
    }

    /// Advance by one cycle and return the targets.
    pub fn advance(&mut self, dt_s: f64) -> LegTargets {
        self.ramp.advance_targets(dt_s)
    }
}

/// A behavior that ramps every leg to one configured pose and holds it: the open-loop stand
/// (`stand.*`) and the sit (`sit.*`) differ only in which pose and duration they read.
#[derive(Debug, Clone)]
pub struct PoseBehavior {
    kind: BehaviorKind,
    ramp: PoseRamp,
    /// `stand.wait_lag_rad` for the stand; 0 for the sit, which must always finish (it is the
    /// safe fallback, and a jammed leg must not keep the body up).
    wait_lag_rad: f64,
    /// Ramp time lost to waiting so far, s (at most [`WAIT_BUDGET_FRACTION`] of the duration).
    waited_s: f64,
}

/// The stand waits for a lagging leg for at most this fraction of `stand.duration_s` in all: a
/// leg that cannot reach its target at all (blocked under the body, jammed) must not hold the
/// stand forever at its stall current; past the budget the stand goes on open loop.
pub const WAIT_BUDGET_FRACTION: f64 = 0.5;

/// The open-loop stand: every leg to `stand.angle_rad` over `stand.duration_s`, then hold.
pub type Stand = PoseBehavior;

impl PoseBehavior {
    /// The open-loop stand from the legs' current angles.
    pub fn stand(cfg: &Config, start: &Observation) -> PoseBehavior {
        PoseBehavior::new(BehaviorKind::Stand, cfg, start)
    }

    /// The sit from the legs' current angles.
    pub fn sit(cfg: &Config, start: &Observation) -> PoseBehavior {
        PoseBehavior::new(BehaviorKind::Sit, cfg, start)
    }

    fn new(kind: BehaviorKind, cfg: &Config, start: &Observation) -> PoseBehavior {
        let (angle_rad, duration_s) = Self::pose_of(kind, cfg);
        PoseBehavior {
            kind,
            ramp: PoseRamp::new(angle_rad, duration_s, &start.angle_rad),
            wait_lag_rad: Self::wait_of(kind, cfg),
            waited_s: 0.0,
        }
    }

    fn wait_of(kind: BehaviorKind, cfg: &Config) -> f64 {
        match kind {
            BehaviorKind::Sit => 0.0,
            _ => cfg.stand.wait_lag_rad,
        }
    }

    /// How fast the ramp runs this cycle, 0..=1: 1 while every online leg is within
    /// `wait_lag_rad` of its target, falling to 0 at twice that lag.
    fn pace(&self, obs: &Observation) -> f64 {
        let lag0 = self.wait_lag_rad;
        if lag0.is_nan()
            || lag0 <= 0.0
            || self.ramp.done()
            || self.waited_s >= WAIT_BUDGET_FRACTION * self.ramp.duration_s
        {
            return 1.0;
        }
        let (target, _) = self.ramp.ramp.sample();
        let lag = (0..LEG_COUNT)
            .filter(|&k| obs.online[k] && obs.angle_rad[k].is_finite())
            .map(|k| (target[k] - obs.angle_rad[k]).abs())
            .fold(0.0, f64::max);
        ((2.0 * lag0 - lag) / lag0).clamp(0.0, 1.0)
    }

    fn pose_of(kind: BehaviorKind, cfg: &Config) -> (f64, f64) {
        match kind {
            BehaviorKind::Sit => (cfg.sit.angle_rad, cfg.sit.duration_s),
            _ => (cfg.stand.angle_rad, cfg.stand.duration_s),
        }
    }

    /// The pose each leg ends in (the copy of the configured angle nearest its start).
    pub fn pose(&self) -> [f64; LEG_COUNT] {
        self.ramp.end()
    }
}

impl Behavior for PoseBehavior {
    fn kind(&self) -> BehaviorKind {
        self.kind
    }

    fn step(&mut self, obs: &Observation, dt_s: f64) -> LegTargets {
        let pace = self.pace(obs);
        self.waited_s += dt_s.max(0.0) * (1.0 - pace);
        let mut t = self.ramp.advance(dt_s * pace);
        for v in &mut t.velocity_rad_s {
            *v *= pace;
        }
        t
    }

    fn status(&self) -> BehaviorStatus {
        BehaviorStatus {
            converged: self.ramp.done(),
            ..BehaviorStatus::default()
        }
    }

    fn set_config(&mut self, cfg: &Config) {
        self.wait_lag_rad = Self::wait_of(self.kind, cfg);
        let (angle_rad, duration_s) = Self::pose_of(self.kind, cfg);
        self.ramp.retarget(angle_rad, duration_s);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::f64::consts::TAU;

    pub(crate) fn obs_at(angle_rad: [f64; LEG_COUNT]) -> Observation {
        Observation {
            time_s: 0.0,
            angle_rad,
            velocity_rad_s: [0.0; LEG_COUNT],
            torque_nm: [0.0; LEG_COUNT],
            online: [true; LEG_COUNT],
            winding_temp_c: [25.0; LEG_COUNT],
            current_limit_a: [10.0; LEG_COUNT],
            body: None,
        }
    }

    #[test]
    fn stand_ramps_to_the_pose_at_the_duration_and_holds() {
        let mut cfg = Config::default();
        cfg.stand.angle_rad = 0.1;
        cfg.stand.duration_s = 1.5;
        let start = [1.6, 1.5, 1.7, 1.6, 1.6, 1.4];
        let obs = obs_at(start);
        let mut b = Stand::stand(&cfg, &obs);
        let dt = 0.005;
        let mut prev = start;
        let mut t = 0.0;
        while t < 1.5 - 1e-9 {
            // Legs that follow their targets: the ramp never waits.
            let out = b.step(&obs_at(prev), dt);
            t += dt;
            for k in 0..LEG_COUNT {
                // Monotone toward the pose, never past it.
                assert!(out.angle_rad[k] <= prev[k] + 1e-12);
                assert!(out.angle_rad[k] >= 0.1 - 1e-12);
                assert!(out.velocity_rad_s[k] <= 1e-12);
            }
            prev = out.angle_rad;
        }
        for a in prev {
            assert!((a - 0.1).abs() < 1e-9, "{prev:?}");
        }
        assert!(b.status().converged);
        for _ in 0..1000 {
            let out = b.step(&obs, dt);
            assert_eq!(out.angle_rad, [0.1; 6]);
            assert_eq!(out.velocity_rad_s, [0.0; 6]);
        }
    }

    #[test]
    fn the_stand_waits_for_a_leg_that_lags_and_the_sit_does_not() {
        let cfg = Config::default();
        assert_eq!(cfg.stand.wait_lag_rad, 0.15);
        let start = [1.6; 6];
        let dt = 0.005;
        // Leg 2 is stuck at its start; the others follow their targets.
        let run = |b: &mut PoseBehavior, steps: usize| {
            let mut out = LegTargets::hold(start);
            for _ in 0..steps {
                let mut seen = out.angle_rad;
                seen[2] = 1.6;
                out = b.step(&obs_at(seen), dt);
            }
            out
        };
        let mut stand = Stand::stand(&cfg, &obs_at(start));
        // 1 s: unhindered, the ramp would be 1.26 rad down; it slowed as leg 2 fell behind and
        // all but stopped short of twice the wait lag, the others waiting there.
        let held = run(&mut stand, 200);
        assert!(!stand.status().converged);
        let lag = 1.6 - held.angle_rad[0];
        assert!((0.2..=0.3 + 1e-9).contains(&lag), "lag {lag}");
        // Once leg 2 moves again the ramp goes on and finishes.
        let mut out = held;
        for _ in 0..1000 {
            out = stand.step(&obs_at(out.angle_rad), dt);
        }
        assert!(stand.status().converged);
        assert_eq!(out.angle_rad, [0.0; 6]);
        // A leg that never moves holds the stand for at most half its duration in all.
        let mut stand = Stand::stand(&cfg, &obs_at(start));
        run(&mut stand, 400); // 2.0 s
        assert!(!stand.status().converged);
        run(&mut stand, 60); // 2.3 s > 1.5 s · (1 + WAIT_BUDGET_FRACTION)
        assert!(stand.status().converged);
        // An offline leg is not waited for.
        let mut stand = Stand::stand(&cfg, &obs_at(start));
        let mut out = LegTargets::hold(start);
        for _ in 0..400 {
            let mut o = obs_at(out.angle_rad);
            o.angle_rad[2] = 1.6;
            o.online[2] = false;
            out = stand.step(&o, dt);
        }
        assert!(stand.status().converged);
        // The sit is the safe fallback: it finishes whatever a leg does.
        let mut sit = PoseBehavior::sit(&cfg, &obs_at([0.0; 6]));
        let mut out = LegTargets::hold([0.0; 6]);
        for _ in 0..400 {
            let mut seen = out.angle_rad;
            seen[2] = 0.0;
            out = sit.step(&obs_at(seen), dt);
        }
        assert!(sit.status().converged);
        // Off (0): the stand does not wait either.
        let mut c = cfg.clone();
        c.stand.wait_lag_rad = 0.0;
        let mut stand = Stand::stand(&c, &obs_at(start));
        run(&mut stand, 400);
        assert!(stand.status().converged);
    }

    #[test]
    fn stand_is_smooth_no_jump_at_start() {
        let cfg = Config::default();
        let start = [1.6; 6];
        let mut b = Stand::stand(&cfg, &obs_at(start));
        let out = b.step(&obs_at(start), 0.005);
        for k in 0..LEG_COUNT {
            assert!((out.angle_rad[k] - start[k]).abs() < 1e-4);
            assert!(out.velocity_rad_s[k].abs() < 0.05);
        }
    }

    #[test]
    fn stand_after_walking_goes_to_the_nearest_copy() {
        let cfg = Config::default();
        let start = [-12.3, -12.6, -9.5, -12.4, -9.3, -12.0];
        let mut b = Stand::stand(&cfg, &obs_at(start));
        let mut out = b.step(&obs_at(start), 0.005);
        for _ in 0..400 {
            out = b.step(&obs_at(out.angle_rad), 0.005);
        }
        for k in 0..LEG_COUNT {
            let r = out.angle_rad[k] / TAU;
            assert!((r - r.round()).abs() < 1e-9, "{out:?}");
            assert!((out.angle_rad[k] - start[k]).abs() <= TAU / 2.0 + 1e-9);
        }
    }

    #[test]
    fn retuning_the_pose_moves_smoothly() {
        let mut cfg = Config::default();
        let obs = obs_at([0.0; 6]);
        let mut b = Stand::stand(&cfg, &obs);
        for _ in 0..400 {
            b.step(&obs, 0.005);
        }
        cfg.stand.angle_rad = 0.2;
        b.set_config(&cfg);
        let mut out = b.step(&obs, 0.005);
        assert!(out.angle_rad[0] < 0.01);
        for _ in 0..400 {
            out = b.step(&obs_at(out.angle_rad), 0.005);
        }
        assert!((b.step(&obs_at(out.angle_rad), 0.005).angle_rad[0] - 0.2).abs() < 1e-9);
    }
}
