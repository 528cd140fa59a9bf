//! Operation and fault episodes: random operation, getting ready for an episode, the
//! injection of each fault kind, and the recovery (disarm, re-arm, stand) after it.

use std::f64::consts::TAU;

use nalgebra::Vector3;
use rand::Rng;

use hexd_control::control::api::{Command, Snapshot, SystemState};
use hexd_control::control::supervisor::TEMP_HYSTERESIS_K;
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::LEG_COUNT;
use hexd_drive::drive::codec;

use super::invariants::wrap_to_turn;
use super::{Campaign, Check, FaultKind, Watch};

impl Campaign {
    /// Normal operation for `seconds`: about one random operator command a second.
    pub(super) fn operate(&mut self, seconds: f64) -> Check {
        let n = (seconds / self.rig.dt_s()).round().max(1.0) as u64;
        let p = self.rig.dt_s();
        for _ in 0..n {
            if self.rng.random_bool(p.min(1.0)) {
                let c = self.random_command();
                let link = self.random_link();
                self.send(link, c)?;
            }
            self.step()?;
        }
        Ok(())
    }

    /// Armed in a random active behavior (walking for the GCS loss).
    pub(super) fn prepare(&mut self, walking: bool) -> Check {
        if self.rig.snapshot().state == SystemState::Fault || !self.rig.snapshot().armed {
            self.recover()?;
        }
        if self.rig.snapshot().paused {
            self.must(Command::Resume)?;
        }
        if self.rig.snapshot().behavior == BehaviorKind::Sit {
            // Out of sit only into the open-loop stand (the transition table).
            self.must(Command::SetBehavior(BehaviorKind::Stand))?;
            self.steps(self.cfg.stand.duration_s + 0.5)?;
        }
        let choices: &[BehaviorKind] = if walking {
            &[BehaviorKind::Walk, BehaviorKind::ReactiveWalk]
        } else {
            &[
                BehaviorKind::Stand,
                BehaviorKind::ReactiveStand,
                BehaviorKind::Walk,
                BehaviorKind::ReactiveWalk,
            ]
        };
        let b = choices[self.rng.random_range(0..choices.len())];
        if b != self.rig.snapshot().behavior {
            self.must(Command::SetBehavior(b))?;
        }
        if b.is_walk() {
            let speed = self.rng.random_range(-1.0..=1.0f64);
            let turn = self.rng.random_range(-0.5..=0.5f64);
            self.must(Command::Walk { speed, turn })?;
        }
        let settle_s = self.rng.random_range(1.0..4.0);
        self.steps(settle_s)
    }

