//! What crosses between the control loop and the operator links (HTTP, MAVLink).
//!
//! Commands go in on a bounded channel and each gets exactly one answer; the latest state comes
//! out as a [`Snapshot`] on a `watch` channel. Nothing else is shared (ARCHITECTURE.md §2). These
//! are the types; the channels that carry them are in `hexd_control::control::api`, which
//! re-exports all of this.

pub use crate::behavior::BehaviorKind;
pub use crate::params::ParamValue;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Supervisor top-level state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SystemState {
    /// Drives being configured; no command accepted yet.
    Starting,
    /// Disarmed: axes idle.
    Standby,
    /// Armed: axes in closed loop, behaviors run.
    Active,
    /// A failsafe tripped; see `faults`. Clears by disarming once the cause is gone.
    Fault,
}

/// Who sent a command (for events and per-link bookkeeping).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum CommandSource {
    Http,
    Mavlink,
    Internal,
}

/// Ground-station link state as the MAVLink endpoint sees it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct GcsLinkState {
    /// The ground station (`mavlink.gcs_system_id`, `mavlink.extra_gcs_system_ids`, MAV_TYPE_GCS)
    /// is in the table and the failsafe has not fired since its last heartbeat.
    pub connected: bool,
    /// Stations currently in the table: every node heard, ground station or not.
    pub stations: u32,
    /// Age of the newest ground-station heartbeat, s (other nodes' heartbeats do not count);
    /// `None` if none was ever seen.
    pub last_heartbeat_age_s: Option<f64>,
    /// The failsafe fired and has not been cleared by a new heartbeat.
    pub failsafe_active: bool,
}

/// Operator commands. Every one is answered with [`CommandOutcome`].
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Switch behavior (through the supervisor's transition table).
    SetBehavior(BehaviorKind),
    /// Arm (axes to closed loop) or disarm (axes idle).
    Arm(bool),
    /// Walking speed and turn, each in −1..=1 (negative speed walks backward).
    Walk { speed: f64, turn: f64 },
    /// Pause-and-stand: while walking, reactive stand in place.
    Pause,
    /// Back to the walk behavior that was paused.
    Resume,
    /// Set parameters by name (see `crate::params`); all or nothing.
    SetParams(Vec<(String, f64)>),
    /// The ground-station link changed (informational; always accepted).
    GcsLink(GcsLinkState),
    /// Ground-station heartbeat lost for FS_GCS_TIMEOUT: pause if walking.
    GcsLost,
    /// Emergency stop: all axes idle now, enter fault.
    Estop,
    /// Leg calibration: every leg is being held at `angle_rad` (e.g. 0 = toes straight down,
    /// in a jig); make each drive's encoder read that. Only while disarmed with every axis
    /// online, and |angle_rad| ≤ π.
    Calibrate { angle_rad: f64 },
}

/// Why a command was refused. Maps to HTTP 409/422/503 and MAVLink DENIED/TEMPORARILY_REJECTED/
/// FAILED.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RefusalKind {
    /// Not allowed in the current state (HTTP 409, MAV_RESULT_DENIED).
    Denied,
    /// Not now, try again later, e.g. still starting or mid-transition (HTTP 409,
    /// MAV_RESULT_TEMPORARILY_REJECTED).
    TemporarilyRejected,
    /// A well-formed but invalid value (HTTP 422, MAV_RESULT_DENIED).
    InvalidValue,
    /// The control loop did not answer in time (HTTP 503, MAV_RESULT_FAILED).
    Unavailable,
}

/// A refusal with the supervisor's reason.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Refusal {
    pub kind: RefusalKind,
    pub reason: String,
}

impl Refusal {
    pub fn denied(reason: impl Into<String>) -> Refusal {
        Refusal {
            kind: RefusalKind::Denied,
            reason: reason.into(),
        }
    }
    pub fn temporarily(reason: impl Into<String>) -> Refusal {
        Refusal {
            kind: RefusalKind::TemporarilyRejected,
            reason: reason.into(),
        }
    }
    pub fn invalid(reason: impl Into<String>) -> Refusal {
        Refusal {
            kind: RefusalKind::InvalidValue,
            reason: reason.into(),
        }
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.reason)
    }
}

