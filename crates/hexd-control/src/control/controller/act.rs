//! Acting on the cycle (step 5): the supervisor's actions carried out (switches, a new
//! config), then behavior → current guard → safety stage → `hw.write`, and the current limits
//! the guard gives the axes.

use std::sync::Arc;

use super::Controller;
use crate::control::api::{Severity, SystemState};
use crate::control::supervisor::{Switch, SwitchHow};
use hexd_core::behavior::compliance::DriveGains;
use hexd_core::behavior::{self, BehaviorKind, LegTargets};
use hexd_core::config::{LEG_COUNT, ValidConfig};
use hexd_core::control::current_guard::GuardInput;
use hexd_drive::drive::hardware::{Hardware, JointCommands};

impl<H: Hardware> Controller<H> {
    /// Carry out what the supervisor decided.
    pub(super) fn apply_actions(&mut self) {
        let a = self.sup.take_actions();
        if a.is_empty() {
            return;
        }
        let now_s = self.obs.time_s;
        if a.estop {
            let r = self.hw.estop();
            self.drive_result(now_s, "estop", r);
            self.hold = None;
            self.behavior = behavior::make(BehaviorKind::Sit, &self.cfg, &self.obs, None);
        }
        if a.disarm {
            let r = self.hw.disarm();
            self.drive_result(now_s, "disarm", r);
            // Latched errors (ESTOP_REQUESTED, a watchdog disarm reason) would otherwise block
            // the next arm; a real fault raises its error again.
            for k in 0..LEG_COUNT {
                let _ = self.hw.clear_errors(k);
            }
            self.hold = None;
            self.behavior = behavior::make(BehaviorKind::Sit, &self.cfg, &self.obs, None);
        }
        if let Some(cfg) = a.config {
            self.set_config(*cfg);
        }
        if a.arm {
            let r = self.hw.arm();
            self.drive_result(now_s, "arm", r);
            self.safety.reset();
            self.hold = None;
        }
        if let Some(sw) = a.switch {
            self.switch(sw);
        }
        if a.fault_hold {
            self.hold = Some(self.obs.angle_rad);
        }
        // After the hold (both may come in one cycle): a winding reached the warning level in the fault
        // hold, so the healthy axes sit from where the legs are; `act` keeps the faulted axes'
        // targets.
        if a.fault_lower {
            self.behavior = behavior::make(BehaviorKind::Sit, &self.cfg, &self.obs, None);
            self.applied_walk = None;
        }
        if a.walk.is_some() {
            // Applied (with derating) in `act`.
            self.applied_walk = None;
        }
        if let Some(angle) = a.calibrate_rad {
            let mut result = Ok(());
            for k in 0..LEG_COUNT {
                let r = self.hw.calibrate(k, angle);
                if result.is_ok() {
                    result = r;
                }
            }
            self.drive_result(now_s, "calibrate", result);
            // The legs did not move but their readings did: nothing held from before stays
            // held (arming then starts every behavior from the new readings).
            self.hold = None;
        }
    }

    fn set_config(&mut self, cfg: ValidConfig) {
        self.behavior.set_config(&cfg);
        self.safety.set_config(&cfg);
        self.guard.set_config(&cfg);
        self.telemetry.set_config(&cfg);
        self.params = Arc::new(hexd_core::params::values(&cfg));
        self.cfg = cfg;
        self.applied_walk = None;
    }

    fn switch(&mut self, sw: Switch) {
        let cfg = &self.cfg;
        self.behavior = match sw.how {
            SwitchHow::Start => behavior::make(sw.kind, cfg, &self.obs, None),
            SwitchHow::Pause => {
                let sit = behavior::make(BehaviorKind::Sit, cfg, &self.obs, None);
                let walk = std::mem::replace(&mut self.behavior, sit);
                behavior::pause(walk, cfg, &self.obs)
            }
            SwitchHow::Resume => {
                let resume = self.behavior.walk_resume();
                behavior::make(sw.kind, cfg, &self.obs, resume.as_ref())
            }
        };
        self.applied_walk = None;
    }