    /// After a cleared fault: disarm (clears it), re-arm, stand; checked.
    pub(super) fn recover(&mut self) -> Check {
        // A hot motor first cools below the warning level (the supervisor refuses walks and
        // the stand derates until then); the drives cool idle.
        let t_warn = self.cfg.safety.temp_warn_fraction * self.cfg.motor.max_temp_c;
        let cool = |s: &Snapshot| {
            s.legs
                .iter()
                .all(|l| l.winding_temp_c < t_warn - TEMP_HYSTERESIS_K - 1.0)
        };
        // Always (also when already disarmed): a disarm is how an operator clears the drives.
        self.must(Command::Arm(false))?;
        let mut waited = 0.0;
        while !(cool(self.rig.snapshot()) && self.rig.snapshot().state == SystemState::Standby) {
            if waited > 1800.0 {
                return Err(self.violation(
                    "not back in standby (cool, fault cleared) within 1800 s of disarming",
                ));
            }
            self.steps(0.5)?;
            waited += 0.5;
        }
        self.steps(0.3)?;
        if let Err(r) = self.command_now(Command::Arm(true))? {
            // What the drives say, next to what the supervisor saw: a refusal here is either a
            // drive that really kept its error or a stale view of it.
            let truth: Vec<String> = (0..LEG_COUNT)
                .map(|k| {
                    let a = self.rig.sim().axis(k);
                    format!(
                        "leg {k}: {:?} errors {:#x} reason {:#x}{}",
                        a.state(),
                        a.active_errors(),
                        a.disarm_reason(),
                        if a.is_rebooting() { " rebooting" } else { "" }
                    )
                })
                .collect();
            return Err(self.violation(format!(
                "Arm(true) refused after the disarm: {}; the simulated drives: {}",
                r.reason,
                truth.join(", ")
            )));
        }
        self.must(Command::SetBehavior(BehaviorKind::Stand))?;
        self.steps(self.cfg.stand.duration_s + 1.5)?;
        let s = self.rig.snapshot_arc();
        let stand = self.cfg.stand.angle_rad;
        let standing = s.state == SystemState::Active
            && s.behavior == BehaviorKind::Stand
            && s.legs
                .iter()
                .all(|l| wrap_to_turn(l.angle_rad - stand).abs() < 0.15)
            && self.rig.sim().plant().state().body_up;
        if !standing {
            let angles: Vec<f64> = s.legs.iter().map(|l| l.angle_rad).collect();
            let p = self.rig.sim().plant().state();
            return Err(self.violation(format!(
                "did not stand after re-arming: leg angles {angles:.3?}, body up {}, body at {:.3?} m, roll/pitch/yaw {:.3?} rad, toe contacts {:?}, belly force {:.1} N, converged {} ({} failed solves)",
                p.body_up,
                p.body_position_m.as_slice(),
                p.body_rpy_rad,
                p.contact,
                p.belly_force_n,
                p.converged,
                p.failures
            )));
        }
        self.recoveries += 1;
        Ok(())
    }

    pub(super) fn episode(&mut self, kind: FaultKind) -> Check {
        let hardware = !matches!(
            kind,
            FaultKind::BadInput | FaultKind::DiskFull | FaultKind::FileSizeLimit
        );
        self.prepare(matches!(
            kind,
            FaultKind::GcsLoss | FaultKind::MaskingPeer | FaultKind::FloodingPeer
        ))?;
        self.fault = Some(kind);
        self.injected_cycle = self.rig.cycles();
        self.detected = false;
        self.rows.entry(kind).or_default().injected += 1;
        let leg = self.rng.random_range(0..LEG_COUNT);
        let hold_s = self.rng.random_range(0.5..6.0);
        match kind {
            FaultKind::DriveOffline => {
                self.rig.sim_mut().faults().set_offline(leg, true);
                self.operate(hold_s)?;
                self.rig.sim_mut().faults().set_offline(leg, false);
            }
            FaultKind::AxisError => self.axis_error(leg, hold_s)?,
            FaultKind::OverTemperature => self.over_temperature(leg, hold_s)?,
            FaultKind::HotFaultHold => self.hot_fault_hold(leg, hold_s)?,
            FaultKind::Push => {
                let f = self.rng.random_range(10.0..60.0);
                let a = self.rng.random_range(0.0..TAU);
                let force = Vector3::new(f * a.cos(), f * a.sin(), 0.0);
                let d = self.rng.random_range(0.1..1.0);
                self.rig.sim_mut().faults().push_body(force, d);
                self.operate(hold_s + d)?;
            }
            FaultKind::SlipperyGround => {
                let mu = self.rng.random_range(0.1..0.4);
                self.rig.sim_mut().faults().set_friction(mu);
                self.operate(hold_s * 3.0)?;
                let mu0 = self.cfg.sim.friction_mu;
                self.rig.sim_mut().faults().set_friction(mu0);
            }
            FaultKind::FrameLoss => {
                let f = self.rng.random_range(0.01..0.3);
                self.rig.sim_mut().faults().set_drop_fraction(f);
                self.operate(hold_s)?;
            }
            FaultKind::FrameDelay => {
                let d = self.rng.random_range(0.001..0.05);
                self.rig.sim_mut().faults().set_extra_delay_s(d);
                self.operate(hold_s)?;
            }
            FaultKind::FrameDuplication => {
                let f = self.rng.random_range(0.05..0.5);
                self.rig.sim_mut().faults().set_duplicate_fraction(f);
                self.operate(hold_s)?;
            }
            FaultKind::FrameReordering => {
                let f = self.rng.random_range(0.05..0.5);
                self.rig.sim_mut().faults().set_reorder_fraction(f);
                self.operate(hold_s)?;
            }
            FaultKind::LinkLoss => self.link_loss(hold_s)?,
            FaultKind::GcsLoss | FaultKind::MaskingPeer => self.gcs_loss(kind)?,
            FaultKind::FloodingPeer => self.flood(hold_s)?,
            FaultKind::BadInput => self.bad_input()?,
            FaultKind::DiskFull => self.recording_write_error(libc::ENOSPC, hold_s)?,
            FaultKind::FileSizeLimit => self.recording_write_error(libc::EFBIG, hold_s)?,
            FaultKind::Wedged => self.wedged(hold_s)?,
        }
        self.rig.sim_mut().faults().clear_bus_impairments();
        self.gcs = Watch::default();
        if hardware || self.rig.snapshot().state == SystemState::Fault {
            self.steps(0.5)?;
        }
        self.recover()?;
        self.rows.entry(kind).or_default().survived += 1;
        self.fault = None;
        Ok(())
    }

