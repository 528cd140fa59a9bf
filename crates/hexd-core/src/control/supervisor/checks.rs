//! The supervisor evaluates the failsafe table ([`super::failsafe::FAILSAFES`]): one evaluator
//! per row judges its condition and latches what the row must remember, and [`Pass`] carries
//! the one precedence rule ([`Action::yields_to`]) through one evaluation. What each action does
//! is written once, in [`Supervisor::carry_out`].

use super::failsafe::{Action, FAILSAFES, Failsafe, When};
use super::thermal::{self, TempLevel, Thresholds};
use super::{ARM_GRACE_S, FaultCause, HOT_STAND_SIT_S, Health, Supervisor, SwitchHow};
use crate::behavior::{BehaviorKind, BehaviorStatus, WalkStatus};
use crate::config::LEG_COUNT;
use crate::control::api::{Severity, SystemState};

/// One evaluation of the table (a control cycle's `check`, a walk status, a lost station).
#[derive(Debug, Default)]
pub(super) struct Pass {
    /// The highest-ranked action carried out so far in this evaluation.
    taken: Option<Action>,
    /// A winding reached the critical level in this cycle (the over-temperature row found it,
    /// the critical row acts on it).
    went_critical: bool,
}

impl Supervisor {
    /// Check axis health and temperatures; call once per cycle after polling the drives.
    /// Evaluates the every-cycle rows of the failsafe table in its order.
    pub fn check(&mut self, now_s: f64, health: &Health) {
        self.now_s = now_s;
        self.health = Some(*health);
        let mut pass = Pass::default();
        for row in FAILSAFES.iter().filter(|r| r.when == When::EveryCycle) {
            self.evaluate(row.failsafe, &mut pass, health);
        }
    }

    fn evaluate(&mut self, failsafe: Failsafe, pass: &mut Pass, health: &Health) {
        match failsafe {
            Failsafe::OverTemperature => self.eval_over_temperature(pass, health),
            Failsafe::OverTemperatureCritical => self.eval_over_temperature_critical(pass),
            Failsafe::HotStand => self.eval_hot_stand(pass),
            Failsafe::GcsLoss => self.eval_gcs(pass),
            Failsafe::DriveFault => self.eval_drive_fault(pass, health),
            Failsafe::FaultHoldHeat => self.eval_fault_heat(pass, health),
            // Both are warnings (the safety stage and the current guard act): the warning list
            // is rebuilt from the health once, when what it depends on changed.
            Failsafe::StaleFeedback | Failsafe::ThermalLimp => self.rebuild_warnings(health),
            // Evaluated on a walk status (`note_behavior_status`).
            Failsafe::UpsideDown | Failsafe::TiltGuard | Failsafe::WalkHeat => {}
        }
    }

    /// Carry out `action` unless it yields to one already taken in this pass; `true` when it
    /// was carried out. The one place a failsafe changes what the legs do.
    pub(super) fn carry_out(&mut self, pass: &mut Pass, action: Action) -> bool {
        if action.yields_to(pass.taken) {
            return false;
        }
        pass.taken = pass.taken.max(Some(action));
        match action {
            Action::Warn | Action::Derate => {}
            Action::PauseAndStand => {
                let walk = self.behavior;
                self.enter_pause(walk);
            }
            Action::Stand => self.switch_to(BehaviorKind::Stand, SwitchHow::Start, None),
            Action::ReactiveStand => {
                let how = if self.behavior.is_walk() {
                    SwitchHow::Pause
                } else {
                    SwitchHow::Start
                };
                self.switch_to(BehaviorKind::ReactiveStand, how, None);
            }
            Action::Sit => self.switch_to(BehaviorKind::Sit, SwitchHow::Start, None),
            Action::FaultHold => {
                self.state = SystemState::Fault;
                self.paused_behavior = None;
                self.actions.switch = None;
                self.actions.fault_hold = true;
            }
            Action::LowerInFault => {
                self.fault_lowering = true;
                self.actions.fault_lower = true;
                // What the links report as the behavior (HTTP `/status` `behavior`, MAVLink
                // HEARTBEAT/CURRENT_MODE `custom_mode`) is what the healthy axes now run.
                self.behavior = BehaviorKind::Sit;
                self.paused_behavior = None;
            }
        }
        true
    }

    /// A row fired: carry out its action and log its event. An action that yields to a
    /// higher one of the same pass is left out, and its event says so.
    pub(super) fn fire(
        &mut self,
        pass: &mut Pass,
        action: Action,
        severity: Severity,
        text: String,
    ) {
        let taken = pass.taken;
        if self.carry_out(pass, action) {
            self.event(severity, text);
        } else {
            let over = taken.map_or("", |t| t.name());
            self.event(severity, format!("{text} (overridden by {over})"));
        }
    }

