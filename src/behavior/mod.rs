//! Behaviors: pure functions of the observation, one `step` per control cycle.
//!
//! Sign conventions (shared with the simulator and telemetry):
//! - θ_k (`angle_rad`): leg angle in the body frame, 0 = straight down, + swings the toe forward
//!   (+x). Converted from motor turns with the leg's `direction` and the gear ratio
//!   (`crate::model::motor_turns_to_leg_rad`).
//! - τ_k (`torque_nm`): torque the *motor* applies to the leg about the hip, in the +θ direction,
//!   N·m at the leg: τ = direction · Kt · N · Iq. Positive Iq produces positive torque in motor
//!   turns. At quasi-static equilibrium it balances the load torque the ground puts on the leg.

use crate::config::LEG_COUNT;
pub use crate::control::api::BehaviorKind;

/// What a behavior sees each cycle (already converted to leg units).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Loop time, s.
    pub time_s: f64,
    /// Measured leg angles θ_k, rad.
    pub angle_rad: [f64; LEG_COUNT],
    /// Measured leg velocities, rad/s.
    pub velocity_rad_s: [f64; LEG_COUNT],
    /// Motor torque on each leg (from Iq, unfiltered), N·m.
    pub torque_nm: [f64; LEG_COUNT],
    /// Axis has fresh feedback and is in closed loop.
    pub online: [bool; LEG_COUNT],
}

/// What a behavior asks for: position targets with velocity feed-forward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegTargets {
    pub angle_rad: [f64; LEG_COUNT],
    pub velocity_rad_s: [f64; LEG_COUNT],
}

impl LegTargets {
    /// Hold the given angles still.
    pub fn hold(angle_rad: [f64; LEG_COUNT]) -> LegTargets {
        LegTargets {
            angle_rad,
            velocity_rad_s: [0.0; LEG_COUNT],
        }
    }
}

/// Extra status a behavior can report (reactive stand convergence, walk phase …).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BehaviorStatus {
    pub converged: bool,
    pub converge_time_s: Option<f64>,
    pub reengagements: u32,
}

/// A behavior. Implementations are pure: no I/O, no clocks; time comes in `obs` and `dt_s`.
pub trait Behavior: Send {
    fn kind(&self) -> BehaviorKind;
    /// One control cycle.
    fn step(&mut self, obs: &Observation, dt_s: f64) -> LegTargets;
    /// Progress report for telemetry.
    fn status(&self) -> BehaviorStatus {
        BehaviorStatus::default()
    }
}