    /// An axis error that disarms `leg`'s drive (a random one of the bits that do), held for
    /// `hold_s` of operation.
    fn axis_error(&mut self, leg: usize, hold_s: f64) -> Check {
        // ODrive 0.6 error bits that disarm an axis (the names the links report; the
        // list had raw values that were not these errors, one of them no error at all).
        use codec::axis_error as e;
        const BITS: [u32; 5] = [
            e::DRV_FAULT,
            e::DC_BUS_OVER_VOLTAGE,
            e::CURRENT_LIMIT_VIOLATION,
            e::WATCHDOG_TIMER_EXPIRED,
            e::MOTOR_OVER_TEMP,
        ];
        let bits = BITS[self.rng.random_range(0..BITS.len())];
        self.rig.sim_mut().faults().raise_axis_error(leg, bits);
        self.operate(hold_s)?;
        Ok(())
    }

    /// `leg`'s winding heated to a random temperature between the critical level and T_max.
    fn over_temperature(&mut self, leg: usize, hold_s: f64) -> Check {
        let now = self.rig.sim().axis(leg).winding_temp_c();
        let target = self
            .rng
            .random_range(self.t_crit_c + 0.5..self.cfg.motor.max_temp_c - 1.0);
        self.rig
            .sim_mut()
            .faults()
            .heat_motor(leg, (target - now).max(0.0));
        self.operate(hold_s)?;
        Ok(())
    }

    /// The fault-hold trial: `leg` trips its drive, then another (held) leg's winding reaches the
    /// critical level; the body must be lowered.
    fn hot_fault_hold(&mut self, leg: usize, hold_s: f64) -> Check {
        // The fault-hold trial: a leg trips its drive (the others hold the body up),
        // then a held leg's winding reaches the critical level. No operator commands
        // until the sit is over (in fault they would only be the disarm that ends it).
        let bits = codec::axis_error::VELOCITY_LIMIT_VIOLATION;
        self.rig.sim_mut().faults().raise_axis_error(leg, bits);
        let held_s = self.rng.random_range(0.2..1.0);
        self.steps(held_s)?;
        let other = (leg + self.rng.random_range(1..LEG_COUNT)) % LEG_COUNT;
        let now = self.rig.sim().axis(other).winding_temp_c();
        let target = self
            .rng
            .random_range(self.t_crit_c + 0.5..self.cfg.motor.max_temp_c - 1.0);
        self.rig
            .sim_mut()
            .faults()
            .heat_motor(other, (target - now).max(0.0));
        self.steps(self.cfg.sit.duration_s + 2.0)?;
        self.check_sat_in_fault()?;
        self.operate(hold_s)?;
        Ok(())
    }

