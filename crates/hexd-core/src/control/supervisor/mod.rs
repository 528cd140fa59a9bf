//! Supervisor, pure: the system state machine, the behavior transition table, arming,
//! pause/resume and the failsafe table ([`failsafe`]); the event log is [`events`].
//!
//! It decides; the controller acts. Every call that changes something leaves [`Actions`] for
//! the controller to carry out (arm the drives, switch behavior, hold for a fault …), so this
//! module has no I/O and is tested exhaustively without drives.
//!
//! # System states
//! `starting` (drives being set up; only informational commands, walk presets, params and estop
//! are accepted) → `standby` (disarmed, axes idle, behavior is always `sit`) → `active` (armed,
//! behaviors run) → `fault` (a failsafe tripped or estop; the axes that still answer hold where
//! they are, or sit once a winding is critical). A fault clears by disarming once its cause is gone (estop is cleared by the disarm
//! itself, an axis fault when that axis is online and error-free again).
//!
//! # Behavior transitions (when active) — see [`transition_rule`]
//! | from \ to        | sit | stand | reactive_stand | walk | reactive_walk |
//! |------------------|-----|-------|----------------|------|---------------|
//! | sit              | =   | yes   | no (stand first) | no (stand first) | no (stand first) |
//! | stand            | yes | =     | yes            | yes  | yes           |
//! | reactive_stand   | yes | yes   | =              | yes  | yes           |
//! | walk             | no (stop first) | yes | yes  | =    | yes           |
//! | reactive_walk    | no (stop first) | yes | yes  | yes  | =             |
//!
//! `=` is accepted and changes nothing (idempotent). Disarmed, only `sit` is accepted
//! ("sit → stand needs arming"). While any motor is at T_max only `sit` and `reactive_stand`
//! are accepted (and resume is refused).
//!
//! # Disarm while standing
//! Disarm is always accepted (it is the operator's way to make the robot limp, and refusing a
//! safety action is worse than a drop of a few centimetres onto the belly), but when the robot
//! is not sitting a warning event says the body drops.
//!
//! # Failsafes ([`Supervisor::check`], every cycle)
//! Each is a row of the failsafe table ([`failsafe::FAILSAFES`], rendered as
//! `docs/failsafes.md`), evaluated in its order with one precedence rule; in short:
//! - stale feedback (no encoder frame for `safety.stale_cycles` cycles) → the safety stage holds
//!   that leg and a warning names it: a few lost frames are not a fault;
//! - an axis offline (nothing for `can.drive_timeout_ms`), reporting an axis error, or dropping
//!   out of closed loop while armed → `fault` in that same cycle, naming the leg and the error;
//!   the controller holds the other axes at their current positions;
//! - winding temperature ≥ `safety.temp_warn_fraction`·T_max → warning, event and a derating
//!   factor (1 at the warning level, linearly down to `safety.derate_min_fraction` at the
//!   critical level); at the critical level, T_max − [`TEMP_CRITICAL_MARGIN_K`] (the drives trip
//!   at T_max itself), a standing or walking robot switches to reactive stand (the stance with
//!   the least copper loss) and only sit / reactive stand are accepted until it cools;
//! - a critical winding while in `fault` with the axes held ([`Supervisor::lowering_in_fault`])
//!   → the healthy axes leave the hold and sit (the body is lowered onto its belly, where the
//!   hip torques are near zero), once per fault; the state stays `fault` and the faulted axes
//!   stay as they are. Holding a loaded stance has no thermal relief: without this the held
//!   legs heat on to the drives' own T_max trip and the robot drops uncontrolled;
//! - GCS lost while walking → pause-and-stand.

use crate::behavior::{BehaviorKind, BehaviorStatus};
use crate::config::{Config, LEG_COUNT, ValidConfig};
use crate::control::api::{Event, GcsLinkState, Severity, SystemState};
use std::sync::Arc;

mod checks;
mod commands;
mod events;
pub mod failsafe;
mod thermal;
mod transitions;

pub use events::{EventLog, MAX_EVENTS};

pub use thermal::{TEMP_CRITICAL_MARGIN_K, TEMP_HYSTERESIS_K, TempLevel, Thresholds};
pub use transitions::transition_rule;