/// The answer to a command: accepted, or refused with a reason.
pub type CommandOutcome = Result<(), Refusal>;

/// Body attitude relative to gravity, rad, in the aviation sense MAVLink's ATTITUDE uses:
/// `pitch_rad` positive nose up, `roll_rad` positive right side down, `yaw_rad` heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Attitude {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
}

/// The IMU as the snapshot reports it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ImuStatus {
    /// `imu.source` as configured (`none`, `sim`, `mavlink:…`).
    pub source: String,
    /// fresh, stale or lost (always lost with `imu.source = "none"`).
    pub freshness: crate::model::attitude::ImuFreshness,
    /// Age of the latest sample, s; `None` before the first.
    pub age_s: Option<f64>,
    /// Body roll and pitch rates of the latest sample, rad/s (0 when the source sends none).
    pub roll_rate_rad_s: f64,
    pub pitch_rate_rad_s: f64,
    /// Body tilt from upright (the angle between the body's up axis and the vertical), rad.
    pub tilt_rad: Option<f64>,
    /// The walks' tilt guard: clock factor now (1 = not slowing).
    pub tilt_clock_factor: f64,
}

/// Whole-robot power and energy.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct PowerSnapshot {
    /// Σ Iq²·R over the six motors now, W (the paper's static cost; no three-phase factor).
    pub copper_loss_w: f64,
    /// The same, averaged over the last 1 s, W.
    pub copper_loss_w_avg: f64,
    /// Electrical power from the drives' bus readings, Σ V·I, W.
    pub electrical_w: f64,
    /// Mean bus voltage reported by the online drives, V.
    pub bus_voltage_v: f64,
    /// Σ bus current of the drives, A.
    pub bus_current_a: f64,
    /// Electrical energy since start, J.
    pub energy_j: f64,
    /// Copper-loss energy since start, J.
    pub copper_energy_j: f64,
    /// Charge drawn since start, C.
    pub charge_c: f64,
}

/// One leg.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LegSnapshot {
    pub index: usize,
    pub name: String,
    /// Measured leg angle, rad (0 straight down, + toe forward).
    pub angle_rad: f64,
    /// Commanded leg angle, rad.
    pub target_angle_rad: f64,
    pub velocity_rad_s: f64,
    /// Motor torque on the leg in the +θ direction, N·m (Iq·Kt·N·direction, filtered).
    pub torque_nm: f64,
    /// Measured Iq, A.
    pub current_a: f64,
    pub copper_loss_w: f64,
    pub copper_energy_j: f64,
    pub winding_temp_c: f64,
    /// `"drive"` when the drive reports a motor temperature, `"model"` for the thermal estimate.
    pub temp_source: String,
    /// The current limit this axis holds now, A: the thermal budget (what, held for
    /// `safety.thermal_horizon_s`, keeps the winding below the warning level), the derated
    /// drive limit, or 0 while limp.
    pub current_limit_a: f64,
    /// The winding is at its thermal limit: the axis carries no current until it cools.
    pub limp: bool,
    pub online: bool,
    /// The CAN bus this leg's drive is on (`legs[k].bus`, e.g. `can0`).
    pub bus: String,
    /// ODrive axis state name, e.g. `CLOSED_LOOP_CONTROL`.
    pub axis_state: String,
    /// Active axis error names.
    pub axis_errors: Vec<String>,
}

/// Control-loop timing.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LoopStats {
    pub rate_hz: f64,
    pub cycles: u64,
    pub overruns: u64,
    /// Compute time of the last cycle, µs.
    pub cycle_time_us: f64,
    /// Median and p99 compute time over the last few seconds, µs.
    pub cycle_time_us_p50: f64,
    pub cycle_time_us_p99: f64,
}

/// One CAN bus (`legs[k].bus`): its legs, link and counters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BusStats {
    /// Bus name, e.g. `can1`.
    pub bus: String,
    /// Indices of the legs on it.
    pub legs: Vec<usize>,
    /// Its transport, e.g. `socketcand://127.0.0.1:29536/can1`.
    pub interface: String,
    /// Frames can flow on this bus now.
    pub connected: bool,
    /// Worst-case load of this bus's configured traffic, fraction of the bitrate.
    pub bus_load: f64,
    pub frames_sent: u64,
    pub frames_received: u64,
    /// Online → offline transitions of this bus's axes.
    pub timeouts: u64,
    pub send_errors: u64,
    /// The most recent link problem of this bus, in words (kept after recovery).
    pub last_error: Option<String>,
}