    /// All six drives silent at once (the lockstep stand-in for a lost socketcand link).
    fn link_loss(&mut self, hold_s: f64) -> Check {
        // Shorter than the drive timeout (the legs are held) or longer (a fault).
        let d = self.rng.random_range(0.02..1.5);
        for k in 0..LEG_COUNT {
            self.rig.sim_mut().faults().set_offline(k, true);
        }
        self.operate(d)?;
        for k in 0..LEG_COUNT {
            self.rig.sim_mut().faults().set_offline(k, false);
        }
        self.operate(hold_s)?;
        Ok(())
    }

    /// The ground station falls silent (with the masking peer heartbeating for `MaskingPeer`):
    /// the failsafe fires within `mavlink.gcs_timeout_s`, and clears once heartbeats resume.
    fn gcs_loss(&mut self, kind: FaultKind) -> Check {
        self.masker_beating = kind == FaultKind::MaskingPeer;
        self.next_masker_beat_s = self.rig.time_s();
        self.gcs_beating = false;
        let timeout = self.cfg.mavlink.gcs_timeout_s;
        let extra_s = self.rng.random_range(0.5..3.0);
        self.steps(timeout + extra_s)?;
        if !self.detected {
            return Err(self.violation(format!(
                "the GCS failsafe did not fire within {timeout} s of the last heartbeat"
            )));
        }
        if self.rig.snapshot().gcs.connected {
            return Err(self.violation("gcs.connected while only another node heartbeats"));
        }
        self.gcs_beating = true;
        self.next_gcs_beat_s = self.rig.time_s();
        self.steps(1.2)?;
        self.masker_beating = false;
        if self.rig.snapshot().gcs.failsafe_active {
            return Err(self.violation("the GCS failsafe stayed on after heartbeats resumed"));
        }
        Ok(())
    }

    /// Several legs blocked where they are while random commands go on.
    fn wedged(&mut self, hold_s: f64) -> Check {
        // Three to six legs blocked where they are, for up to 12 s of random commands:
        // the current guard must let each go, and no winding may pass T_max.
        let n = self.rng.random_range(3..=LEG_COUNT);
        let first = self.rng.random_range(0..LEG_COUNT);
        let blocked: Vec<usize> = (0..n).map(|i| (first + i) % LEG_COUNT).collect();
        for &k in &blocked {
            self.rig.sim_mut().set_jammed(k, true);
        }
        self.operate(hold_s * 2.0)?;
        for &k in &blocked {
            self.rig.sim_mut().set_jammed(k, false);
        }
        self.operate(hold_s)?;
        Ok(())
    }

    /// After the fault hold's lowering had time to finish: still in fault, and the healthy
    /// legs' targets at the sit pose (the copy of `sit.angle_rad` nearest each).
    pub(super) fn check_sat_in_fault(&mut self) -> Check {
        let s = self.rig.snapshot_arc();
        if s.state != SystemState::Fault || !s.armed {
            return Err(self.violation("the fault hold's lowering left the armed fault"));
        }
        let faulted = self.rig.controller().supervisor().faulted_legs();
        let sit = self.cfg.sit.angle_rad;
        // A limp leg (its winding at its thermal limit) carries no current and follows nothing.
        for k in (0..LEG_COUNT).filter(|&k| !faulted[k] && !s.legs[k].limp) {
            let target = s.legs[k].target_angle_rad;
            let pose = sit + TAU * ((target - sit) / TAU).round();
            if (target - pose).abs() > 1e-3 {
                return Err(self.violation(format!(
                    "leg {k} target {target:.4} rad did not reach the sit pose {pose:.4} rad within {:.1} s of the lowering",
                    self.cfg.sit.duration_s + 2.0
                )));
            }
        }
        Ok(())
    }
}