    /// Levels, derating and the level-change events of every winding.
    fn eval_over_temperature(&mut self, pass: &mut Pass, health: &Health) {
        let th = Thresholds::new(&self.cfg);
        let a = thermal::assess(&self.temp, &health.winding_temp_c, &th);
        self.temp = a.levels;
        self.derate = a.derate;
        for c in &a.changes {
            pass.went_critical |= c.to == TempLevel::Critical;
            let leg = self.leg_name(c.leg);
            if let Some((severity, text)) = thermal::change_text(c, &leg, &th) {
                self.event(severity, text);
            }
        }
        if self.over_temp_warning() {
            self.carry_out(pass, Action::Derate);
        }
    }

    /// A winding went critical while standing or walking: the reactive stand.
    fn eval_over_temperature_critical(&mut self, pass: &mut Pass) {
        if pass.went_critical
            && self.state == SystemState::Active
            && matches!(
                self.behavior,
                BehaviorKind::Stand | BehaviorKind::Walk | BehaviorKind::ReactiveWalk
            )
        {
            let text = format!(
                "over-temperature failsafe: {} → reactive_stand (the stance with the least copper loss)",
                self.behavior.name()
            );
            self.fire(pass, Action::ReactiveStand, Severity::Critical, text);
        }
    }

    /// A winding still critical [`HOT_STAND_SIT_S`] into the reactive stand (the failsafe's, or
    /// one the operator chose) is not cooling there: sit. Only an active, armed robot standing
    /// reactively; the clock restarts whenever no winding is critical or the behavior changes.
    /// Evaluated after the critical row, so its reactive stand's clock starts in the cycle it
    /// begins.
    fn eval_hot_stand(&mut self, pass: &mut Pass) {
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
        let text = format!(
            "over-temperature: {} still critical after {HOT_STAND_SIT_S:.0} s of reactive stand; sitting (the body on its belly, hip torques near zero)",
            self.critical_leg_names()
        );
        self.fire(pass, Action::Sit, Severity::Critical, text);
    }

    /// The ground-station failsafe (ArduPilot Rover's FS_GCS), timed here in loop time: it arms
    /// itself with the first ground-station heartbeat the MAVLink endpoint reports, fires once
    /// when none came for `FS_GCS_TIMEOUT` (`mavlink.gcs_timeout_s`), and clears with the next.
    /// The age grows in loop time since the last report, so a MAVLink task that died (and is
    /// being restarted) counts as a lost station too.
    fn eval_gcs(&mut self, pass: &mut Pass) {
        if self.gcs.failsafe_active {
            return;
        }
        if let Some(age) = self.gcs_at(self.now_s).last_heartbeat_age_s
            && age >= self.cfg.mavlink.gcs_timeout_s
        {
            self.gcs_lost(pass);
        }
    }

    /// The station is lost (timed out here, or reported lost by the endpoint).
    pub(super) fn gcs_lost(&mut self, pass: &mut Pass) {
        self.gcs.failsafe_active = true;
        self.gcs.connected = false;
        if self.state == SystemState::Active && self.behavior.is_walk() && !self.paused() {
            let text = "GCS failsafe: pause-and-stand".to_string();
            self.fire(pass, Action::PauseAndStand, Severity::Warning, text);
        } else if self.paused() {
            let text = "ground station lost (already paused)".to_string();
            self.fire(pass, Action::Warn, Severity::Warning, text);
        } else {
            let text = "ground station lost (not walking: nothing to pause)".to_string();
            self.fire(pass, Action::Warn, Severity::Warning, text);
        }
    }