/// CAN counters: the whole robot (every bus summed) and each bus.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CanStats {
    /// Every bus's transport, joined by `, ` (one unless the legs are split).
    pub interface: String,
    pub frames_sent: u64,
    pub frames_received: u64,
    pub malformed: u64,
    pub unknown_ids: u64,
    pub timeouts: u64,
    pub send_errors: u64,
    /// Worst-case bus load of the configured traffic on the most loaded bus, fraction of the
    /// bitrate.
    pub bus_load: f64,
    /// Frames can flow on every bus: the socketcand link is up / the SocketCAN controller is not bus-off
    /// (always true for sim).
    pub connected: bool,
    /// Error frames reported by the CAN controller (SocketCAN: bus errors, error-passive,
    /// bus-off, restarts).
    pub error_frames: u64,
    /// The most recent link problem, in words (kept after recovery).
    pub last_error: Option<String>,
    /// Each bus, in the order of the legs' first appearance.
    pub buses: Vec<BusStats>,
}

/// Reactive-stand progress.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReactiveStatus {
    pub converged: bool,
    /// Time from (re-)engagement to convergence, s.
    pub converge_time_s: Option<f64>,
    /// Number of automatic re-engagements after a disturbance.
    pub reengagements: u32,
    /// Times the guard backed off (cost rose above its value at engagement, or a growing
    /// oscillation) and halved the gains; the events say why.
    pub backoffs: u32,
}

/// What the walks' compliant tracking is doing (zeros and 1s when not walking compliantly).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct WalkingStatus {
    /// Stalls detected since the walk started (a leg near its current limit, behind its clock).
    pub stalls: u32,
    /// The latest stall, in words.
    pub last_stall: Option<String>,
    /// Indices of the legs yielding now (bounded demand until they catch up with their clock).
    pub yielding_legs: Vec<usize>,
    /// Speed factor the hottest winding imposes now (1 = full speed).
    pub heat_speed_factor: f64,
    /// Clock-rate factor a yielding leg imposes now (1 = none).
    pub stall_clock_factor: f64,
}

impl Default for WalkingStatus {
    fn default() -> Self {
        WalkingStatus {
            stalls: 0,
            last_stall: None,
            yielding_legs: Vec::new(),
            heat_speed_factor: 1.0,
            stall_clock_factor: 1.0,
        }
    }
}

/// A supervisor event (transition, fault, failsafe, convergence…). Ids increase by one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Event {
    pub id: u64,
    pub time_s: f64,
    /// `info`, `warning`, `critical` or `emergency`.
    pub severity: Severity,
    pub text: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Severity {
    Info,
    Warning,
    Critical,
    Emergency,
}

/// Everything the links report, published once per control cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Snapshot {
    /// Loop time, s (simulated time in lockstep).
    pub time_s: f64,
    pub state: SystemState,
    pub behavior: BehaviorKind,
    pub armed: bool,
    /// An arm command would be accepted now (armed included): the supervisor's own pre-arm
    /// check (drives online without axis errors, no winding at T_max, not starting, not in
    /// fault, no calibration settling). MAVLink reports it as SYS_STATUS PREARM_CHECK.
    pub armable: bool,
    pub paused: bool,
    /// The walk behavior a pause will resume.
    pub paused_behavior: Option<BehaviorKind>,
    /// Active faults, human readable.
    pub faults: Vec<String>,
    /// Active warnings (e.g. over-temperature at 80 % of T_max).
    pub warnings: Vec<String>,
    /// A motor is above the warning temperature.
    pub over_temp_warning: bool,
    /// Current walk command after ramping, in the command's units (−1..1): the speed command
    /// whose clock rate the walk runs at now (it ramps up from 0 at start, brakes to 0 on stop,
    /// and reads lower while heat slows the walk). 0 while turning in place.
    pub walk_speed: f64,
    /// Current turn command after ramping (−1..1). Turning in place, the ramped turn whose clock
    /// rate the sides run at.
    pub walk_turn: f64,
    pub reactive: ReactiveStatus,
    /// The walks' compliant tracking (`walk.tracking = "compliant"`).
    pub walking: WalkingStatus,
    /// Times a leg stalled at its current limit and let go (every behavior; the current
    /// guard's count since start).
    pub stall_releases: u32,
    pub power: PowerSnapshot,
    pub legs: Vec<LegSnapshot>,
    /// Body attitude from the IMU (`imu.source`) while it is fresh or stale; `None` without an
    /// IMU or when it is lost.
    pub attitude: Option<Attitude>,
    /// The attitude source and how current it is.
    pub imu: ImuStatus,
    pub gcs: GcsLinkState,
    #[serde(rename = "loop")]
    pub loop_stats: LoopStats,
    pub can: CanStats,
    /// Current parameter values (shared, cheap to clone).
    #[serde(skip)]
    #[schema(ignore)]
    pub params: Arc<Vec<ParamValue>>,
    /// Recent events, oldest first (shared, cheap to clone).
    #[serde(skip)]
    #[schema(ignore)]
    pub events: Arc<Vec<Event>>,
}