    /// Log an axis going offline and coming back, whatever the state (the supervisor's events
    /// cover only what changes its state), at most once per leg per second: a flapping axis is
    /// logged with its latest state. Silent until the drives have answered once.
    pub(super) fn act(&mut self, now_s: f64, dt: f64) {
        let fresh: [bool; LEG_COUNT] = std::array::from_fn(|k| !self.health.stale[k]);
        let derate = self.sup.derate();
        let active = matches!(
            (self.sup.state(), self.sup.armed()),
            (SystemState::Active, true)
        );
        let out = match (self.sup.state(), self.sup.armed()) {
            (SystemState::Active, true) => {
                let (speed, turn) = self.sup.walk_command();
                let cap = self.imu_speed_cap();
                let want = ((speed * derate).clamp(-cap, cap), turn);
                if self.applied_walk != Some(want) {
                    self.behavior.set_walk_command(want.0, want.1);
                    self.applied_walk = Some(want);
                }
                let kind = self.behavior.kind();
                let mut wanted = self.behavior.step(&self.obs, dt);
                self.guard_step(&mut wanted, &fresh, derate, dt);
                Some(
                    self.safety
                        .apply(kind, &wanted, &self.obs.angle_rad, &fresh, derate, dt),
                )
            }
            (SystemState::Fault, true) => {
                let wanted = if self.sup.lowering_in_fault() {
                    // Over-temperature in the fault hold: the sit (started in `apply_actions`)
                    // lowers the body on the healthy axes. A faulted axis keeps the target it
                    // was last sent (its hold, or where the sit had brought it when it faulted),
                    // exactly as the hold treats it: idle or unreachable, it follows nothing,
                    // and nothing new is sent that it could act on if it came back.
                    let mut t = self.behavior.step(&self.obs, dt);
                    let faulted = self.sup.faulted_legs();
                    for k in (0..LEG_COUNT).filter(|&k| faulted[k]) {
                        t.angle_rad[k] = self.targets.angle_rad[k];
                        t.velocity_rad_s[k] = 0.0;
                    }
                    t
                } else {
                    LegTargets::hold(self.hold.unwrap_or(self.obs.angle_rad))
                };
                // The fault hold and its lowering carry current too: the guard bounds it.
                let mut wanted = wanted;
                self.guard_step(&mut wanted, &fresh, derate, dt);
                // Sit: no joint-limit clamp (the hold is exactly where the legs are; the sit
                // folds beyond the standing range by design); rate limit, derating and stale →
                // hold apply as to every behavior.
                Some(self.safety.apply(
                    BehaviorKind::Sit,
                    &wanted,
                    &self.obs.angle_rad,
                    &fresh,
                    derate,
                    dt,
                ))
            }
            _ => None,
        };
        let Some(out) = out else {
            self.targets = LegTargets::hold(self.obs.angle_rad);
            self.safety.reset();
            self.guard.reset();
            self.send_current_limits(now_s, derate);
            return;
        };
        self.targets = out.targets;
        let r = self.hw.write(&JointCommands {
            angle_rad: out.targets.angle_rad,
            velocity_rad_s: out.targets.velocity_rad_s,
        });
        self.drive_result(now_s, "position targets", r);
        // A walk's own per-phase gains while it runs; the `[drive]` gains otherwise. Sent only on
        // a change (a few frames per stride).
        let stiff = DriveGains::of_drive(&self.cfg);
        let want = if active {
            self.behavior.drive_gains().unwrap_or([stiff; LEG_COUNT])
        } else {
            [stiff; LEG_COUNT]
        };
        for (k, g) in want.iter().enumerate() {
            if *g != self.sent_gains[k] {
                let r = self
                    .hw
                    .set_gains(k, g.pos_gain, g.vel_gain, g.vel_integrator_gain);
                if r.is_ok() {
                    self.sent_gains[k] = *g;
                }
                self.drive_result(now_s, "gains", r);
            }
        }
        self.send_current_limits(now_s, derate);
    }