    /// Armed: a leg offline, reporting an axis error or out of closed loop is a fault in the
    /// same cycle. Disarmed in fault: the fault clears by itself once every cause is gone (e.g.
    /// the drive's axis error the disarm cleared), so one disarm is enough.
    fn eval_drive_fault(&mut self, pass: &mut Pass, health: &Health) {
        if matches!(self.state, SystemState::Active | SystemState::Fault) && self.armed {
            let new = self.new_fault_causes(health);
            if !new.is_empty() {
                let entering = self.state != SystemState::Fault;
                self.causes.extend(new.iter().copied());
                self.rebuild_faults();
                if entering {
                    self.carry_out(pass, Action::FaultHold);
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
        if self.state == SystemState::Fault && !self.armed {
            self.clear_gone_faults();
        }
    }

    /// The causes this health shows that are not known yet (one per leg: offline before an
    /// axis error before out of closed loop, the last only after [`ARM_GRACE_S`]).
    fn new_fault_causes(&self, health: &Health) -> Vec<FaultCause> {
        let grace_over = self.now_s - self.armed_since_s >= ARM_GRACE_S;
        (0..LEG_COUNT)
            .filter_map(|k| {
                if !health.online[k] {
                    Some(FaultCause::Offline(k, health.link_down[k]))
                } else if health.axis_errors[k] != 0 {
                    Some(FaultCause::AxisError(k, health.axis_errors[k]))
                } else if grace_over && !health.closed_loop[k] {
                    Some(FaultCause::NotClosedLoop(k))
                } else {
                    None
                }
            })
            .filter(|c| !self.causes.iter().any(|x| same_leg_cause(x, c)))
            .collect()
    }

    /// Disarmed in fault: drop the causes that are gone; standby once none is left.
    fn clear_gone_faults(&mut self) {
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

    /// Over-temperature in the fault hold: the over-temperature failsafe of an active robot
    /// (reactive stand) cannot run in fault, and holding the loaded stance only heats the held
    /// windings further, toward the drives' own trip at T_max and an uncontrolled drop. So once
    /// a winding reaches the warning level while the axes are held (armed, in fault), the
    /// healthy axes sit: the body is lowered onto its belly, where the hip torques are near
    /// zero. The warning level, not the critical one: the derating that starts there can
    /// balance a held leg's heat just below critical for as long as the hold lasts (the
    /// fault-hold trial: 115.9 °C for 50 s, 9 K under the drive's trip), and the hold does no
    /// work worth that. Level-triggered (a winding already warm when the fault came counts too)
    /// and once per fault: a second hot winding does not restart the sit. Evaluated after the
    /// drive-fault row, so a fault and the heat in the same cycle give both actions in one go.
    fn eval_fault_heat(&mut self, pass: &mut Pass, health: &Health) {
        if self.state != SystemState::Fault || !self.armed {
            self.fault_lowering = false;
            return;
        }
        if self.fault_lowering || !self.over_temp_warning() {
            return;
        }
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
        let text =
            format!("over-temperature in fault hold: {hot}; lowering the body to the ground");
        self.fire(pass, Action::LowerInFault, Severity::Critical, text);
    }

    /// Record a behavior status report; emits the reactive stand's convergence and
    /// re-engagement events and evaluates the walk-status rows of the failsafe table.
    pub fn note_behavior_status(&mut self, now_s: f64, status: &BehaviorStatus) {
        self.now_s = now_s;
        if self.behavior == BehaviorKind::ReactiveStand {
            self.note_reactive_stand(status);
        }
        if self.behavior.is_walk()
            && let Some(w) = &status.walk
        {
            let before = self.reactive.walk.clone();
            let count_before = before
                .as_ref()
                .and_then(|w| w.stall.as_ref())
                .map_or(0, |s| s.count);
            if let Some(s) = &w.stall
                && s.count > count_before
            {
                self.event(Severity::Warning, format!("walk: {}", s.reason));
            }
            let mut pass = Pass::default();
            for row in FAILSAFES.iter().filter(|r| r.when == When::WalkStatus) {
                self.evaluate_walk(row.failsafe, &mut pass, w, before.as_ref());
            }
        }
        self.reactive = status.clone();
    }

    fn note_reactive_stand(&mut self, status: &BehaviorStatus) {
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

    fn evaluate_walk(
        &mut self,
        failsafe: Failsafe,
        pass: &mut Pass,
        w: &WalkStatus,
        before: Option<&WalkStatus>,
    ) {
        match failsafe {
            Failsafe::UpsideDown => {
                // Legs that keep walking a robot on its back only strike the ground and heat:
                // stop into the stand, which holds them still whichever way up the robot is.
                let off_before = before.is_some_and(|b| b.off_feet.is_some());
                if let Some(why) = &w.off_feet
                    && !off_before
                    && self.state == SystemState::Active
                {
                    let text =
                        format!("walk stopped: {why}; standing (right the robot, then walk again)");
                    self.fire(pass, Action::Stand, Severity::Critical, text);
                }
            }
            Failsafe::TiltGuard => {
                // Before the body passes its limit: pause-and-stand (the reactive stand holds
                // the body where it is; resume walks on once the operator has looked).
                let tilt_before = before.is_some_and(|b| b.tilt_stop.is_some());
                if let Some(why) = &w.tilt_stop
                    && !tilt_before
                    && w.off_feet.is_none()
                    && self.state == SystemState::Active
                    && !self.paused()
                {
                    let text = format!(
                        "walk paused by the tilt guard: {why}; reactive stand (resume to walk on)"
                    );
                    self.fire(pass, Action::PauseAndStand, Severity::Warning, text);
                }
            }
            Failsafe::WalkHeat => {
                let heat_before = before.map_or(1.0, |b| b.heat_speed_factor);
                if w.heat_speed_factor < 1.0 && heat_before >= 1.0 {
                    let text = format!(
                        "walk slowing: the hottest winding is above {:.0} °C ({:.0} % of T_max)",
                        self.cfg.walk.heat_slow_fraction * self.cfg.motor.max_temp_c,
                        self.cfg.walk.heat_slow_fraction * 100.0
                    );
                    self.fire(pass, Action::Derate, Severity::Warning, text);
                } else if w.heat_speed_factor >= 1.0 && heat_before < 1.0 {
                    self.event(
                        Severity::Info,
                        "walk back to the commanded speed: windings cooler",
                    );
                }
            }
            _ => {}
        }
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