impl Snapshot {
    /// The snapshot before the first control cycle: starting, sitting, disarmed, legs offline.
    pub fn initial(cfg: &crate::config::Config) -> Snapshot {
        Snapshot {
            time_s: 0.0,
            state: SystemState::Starting,
            behavior: BehaviorKind::Sit,
            armed: false,
            armable: false,
            paused: false,
            paused_behavior: None,
            faults: Vec::new(),
            warnings: Vec::new(),
            over_temp_warning: false,
            walk_speed: 0.0,
            walk_turn: 0.0,
            walking: WalkingStatus::default(),
            stall_releases: 0,
            reactive: ReactiveStatus::default(),
            power: PowerSnapshot::default(),
            legs: cfg
                .legs
                .iter()
                .enumerate()
                .map(|(index, leg)| LegSnapshot {
                    index,
                    name: leg.name.clone(),
                    angle_rad: 0.0,
                    target_angle_rad: 0.0,
                    velocity_rad_s: 0.0,
                    torque_nm: 0.0,
                    current_a: 0.0,
                    copper_loss_w: 0.0,
                    copper_energy_j: 0.0,
                    winding_temp_c: cfg.motor.ambient_temp_c,
                    temp_source: "model".into(),
                    current_limit_a: cfg.drive.current_limit_a,
                    limp: false,
                    online: false,
                    bus: cfg.leg_bus_name(index),
                    axis_state: "UNDEFINED".into(),
                    axis_errors: Vec::new(),
                })
                .collect(),
            attitude: None,
            imu: ImuStatus {
                source: cfg.imu.source.clone(),
                ..ImuStatus::default()
            },
            gcs: GcsLinkState::default(),
            loop_stats: LoopStats {
                rate_hz: cfg.control.rate_hz,
                ..LoopStats::default()
            },
            can: CanStats {
                interface: cfg.can.interface.clone(),
                buses: cfg
                    .buses()
                    .into_iter()
                    .map(|b| BusStats {
                        interface: b.interface.with_channel(&b.name).to_string(),
                        bus: b.name,
                        legs: b.legs,
                        ..BusStats::default()
                    })
                    .collect(),
                ..CanStats::default()
            },
            params: Arc::new(crate::params::values(cfg)),
            events: Arc::new(Vec::new()),
        }
    }
}

/// The OpenAPI schema of [`BehaviorKind`], written here with the link types (the HTTP edge's
/// `hexd_links::http::openapi` cannot implement a foreign trait for a foreign type) so the pure
/// behavior layer carries no schema derive: a string enum of the wire names.
impl utoipa::PartialSchema for BehaviorKind {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        utoipa::openapi::ObjectBuilder::new()
            .schema_type(utoipa::openapi::schema::Type::String)
            .description(Some(
                "The five behaviors (sit is the start state; stand is the open-loop baseline).",
            ))
            .enum_values(Some(BehaviorKind::ALL.map(BehaviorKind::name)))
            .into()
    }
}

impl utoipa::ToSchema for BehaviorKind {}