/// After arming, an axis has this long to reach closed loop before "not in closed loop" is a
/// fault, s (the drives need a few heartbeats to switch state).
pub const ARM_GRACE_S: f64 = 0.5;

/// After a calibration the drives need a moment before their encoder estimates (which arming
/// takes as the first targets) carry the new zero: arming is refused for this long, s.
pub const CALIBRATE_SETTLE_S: f64 = 0.1;

/// Axis health for one cycle, from the drive layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Health {
    /// The axis answers: heartbeat and encoder feedback younger than `can.drive_timeout_ms`.
    /// An axis that is not online is a fault while armed.
    pub online: [bool; LEG_COUNT],
    /// Encoder feedback older than `safety.stale_cycles` cycles: the safety stage holds the leg
    /// (a short gap, e.g. lost frames, is not yet a fault; it becomes one at `drive_timeout_ms`).
    pub stale: [bool; LEG_COUNT],
    /// The leg's CAN bus link is down (socketcand connection lost, bus-off): nothing it
    /// reports can arrive. Its axis is stale at once and offline after `can.drive_timeout_ms`,
    /// as a silent drive; warnings and faults then name the bus.
    pub link_down: [bool; LEG_COUNT],
    /// Active axis error bits (0 = none).
    pub axis_errors: [u32; LEG_COUNT],
    /// Axis reports CLOSED_LOOP_CONTROL.
    pub closed_loop: [bool; LEG_COUNT],
    /// Winding temperature, °C.
    pub winding_temp_c: [f64; LEG_COUNT],
}

impl Health {
    /// Everything fine at the given temperature (tests, and the state before the first poll).
    pub fn nominal(temp_c: f64) -> Health {
        Health {
            online: [true; LEG_COUNT],
            stale: [false; LEG_COUNT],
            link_down: [false; LEG_COUNT],
            axis_errors: [0; LEG_COUNT],
            closed_loop: [false; LEG_COUNT],
            winding_temp_c: [temp_c; LEG_COUNT],
        }
    }
}

/// A behavior switch for the controller to carry out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Switch {
    pub kind: BehaviorKind,
    pub how: SwitchHow,
}

/// How the controller builds the next behavior.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SwitchHow {
    /// A fresh behavior from the measured pose.
    Start,
    /// Stop the current walk in place, then reactive stand (`behavior::pause`).
    Pause,
    /// Continue the paused walk (`behavior::make` with the pause's `WalkResume`).
    Resume,
}

/// What the controller must do after a supervisor call. Cleared by [`Supervisor::take_actions`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Actions {
    /// Put the axes into closed loop.
    pub arm: bool,
    /// Put the axes into idle.
    pub disarm: bool,
    /// Emergency stop the axes.
    pub estop: bool,
    /// Start this behavior.
    pub switch: Option<Switch>,
    /// New operator walk command (speed, turn).
    pub walk: Option<(f64, f64)>,
    /// New live configuration (after SetParams).
    pub config: Option<Box<ValidConfig>>,
    /// A fault was entered: hold the axes that still answer at their current positions.
    pub fault_hold: bool,
    /// In the fault hold a winding reached the warning level: the healthy axes leave the hold
    /// and run the sit from the measured pose (lowering the body to the ground); the faulted
    /// axes keep their targets. Issued once per fault (see [`Supervisor::lowering_in_fault`]);
    /// when given together with `fault_hold` (the fault and the heat in the same cycle), the
    /// controller carries out the hold first and this after it.
    pub fault_lower: bool,
    /// Calibrate the encoders: every leg is at this angle now, rad.
    pub calibrate_rad: Option<f64>,
}

impl Actions {
    pub fn is_empty(&self) -> bool {
        *self == Actions::default()
    }
}

/// Why the system is in fault (latched while armed; once disarmed, each cause clears when it is
/// gone).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FaultCause {
    Estop,
    /// The leg's axis is gone; `true` when its CAN bus's link was down (the reason to report).
    Offline(usize, bool),
    AxisError(usize, u32),
    NotClosedLoop(usize),
}