    /// One cycle of the current guard on the targets about to pass the safety stage: limp legs
    /// and legs backing off a stall get their targets replaced; each axis's limit is kept for
    /// [`Controller::send_current_limits`]; a leg going limp is a critical event on both links.
    fn guard_step(
        &mut self,
        wanted: &mut LegTargets,
        fresh: &[bool; LEG_COUNT],
        derate: f64,
        dt: f64,
    ) {
        let winding_temp_c = self.health.winding_temp_c;
        let sent_target_rad = self.targets.angle_rad;
        let input = GuardInput {
            thermal: self.telemetry.thermal_models(),
            winding_temp_c: &winding_temp_c,
            current_a: &self.current_a,
            torque_nm: &self.obs.torque_nm,
            angle_rad: &self.obs.angle_rad,
            velocity_rad_s: &self.obs.velocity_rad_s,
            fresh,
            drive_limit_a: self.safety.current_limit_a(derate),
            stall_current_a: self.stall_current_a,
            held_limit_a: &self.sent_current_limit_a,
            sent_target_rad: &sent_target_rad,
        };
        let was_limp = self.guard.limp();
        let out = self.guard.step(&input, wanted, dt);
        self.guard_limits = Some(out.current_limit_a);
        let now_s = self.obs.time_s;
        for k in 0..LEG_COUNT {
            let name = &self.cfg.legs[k].name;
            if out.went_limp[k] {
                self.sup.note(
                    now_s,
                    Severity::Critical,
                    format!(
                        "{name} limp: winding {:.0} °C at its thermal limit; the axis carries no current until it cools",
                        winding_temp_c[k]
                    ),
                );
            } else if was_limp[k] && !out.limp[k] {
                self.sup.note(
                    now_s,
                    Severity::Info,
                    format!(
                        "{name} cooled to {:.0} °C: the axis carries current again",
                        winding_temp_c[k]
                    ),
                );
            }
        }
        self.sup.set_limp(out.limp);
    }

    /// Send each axis the current limit the guard gave it this cycle (the derated drive limit
    /// when it did not run). A lower limit goes out at once when it falls by more than 2 % of
    /// the drives' limit (and at once to 0 for a limp axis), a higher one when it rises by 5 %:
    /// a budget moves with the winding's temperature, so this is a few frames a second at
    /// most, not one per cycle. An event when the derating starts and when it ends; the
    /// budget's own steps only log.
    fn send_current_limits(&mut self, now_s: f64, derate: f64) {
        let full = self.cfg.drive.current_limit_a;
        let derated = self.safety.current_limit_a(derate);
        // Disarmed (no guard this cycle): a limp axis stays at 0 so that arming cannot put
        // current into it before the guard's first cycle.
        let limp = self.guard.limp();
        let want = self
            .guard_limits
            .take()
            .unwrap_or_else(|| std::array::from_fn(|k| if limp[k] { 0.0 } else { derated }));
        let was_derated = self.derate_announced;
        let now_derated = derated < full - 1e-9;
        for (k, &w) in want.iter().enumerate() {
            let sent = self.sent_current_limit_a[k];
            let restoring = w >= full - 1e-9 && sent < full - 1e-9;
            let to_zero = w <= 0.0 && sent > 0.0;
            let change = w < sent - 0.02 * full || w > sent + 0.05 * full;
            if (restoring || to_zero || change) && self.hw.set_current_limit(k, w).is_ok() {
                tracing::debug!("{} current limit {w:.2} A", self.cfg.legs[k].name);
                self.sent_current_limit_a[k] = w;
            }
        }
        if now_derated && !was_derated {
            self.sup.note(
                now_s,
                Severity::Warning,
                format!("drive current limit derated to {derated:.1} A"),
            );
        } else if !now_derated && was_derated {
            self.sup.note(
                now_s,
                Severity::Info,
                format!("drive current limit restored to {full:.1} A"),
            );
        }
        self.derate_announced = now_derated;
    }
}
