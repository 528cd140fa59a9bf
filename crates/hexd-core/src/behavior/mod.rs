//! Behaviors: pure functions of the observation, one `step` per control cycle.
//!
//! Sign conventions (shared with the simulator and telemetry):
//! - θ_k (`angle_rad`): leg angle in the body frame, 0 = straight down, + swings the toe forward
//!   (+x). Converted from motor turns with the leg's `direction` and the gear ratio
//!   (`crate::model::motor_turns_to_leg_rad`).
//! - τ_k (`torque_nm`): torque the *motor* applies to the leg about the hip, in the +θ direction,
//!   N·m at the leg: τ = direction · Kt · N · Iq. Positive Iq produces positive torque in motor
//!   turns. At quasi-static equilibrium it balances the load torque the ground puts on the leg.

use crate::config::{Config, LEG_COUNT};

pub mod compliance;
pub(crate) mod filter;
pub(crate) mod inversion;
pub(crate) mod phase_adapter;
pub(crate) mod reactive_stand;
pub mod reactive_walk;
pub(crate) mod sit;
pub(crate) mod stand;
pub mod tilt_guard;
pub mod walk;

pub use reactive_stand::{PauseStand, ReactiveStand};
pub use sit::Sit;
pub use stand::Stand;
pub use walk::{Walk, WalkResume};

/// The five behaviors. Their wire names (`name`, the serde form) are the HTTP contract; the
/// MAVLink custom-mode numbers live with the MAVLink mapping, and the OpenAPI schema at the
/// HTTP edge, so this pure layer knows neither link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BehaviorKind {
    Sit,
    Stand,
    ReactiveStand,
    Walk,
    ReactiveWalk,
}

impl BehaviorKind {
    pub const ALL: [BehaviorKind; 5] = [
        BehaviorKind::Sit,
        BehaviorKind::Stand,
        BehaviorKind::ReactiveStand,
        BehaviorKind::Walk,
        BehaviorKind::ReactiveWalk,
    ];

    /// The wire name (`reactive_stand`, …).
    pub fn name(self) -> &'static str {
        match self {
            BehaviorKind::Sit => "sit",
            BehaviorKind::Stand => "stand",
            BehaviorKind::ReactiveStand => "reactive_stand",
            BehaviorKind::Walk => "walk",
            BehaviorKind::ReactiveWalk => "reactive_walk",
        }
    }

    pub fn from_name(name: &str) -> Option<BehaviorKind> {
        BehaviorKind::ALL.into_iter().find(|b| b.name() == name)
    }

    /// Walking behaviors (the ones pause applies to).
    pub fn is_walk(self) -> bool {
        matches!(self, BehaviorKind::Walk | BehaviorKind::ReactiveWalk)
    }

    /// Standing behaviors (the ones a walk may start from).
    pub fn is_stand(self) -> bool {
        matches!(self, BehaviorKind::Stand | BehaviorKind::ReactiveStand)
    }
}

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
    /// Winding temperature of each motor (telemetry's estimate or the thermistor), °C.
    pub winding_temp_c: [f64; LEG_COUNT],
    /// The most current a drive can push through a blocked leg's motor now, A: the current
    /// limit the drives hold (`drive.current_limit_a`, thermally derated) or what the measured
    /// bus voltage drives through the stalled winding (`model::motor::stall_current_a`: 5.7 A
    /// at 24 V for the defaults), whichever is lower.
    pub current_limit_a: [f64; LEG_COUNT],
    /// The body's attitude while the IMU is fresh (`imu.stale_s`), else `None`: the walks'
    /// tilt guard and their upside-down check read it; nothing acts on a stale attitude.
    pub body: Option<crate::model::attitude::ImuSample>,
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
    /// The reactive stand's guard backed off (count and the last reason), if it ever did.
    pub backoff: Option<reactive_stand::Backoff>,
    /// The walks' compliant tracking: stalls, yielding legs, slowdowns.
    pub walk: Option<WalkStatus>,
    /// The reactive stand: the body's attitude (a fresh IMU's) when it started and now, so its
    /// "lean up" on a slope shows.
    pub body_tilt: Option<BodyTilt>,
}

/// Body roll and pitch at a behavior's start and now, rad (aviation convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyTilt {
    pub start_roll_rad: f64,
    pub start_pitch_rad: f64,
    pub roll_rad: f64,
    pub pitch_rad: f64,
}