/// The supervisor.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: ValidConfig,
    /// Names the hardware's error bits in faults and warnings (the hardware's vocabulary, not
    /// the supervisor's: [`Supervisor::set_error_names`]).
    error_names: fn(u32) -> Vec<String>,
    now_s: f64,
    state: SystemState,
    behavior: BehaviorKind,
    armed: bool,
    armed_since_s: f64,
    /// When the last calibration was sent (`None`: never).
    calibrated_at_s: Option<f64>,
    paused_behavior: Option<BehaviorKind>,
    causes: Vec<FaultCause>,
    faults: Vec<String>,
    warnings: Vec<String>,
    warn_key: Option<WarnKey>,
    temp: [TempLevel; LEG_COUNT],
    /// Axes the current guard holds limp (no current: their winding is at its thermal limit).
    limp: [bool; LEG_COUNT],
    derate: f64,
    gcs: GcsLinkState,
    /// Loop time of the last `GcsLink` report: the endpoint reports only changes, so the
    /// heartbeat age is aged here from then on ([`Supervisor::gcs_at`]).
    gcs_reported_s: Option<f64>,
    walk: (f64, f64),
    health: Option<Health>,
    events: EventLog,
    reactive: BehaviorStatus,
    /// In fault, armed: the body is being lowered (or is down) because a winding reached the warning level
    /// in the fault hold. Cleared whenever the state is not an armed fault (disarm, estop).
    fault_lowering: bool,
    /// Since when (s) a winding has been critical while the robot stood in the reactive stand
    /// (see [`HOT_STAND_SIT_S`]); `None` when not.
    hot_stand_since_s: Option<f64>,
    actions: Actions,
}

/// A winding still critical after this long in the reactive stand, s, sits the robot. The
/// over-temperature failsafe's reactive stand converges in well under 2 s on every bench plant
/// (t90 ≤ 0.7 s), and then draws a few watts: a winding that stays critical for this long is
/// not cooling in it (a leg loaded on an edge, the current derated to its floor and the leg at
/// that limit), and only the sit — the body on its belly, hip torques near zero — unloads it
/// before the drive's own trip at T_max.
pub const HOT_STAND_SIT_S: f64 = 10.0;

/// What the warning texts depend on; they are rebuilt only when this changes.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WarnKey {
    offline: [bool; LEG_COUNT],
    stale: [bool; LEG_COUNT],
    link_down: [bool; LEG_COUNT],
    errors: [u32; LEG_COUNT],
    temp: [TempLevel; LEG_COUNT],
    limp: [bool; LEG_COUNT],
    standby: bool,
    fault_lowering: bool,
}

impl Supervisor {
    pub fn new(cfg: &ValidConfig) -> Supervisor {
        Supervisor {
            cfg: cfg.clone(),
            error_names: hex_error_bits,
            now_s: 0.0,
            state: SystemState::Starting,
            behavior: BehaviorKind::Sit,
            armed: false,
            armed_since_s: 0.0,
            calibrated_at_s: None,
            paused_behavior: None,
            causes: Vec::new(),
            faults: Vec::new(),
            warnings: Vec::new(),
            warn_key: None,
            temp: [TempLevel::Normal; LEG_COUNT],
            limp: [false; LEG_COUNT],
            derate: 1.0,
            gcs: GcsLinkState::default(),
            gcs_reported_s: None,
            walk: (0.0, 0.0),
            health: None,
            events: EventLog::default(),
            reactive: BehaviorStatus::default(),
            fault_lowering: false,
            hot_stand_since_s: None,
            actions: Actions::default(),
        }
    }

    // ---- read side -------------------------------------------------------------------------

    pub fn state(&self) -> SystemState {
        self.state
    }
    pub fn behavior(&self) -> BehaviorKind {
        self.behavior
    }
    pub fn armed(&self) -> bool {
        self.armed
    }
    pub fn paused(&self) -> bool {
        self.paused_behavior.is_some()
    }
    pub fn paused_behavior(&self) -> Option<BehaviorKind> {
        self.paused_behavior
    }
    pub fn faults(&self) -> &[String] {
        &self.faults
    }
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// A motor is at or above the warning temperature.
    /// The axes the current guard holds limp now (shown in the warnings).
    pub fn set_limp(&mut self, limp: [bool; LEG_COUNT]) {
        self.limp = limp;
    }

    pub fn limp(&self) -> [bool; LEG_COUNT] {
        self.limp
    }

