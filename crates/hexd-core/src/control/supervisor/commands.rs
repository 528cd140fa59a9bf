//! Operator commands: every command gets exactly one answer (accepted, or a refusal that says
//! why), and what an accepted one changes is left in [`Actions`] for the controller.

use super::{
    CALIBRATE_SETTLE_S, FaultCause, Supervisor, Switch, SwitchHow, TempLevel, transition_rule,
};
use crate::behavior::BehaviorKind;
use crate::config::LEG_COUNT;
use crate::control::api::{Command, CommandOutcome, CommandSource, Refusal, Severity, SystemState};

impl Supervisor {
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
                self.gcs_lost(&mut super::checks::Pass::default());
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

    pub(super) fn starting_refusal() -> Refusal {
        Refusal::temporarily("the drives are still starting; try again shortly")
    }

    pub(super) fn fault_text(&self) -> String {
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
    pub(super) fn drop_gone_causes(&mut self) {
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
    pub(super) fn critical_leg_names(&self) -> String {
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
}
