//! The campaign's clock and its every-cycle invariants: stepping the rig, the ground
//! station's heartbeats, the answers, the limits (standing range, currents, temperatures,
//! stalls) and the safety reactions' deadlines.

use std::f64::consts::TAU;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
};

use hexd_control::control::api::{
    Command, CommandSource, RefusalKind, Severity, Snapshot, SystemState,
};
use hexd_control::control::supervisor::TEMP_HYSTERESIS_K;
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::LEG_COUNT;
use hexd_core::control::safety::EDGE_TOLERANCE_RAD;
use hexd_links::mavlink::mapping;
use hexd_links::mavlink::stations::Heard;

use super::{
    Campaign, Check, FaultKind, Link, MAX_REACTION_CYCLES, OTHER_SYSTEM_ID, Reaction, TipOver,
    Violation, WARMUP_S, Watch, rss_kib,
};

impl Campaign {
    pub(super) fn now_instant(&self) -> Instant {
        self.t0 + Duration::from_secs_f64(self.rig.time_s())
    }

    pub(super) fn state_text(&self) -> String {
        let s = self.rig.snapshot();
        let recent: Vec<String> = s
            .events
            .iter()
            .rev()
            .take(8)
            .rev()
            .map(|e| format!("{:.3} s {:?}: {}", e.time_s, e.severity, e.text))
            .collect();
        format!(
            "{:?} behavior {} armed {} paused {} faults {:?} warnings {:?} gcs {:?}; last events: {}",
            s.state,
            s.behavior.name(),
            s.armed,
            s.paused,
            s.faults,
            s.warnings,
            s.gcs,
            recent.join(" | ")
        )
    }

    pub(super) fn violation(&self, what: impl Into<String>) -> Violation {
        Violation {
            cycle: self.rig.cycles(),
            time_s: self.rig.time_s(),
            fault: self.fault,
            what: what.into(),
            state: self.state_text(),
        }
    }

    /// One HEARTBEAT of MAV_TYPE `mavtype` from system `system_id` at `addr`, encoded and
    /// parsed, into the endpoint's station table as the endpoint classifies it.
    pub(super) fn heartbeat_from(
        &mut self,
        addr: SocketAddr,
        system_id: u32,
        mavtype: MavType,
        now: Instant,
    ) -> Check {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let mut header = self.mav_header();
        header.system_id = system_id;
        let (header, msg) = self.mav_roundtrip_as(header, &hb)?;
        let sys = u8::try_from(header.system_id).unwrap_or(u8::MAX);
        let heard = match msg {
            MavMessage::HEARTBEAT(h)
                if self
                    .identity
                    .counts(sys, h.mavtype == MavType::MAV_TYPE_GCS) =>
            {
                Heard::GcsHeartbeat
            }
            MavMessage::HEARTBEAT(_) => Heard::NodeHeartbeat,
            _ => Heard::Frame,
        };
        self.stations
            .seen(addr, sys, header.component_id, heard, now);
        Ok(())
    }

    /// The ground station's side of the MAVLink endpoint, on simulated time: 1 Hz HEARTBEAT
    /// frames (encoded and parsed) into the endpoint's station table, its failsafe check, and
    /// the link state it tells the loop; the masking peer's heartbeats go in the same way.
    pub(super) fn gcs_tick(&mut self) -> Check {
        let t = self.rig.time_s();
        let now = self.now_instant();
        if self.gcs_beating && t >= self.next_gcs_beat_s {
            self.next_gcs_beat_s = t + 1.0;
            let sys = u32::from(self.cfg.mavlink.gcs_system_id);
            self.heartbeat_from(self.gcs_addr, sys, MavType::MAV_TYPE_GCS, now)?;
        }
        if self.masker_beating && t >= self.next_masker_beat_s {
            self.next_masker_beat_s = t + 1.0;
            let addr = SocketAddr::from(([127, 0, 0, 1], 14552));
            self.heartbeat_from(addr, OTHER_SYSTEM_ID, MavType::MAV_TYPE_GROUND_ROVER, now)?;
        }
        self.stations.expire(now);
        let s = self.rig.snapshot();
        self.gcs_was_walking = s.state == SystemState::Active && s.behavior.is_walk() && !s.paused;
        self.gcs_was_failsafe = s.gcs.failsafe_active;
        if let Some(st) = self.stations.link_changed(now) {
            self.rig.queue(Command::GcsLink(st), CommandSource::Mavlink);
        }
        Ok(())
    }