    pub fn over_temp_warning(&self) -> bool {
        self.temp.iter().any(|&t| t >= TempLevel::Warn)
    }
    /// A motor is at or above T_max.
    pub fn over_temp_critical(&self) -> bool {
        self.temp.contains(&TempLevel::Critical)
    }
    /// In fault (armed), a winding reached the warning level while the axes were held, so the
    /// healthy axes sit instead of holding the loaded stance. The state stays `fault` (only a
    /// disarm clears it); this is false again once the state is not an armed fault.
    pub fn lowering_in_fault(&self) -> bool {
        self.fault_lowering
    }
    /// The legs a fault cause names (offline, axis error, out of closed loop): the controller
    /// leaves their targets as they are. Estop names no leg (every axis is idle then).
    pub fn faulted_legs(&self) -> [bool; LEG_COUNT] {
        let mut legs = [false; LEG_COUNT];
        for c in &self.causes {
            match *c {
                FaultCause::Offline(k, _)
                | FaultCause::AxisError(k, _)
                | FaultCause::NotClosedLoop(k) => {
                    if let Some(l) = legs.get_mut(k) {
                        *l = true;
                    }
                }
                FaultCause::Estop => {}
            }
        }
        legs
    }
    /// How the hardware names its error bits (the controller passes its hardware's names).
    pub fn set_error_names(&mut self, names: fn(u32) -> Vec<String>) {
        self.error_names = names;
    }

    /// Speed/current derating factor in (0, 1].
    pub fn derate(&self) -> f64 {
        self.derate
    }
    pub fn gcs(&self) -> &GcsLinkState {
        &self.gcs
    }
    /// The link state at loop time `now_s`: as last reported, with the heartbeat age grown by
    /// the time since the report (the endpoint tells the loop about changes only, and the age
    /// alone is not one, so without this `/status` showed the age frozen at the last change).
    pub fn gcs_at(&self, now_s: f64) -> GcsLinkState {
        let mut g = self.gcs.clone();
        if let (Some(age), Some(t)) = (g.last_heartbeat_age_s, self.gcs_reported_s) {
            g.last_heartbeat_age_s = Some(age + (now_s - t).max(0.0));
        }
        g
    }
    /// The operator's walk command (speed, turn).
    pub fn walk_command(&self) -> (f64, f64) {
        self.walk
    }
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    /// The event log as a shared vector; a new `Arc` only when an event was added.
    pub fn events(&mut self) -> Arc<Vec<Event>> {
        self.events.shared()
    }
    /// Newest event, if any.
    pub fn last_event(&self) -> Option<&Event> {
        self.events.last()
    }

    /// Take the actions accumulated since the last call.
    pub fn take_actions(&mut self) -> Actions {
        std::mem::take(&mut self.actions)
    }

    // ---- events ----------------------------------------------------------------------------

    fn event(&mut self, severity: Severity, text: impl Into<String>) {
        self.events.push(self.now_s, severity, text.into());
    }

    fn leg_name(&self, k: usize) -> String {
        match self.cfg.legs.get(k) {
            Some(l) => format!("leg {k} ({})", l.name),
            None => format!("leg {k}"),
        }
    }

    // ---- lifecycle -------------------------------------------------------------------------

    /// The drives are set up and every axis has sent a heartbeat: starting → standby.
    pub fn drives_ready(&mut self, now_s: f64) {
        self.now_s = now_s;
        if self.state == SystemState::Starting {
            self.state = SystemState::Standby;
            self.event(Severity::Info, "drives online: standby (disarmed)");
        }
    }

    /// Log an event from the controller (drive errors, start-up problems, shutdown).
    pub fn note(&mut self, now_s: f64, severity: Severity, text: impl Into<String>) {
        self.now_s = now_s;
        self.event(severity, text);
    }

    /// Shutdown: sit down regardless of the transition table (the controller then disarms).
    pub fn force_sit(&mut self, now_s: f64, why: &str) {
        self.now_s = now_s;
        self.paused_behavior = None;
        self.actions.switch = None;
        if self.state == SystemState::Active {
            self.behavior = BehaviorKind::Sit;
        }
        self.event(Severity::Info, why.to_string());
    }