impl BodyTilt {
    /// "body pitch +9.8° → +4.1°, roll +0.2° → +0.1°".
    pub fn describe(&self) -> String {
        format!(
            "body pitch {:+.1}° → {:+.1}°, roll {:+.1}° → {:+.1}°",
            self.start_pitch_rad.to_degrees(),
            self.pitch_rad.to_degrees(),
            self.start_roll_rad.to_degrees(),
            self.roll_rad.to_degrees()
        )
    }
}

/// What the walks' compliant tracking ([`compliance`]) is doing.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WalkStatus {
    /// The latest stall (and how many so far), if any.
    pub stall: Option<compliance::StallReport>,
    /// Legs yielding now.
    pub yielding: [bool; LEG_COUNT],
    /// Speed factor the hottest winding imposes now (1 = none).
    pub heat_speed_factor: f64,
    /// Clock-rate factor a yielding leg imposes now (1 = none).
    pub stall_clock_factor: f64,
    /// Set once the leg torques say the robot is upside down (its legs loaded in flight;
    /// [`inversion::FootingWatch`]): the reason.
    #[serde(default)]
    pub off_feet: Option<String>,
    /// Clock-rate factor the tilt guard imposes now (1 = none; [`tilt_guard`]).
    #[serde(default = "one")]
    pub tilt_clock_factor: f64,
    /// Set once the tilt guard found the body at its pitch or roll limit: the reason (the
    /// supervisor then pauses the walk into the reactive stand).
    #[serde(default)]
    pub tilt_stop: Option<String>,
}

fn one() -> f64 {
    1.0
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
    /// Drive gains this behavior wants per axis now (the walks' compliant tracking); `None` =
    /// the stiff `[drive]` gains, which the controller restores.
    fn drive_gains(&self) -> Option<[compliance::DriveGains; LEG_COUNT]> {
        None
    }
    /// Live retuning (PARAM_SET / PATCH /params): take the new gains without restarting.
    fn set_config(&mut self, _cfg: &Config) {}
    /// Operator walk command, speed and turn each in −1..=1 (walks only; others ignore it).
    /// Negative speed walks backward; positive turn turns left (counter-clockwise from above).
    fn set_walk_command(&mut self, _speed: f64, _turn: f64) {}
    /// For walks (and a paused walk): what resume needs to continue it.
    fn walk_resume(&self) -> Option<WalkResume> {
        None
    }
    /// Standing still on all legs (a walk after its stop sequence; always true for the others).
    fn is_settled(&self) -> bool {
        true
    }
    /// Ramped walk state for telemetry: (speed in the command's units −1..1, i.e. the command
    /// whose clock rate the walk runs at now, after its acceleration bound and heat slowing;
    /// turn).
    fn walk_state(&self) -> (f64, f64) {
        (0.0, 0.0)
    }
}

/// Create a behavior starting from the measured state `start` (nothing jumps: every behavior
/// begins where the legs are). `resume` continues a paused walk (ignored by the others).
pub fn make(
    kind: BehaviorKind,
    cfg: &Config,
    start: &Observation,
    resume: Option<&WalkResume>,
) -> Box<dyn Behavior> {
    match kind {
        BehaviorKind::Sit => Box::new(Sit::sit(cfg, start)),
        BehaviorKind::Stand => Box::new(Stand::stand(cfg, start)),
        BehaviorKind::ReactiveStand => Box::new(ReactiveStand::new(cfg, start)),
        BehaviorKind::Walk => Box::new(Walk::new(cfg, start, resume)),
        BehaviorKind::ReactiveWalk => Box::new(reactive_walk::reactive_walk(cfg, start, resume)),
    }
}

/// Pause-and-stand: stop the walk in place (the clock brakes and every leg ends in stance, as on a
/// speed-0 command) and then run the reactive stand from there. The returned behavior reports
/// the walk's kind while the walk is still stopping (the legs are recirculating: walking limits
/// apply), then `ReactiveStand`; it keeps the walk's [`WalkResume`] for resume:
/// `make(r.kind, cfg, obs, Some(&r))` with `r = paused.walk_resume()`.
/// A behavior that is not a walk is replaced by a reactive stand from `obs` directly.
pub fn pause(walk: Box<dyn Behavior>, cfg: &Config, obs: &Observation) -> Box<dyn Behavior> {
    Box::new(PauseStand::new(walk, cfg, obs))
}