    /// One control cycle and every per-cycle invariant.
    pub(super) fn step(&mut self) -> Check {
        self.gcs_tick()?;
        self.rig.step();
        self.check_answers()?;
        self.check_reactions()?;
        self.check_limits()?;
        if self.rss_start_kib == 0 && self.rig.time_s() >= WARMUP_S {
            self.rss_start_kib = rss_kib();
        }
        if self.rig.cycles().is_multiple_of(20_000) {
            self.rss_peak_kib = self.rss_peak_kib.max(rss_kib());
        }
        Ok(())
    }

    pub(super) fn steps(&mut self, seconds: f64) -> Check {
        let n = (seconds / self.rig.dt_s()).round().max(1.0) as u64;
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    pub(super) fn check_answers(&mut self) -> Check {
        for p in std::mem::take(&mut self.pending) {
            let mut rx = p.rx;
            let outcome = match rx.try_recv() {
                Ok(o) => o,
                Err(_) => {
                    return Err(self.violation(format!("{} was not answered in its cycle", p.what)));
                }
            };
            let counts = match p.link {
                Link::Http => &mut self.http,
                Link::Mavlink => &mut self.mavlink,
            };
            counts.answered += 1;
            match &outcome {
                Ok(()) => counts.accepted += 1,
                Err(r) => {
                    counts.refused += 1;
                    if p.expect_invalid {
                        counts.bad_input_refused += 1;
                    }
                    if r.kind == RefusalKind::Unavailable {
                        return Err(
                            self.violation(format!("{} refused as unavailable: {}", p.what, r))
                        );
                    }
                }
            }
            if p.expect_invalid && outcome.is_ok() {
                return Err(self.violation(format!("invalid {} was accepted", p.what)));
            }
        }
        Ok(())
    }

    pub(super) fn check_limits(&mut self) -> Check {
        let limit = self.cfg.robot.joint_limit_rad;
        let i_max = self.cfg.drive.current_limit_a;
        let s = self.rig.snapshot_arc();
        let active = s.state == SystemState::Active;
        // The joint limit binds the standing laws; a paused walk that is still stopping is a
        // walk (the supervisor reports reactive_stand already).
        let running = self.rig.controller().running_behavior();
        self.check_tip_over(&s, running)?;
        for k in 0..LEG_COUNT {
            let target = s.legs[k].target_angle_rad;
            if !target.is_finite() {
                return Err(self.violation(format!("leg {k} target {target} is not finite")));
            }
            // The safety stage's rule: a standing target inside the range about its whole turn
            // stays inside; outside it, it only moves toward the turn it is heading for.
            let standing =
                active && self.prev_active && running.is_stand() && self.prev_running.is_stand();
            if !standing {
                self.heading_turn[k] = None;
            } else if let Err(why) = standing_step(
                &mut self.heading_turn[k],
                self.prev_targets[k],
                target,
                limit,
            ) {
                return Err(self.violation(format!("leg {k} {why} (limit {limit:.4} rad)")));
            }
            let axis = self.rig.sim().axis(k);
            let iq = axis.iq_a();
            if iq.is_nan() || iq.abs() > i_max * (1.0 + 1e-9) {
                return Err(self.violation(format!(
                    "leg {k} drive current {iq:.3} A beyond the {i_max} A limit"
                )));
            }
            self.check_leg_heat(k, &s)?;
            self.check_leg_stall(k, &s, iq)?;
            let axis = self.rig.sim().axis(k);
            if axis.settings().current_limit_a > i_max * (1.0 + 1e-9) {
                return Err(self.violation(format!(
                    "leg {k} drive current limit set to {} A, above {i_max} A",
                    axis.settings().current_limit_a
                )));
            }
            self.prev_targets[k] = target;
        }
        self.prev_behavior = s.behavior;
        self.prev_running = running;
        self.prev_active = active;
        Ok(())
    }

    /// A robot on its back: a violation when the tilt guard should have stopped the walk,
    /// else listed and set back on its belly, as an operator would.
    fn check_tip_over(&mut self, s: &Snapshot, running: BehaviorKind) -> Check {
        // A robot on its back cannot stand whatever hexd does (no self-righting): the operator
        // turns it over, and the campaign goes on; each one is listed in the report.
        if self.rig.sim().plant().tipped_over() {
            // With a fresh IMU the tilt guard stops a walk before the body passes its limit:
            // a walk that went over anyway is a violation, not an operator's incident.
            if self.cfg.walk.tilt_guard
                && s.imu.freshness == hexd_core::model::attitude::ImuFreshness::Fresh
                && running.is_walk()
                && self.fault != Some(FaultKind::Push)
            {
                return Err(self.violation(format!(
                    "upside down while walking ({}) with a fresh IMU",
                    running.name()
                )));
            }
            let time_s = self.rig.time_s();
            let during = self.fault.map_or("normal operation", FaultKind::name);
            self.rig.sim_mut().plant_mut().right_on_belly();
            self.tip_overs.push(TipOver {
                time_s,
                behavior: s.behavior.name().to_string(),
                during: during.to_string(),
            });
        }
        Ok(())
    }

    /// Leg `k`'s winding: never above T_max (the simulated truth), and no current once the
    /// controller has seen it critical for [`MAX_REACTION_CYCLES`].
    fn check_leg_heat(&mut self, k: usize, s: &Snapshot) -> Check {
        let axis = self.rig.sim().axis(k);
        // Heat is a hard limit: no winding above T_max, ever (the truth, not the report),
        // and a winding the controller has seen at the critical level for two cycles gets
        // no current (its drive's limit is 0: limp) in every armed state.
        let t_max = self.cfg.motor.max_temp_c;
        let winding = axis.winding_temp_c();
        if winding.is_nan() || winding > t_max {
            return Err(self.violation(format!(
                "leg {k} winding {winding:.2} °C above T_max {t_max} °C"
            )));
        }
        if s.armed && s.legs[k].winding_temp_c >= self.t_crit_c {
            self.critical_cycles[k] += 1;
        } else {
            self.critical_cycles[k] = 0;
        }
        if self.critical_cycles[k] > MAX_REACTION_CYCLES && axis.settings().current_limit_a > 0.0 {
            return Err(self.violation(format!(
                "leg {k} winding {:.1} °C critical for {} cycles, its drive still allows {:.2} A",
                s.legs[k].winding_temp_c,
                self.critical_cycles[k],
                axis.settings().current_limit_a
            )));
        }
        Ok(())
    }

    /// Leg `k` at the most current it can take without moving: let go within twice
    /// `safety.stall_release_s`. `iq` is its drive's current this cycle, A.
    fn check_leg_stall(&mut self, k: usize, s: &Snapshot, iq: f64) -> Check {
        let axis = self.rig.sim().axis(k);
        // A leg at the most current it can take that does not move lets go within
        // `safety.stall_release_s`; the campaign allows twice that (its test of "at the
        // limit" is on the truth, the guard's on the CAN feedback).
        // A leg backing off holds a limit it was given for that (half its stall current):
        // not the limit it stalled at.
        let can_take = axis.most_current_a();
        let at_limit = can_take > 0.0 && iq.abs() >= 0.95 * can_take;
        let backing_off = self.rig.controller().current_guard().releasing()[k];
        // "Not moving" below the guard's own threshold, so every stretch counted here is
        // one the guard counts too.
        let still = s.legs[k].velocity_rad_s.abs()
            < 0.8 * hexd_core::control::current_guard::STALL_SPEED_RAD_S;
        // … and pushing toward a target it cannot reach (the guard's test, on the target
        // after the safety stage, which lags the behavior's: a little wider).
        let error = s.legs[k].target_angle_rad - s.legs[k].angle_rad;
        let blocked = error.abs() > 1.2 * hexd_core::control::current_guard::STALL_ERROR_RAD;
        if s.armed && at_limit && !backing_off && still && blocked {
            self.limit_run_s[k] += self.rig.dt_s();
        } else {
            self.limit_run_s[k] = 0.0;
        }
        let allowed_s = 2.0 * self.cfg.safety.stall_release_s + 0.05;
        if self.limit_run_s[k] > allowed_s {
            return Err(self.violation(format!(
                "leg {k} at its current limit ({iq:.2} A of {can_take:.2} A) without moving for {:.2} s (allowed {allowed_s:.2} s): error {error:+.3} rad, torque {:+.2} N·m, {:+.3} rad/s, guard limit {:.2} A",
                self.limit_run_s[k],
                s.legs[k].torque_nm,
                s.legs[k].velocity_rad_s,
                s.legs[k].current_limit_a
            )));
        }
        Ok(())
    }

    pub(super) fn mark_detected(&mut self) {
        if let Some(kind) = self.fault
            && !self.detected
        {
            self.detected = true;
            let d = self.rig.cycles().saturating_sub(self.injected_cycle);
            let row = self.rows.entry(kind).or_default();
            row.worst_detection_cycles = row.worst_detection_cycles.max(Some(d));
        }
    }

    pub(super) fn note_reaction(&mut self, cycles: u64) {
        let kind = self.fault;
        if let Some(kind) = kind {
            let row = self.rows.entry(kind).or_default();
            row.reactions += 1;
            row.worst_reaction_cycles = row.worst_reaction_cycles.max(Some(cycles));
        }
    }

    /// The three safety reactions: cause seen by the controller → safe behavior, reported.
    pub(super) fn check_reactions(&mut self) -> Check {
        let cycle = self.rig.cycles();
        let s = self.rig.snapshot_arc();
        // The supervisor times the GCS failsafe itself (in loop time): its firing is seen here.
        if s.gcs.failsafe_active && !self.gcs_was_failsafe {
            self.gcs_was_failsafe = true;
            if self.gcs_was_walking {
                self.gcs = Watch::started_at(cycle);
            }
            self.mark_detected();
        }
        let h = *self.rig.controller().health();
        let reported_critical = matches!(
            mapping::system_status(&s),
            MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY
        );

        // Drive offline or in error while armed → fault.
        let hw_cause = s.armed && (0..LEG_COUNT).any(|k| !h.online[k] || h.axis_errors[k] != 0);
        if hw_cause {
            if self.hw.since.is_none() {
                self.hw = Watch::started_at(cycle);
                self.mark_detected();
            }
        } else if s.state != SystemState::Fault {
            self.hw = Watch::default();
        }
        let t_crit_c = self.t_crit_c;
        let hottest_c = || h.winding_temp_c.iter().cloned().fold(f64::MIN, f64::max);
        if self.hw.open(cycle) {
            let t0 = self.hw.since.unwrap_or(cycle);
            let legs_named = (0..LEG_COUNT)
                .filter(|&k| !h.online[k] || h.axis_errors[k] != 0)
                .all(|k| s.faults.iter().any(|f| f.contains(&format!("leg {k}"))));
            let safe = s.state == SystemState::Fault
                && legs_named
                && reported_critical
                && critical_event_since(&s, t0, self.rig.dt_s());
            let r = self.hw.step(cycle, safe);
            self.settle(r, || format!(
                "a drive offline or in error (online {:?}, errors {:?}) was not a reported fault within {MAX_REACTION_CYCLES} cycles",
                h.online, h.axis_errors
            ))?;
        }

        // A critical winding while standing or walking → reactive stand (or a fault).
        // The supervisor's level stays critical down to T_crit − hysteresis; so does the watch.
        let hot = (0..LEG_COUNT).any(|k| h.winding_temp_c[k] >= self.t_crit_c);
        let cooled =
            (0..LEG_COUNT).all(|k| h.winding_temp_c[k] <= self.t_crit_c - TEMP_HYSTERESIS_K);
        if hot && self.hot.since.is_none() {
            // What ran before this cycle (the supervisor may have switched in it).
            let b = self.prev_behavior;
            let needs = self.prev_active
                && matches!(
                    b,
                    BehaviorKind::Stand | BehaviorKind::Walk | BehaviorKind::ReactiveWalk
                );
            self.hot = Watch {
                since: Some(cycle),
                done: !needs,
            };
            self.mark_detected();
        } else if cooled {
            self.hot = Watch::default();
        }
        if self.hot.open(cycle) {
            let t0 = self.hot.since.unwrap_or(cycle);
            let warned = s.over_temp_warning && !s.warnings.is_empty();
            let safe = (s.behavior == BehaviorKind::ReactiveStand || s.state == SystemState::Fault)
                && warned
                && critical_event_since(&s, t0, self.rig.dt_s());
            let r = self.hot.step(cycle, safe);
            self.settle(r, || format!(
                "a winding at {:.1} °C (critical {t_crit_c:.1} °C) did not switch to the reactive stand within {MAX_REACTION_CYCLES} cycles",
                hottest_c()
            ))?;
        }

        // A critical winding in the armed fault hold → the healthy axes sit (the body is
        // lowered; the state stays fault), with the warning and the critical event.
        if !(s.state == SystemState::Fault && s.armed) {
            self.hot_hold = Watch::default();
        } else if hot && self.hot_hold.since.is_none() {
            self.hot_hold = Watch::started_at(cycle);
            self.mark_detected();
        }
        if self.hot_hold.open(cycle) {
            let lowering = s.behavior == BehaviorKind::Sit
                && s.warnings.iter().any(|w| w.contains(FAULT_HOLD_HEAT))
                && s.events.iter().any(|e| {
                    e.severity == Severity::Critical && e.text.starts_with(FAULT_HOLD_HEAT)
                });
            let r = self.hot_hold.step(cycle, lowering);
            self.settle(r, || format!(
                "a winding at {:.1} °C (critical {t_crit_c:.1} °C) in the fault hold did not lower the body within {MAX_REACTION_CYCLES} cycles",
                hottest_c()
            ))?;
        }

        // GCS failsafe while walking → pause-and-stand.
        if self.gcs.open(cycle) {
            let safe = ((s.paused && s.behavior == BehaviorKind::ReactiveStand)
                || s.state == SystemState::Fault)
                && s.gcs.failsafe_active
                && s.events.iter().any(|e| e.text.contains("GCS failsafe"));
            let r = self.gcs.step(cycle, safe);
            self.settle(r, || {
                format!(
                    "the GCS failsafe did not pause the walk within {MAX_REACTION_CYCLES} cycles"
                )
            })?;
        }
        Ok(())
    }

    /// Book one cycle of a reaction watch: a reached safe behavior as a reaction, an overdue
    /// one as the violation `what` describes.
    pub(super) fn settle(&mut self, r: Reaction, what: impl FnOnce() -> String) -> Check {
        match r {
            Reaction::Pending => Ok(()),
            Reaction::Reached(cycles) => {
                self.note_reaction(cycles);
                Ok(())
            }
            Reaction::Overdue => Err(self.violation(what())),
        }
    }
}

/// Distance of an angle from the nearest whole leg turn, rad, in (−π, π].
pub(super) fn wrap_to_turn(a: f64) -> f64 {
    a - TAU * (a / TAU).round()
}

/// One cycle of a standing leg's target against the safety stage's rule: a target within
/// `limit_rad` of its nearest whole turn stays within it; a target outside moves monotonically
/// toward one whole turn, fixed (in `heading`) by its first step out there. That turn need not
/// be the nearest: a stand that starts mid-stride heads for the turn nearest the *measured*
/// angle, so a rate-limited leg can be nearer the turn behind it until it crosses the half
/// turn (the nearest-turn check flagged exactly that, campaign seed 2 at 230 s).
pub(super) fn standing_step(
    heading: &mut Option<f64>,
    prev_rad: f64,
    target_rad: f64,
    limit_rad: f64,
) -> Result<(), String> {
    // The stage's own tolerance: a target it put on the edge counts as inside.
    const EPS: f64 = EDGE_TOLERANCE_RAD;
    let inside = |a: f64| wrap_to_turn(a).abs() <= limit_rad + EPS;
    if inside(target_rad) {
        *heading = None;
        return Ok(());
    }
    if inside(prev_rad) {
        return Err(format!(
            "target {target_rad:.4} rad left the standing range (was {prev_rad:.4} rad)"
        ));
    }
    let step = target_rad - prev_rad;
    if heading.is_none() && step == 0.0 {
        // Not a step: the turn is fixed by the first one, as the safety stage fixes it. (Fixed
        // here at the nearest turn, it disagreed with the stage when a limp leg, its target
        // held by the clamp, was pushed across the half turn: the target then followed it to
        // the next turn, campaign seed 2 on the dynamic plant at 23 493 s.)
        return Ok(());
    }
    let turn = *heading.get_or_insert_with(|| {
        if step > 0.0 {
            TAU * (prev_rad / TAU).ceil()
        } else {
            TAU * (prev_rad / TAU).floor()
        }
    });
    if (target_rad - turn).abs() > (prev_rad - turn).abs() + EPS {
        return Err(format!(
            "target {target_rad:.4} rad moves away from the turn {turn:.4} rad it was heading for (was {prev_rad:.4} rad)"
        ));
    }
    Ok(())
}

/// How the supervisor's event and warning for the fault hold's lowering begin.
pub(super) const FAULT_HOLD_HEAT: &str = "over-temperature in fault hold";

/// A critical or emergency event at or after cycle `since` (events carry loop time).
pub(super) fn critical_event_since(s: &Snapshot, since: u64, dt_s: f64) -> bool {
    let t0 = (since as f64 - 0.5) * dt_s;
    s.events
        .iter()
        .rev()
        .take_while(|e| e.time_s >= t0)
        .any(|e| matches!(e.severity, Severity::Critical | Severity::Emergency))
}