    /// Run `kind` from now (`how`), remembering `paused` as the walk a pause keeps: the one
    /// place the supervisor's behavior, its paused walk and the controller's switch change.
    fn switch_to(&mut self, kind: BehaviorKind, how: SwitchHow, paused: Option<BehaviorKind>) {
        self.paused_behavior = paused;
        self.behavior = kind;
        self.actions.switch = Some(Switch { kind, how });
    }

    fn enter_pause(&mut self, walk: BehaviorKind) {
        self.switch_to(BehaviorKind::ReactiveStand, SwitchHow::Pause, Some(walk));
    }

    // ---- fault and warning texts ------------------------------------------------------

    fn cause_text(&self, c: &FaultCause) -> String {
        match *c {
            FaultCause::Estop => "emergency stop".into(),
            FaultCause::Offline(k, false) => format!(
                "{} offline (no heartbeat or encoder feedback for {} ms)",
                self.leg_name(k),
                self.cfg.can.drive_timeout_ms
            ),
            FaultCause::Offline(k, true) => format!(
                "{} offline: CAN bus {} down (no heartbeat or encoder feedback for {} ms)",
                self.leg_name(k),
                self.cfg.leg_bus_name(k),
                self.cfg.can.drive_timeout_ms
            ),
            FaultCause::AxisError(k, bits) => format!(
                "{} axis error {}",
                self.leg_name(k),
                (self.error_names)(bits).join("|")
            ),
            FaultCause::NotClosedLoop(k) => {
                format!("{} dropped out of closed-loop control", self.leg_name(k))
            }
        }
    }

    fn rebuild_faults(&mut self) {
        self.faults = self.causes.iter().map(|c| self.cause_text(c)).collect();
    }

    fn rebuild_warnings(&mut self, h: &Health) {
        let standby = matches!(self.state, SystemState::Standby | SystemState::Starting);
        let key = WarnKey {
            offline: std::array::from_fn(|k| !h.online[k]),
            stale: h.stale,
            link_down: h.link_down,
            errors: h.axis_errors,
            temp: self.temp,
            limp: self.limp,
            standby,
            fault_lowering: self.fault_lowering,
        };
        if self.warn_key == Some(key) {
            return;
        }
        self.warn_key = Some(key);
        let mut w = Vec::new();
        for k in 0..LEG_COUNT {
            if standby && !h.online[k] && h.link_down[k] {
                w.push(format!(
                    "{} offline: CAN bus {} down",
                    self.leg_name(k),
                    self.cfg.leg_bus_name(k)
                ));
            } else if standby && !h.online[k] {
                w.push(format!("{} offline", self.leg_name(k)));
            } else if h.online[k] && h.stale[k] && h.link_down[k] {
                w.push(format!(
                    "{} feedback stale: CAN bus {} down, holding",
                    self.leg_name(k),
                    self.cfg.leg_bus_name(k)
                ));
            } else if h.online[k] && h.stale[k] {
                w.push(format!("{} feedback stale: holding", self.leg_name(k)));
            } else if standby && h.axis_errors[k] != 0 {
                w.push(format!(
                    "{} axis error {}",
                    self.leg_name(k),
                    (self.error_names)(h.axis_errors[k]).join("|")
                ));
            }
            match (self.limp[k], self.temp[k]) {
                (true, _) => w.push(format!(
                    "{} limp: winding at its thermal limit, no current until it cools",
                    self.leg_name(k)
                )),
                (false, TempLevel::Warn) => w.push(format!(
                    "{} over-temperature warning: derating",
                    self.leg_name(k)
                )),
                (false, TempLevel::Critical) => w.push(format!(
                    "{} winding near its maximum temperature: current cut to what keeps it below",
                    self.leg_name(k)
                )),
                (false, TempLevel::Normal) => {}
            }
        }
        if self.fault_lowering {
            w.push(
                "over-temperature in fault hold: the healthy axes lower the body to the ground; disarm to clear the fault"
                    .into(),
            );
        }
        self.warnings = w;
    }
}

/// Error bits as a hexadecimal word, for hardware that gives no names.
fn hex_error_bits(bits: u32) -> Vec<String> {
    vec![format!("0x{bits:08X}")]
}

#[cfg(test)]
mod failsafe_tests;
#[cfg(test)]
mod tests;
