//! Supervisor, pure: the system state machine, the behavior transition table, arming,
//! pause/resume, failsafes and the event log.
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
use crate::control::api::{
    Command, CommandOutcome, CommandSource, Event, GcsLinkState, Refusal, Severity, SystemState,
};
use std::sync::Arc;

mod thermal;
mod transitions;

pub use thermal::{TEMP_CRITICAL_MARGIN_K, TEMP_HYSTERESIS_K, TempLevel, Thresholds};
pub use transitions::transition_rule;

/// At most this many events are kept (oldest dropped first).
pub const MAX_EVENTS: usize = 200;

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
    events: Vec<Event>,
    events_arc: Arc<Vec<Event>>,
    events_dirty: bool,
    next_event_id: u64,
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
            events: Vec::new(),
            events_arc: Arc::new(Vec::new()),
            events_dirty: false,
            next_event_id: 1,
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
        if self.events_dirty {
            self.events_arc = Arc::new(self.events.clone());
            self.events_dirty = false;
        }
        Arc::clone(&self.events_arc)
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
        let text = text.into();
        match severity {
            Severity::Info => tracing::info!(target: "hexd::supervisor", "{text}"),
            Severity::Warning => tracing::warn!(target: "hexd::supervisor", "{text}"),
            _ => tracing::error!(target: "hexd::supervisor", "{text}"),
        }
        if self.events.len() >= MAX_EVENTS {
            self.events.remove(0);
        }
        self.events.push(Event {
            id: self.next_event_id,
            time_s: self.now_s,
            severity,
            text,
        });
        self.next_event_id += 1;
        self.events_dirty = true;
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

    /// Record a reactive-stand status report; emits convergence / re-engagement events.
    pub fn note_behavior_status(&mut self, now_s: f64, status: &BehaviorStatus) {
        self.now_s = now_s;
        if self.behavior == BehaviorKind::ReactiveStand {
            if status.converged && !self.reactive.converged {
                let t = status
                    .converge_time_s
                    .map(|t| format!(" in {t:.2} s"))
                    .unwrap_or_default();
                let tilt = status
                    .body_tilt
                    .map(|b| format!(": {}", b.describe()))
                    .unwrap_or_default();
                self.event(Severity::Info, format!("reactive stand converged{t}{tilt}"));
            }
            let backoffs = |s: &BehaviorStatus| s.backoff.as_ref().map_or(0, |b| b.count);
            if let Some(b) = &status.backoff
                && backoffs(status) > backoffs(&self.reactive)
            {
                self.event(
                    Severity::Warning,
                    format!("reactive stand backed off: {}", b.reason),
                );
            }
            if status.reengagements > self.reactive.reengagements {
                self.event(
                    Severity::Info,
                    format!(
                        "reactive stand re-engaged after a disturbance ({} so far)",
                        status.reengagements
                    ),
                );
            }
        }
        if self.behavior.is_walk()
            && let Some(w) = &status.walk
        {
            let before = self.reactive.walk.as_ref();
            let count_before = before.and_then(|w| w.stall.as_ref()).map_or(0, |s| s.count);
            let heat_before = before.map_or(1.0, |b| b.heat_speed_factor);
            let off_before = before.is_some_and(|b| b.off_feet.is_some());
            let tilt_before = before.is_some_and(|b| b.tilt_stop.is_some());
            if let Some(s) = &w.stall
                && s.count > count_before
            {
                self.event(Severity::Warning, format!("walk: {}", s.reason));
            }
            if let Some(why) = &w.off_feet
                && !off_before
                && self.state == SystemState::Active
            {
                // Legs that keep walking a robot on its back only strike the ground and heat:
                // stop into the stand, which holds them still whichever way up the robot is.
                self.switch_to(BehaviorKind::Stand, SwitchHow::Start, None);
                self.event(
                    Severity::Critical,
                    format!("walk stopped: {why}; standing (right the robot, then walk again)"),
                );
            }

            if let Some(why) = &w.tilt_stop
                && !tilt_before
                && w.off_feet.is_none()
                && self.state == SystemState::Active
                && !self.paused()
            {
                // Before the body passes its limit: pause-and-stand (the reactive stand holds
                // the body where it is; resume walks on once the operator has looked).
                let walk = self.behavior;
                self.enter_pause(walk);
                self.event(
                    Severity::Warning,
                    format!(
                        "walk paused by the tilt guard: {why}; reactive stand (resume to walk on)"
                    ),
                );
            }
            if w.heat_speed_factor < 1.0 && heat_before >= 1.0 {
                self.event(
                    Severity::Warning,
                    format!(
                        "walk slowing: the hottest winding is above {:.0} °C ({:.0} % of T_max)",
                        self.cfg.walk.heat_slow_fraction * self.cfg.motor.max_temp_c,
                        self.cfg.walk.heat_slow_fraction * 100.0
                    ),
                );
            } else if w.heat_speed_factor >= 1.0 && heat_before < 1.0 {
                self.event(
                    Severity::Info,
                    "walk back to the commanded speed: windings cooler",
                );
            }
        }
        self.reactive = status.clone();
    }

    // ---- commands --------------------------------------------------------------------------

    /// Handle one operator command. Every command gets exactly one answer.
    pub fn handle(
        &mut self,
        now_s: f64,
        command: &Command,
        source: CommandSource,
    ) -> CommandOutcome {
        self.now_s = now_s;
        let src = match source {
            CommandSource::Http => "http",
            CommandSource::Mavlink => "mavlink",
            CommandSource::Internal => "internal",
        };
        match command {
            Command::Estop => {
                self.estop(src);
                Ok(())
            }
            Command::GcsLink(link) => {
                // The failsafe is the supervisor's: a report clears it only with a heartbeat
                // newer than the timeout (a station leaving the table is no heartbeat).
                let fired = self.gcs.failsafe_active
                    && !link
                        .last_heartbeat_age_s
                        .is_some_and(|a| a < self.cfg.mavlink.gcs_timeout_s);
                self.gcs = link.clone();
                self.gcs.failsafe_active = fired;
                // A station still listed but silent past the timeout is not connected.
                self.gcs.connected = link.connected && !fired;
                self.gcs_reported_s = Some(now_s);
                Ok(())
            }
            Command::GcsLost => {
                self.gcs_lost();
                Ok(())
            }
            Command::Walk { speed, turn } => self.set_walk(*speed, *turn),
            Command::SetParams(changes) => self.set_params(changes, src),
            Command::Arm(true) => self.arm(src),
            Command::Arm(false) => self.disarm(src),
            Command::SetBehavior(kind) => self.set_behavior(*kind, src),
            Command::Pause => self.pause(src),
            Command::Resume => self.resume(src),
            Command::Calibrate { angle_rad } => self.calibrate(*angle_rad, src),
        }
    }

    /// Leg calibration is a bench procedure: the legs must be still and held by hand or a jig,
    /// so only while disarmed (standby) with every axis answering.
    fn calibrate(&mut self, angle_rad: f64, src: &str) -> CommandOutcome {
        if !angle_rad.is_finite() || angle_rad.abs() > std::f64::consts::PI {
            return Err(Refusal::invalid(format!(
                "calibration angle {angle_rad} rad: must be finite and within ±π"
            )));
        }
        match self.state {
            SystemState::Starting => return Err(Self::starting_refusal()),
            SystemState::Active | SystemState::Fault => {
                return Err(Refusal::denied(
                    "calibrate only while disarmed, with the legs held in the calibration pose",
                ));
            }
            SystemState::Standby => {}
        }
        let Some(h) = self.health else {
            return Err(Refusal::temporarily("no axis feedback yet"));
        };
        let offline: Vec<String> = (0..LEG_COUNT)
            .filter(|&k| !h.online[k])
            .map(|k| self.leg_name(k))
            .collect();
        if !offline.is_empty() {
            return Err(Refusal::denied(format!(
                "cannot calibrate: {} offline",
                offline.join(", ")
            )));
        }
        self.actions.calibrate_rad = Some(angle_rad);
        self.calibrated_at_s = Some(self.now_s);
        self.event(
            Severity::Info,
            format!(
                "legs calibrated: encoders now read {:.1}° ({src})",
                angle_rad.to_degrees()
            ),
        );
        Ok(())
    }

    fn starting_refusal() -> Refusal {
        Refusal::temporarily("the drives are still starting; try again shortly")
    }

    fn fault_text(&self) -> String {
        if self.faults.is_empty() {
            "fault".into()
        } else {
            self.faults.join("; ")
        }
    }

    fn estop(&mut self, src: &str) {
        self.actions.estop = true;
        self.actions.switch = None;
        self.actions.fault_lower = false;
        self.fault_lowering = false;
        self.armed = false;
        self.behavior = BehaviorKind::Sit;
        self.paused_behavior = None;
        self.state = SystemState::Fault;
        if !self.causes.contains(&FaultCause::Estop) {
            self.causes.push(FaultCause::Estop);
        }
        self.rebuild_faults();
        self.event(
            Severity::Emergency,
            format!("emergency stop ({src}): all axes idle; disarm to clear"),
        );
    }

    /// The ground-station failsafe (ArduPilot Rover's FS_GCS), timed here in loop time: it arms
    /// itself with the first ground-station heartbeat the MAVLink endpoint reports, fires once
    /// when none came for `FS_GCS_TIMEOUT` (`mavlink.gcs_timeout_s`), and clears with the next.
    /// The age grows in loop time since the last report, so a MAVLink task that died (and is
    /// being restarted) counts as a lost station too.
    fn check_gcs(&mut self, now_s: f64) {
        if self.gcs.failsafe_active {
            return;
        }
        if let Some(age) = self.gcs_at(now_s).last_heartbeat_age_s
            && age >= self.cfg.mavlink.gcs_timeout_s
        {
            self.gcs_lost();
        }
    }

    fn gcs_lost(&mut self) {
        self.gcs.failsafe_active = true;
        self.gcs.connected = false;
        if self.state == SystemState::Active && self.behavior.is_walk() && !self.paused() {
            let walk = self.behavior;
            self.enter_pause(walk);
            self.event(Severity::Warning, "GCS failsafe: pause-and-stand");
        } else if self.paused() {
            self.event(Severity::Warning, "ground station lost (already paused)");
        } else {
            self.event(
                Severity::Warning,
                "ground station lost (not walking: nothing to pause)",
            );
        }
    }

    fn set_walk(&mut self, speed: f64, turn: f64) -> CommandOutcome {
        for (name, v) in [("speed", speed), ("turn", turn)] {
            if !v.is_finite() || v.abs() > 1.0 {
                return Err(Refusal::invalid(format!(
                    "walk {name} must be a finite number in -1..=1, got {v}"
                )));
            }
        }
        self.walk = (speed, turn);
        self.actions.walk = Some((speed, turn));
        Ok(())
    }

    fn set_params(&mut self, changes: &[(String, f64)], src: &str) -> CommandOutcome {
        if changes.is_empty() {
            return Err(Refusal::invalid("no parameters given"));
        }
        let next = crate::params::apply(&self.cfg, changes)
            .map_err(|e| Refusal::invalid(e.to_string()))?;
        self.cfg = next;
        self.actions.config = Some(Box::new(self.cfg.clone()));
        let list = changes
            .iter()
            .map(|(n, v)| format!("{n}={v}"))
            .collect::<Vec<_>>()
            .join(", ");
        self.event(Severity::Info, format!("parameters set ({src}): {list}"));
        Ok(())
    }

    /// Why an arm command would be refused now, `None` when it would be accepted (armed
    /// included: arming again is accepted and changes nothing). The one pre-arm check: `arm`
    /// applies it and the snapshot's `armable` reports it, so that MAVLink's SYS_STATUS
    /// PREARM_CHECK bit (what MAVSDK's `health.is_armable` reads) and HTTP `/status` say exactly
    /// what the next arm command will meet.
    pub fn arm_refusal(&self) -> Option<Refusal> {
        match self.state {
            SystemState::Starting => Some(Self::starting_refusal()),
            SystemState::Active => None,
            SystemState::Fault => Some(Refusal::denied(format!(
                "cannot arm in fault ({}): disarm to clear it first",
                self.fault_text()
            ))),
            SystemState::Standby => {
                let Some(h) = self.health else {
                    return Some(Refusal::temporarily("no axis feedback yet"));
                };
                if self
                    .calibrated_at_s
                    .is_some_and(|t| self.now_s - t < CALIBRATE_SETTLE_S)
                {
                    return Some(Refusal::temporarily(
                        "the encoders are taking the new calibration; arm again shortly",
                    ));
                }
                let mut why = Vec::new();
                for k in 0..LEG_COUNT {
                    if !h.online[k] {
                        why.push(format!("{} offline", self.leg_name(k)));
                    } else if h.axis_errors[k] != 0 {
                        why.push(format!(
                            "{} axis error {}",
                            self.leg_name(k),
                            (self.error_names)(h.axis_errors[k]).join("|")
                        ));
                    }
                }
                if self.over_temp_critical() {
                    why.push("a motor is at its maximum temperature".into());
                }
                if why.is_empty() {
                    None
                } else {
                    Some(Refusal::denied(format!("cannot arm: {}", why.join("; "))))
                }
            }
        }
    }

    /// An arm command would be accepted now (see [`Supervisor::arm_refusal`]).
    pub fn armable(&self) -> bool {
        self.arm_refusal().is_none()
    }

    fn arm(&mut self, src: &str) -> CommandOutcome {
        if let Some(r) = self.arm_refusal() {
            return Err(r);
        }
        if self.state == SystemState::Active {
            return Ok(());
        }
        self.armed = true;
        self.armed_since_s = self.now_s;
        self.state = SystemState::Active;
        self.behavior = BehaviorKind::Sit;
        self.actions.arm = true;
        self.actions.switch = Some(Switch {
            kind: BehaviorKind::Sit,
            how: SwitchHow::Start,
        });
        self.event(Severity::Info, format!("armed ({src})"));
        Ok(())
    }

    fn disarm(&mut self, src: &str) -> CommandOutcome {
        match self.state {
            SystemState::Starting => Ok(()),
            SystemState::Standby => {
                // Idempotent, except that a disarm is how an operator clears the drives: an
                // axis that latched an error after the last disarm (its IDLE frame was lost on
                // a lossy bus, so it stayed in closed loop until its watchdog tripped) or that
                // is still in closed loop gets IDLE and Clear_Errors again. Without this, arming
                // is refused ("axis error …") and no command can clear it.
                if let Some(h) = self.health {
                    let stuck: Vec<String> = (0..LEG_COUNT)
                        .filter(|&k| h.online[k] && (h.axis_errors[k] != 0 || h.closed_loop[k]))
                        .map(|k| self.leg_name(k))
                        .collect();
                    if !stuck.is_empty() {
                        self.actions.disarm = true;
                        self.event(
                            Severity::Info,
                            format!(
                                "disarmed ({src}): idle and clear errors sent again to {}",
                                stuck.join(", ")
                            ),
                        );
                    }
                }
                Ok(())
            }
            SystemState::Active => {
                let was = self.behavior;
                self.armed = false;
                self.state = SystemState::Standby;
                self.behavior = BehaviorKind::Sit;
                self.paused_behavior = None;
                self.actions.disarm = true;
                self.actions.switch = None;
                if was == BehaviorKind::Sit {
                    self.event(Severity::Info, format!("disarmed ({src})"));
                } else {
                    self.event(
                        Severity::Warning,
                        format!(
                            "disarmed ({src}) while in {}: legs go limp and the body drops onto its belly",
                            was.name()
                        ),
                    );
                }
                Ok(())
            }
            SystemState::Fault => {
                self.armed = false;
                self.behavior = BehaviorKind::Sit;
                self.paused_behavior = None;
                self.actions.disarm = true;
                self.actions.switch = None;
                self.actions.fault_lower = false;
                self.fault_lowering = false;
                self.causes.retain(|c| *c != FaultCause::Estop);
                self.drop_gone_causes();
                if self.causes.is_empty() {
                    self.state = SystemState::Standby;
                    self.event(
                        Severity::Info,
                        format!("disarmed ({src}): fault cleared, standby"),
                    );
                } else {
                    let text = self.fault_text();
                    self.event(
                        Severity::Warning,
                        format!(
                            "disarmed ({src}); the fault remains: {text} (clears by itself once its cause is gone)"
                        ),
                    );
                }
                Ok(())
            }
        }
    }

    /// Forget the fault causes that are gone (disarmed: out of closed loop is expected; an
    /// axis error counts until the drive reports it cleared, which the disarm asks for).
    fn drop_gone_causes(&mut self) {
        let Some(h) = self.health else {
            self.rebuild_faults();
            return;
        };
        self.causes.retain(|c| match *c {
            FaultCause::Estop => true,
            FaultCause::Offline(k, _) => !h.online[k],
            FaultCause::AxisError(k, _) => h.axis_errors[k] != 0 || !h.online[k],
            FaultCause::NotClosedLoop(k) => !h.online[k],
        });
        self.rebuild_faults();
    }

    /// The legs whose winding is at the critical level, named, comma-separated.
    fn critical_leg_names(&self) -> String {
        (0..LEG_COUNT)
            .filter(|&k| self.temp[k] == TempLevel::Critical)
            .map(|k| self.leg_name(k))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn hot_refusal(&self, to: BehaviorKind) -> Option<Refusal> {
        if self.over_temp_critical()
            && !matches!(to, BehaviorKind::Sit | BehaviorKind::ReactiveStand)
        {
            let legs = self.critical_leg_names();
            Some(Refusal::denied(format!(
                "{legs} at maximum winding temperature: only sit or reactive_stand until it cools"
            )))
        } else {
            None
        }
    }

    fn set_behavior(&mut self, to: BehaviorKind, src: &str) -> CommandOutcome {
        match self.state {
            SystemState::Starting => Err(Self::starting_refusal()),
            SystemState::Fault => Err(Refusal::denied(format!(
                "in fault ({}): disarm to clear it first",
                self.fault_text()
            ))),
            SystemState::Standby => {
                if to == BehaviorKind::Sit {
                    Ok(())
                } else {
                    Err(Refusal::denied(format!(
                        "disarmed: arm before {}",
                        to.name()
                    )))
                }
            }
            SystemState::Active => {
                let from = self.behavior;
                // While paused, the mode a ground station repeats (the reactive stand its
                // HEARTBEAT shows, Rover's HOLD) keeps the pause: some stations re-send their
                // mode, and that must not end a pause. The paused walk's own mode continues it
                // as a resume does; any other mode ends the pause by switching to that mode.
                if let Some(walk) = self.paused_behavior {
                    if to == from {
                        return Ok(());
                    }
                    if to == walk {
                        return self.resume(src);
                    }
                }
                if to == from {
                    return Ok(());
                }
                transition_rule(from, to).map_err(|why| {
                    Refusal::denied(format!("{} → {}: {why}", from.name(), to.name()))
                })?;
                if let Some(r) = self.hot_refusal(to) {
                    return Err(r);
                }
                let how = if from.is_walk() && to == BehaviorKind::ReactiveStand {
                    SwitchHow::Pause
                } else {
                    SwitchHow::Start
                };
                self.switch_to(to, how, None);
                self.event(
                    Severity::Info,
                    format!("behavior {} → {} ({src})", from.name(), to.name()),
                );
                Ok(())
            }
        }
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

    fn pause(&mut self, src: &str) -> CommandOutcome {
        match self.state {
            SystemState::Starting => Err(Self::starting_refusal()),
            SystemState::Standby | SystemState::Fault => Err(Refusal::denied(
                "pause applies only while walking (the robot is not armed)",
            )),
            SystemState::Active => {
                if self.paused() {
                    return Ok(());
                }
                if !self.behavior.is_walk() {
                    return Err(Refusal::denied(format!(
                        "pause applies only while walking (now {})",
                        self.behavior.name()
                    )));
                }
                let walk = self.behavior;
                self.enter_pause(walk);
                self.event(
                    Severity::Info,
                    format!("paused {} ({src}): reactive stand in place", walk.name()),
                );
                Ok(())
            }
        }
    }

    fn resume(&mut self, src: &str) -> CommandOutcome {
        if self.state == SystemState::Starting {
            return Err(Self::starting_refusal());
        }
        let Some(walk) = self
            .paused_behavior
            .filter(|_| self.state == SystemState::Active)
        else {
            return Err(Refusal::denied("not paused: nothing to resume"));
        };
        if let Some(r) = self.hot_refusal(walk) {
            return Err(r);
        }
        self.switch_to(walk, SwitchHow::Resume, None);
        if self.gcs.failsafe_active && self.gcs.connected {
            self.gcs.failsafe_active = false;
        }
        self.event(Severity::Info, format!("resumed {} ({src})", walk.name()));
        Ok(())
    }

    // ---- failsafes -------------------------------------------------------------------------

    /// Check axis health and temperatures; call once per cycle after polling the drives.
    pub fn check(&mut self, now_s: f64, health: &Health) {
        self.now_s = now_s;
        self.health = Some(*health);
        self.check_temperatures(health);
        self.check_gcs(now_s);
        if matches!(self.state, SystemState::Active | SystemState::Fault) && self.armed {
            let grace_over = now_s - self.armed_since_s >= ARM_GRACE_S;
            let mut new = Vec::new();
            for k in 0..LEG_COUNT {
                let cause = if !health.online[k] {
                    Some(FaultCause::Offline(k, health.link_down[k]))
                } else if health.axis_errors[k] != 0 {
                    Some(FaultCause::AxisError(k, health.axis_errors[k]))
                } else if grace_over && !health.closed_loop[k] {
                    Some(FaultCause::NotClosedLoop(k))
                } else {
                    None
                };
                if let Some(c) = cause {
                    let known = self.causes.iter().any(|x| same_leg_cause(x, &c));
                    if !known {
                        new.push(c);
                    }
                }
            }
            if !new.is_empty() {
                let entering = self.state != SystemState::Fault;
                self.causes.extend(new.iter().copied());
                self.rebuild_faults();
                if entering {
                    self.state = SystemState::Fault;
                    self.paused_behavior = None;
                    self.actions.switch = None;
                    self.actions.fault_hold = true;
                }
                for c in new {
                    let text = self.cause_text(&c);
                    let others = if self.fault_lowering {
                        "the other axes go on lowering the body"
                    } else {
                        "holding the other axes"
                    };
                    self.event(Severity::Critical, format!("fault: {text}; {others}"));
                }
            }
        }
        self.check_fault_heat(health);
        // Disarmed in fault: the fault clears by itself once every cause is gone (e.g. the
        // drive's axis error the disarm cleared), so one disarm is enough.
        if self.state == SystemState::Fault && !self.armed {
            let before = self.causes.len();
            self.drop_gone_causes();
            if self.causes.is_empty() {
                self.state = SystemState::Standby;
                // Once more to the drives: idle and clear their latched errors (a drive that
                // was off the bus comes back with e.g. its CAN watchdog error, which would
                // block the next arm).
                self.actions.disarm = true;
                self.event(Severity::Info, "fault cleared (its cause is gone): standby");
            } else if self.causes.len() != before {
                let text = self.fault_text();
                self.event(
                    Severity::Info,
                    format!("fault partly cleared; remains: {text}"),
                );
            }
        }
        self.rebuild_warnings(health);
    }

    fn check_temperatures(&mut self, health: &Health) {
        let th = Thresholds::new(&self.cfg);
        let a = thermal::assess(&self.temp, &health.winding_temp_c, &th);
        self.temp = a.levels;
        self.derate = a.derate;
        let mut went_critical = false;
        for c in &a.changes {
            went_critical |= c.to == TempLevel::Critical;
            let leg = self.leg_name(c.leg);
            if let Some((severity, text)) = thermal::change_text(c, &leg, &th) {
                self.event(severity, text);
            }
        }
        if went_critical
            && self.state == SystemState::Active
            && matches!(
                self.behavior,
                BehaviorKind::Stand | BehaviorKind::Walk | BehaviorKind::ReactiveWalk
            )
        {
            let from = self.behavior;
            let how = if from.is_walk() {
                SwitchHow::Pause
            } else {
                SwitchHow::Start
            };
            self.switch_to(BehaviorKind::ReactiveStand, how, None);
            self.event(
                Severity::Critical,
                format!(
                    "over-temperature failsafe: {} → reactive_stand (the stance with the least copper loss)",
                    from.name()
                ),
            );
        }
        // After the failsafe, so its reactive stand's clock starts in the cycle it begins.
        self.check_hot_stand();
    }

    /// A winding still critical [`HOT_STAND_SIT_S`] into the reactive stand (the failsafe's, or
    /// one the operator chose) is not cooling there: sit. Only an active, armed robot standing
    /// reactively; the clock restarts whenever no winding is critical or the behavior changes.
    fn check_hot_stand(&mut self) {
        let standing = self.state == SystemState::Active
            && self.armed
            && self.behavior == BehaviorKind::ReactiveStand;
        if !(standing && self.over_temp_critical()) {
            self.hot_stand_since_s = None;
            return;
        }
        let since = *self.hot_stand_since_s.get_or_insert(self.now_s);
        if self.now_s - since < HOT_STAND_SIT_S {
            return;
        }
        self.hot_stand_since_s = None;
        let hot = self.critical_leg_names();
        self.switch_to(BehaviorKind::Sit, SwitchHow::Start, None);
        self.event(
            Severity::Critical,
            format!(
                "over-temperature: {hot} still critical after {HOT_STAND_SIT_S:.0} s of reactive stand; sitting (the body on its belly, hip torques near zero)"
            ),
        );
    }

    /// Over-temperature in the fault hold: the over-temperature failsafe of an active robot
    /// (reactive stand) cannot run in fault, and holding the loaded stance only heats the held
    /// windings further, toward the drives' own trip at T_max and an uncontrolled drop. So once
    /// a winding reaches the warning level while the axes are held (armed, in fault), the
    /// healthy axes sit: the body is lowered onto its belly, where the hip torques are near
    /// zero. The warning level, not the critical one: the derating that starts there can
    /// balance a held leg's heat just below critical for as long as the hold lasts (the fault-hold trial's
    /// trial: 115.9 °C for 50 s, 9 K under the drive's trip), and the hold does no work worth
    /// that. Level-triggered (a winding already warm when the fault came counts too) and once
    /// per fault: a second hot winding does not restart the sit. Runs after the fault
    /// detection, so a fault and the heat in the same cycle give both actions in one go.
    fn check_fault_heat(&mut self, health: &Health) {
        if self.state != SystemState::Fault || !self.armed {
            self.fault_lowering = false;
            return;
        }
        if self.fault_lowering || !self.over_temp_warning() {
            return;
        }
        self.fault_lowering = true;
        self.actions.fault_lower = true;
        // What the links report as the behavior (HTTP `/status` `behavior`, MAVLink
        // HEARTBEAT/CURRENT_MODE `custom_mode`) is what the healthy axes now run.
        self.behavior = BehaviorKind::Sit;
        self.paused_behavior = None;
        let hot = (0..LEG_COUNT)
            .filter(|&k| self.temp[k] >= TempLevel::Warn)
            .map(|k| {
                let t = health.winding_temp_c[k];
                if t.is_finite() {
                    format!("{} at {t:.1} °C", self.leg_name(k))
                } else {
                    format!("{} (no reading now)", self.leg_name(k))
                }
            })
            .collect::<Vec<_>>()
            .join(", ");
        self.event(
            Severity::Critical,
            format!("over-temperature in fault hold: {hot}; lowering the body to the ground"),
        );
    }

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

fn same_leg_cause(a: &FaultCause, b: &FaultCause) -> bool {
    use FaultCause::*;
    match (a, b) {
        (Offline(x, _), Offline(y, _)) => x == y,
        (AxisError(x, _), AxisError(y, _)) => x == y,
        (NotClosedLoop(x), NotClosedLoop(y)) => x == y,
        _ => false,
    }
}

/// Error bits as a hexadecimal word, for hardware that gives no names.
fn hex_error_bits(bits: u32) -> Vec<String> {
    vec![format!("0x{bits:08X}")]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::api::RefusalKind;
    use hexd_drive::drive::codec::axis_error;

    /// A supervisor that names errors as the ODrive hardware does.
    fn sup(cfg: &ValidConfig) -> Supervisor {
        let mut s = Supervisor::new(cfg);
        s.set_error_names(axis_error::names);
        s
    }
    use BehaviorKind::*;

    const SRC: CommandSource = CommandSource::Http;

    fn healthy() -> Health {
        let mut h = Health::nominal(25.0);
        h.closed_loop = [true; LEG_COUNT];
        h
    }

    fn standby() -> Supervisor {
        let mut s = sup(&ValidConfig::default());
        s.drives_ready(0.0);
        s.check(0.0, &healthy());
        s.take_actions();
        s
    }

    fn armed() -> Supervisor {
        let mut s = standby();
        s.handle(0.0, &Command::Arm(true), SRC).unwrap();
        s.take_actions();
        s
    }

    /// `armable` (the snapshot's, SYS_STATUS PREARM_CHECK) is exactly whether an arm command
    /// would be accepted, in every state it can be asked in.
    #[test]
    fn armable_is_what_an_arm_command_meets() {
        let agrees = |s: &Supervisor, what: &str| {
            let outcome = s.clone().handle(s.now_s, &Command::Arm(true), SRC);
            assert_eq!(s.armable(), outcome.is_ok(), "{what}: {outcome:?}");
            s.armable()
        };
        let starting = sup(&ValidConfig::default());
        assert!(!agrees(&starting, "starting"));
        let mut s = standby();
        assert!(agrees(&s, "standby"));
        let mut h = healthy();
        h.online[4] = false;
        s.check(0.1, &h);
        assert!(!agrees(&s, "standby, a drive offline"));
        s.check(0.2, &healthy());
        assert!(agrees(&s, "standby, the drive back"));
        s.handle(0.3, &Command::Estop, SRC).unwrap();
        assert!(!agrees(&s, "fault"));
        s.handle(0.4, &Command::Arm(false), SRC).unwrap();
        assert!(agrees(&s, "the fault cleared by a disarm"));
        assert!(agrees(&in_behavior(Walk), "armed and walking"));
    }

    /// An armed supervisor in `kind`, reached through allowed transitions.
    fn in_behavior(kind: BehaviorKind) -> Supervisor {
        let mut s = armed();
        let path: &[BehaviorKind] = match kind {
            Sit => &[],
            Stand => &[Stand],
            ReactiveStand => &[Stand, ReactiveStand],
            Walk => &[Stand, Walk],
            ReactiveWalk => &[Stand, ReactiveWalk],
        };
        for &b in path {
            s.handle(1.0, &Command::SetBehavior(b), SRC).unwrap();
        }
        s.take_actions();
        assert_eq!(s.behavior(), kind);
        s
    }

    fn kind(r: CommandOutcome) -> Option<RefusalKind> {
        r.err().map(|e| {
            assert!(!e.reason.is_empty());
            e.kind
        })
    }

    #[test]
    fn calibrate_only_disarmed_with_every_leg_online_and_a_sane_angle() {
        let cal = |a: f64| Command::Calibrate { angle_rad: a };
        // Starting: not yet.
        let mut s = sup(&ValidConfig::default());
        assert_eq!(
            kind(s.handle(0.0, &cal(0.0), SRC)),
            Some(RefusalKind::TemporarilyRejected)
        );
        // Standby, all online: accepted, one action, an event.
        let mut s = standby();
        assert!(s.handle(1.0, &cal(0.0), SRC).is_ok());
        assert_eq!(s.take_actions().calibrate_rad, Some(0.0));
        assert!(
            s.events()
                .iter()
                .any(|e| e.text.contains("legs calibrated"))
        );
        // Arming right after is refused for a moment, then allowed.
        assert_eq!(
            kind(s.handle(1.05, &Command::Arm(true), SRC)),
            Some(RefusalKind::TemporarilyRejected)
        );
        assert!(
            s.handle(1.0 + CALIBRATE_SETTLE_S, &Command::Arm(true), SRC)
                .is_ok()
        );
        // Armed: denied (the legs are not held in a jig).
        assert_eq!(
            kind(s.handle(2.0, &cal(0.0), SRC)),
            Some(RefusalKind::Denied)
        );
        assert!(s.take_actions().calibrate_rad.is_none());
        // Bad angles are invalid values, whatever the state.
        let mut s = standby();
        for a in [f64::NAN, f64::INFINITY, 3.2, -4.0] {
            assert_eq!(
                kind(s.handle(1.0, &cal(a), SRC)),
                Some(RefusalKind::InvalidValue)
            );
        }
        // An offline leg: denied, naming it.
        let mut h = healthy();
        h.online[4] = false;
        s.check(1.0, &h);
        let e = s.handle(1.0, &cal(0.1), SRC).unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied);
        assert!(e.reason.contains("leg 4"), "{}", e.reason);
        assert!(s.take_actions().calibrate_rad.is_none());
    }

    #[test]
    fn starting_to_standby_and_commands_while_starting() {
        let mut s = sup(&ValidConfig::default());
        assert_eq!(s.state(), SystemState::Starting);
        for c in [
            Command::Arm(true),
            Command::SetBehavior(Stand),
            Command::SetBehavior(Sit),
            Command::Pause,
            Command::Resume,
        ] {
            assert_eq!(
                kind(s.handle(0.0, &c, SRC)),
                Some(RefusalKind::TemporarilyRejected),
                "{c:?}"
            );
        }
        // Informational and presets are fine.
        assert!(
            s.handle(
                0.0,
                &Command::Walk {
                    speed: 0.5,
                    turn: 0.0
                },
                SRC
            )
            .is_ok()
        );
        assert!(
            s.handle(0.0, &Command::GcsLink(GcsLinkState::default()), SRC)
                .is_ok()
        );
        assert!(s.handle(0.0, &Command::Arm(false), SRC).is_ok());
        s.drives_ready(0.1);
        assert_eq!(s.state(), SystemState::Standby);
        assert!(s.last_event().unwrap().text.contains("standby"));
    }

    #[test]
    fn arm_needs_feedback_all_online_and_no_errors() {
        let mut s = sup(&ValidConfig::default());
        s.drives_ready(0.0);
        assert_eq!(
            kind(s.handle(0.0, &Command::Arm(true), SRC)),
            Some(RefusalKind::TemporarilyRejected)
        );
        let mut h = healthy();
        h.online[4] = false;
        h.axis_errors[1] = axis_error::DRV_FAULT;
        s.check(0.0, &h);
        let e = s.handle(0.0, &Command::Arm(true), SRC).unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied);
        assert!(
            e.reason.contains("leg 4 (right_middle) offline"),
            "{}",
            e.reason
        );
        assert!(e.reason.contains("DRV_FAULT"), "{}", e.reason);
        assert_eq!(s.warnings().len(), 2, "{:?}", s.warnings());
        assert!(!s.armed());
        s.check(0.1, &healthy());
        assert!(s.warnings().is_empty());
        assert!(s.handle(0.1, &Command::Arm(true), SRC).is_ok());
        assert_eq!(s.state(), SystemState::Active);
        let a = s.take_actions();
        assert!(a.arm);
        assert_eq!(a.switch.map(|x| x.kind), Some(Sit));
        // Arm again: idempotent, no action.
        assert!(s.handle(0.2, &Command::Arm(true), SRC).is_ok());
        assert!(s.take_actions().is_empty());
    }

    /// Every cell of the transition table, allowed and refused, while armed.
    #[test]
    fn every_transition_in_the_table() {
        let allowed: [(BehaviorKind, [bool; 5]); 5] = [
            //             sit    stand  rstand walk   rwalk
            (Sit, [true, true, false, false, false]),
            (Stand, [true, true, true, true, true]),
            (ReactiveStand, [true, true, true, true, true]),
            (Walk, [false, true, true, true, true]),
            (ReactiveWalk, [false, true, true, true, true]),
        ];
        for (from, row) in allowed {
            for (to, ok) in BehaviorKind::ALL.into_iter().zip(row) {
                assert_eq!(transition_rule(from, to).is_ok(), ok, "{from:?} → {to:?}");
                let mut s = in_behavior(from);
                let before = s.last_event().map(|e| e.id);
                let r = s.handle(2.0, &Command::SetBehavior(to), SRC);
                let a = s.take_actions();
                if ok {
                    assert!(r.is_ok(), "{from:?} → {to:?}: {r:?}");
                    assert_eq!(s.behavior(), to);
                    if from == to {
                        assert!(a.switch.is_none(), "idempotent {from:?}");
                        assert_eq!(s.last_event().map(|e| e.id), before);
                    } else {
                        assert_eq!(
                            a.switch,
                            Some(Switch {
                                kind: to,
                                how: if from.is_walk() && to == ReactiveStand {
                                    SwitchHow::Pause
                                } else {
                                    SwitchHow::Start
                                }
                            })
                        );
                        let ev = s.last_event().unwrap();
                        assert!(ev.text.contains(from.name()) && ev.text.contains(to.name()));
                        assert!(Some(ev.id) > before);
                    }
                } else {
                    let e = r.unwrap_err();
                    assert_eq!(e.kind, RefusalKind::Denied, "{from:?} → {to:?}");
                    assert!(e.reason.contains("first"), "{}", e.reason);
                    assert_eq!(s.behavior(), from);
                    assert!(a.is_empty());
                }
            }
        }
    }

    #[test]
    fn disarmed_only_sit() {
        let mut s = standby();
        assert!(s.handle(0.0, &Command::SetBehavior(Sit), SRC).is_ok());
        for to in [Stand, ReactiveStand, Walk, ReactiveWalk] {
            let e = s.handle(0.0, &Command::SetBehavior(to), SRC).unwrap_err();
            assert_eq!(e.kind, RefusalKind::Denied);
            assert!(e.reason.contains("arm"), "{}", e.reason);
        }
        assert!(s.take_actions().is_empty());
    }

    #[test]
    fn disarm_from_sit_and_while_standing_warns() {
        let mut s = in_behavior(Sit);
        assert!(s.handle(1.0, &Command::Arm(false), SRC).is_ok());
        assert_eq!(s.last_event().unwrap().severity, Severity::Info);
        assert!(s.take_actions().disarm);
        assert_eq!(s.state(), SystemState::Standby);
        // The drives report idle after the disarm.
        let mut idle = healthy();
        idle.closed_loop = [false; LEG_COUNT];
        s.check(1.0, &idle);
        s.take_actions();
        // Disarm in standby: idempotent.
        assert!(s.handle(1.0, &Command::Arm(false), SRC).is_ok());
        assert!(s.take_actions().is_empty());
        // … unless a drive latched an error (or stayed in closed loop) after the last disarm,
        // e.g. its IDLE frame was lost and its watchdog tripped: then the disarm is sent again,
        // which clears the error (the fault campaign found this: arming was refused for good).
        let mut h = healthy();
        h.closed_loop = [false; LEG_COUNT];
        h.axis_errors[2] = 0x800; // DC_BUS_OVER_REGEN_CURRENT
        s.check(1.5, &h);
        assert_eq!(s.state(), SystemState::Standby);
        assert!(kind(s.handle(1.6, &Command::Arm(true), SRC)).is_some());
        s.take_actions();
        assert!(s.handle(1.7, &Command::Arm(false), SRC).is_ok());
        assert!(s.take_actions().disarm);
        assert!(s.last_event().unwrap().text.contains("left_rear"));
        let mut h = healthy();
        h.closed_loop = [false; LEG_COUNT];
        h.closed_loop[4] = true;
        s.check(1.8, &h);
        assert!(s.handle(1.9, &Command::Arm(false), SRC).is_ok());
        assert!(
            s.take_actions().disarm,
            "an axis still in closed loop is idled again"
        );

        let mut s = in_behavior(ReactiveStand);
        assert!(s.handle(1.0, &Command::Arm(false), SRC).is_ok());
        let ev = s.last_event().unwrap();
        assert_eq!(ev.severity, Severity::Warning);
        assert!(ev.text.contains("drops"), "{}", ev.text);
        assert_eq!(s.behavior(), Sit);
        assert!(!s.armed());
    }

    #[test]
    fn pause_and_resume() {
        for walk in [Walk, ReactiveWalk] {
            let mut s = in_behavior(walk);
            assert!(s.handle(3.0, &Command::Pause, SRC).is_ok());
            assert_eq!(s.behavior(), ReactiveStand);
            assert_eq!(s.paused_behavior(), Some(walk));
            assert_eq!(
                s.take_actions().switch,
                Some(Switch {
                    kind: ReactiveStand,
                    how: SwitchHow::Pause
                })
            );
            // Pause again: idempotent.
            assert!(s.handle(3.1, &Command::Pause, SRC).is_ok());
            assert!(s.take_actions().is_empty());
            assert!(s.handle(4.0, &Command::Resume, SRC).is_ok());
            assert_eq!(s.behavior(), walk);
            assert!(!s.paused());
            assert_eq!(
                s.take_actions().switch,
                Some(Switch {
                    kind: walk,
                    how: SwitchHow::Resume
                })
            );
            // Resume when not paused.
            let e = s.handle(4.1, &Command::Resume, SRC).unwrap_err();
            assert_eq!(e.kind, RefusalKind::Denied);
            assert!(e.reason.contains("not paused"));
        }
    }

    #[test]
    fn pause_refused_unless_walking() {
        for b in [Sit, Stand, ReactiveStand] {
            let mut s = in_behavior(b);
            let e = s.handle(1.0, &Command::Pause, SRC).unwrap_err();
            assert_eq!(e.kind, RefusalKind::Denied, "{b:?}");
        }
        let mut s = standby();
        assert_eq!(
            kind(s.handle(1.0, &Command::Pause, SRC)),
            Some(RefusalKind::Denied)
        );
        assert_eq!(
            kind(s.handle(1.0, &Command::Resume, SRC)),
            Some(RefusalKind::Denied)
        );
    }

    #[test]
    fn behavior_change_while_paused_cancels_pause() {
        let mut s = in_behavior(Walk);
        s.handle(1.0, &Command::Pause, SRC).unwrap();
        s.handle(1.0, &Command::SetBehavior(Stand), SRC).unwrap();
        assert!(!s.paused());
        assert_eq!(s.behavior(), Stand);
        assert_eq!(
            kind(s.handle(1.0, &Command::Resume, SRC)),
            Some(RefusalKind::Denied)
        );
        // The other walk is a different mode too: it starts afresh and the pause is gone.
        let mut s = in_behavior(Walk);
        s.handle(1.0, &Command::Pause, SRC).unwrap();
        s.take_actions();
        s.handle(1.0, &Command::SetBehavior(ReactiveWalk), SRC)
            .unwrap();
        assert!(!s.paused());
        assert_eq!(
            s.take_actions().switch,
            Some(Switch {
                kind: ReactiveWalk,
                how: SwitchHow::Start
            })
        );
    }

    /// A ground station that re-sends the mode its HEARTBEAT shows (reactive stand, Rover's
    /// HOLD) while paused must not un-pause the robot; the paused walk's own mode resumes it.
    #[test]
    fn repeated_mode_while_paused_keeps_the_pause() {
        for walk in [Walk, ReactiveWalk] {
            let mut s = in_behavior(walk);
            s.handle(1.0, &Command::Pause, SRC).unwrap();
            s.take_actions();
            for t in [1.1, 1.2, 1.3] {
                s.handle(t, &Command::SetBehavior(ReactiveStand), SRC)
                    .unwrap();
            }
            assert!(s.paused(), "{walk:?}");
            assert_eq!(s.paused_behavior(), Some(walk));
            assert!(s.take_actions().is_empty(), "nothing switches");
            s.handle(2.0, &Command::SetBehavior(walk), SRC).unwrap();
            assert!(!s.paused());
            assert_eq!(s.behavior(), walk);
            assert_eq!(
                s.take_actions().switch,
                Some(Switch {
                    kind: walk,
                    how: SwitchHow::Resume
                })
            );
            assert!(s.last_event().unwrap().text.starts_with("resumed"));
        }
    }

    /// Decided (docs/behaviors.md): the walk command is the operator's
    /// setting, not a behavior, so no state refuses it; the walks follow it once one runs.
    #[test]
    fn walk_command_is_accepted_in_every_state() {
        let walk = Command::Walk {
            speed: 0.4,
            turn: -0.2,
        };
        let mut fault = in_behavior(Stand);
        fault.handle(1.0, &Command::Estop, SRC).unwrap();
        // (Starting takes it too: `starting_to_standby_and_commands_while_starting`.)
        let mut states = vec![standby(), fault];
        states.extend(BehaviorKind::ALL.into_iter().map(in_behavior));
        for mut s in states {
            let before = (s.state(), s.behavior());
            s.take_actions();
            assert!(s.handle(2.0, &walk, SRC).is_ok(), "{before:?}");
            assert_eq!(s.walk_command(), (0.4, -0.2));
            assert_eq!(s.take_actions().walk, Some((0.4, -0.2)), "{before:?}");
            assert_eq!((s.state(), s.behavior()), before, "nothing else changes");
        }
    }

    #[test]
    fn walk_command_validation() {
        let mut s = in_behavior(Walk);
        assert!(
            s.handle(
                1.0,
                &Command::Walk {
                    speed: -1.0,
                    turn: 0.3
                },
                SRC
            )
            .is_ok()
        );
        assert_eq!(s.take_actions().walk, Some((-1.0, 0.3)));
        for (sp, tu) in [
            (1.5, 0.0),
            (0.0, -1.01),
            (f64::NAN, 0.0),
            (0.0, f64::INFINITY),
        ] {
            let e = s
                .handle(
                    1.0,
                    &Command::Walk {
                        speed: sp,
                        turn: tu,
                    },
                    SRC,
                )
                .unwrap_err();
            assert_eq!(e.kind, RefusalKind::InvalidValue, "{sp} {tu}");
        }
        assert_eq!(s.walk_command(), (-1.0, 0.3));
    }

    #[test]
    fn set_params_through_the_table() {
        let mut s = armed();
        assert!(
            s.handle(
                1.0,
                &Command::SetParams(vec![("RS_K_MEAN".into(), 1.5)]),
                SRC
            )
            .is_ok()
        );
        let a = s.take_actions();
        assert_eq!(a.config.unwrap().reactive_stand.k_mean, 1.5);
        assert_eq!(s.config().reactive_stand.k_mean, 1.5);
        let e = s
            .handle(
                1.0,
                &Command::SetParams(vec![("RS_K_MEAN".into(), 99.0)]),
                SRC,
            )
            .unwrap_err();
        assert_eq!(e.kind, RefusalKind::InvalidValue);
        assert!(e.reason.contains("RS_K_MEAN"), "{}", e.reason);
        let e = s
            .handle(1.0, &Command::SetParams(vec![("NOPE".into(), 1.0)]), SRC)
            .unwrap_err();
        assert!(e.reason.contains("unknown parameter NOPE"));
        assert_eq!(
            kind(s.handle(1.0, &Command::SetParams(vec![]), SRC)),
            Some(RefusalKind::InvalidValue)
        );
        assert_eq!(s.config().reactive_stand.k_mean, 1.5, "all or nothing");
    }

    /// Legs 3..6 on `can1`, whose link goes down: stale first (a warning naming the bus, no
    /// fault), then offline — a fault per leg that names the bus; legs 0..3 are not faulted.
    #[test]
    fn a_bus_down_is_named_in_the_warnings_and_faults_of_its_legs_only() {
        let mut cfg = Config::default();
        for leg in &mut cfg.legs[3..] {
            leg.bus = Some("can1".into());
        }
        let mut s = sup(&ValidConfig::new(cfg).unwrap());
        s.drives_ready(0.0);
        s.check(0.0, &healthy());
        s.handle(0.1, &Command::Arm(true), SRC).unwrap();
        s.take_actions();
        let mut h = healthy();
        for k in 3..6 {
            h.stale[k] = true;
            h.link_down[k] = true;
        }
        s.check(1.0, &h);
        assert_eq!(s.state(), SystemState::Active, "stale is not a fault");
        for k in 3..6 {
            assert!(
                s.warnings().iter().any(
                    |w| w.starts_with(&format!("leg {k} (")) && w.contains("CAN bus can1 down")
                ),
                "{:?}",
                s.warnings()
            );
        }
        for k in 3..6 {
            h.online[k] = false;
        }
        s.check(1.3, &h);
        assert_eq!(s.state(), SystemState::Fault);
        assert_eq!(s.faults().len(), 3, "{:?}", s.faults());
        assert!(
            s.faults()
                .iter()
                .all(|f| f.contains("offline: CAN bus can1 down")),
            "{:?}",
            s.faults()
        );
        assert!(s.faults()[0].starts_with("leg 3 (right_front)"));
    }

    #[test]
    fn offline_axis_faults_names_leg_and_clears_on_disarm() {
        let mut s = in_behavior(Stand);
        let mut h = healthy();
        h.online[2] = false;
        s.check(2.0, &h);
        assert_eq!(s.state(), SystemState::Fault);
        let a = s.take_actions();
        assert!(a.fault_hold);
        assert!(
            s.faults()[0].contains("leg 2 (left_rear) offline"),
            "{:?}",
            s.faults()
        );
        assert_eq!(s.last_event().unwrap().severity, Severity::Critical);
        // Same cause again: no duplicate.
        let n = s.last_event().unwrap().id;
        s.check(2.005, &h);
        assert_eq!(s.last_event().unwrap().id, n);
        // Refusals in fault.
        for c in [
            Command::SetBehavior(Sit),
            Command::Arm(true),
            Command::Pause,
        ] {
            let e = s.handle(2.1, &c, SRC).unwrap_err();
            assert_eq!(e.kind, RefusalKind::Denied, "{c:?}");
        }
        // Disarm while the leg is still offline: axes idle, fault stays.
        assert!(s.handle(2.2, &Command::Arm(false), SRC).is_ok());
        assert!(s.take_actions().disarm);
        assert_eq!(s.state(), SystemState::Fault);
        // Leg back: the fault clears by itself (no second disarm), and arming works.
        let mut back = healthy();
        back.closed_loop = [false; LEG_COUNT];
        s.check(3.0, &back);
        assert_eq!(s.state(), SystemState::Standby);
        assert!(
            s.take_actions().disarm,
            "the drives' latched errors are cleared"
        );
        assert!(s.faults().is_empty());
        assert!(s.last_event().unwrap().text.contains("fault cleared"));
        assert!(s.handle(3.1, &Command::Arm(true), SRC).is_ok());
    }

    #[test]
    fn one_disarm_clears_an_axis_error_once_the_drive_cleared_it() {
        let mut s = in_behavior(Stand);
        let mut h = healthy();
        h.axis_errors[1] = axis_error::MOTOR_OVER_TEMP;
        s.check(2.0, &h);
        assert_eq!(s.state(), SystemState::Fault);
        // The disarm asks the drives to clear their errors; this cycle's feedback still has it.
        s.handle(2.1, &Command::Arm(false), SRC).unwrap();
        assert!(s.take_actions().disarm);
        assert_eq!(s.state(), SystemState::Fault);
        assert!(s.last_event().unwrap().text.contains("the fault remains"));
        // Still reported: stays.
        s.check(2.105, &h);
        assert_eq!(s.state(), SystemState::Fault);
        // The drive cleared it (and is idle): standby at once, arm accepted.
        let mut idle = healthy();
        idle.closed_loop = [false; LEG_COUNT];
        s.check(2.11, &idle);
        assert_eq!(s.state(), SystemState::Standby);
        assert!(s.faults().is_empty());
        assert!(s.handle(2.2, &Command::Arm(true), SRC).is_ok());
        assert_eq!(s.state(), SystemState::Active);
    }

    #[test]
    fn an_armed_fault_never_clears_by_itself() {
        let mut s = in_behavior(Stand);
        let mut h = healthy();
        h.online[3] = false;
        s.check(2.0, &h);
        assert_eq!(s.state(), SystemState::Fault);
        s.check(2.5, &healthy());
        assert_eq!(s.state(), SystemState::Fault, "armed: only a disarm clears");
        s.handle(2.6, &Command::Arm(false), SRC).unwrap();
        assert_eq!(s.state(), SystemState::Standby);
    }

    #[test]
    fn axis_error_and_closed_loop_loss_fault() {
        let mut s = in_behavior(Walk);
        let mut h = healthy();
        h.axis_errors[5] = axis_error::MOTOR_OVER_TEMP;
        s.check(2.0, &h);
        assert_eq!(s.state(), SystemState::Fault);
        assert!(s.faults()[0].contains("leg 5 (right_rear) axis error MOTOR_OVER_TEMP"));

        let mut s = armed();
        let mut h = healthy();
        h.closed_loop[0] = false;
        s.check(0.1, &h); // within the arming grace period
        assert_eq!(s.state(), SystemState::Active);
        s.check(0.6, &h);
        assert_eq!(s.state(), SystemState::Fault);
        assert!(s.faults()[0].contains("closed-loop"));
    }

    #[test]
    fn estop_always_faults_and_disarm_clears() {
        for b in [Sit, Stand, Walk] {
            let mut s = in_behavior(b);
            assert!(s.handle(1.0, &Command::Estop, SRC).is_ok());
            let a = s.take_actions();
            assert!(a.estop);
            assert_eq!(s.state(), SystemState::Fault);
            assert!(!s.armed());
            assert_eq!(s.last_event().unwrap().severity, Severity::Emergency);
            assert_eq!(
                kind(s.handle(1.0, &Command::Arm(true), SRC)),
                Some(RefusalKind::Denied)
            );
            s.handle(1.1, &Command::Arm(false), SRC).unwrap();
            assert_eq!(s.state(), SystemState::Standby);
        }
        let mut s = standby();
        s.handle(0.0, &Command::Estop, SRC).unwrap();
        assert_eq!(s.state(), SystemState::Fault);
    }

    #[test]
    fn over_temperature_warns_derates_then_reactive_stand() {
        let mut s = in_behavior(Walk);
        let mut h = healthy();
        // Warning at 80 % of 125 °C = 100 °C, critical at 125 − 5 = 120 °C.
        h.winding_temp_c[1] = 99.0;
        s.check(1.0, &h);
        assert!(!s.over_temp_warning());
        assert_eq!(s.derate(), 1.0);
        h.winding_temp_c[1] = 110.0; // halfway: 1 − 0.5·0.7 = 0.65
        s.check(1.1, &h);
        assert!(s.over_temp_warning());
        assert!((s.derate() - 0.65).abs() < 1e-9, "{}", s.derate());
        assert_eq!(s.last_event().unwrap().severity, Severity::Warning);
        assert!(s.warnings()[0].contains("leg 1"));
        assert_eq!(s.behavior(), Walk);
        h.winding_temp_c[1] = 119.9;
        s.check(1.15, &h);
        assert_eq!(s.behavior(), Walk, "below the critical level");
        h.winding_temp_c[1] = 120.0;
        s.check(1.2, &h);
        assert!((s.derate() - 0.3).abs() < 1e-9);
        assert_eq!(s.behavior(), ReactiveStand);
        assert_eq!(s.take_actions().switch.map(|x| x.kind), Some(ReactiveStand));
        assert_eq!(s.state(), SystemState::Active);
        // While hot: walking and stand refused, sit allowed.
        let e = s.handle(1.3, &Command::SetBehavior(Walk), SRC).unwrap_err();
        assert!(
            e.reason.contains("maximum winding temperature"),
            "{}",
            e.reason
        );
        assert_eq!(
            kind(s.handle(1.3, &Command::SetBehavior(Stand), SRC)),
            Some(RefusalKind::Denied)
        );
        // Hysteresis: 119 °C is still critical, 117 °C is not.
        h.winding_temp_c[1] = 119.0;
        s.check(1.4, &h);
        assert!(s.over_temp_critical());
        h.winding_temp_c[1] = 117.0;
        s.check(1.5, &h);
        assert!(!s.over_temp_critical() && s.over_temp_warning());
        assert!(s.handle(1.6, &Command::SetBehavior(Walk), SRC).is_ok());
        h.winding_temp_c[1] = 60.0;
        s.check(1.7, &h);
        assert!(!s.over_temp_warning());
        assert_eq!(s.derate(), 1.0);
    }

    #[test]
    fn over_temperature_while_sitting_stays_sitting() {
        let mut s = in_behavior(Sit);
        let mut h = healthy();
        h.winding_temp_c[0] = 130.0;
        s.check(1.0, &h);
        assert_eq!(s.behavior(), Sit);
        assert!(s.take_actions().switch.is_none());
    }

    /// A standing robot whose leg 2 trips an axis error holds the others; when a held winding
    /// reaches the critical level the healthy axes sit (once, with a critical event, a warning,
    /// behavior `sit` on the links), the state stays `fault`, a second critical winding does not
    /// restart it, and a disarm clears it as it clears the hold.
    #[test]
    fn a_winding_still_critical_in_the_reactive_stand_sits_the_robot() {
        // The over-temperature failsafe's reactive stand, from a walk.
        let mut s = in_behavior(Walk);
        let mut h = healthy();
        h.winding_temp_c[1] = 121.0;
        s.check(1.0, &h);
        assert_eq!(s.take_actions().switch.map(|w| w.kind), Some(ReactiveStand));
        assert_eq!(s.behavior(), ReactiveStand);
        // Still critical, but not yet for HOT_STAND_SIT_S: the stand stays.
        s.check(1.0 + HOT_STAND_SIT_S - 0.01, &h);
        assert!(s.take_actions().switch.is_none());
        assert_eq!(s.behavior(), ReactiveStand);
        s.check(1.0 + HOT_STAND_SIT_S, &h);
        let a = s.take_actions();
        assert_eq!(
            a.switch.map(|w| (w.kind, w.how)),
            Some((Sit, SwitchHow::Start))
        );
        assert_eq!(s.behavior(), Sit);
        let e = s.last_event().unwrap();
        assert_eq!(e.severity, Severity::Critical);
        assert!(
            e.text
                .starts_with("over-temperature: leg 1 (left_middle) still critical after 10 s"),
            "{}",
            e.text
        );
        // Sitting, nothing more happens.
        s.check(1.0 + 3.0 * HOT_STAND_SIT_S, &h);
        assert!(s.take_actions().is_empty());
        // A winding that cools below critical in the stand restarts the clock.
        let mut s = in_behavior(ReactiveStand);
        let _ = s.take_actions();
        s.check(0.0, &h);
        h.winding_temp_c[1] = 110.0;
        s.check(HOT_STAND_SIT_S * 0.9, &h);
        h.winding_temp_c[1] = 121.0;
        s.check(HOT_STAND_SIT_S * 1.1, &h);
        assert!(s.take_actions().switch.is_none(), "the clock restarted");
        s.check(HOT_STAND_SIT_S * 2.1, &h);
        assert_eq!(s.take_actions().switch.map(|w| w.kind), Some(Sit));
        // Only the reactive stand: a plain stand goes through the failsafe first, and a
        // disarmed robot does nothing.
        let mut s = in_behavior(Sit);
        let _ = s.take_actions();
        s.check(0.0, &h);
        s.check(2.0 * HOT_STAND_SIT_S, &h);
        assert!(s.take_actions().switch.is_none());
    }

    #[test]
    fn over_temperature_in_the_fault_hold_lowers_the_body_once() {
        let mut s = in_behavior(Stand);
        let mut h = healthy();
        h.axis_errors[2] = axis_error::VELOCITY_LIMIT_VIOLATION;
        s.check(2.0, &h);
        assert_eq!(s.state(), SystemState::Fault);
        let a = s.take_actions();
        assert!(a.fault_hold && !a.fault_lower);
        assert_eq!(s.faulted_legs(), [false, false, true, false, false, false]);
        // Warm but below the warning level (100 °C): still holding.
        h.winding_temp_c[4] = 99.9;
        s.check(2.1, &h);
        assert!(!s.take_actions().fault_lower);
        assert!(!s.lowering_in_fault());
        // At the warning level (where the derating starts, which could balance the held leg's
        // heat just below critical): lower the body, in this cycle.
        h.winding_temp_c[4] = 100.4;
        s.check(2.2, &h);
        let a = s.take_actions();
        assert!(a.fault_lower, "{a:?}");
        assert!(!a.fault_hold && a.switch.is_none() && !a.disarm);
        assert!(s.lowering_in_fault());
        assert_eq!(s.state(), SystemState::Fault, "the fault is not cleared");
        assert!(s.armed());
        assert_eq!(
            s.behavior(),
            Sit,
            "the links report what the healthy axes run"
        );
        let e = s.last_event().unwrap();
        assert_eq!(e.severity, Severity::Critical);
        assert_eq!(
            e.text,
            "over-temperature in fault hold: leg 4 (right_middle) at 100.4 °C; lowering the body to the ground"
        );
        assert!(
            s.warnings()
                .iter()
                .any(|w| w.contains("over-temperature in fault hold")),
            "{:?}",
            s.warnings()
        );
        assert!(s.faults()[0].contains("leg 2"), "the fault stays listed");
        // Not repeated: the next cycles, and a second critical winding.
        let n = s.last_event().unwrap().id;
        s.check(2.205, &h);
        assert!(s.take_actions().is_empty());
        assert_eq!(s.last_event().unwrap().id, n);
        h.winding_temp_c[0] = 121.0;
        s.check(2.21, &h);
        assert!(
            !s.take_actions().fault_lower,
            "a second winding: no restart"
        );
        let lowering_events = s
            .events()
            .iter()
            .filter(|e| e.text.contains("fault hold"))
            .count();
        assert_eq!(lowering_events, 1);
        assert!(
            s.last_event().unwrap().text.contains("leg 0"),
            "its level change is still said"
        );
        // Cooling below the hysteresis and heating again: still no restart.
        h.winding_temp_c = [60.0; LEG_COUNT];
        s.check(2.3, &h);
        h.winding_temp_c[4] = 121.0;
        s.check(2.4, &h);
        assert!(!s.take_actions().fault_lower);
        assert!(s.lowering_in_fault());
        // A further fault while lowering: named, no new hold or lowering.
        h.online[5] = false;
        s.check(2.5, &h);
        let a = s.take_actions();
        assert!(!a.fault_hold && !a.fault_lower);
        assert!(
            s.last_event()
                .unwrap()
                .text
                .contains("the other axes go on lowering the body")
        );
        assert_eq!(s.faulted_legs(), [false, false, true, false, false, true]);
        // Commands in fault are refused as before.
        for c in [Command::SetBehavior(Stand), Command::Arm(true)] {
            assert_eq!(kind(s.handle(2.6, &c, SRC)), Some(RefusalKind::Denied));
        }
        // Disarm: clears as before (the causes are still there: the fault stays), and nothing of
        // the lowering lingers, however hot.
        s.handle(2.7, &Command::Arm(false), SRC).unwrap();
        assert!(s.take_actions().disarm);
        assert!(!s.lowering_in_fault());
        s.check(2.8, &h);
        assert_eq!(s.state(), SystemState::Fault);
        assert!(!s.take_actions().fault_lower, "disarmed: nothing to lower");
        assert!(
            !s.warnings().iter().any(|w| w.contains("fault hold")),
            "{:?}",
            s.warnings()
        );
        // Causes gone and cool: standby, then arm again.
        let mut ok = healthy();
        ok.closed_loop = [false; LEG_COUNT];
        s.check(3.0, &ok);
        assert_eq!(s.state(), SystemState::Standby);
        assert!(s.handle(3.1, &Command::Arm(true), SRC).is_ok());
    }

    /// The lowering is for the armed fault hold only: an active robot gets the reactive stand,
    /// a disarmed one nothing, an estop (every axis idle) nothing; a winding already critical
    /// when the fault comes lowers the body in that same cycle, after the hold.
    #[test]
    fn the_fault_hold_lowering_needs_an_armed_fault() {
        let hot = |mut h: Health| {
            h.winding_temp_c[1] = 122.0;
            h
        };
        // Active, standing: the over-temperature failsafe, not the lowering.
        let mut s = in_behavior(Stand);
        s.check(2.0, &hot(healthy()));
        let a = s.take_actions();
        assert!(!a.fault_lower);
        assert_eq!(a.switch.map(|x| x.kind), Some(ReactiveStand));
        // ... then the fault: hold and lower at once.
        let mut h = hot(healthy());
        h.online[3] = false;
        s.check(2.1, &h);
        let a = s.take_actions();
        assert!(a.fault_hold && a.fault_lower, "{a:?}");
        assert!(a.switch.is_none());
        assert_eq!(s.state(), SystemState::Fault);
        assert!(
            s.last_event()
                .unwrap()
                .text
                .starts_with("over-temperature in fault hold: leg 1 (left_middle) at 122.0 °C")
        );
        // Standby: nothing.
        let mut s = standby();
        s.check(1.0, &hot(Health::nominal(25.0)));
        assert!(!s.take_actions().fault_lower);
        assert!(!s.lowering_in_fault());
        // Estop: a fault, but disarmed.
        let mut s = in_behavior(Stand);
        s.handle(1.0, &Command::Estop, SRC).unwrap();
        s.take_actions();
        s.check(1.1, &hot(healthy()));
        assert!(!s.take_actions().fault_lower);
        assert!(!s.lowering_in_fault());
        assert_eq!(s.faulted_legs(), [false; LEG_COUNT]);
        // Estop while lowering: idle, and the lowering is over.
        let mut s = in_behavior(Walk);
        let mut h = hot(healthy());
        h.axis_errors[0] = axis_error::VELOCITY_LIMIT_VIOLATION;
        s.check(2.0, &h);
        assert!(s.take_actions().fault_lower);
        s.handle(2.1, &Command::Estop, SRC).unwrap();
        let a = s.take_actions();
        assert!(a.estop && !a.fault_lower);
        assert!(!s.lowering_in_fault());
    }

    /// The failsafe is timed here, in loop time, from the heartbeats the endpoint reports: once
    /// FS_GCS_TIMEOUT after the last one, not before, once only; a report without a new
    /// heartbeat (a station leaving the table) does not clear it, the next heartbeat does.
    #[test]
    fn the_gcs_failsafe_is_timed_in_loop_time_from_reported_heartbeats() {
        let heard = |age_s: f64, stations: u32| GcsLinkState {
            connected: stations > 0,
            stations,
            last_heartbeat_age_s: Some(age_s),
            failsafe_active: false,
        };
        let mut s = in_behavior(Walk);
        // No ground station ever: no failsafe however long.
        s.check(100.0, &healthy());
        assert!(!s.gcs().failsafe_active && !s.paused());
        s.handle(
            100.0,
            &Command::GcsLink(heard(0.0, 1)),
            CommandSource::Mavlink,
        )
        .unwrap();
        s.check(104.99, &healthy());
        assert!(
            !s.gcs().failsafe_active && !s.paused(),
            "before the timeout"
        );
        s.check(105.0, &healthy());
        assert!(s.gcs().failsafe_active);
        assert!(s.paused(), "a walk pauses the cycle the failsafe fires");
        assert_eq!(
            s.last_event().unwrap().text,
            "GCS failsafe: pause-and-stand"
        );
        let events = s.events().len();
        s.check(106.0, &healthy());
        assert_eq!(s.events().len(), events, "fires once");
        // The station leaves the table: a report, but no heartbeat.
        s.handle(
            110.0,
            &Command::GcsLink(heard(10.0, 0)),
            CommandSource::Mavlink,
        )
        .unwrap();
        s.check(110.0, &healthy());
        assert!(s.gcs().failsafe_active, "no heartbeat, no clearing");
        assert_eq!(s.events().len(), events);
        // A new heartbeat clears it; losing it again fires again.
        s.handle(
            111.0,
            &Command::GcsLink(heard(0.0, 1)),
            CommandSource::Mavlink,
        )
        .unwrap();
        s.check(111.0, &healthy());
        assert!(!s.gcs().failsafe_active);
        s.check(116.0, &healthy());
        assert!(s.gcs().failsafe_active);
        // FS_GCS_TIMEOUT is a live parameter: a longer one holds off the next firing.
        s.handle(
            117.0,
            &Command::GcsLink(heard(0.0, 1)),
            CommandSource::Mavlink,
        )
        .unwrap();
        s.handle(
            117.0,
            &Command::SetParams(vec![("FS_GCS_TIMEOUT".into(), 20.0)]),
            CommandSource::Mavlink,
        )
        .unwrap();
        s.check(130.0, &healthy());
        assert!(!s.gcs().failsafe_active);
        s.check(137.0, &healthy());
        assert!(s.gcs().failsafe_active);
    }

    #[test]
    fn gcs_lost_pauses_walk_only() {
        let mut s = in_behavior(ReactiveWalk);
        s.handle(1.0, &Command::GcsLost, CommandSource::Mavlink)
            .unwrap();
        assert!(s.paused());
        assert_eq!(s.paused_behavior(), Some(ReactiveWalk));
        assert_eq!(
            s.last_event().unwrap().text,
            "GCS failsafe: pause-and-stand"
        );
        assert!(s.gcs().failsafe_active);
        let mut s = in_behavior(Stand);
        s.handle(1.0, &Command::GcsLost, CommandSource::Mavlink)
            .unwrap();
        assert!(!s.paused());
        assert_eq!(s.behavior(), Stand);
        // GcsLink is stored.
        let link = GcsLinkState {
            connected: true,
            stations: 2,
            last_heartbeat_age_s: Some(0.3),
            failsafe_active: false,
        };
        s.handle(1.0, &Command::GcsLink(link.clone()), CommandSource::Mavlink)
            .unwrap();
        assert_eq!(s.gcs(), &link);
    }

    #[test]
    fn event_ids_increase_and_arc_changes_only_with_events() {
        let mut s = standby();
        let a = s.events();
        let b = s.events();
        assert!(Arc::ptr_eq(&a, &b));
        s.handle(0.0, &Command::Arm(true), SRC).unwrap();
        s.handle(0.0, &Command::SetBehavior(Stand), SRC).unwrap();
        let c = s.events();
        assert!(!Arc::ptr_eq(&a, &c));
        let ids: Vec<u64> = c.iter().map(|e| e.id).collect();
        assert!(ids.windows(2).all(|w| w[1] == w[0] + 1), "{ids:?}");
        for i in 0..(MAX_EVENTS + 10) {
            s.handle(
                i as f64,
                &Command::SetBehavior(if i % 2 == 0 { Sit } else { Stand }),
                SRC,
            )
            .unwrap();
        }
        assert_eq!(s.events().len(), MAX_EVENTS);
    }

    #[test]
    fn the_tilt_guard_pauses_the_walk_once() {
        for kind in [Walk, ReactiveWalk] {
            let mut s = in_behavior(kind);
            let status = |why: Option<&str>| BehaviorStatus {
                walk: Some(crate::behavior::WalkStatus {
                    stall: None,
                    yielding: [false; LEG_COUNT],
                    heat_speed_factor: 1.0,
                    stall_clock_factor: 1.0,
                    off_feet: None,
                    tilt_clock_factor: 0.2,
                    tilt_stop: why.map(String::from),
                }),
                ..BehaviorStatus::default()
            };
            s.note_behavior_status(2.0, &status(None));
            assert!(s.take_actions().is_empty());
            s.note_behavior_status(3.0, &status(Some("body pitch +41°")));
            assert!(s.paused(), "{kind:?}");
            assert_eq!(s.paused_behavior(), Some(kind));
            assert_eq!(
                s.take_actions().switch,
                Some(Switch {
                    kind: ReactiveStand,
                    how: SwitchHow::Pause
                })
            );
            let ev = s.last_event().unwrap();
            assert_eq!(ev.severity, Severity::Warning);
            assert!(
                ev.text.starts_with("walk paused by the tilt guard"),
                "{}",
                ev.text
            );
            // Resume walks on.
            s.handle(4.0, &Command::Resume, SRC).unwrap();
            assert_eq!(s.behavior(), kind);
        }
    }

    #[test]
    fn a_walk_that_finds_the_robot_upside_down_stops_into_the_stand_once() {
        use crate::behavior::WalkStatus;
        let walk = |off_feet: Option<&str>| BehaviorStatus {
            walk: Some(WalkStatus {
                stall: None,
                yielding: [false; LEG_COUNT],
                heat_speed_factor: 1.0,
                stall_clock_factor: 1.0,
                off_feet: off_feet.map(String::from),
                tilt_clock_factor: 1.0,
                tilt_stop: None,
            }),
            ..BehaviorStatus::default()
        };
        for kind in [Walk, ReactiveWalk] {
            let mut s = in_behavior(kind);
            s.note_behavior_status(2.0, &walk(None));
            assert_eq!(s.behavior(), kind);
            assert!(s.take_actions().switch.is_none());
            s.note_behavior_status(3.0, &walk(Some("the robot looks upside down: …")));
            assert_eq!(s.behavior(), Stand);
            assert_eq!(s.state(), SystemState::Active);
            let sw = s.take_actions().switch.expect("a switch");
            assert_eq!(sw.kind, Stand);
            let e = s.last_event().unwrap();
            assert_eq!(e.severity, Severity::Critical);
            assert!(
                e.text
                    .starts_with("walk stopped: the robot looks upside down"),
                "{}",
                e.text
            );
            // Once: the walk is over, nothing more is switched or reported.
            let n = e.id;
            s.note_behavior_status(3.1, &walk(Some("the robot looks upside down: …")));
            assert!(s.take_actions().switch.is_none());
            assert_eq!(s.last_event().unwrap().id, n);
        }
    }

    #[test]
    fn reactive_convergence_events() {
        let mut s = in_behavior(ReactiveStand);
        let n = s.last_event().unwrap().id;
        s.note_behavior_status(2.0, &BehaviorStatus::default());
        assert_eq!(s.last_event().unwrap().id, n);
        s.note_behavior_status(
            3.0,
            &BehaviorStatus {
                converged: true,
                converge_time_s: Some(1.25),
                reengagements: 0,
                backoff: None,
                walk: None,
                body_tilt: Some(crate::behavior::BodyTilt {
                    start_roll_rad: 0.0,
                    start_pitch_rad: 10f64.to_radians(),
                    roll_rad: 0.5f64.to_radians(),
                    pitch_rad: 4f64.to_radians(),
                }),
            },
        );
        assert_eq!(
            s.last_event().unwrap().text,
            "reactive stand converged in 1.25 s: body pitch +10.0° → +4.0°, roll +0.0° → +0.5°"
        );
        s.note_behavior_status(
            4.0,
            &BehaviorStatus {
                converged: false,
                converge_time_s: None,
                reengagements: 1,
                backoff: None,
                walk: None,
                body_tilt: None,
            },
        );
        assert!(s.last_event().unwrap().text.contains("re-engaged"));
        let backed = |count: u32| BehaviorStatus {
            reengagements: 1,
            backoff: Some(crate::behavior::reactive_stand::Backoff {
                count,
                reason: "static cost rose".into(),
            }),
            ..BehaviorStatus::default()
        };
        s.note_behavior_status(5.0, &backed(1));
        let e = s.last_event().unwrap();
        assert_eq!(e.text, "reactive stand backed off: static cost rose");
        assert_eq!(e.severity, Severity::Warning);
        let n = e.id;
        // Reported once per back-off, not every cycle.
        s.note_behavior_status(5.1, &backed(1));
        assert_eq!(s.last_event().unwrap().id, n);
    }
}
