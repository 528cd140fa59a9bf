//! Building the [`Snapshot`] the links publish, from one cycle's state: the supervisor's view,
//! the telemetry, the joint states and the hardware's counters. It allocates (leg names, the
//! hardware's state and error names, the fault and warning lists) once per cycle; the event log
//! and the parameter list are shared `Arc`s, new only when they changed.

use std::sync::Arc;

use super::Controller;
use crate::control::api::{
    BusStats, CanStats, ImuStatus, LegSnapshot, LoopStats, PowerSnapshot, ReactiveStatus, Snapshot,
    WalkingStatus,
};
use hexd_core::config::LEG_COUNT;
use hexd_drive::drive::hardware::Hardware;
use hexd_drive::drive::motor_bus::DriveCounters;

impl<H: Hardware> Controller<H> {
    /// This cycle's snapshot; `loop_stats` is filled in by the caller once the cycle is timed.
    pub(super) fn build_snapshot(
        &mut self,
        now_s: f64,
        status: &hexd_core::behavior::BehaviorStatus,
    ) -> Snapshot {
        let legs = self.leg_snapshots();
        let p = self.telemetry.totals();
        let c = self.hw.counters();
        let (walk_speed, walk_turn) = if self.behavior.kind().is_walk() {
            self.behavior.walk_state()
        } else {
            (0.0, 0.0)
        };
        Snapshot {
            time_s: now_s,
            state: self.sup.state(),
            behavior: self.sup.behavior(),
            armed: self.sup.armed(),
            armable: self.sup.armable(),
            paused: self.sup.paused(),
            paused_behavior: self.sup.paused_behavior(),
            faults: self.sup.faults().to_vec(),
            warnings: {
                let mut w = self.sup.warnings().to_vec();
                if self.imu_lost_warned {
                    w.push(format!(
                        "IMU lost ({}): walks slowed to {:.0} %",
                        self.cfg.imu.source,
                        self.cfg.imu.lost_speed * 100.0
                    ));
                }
                w
            },
            over_temp_warning: self.sup.over_temp_warning(),
            walk_speed,
            walk_turn,
            reactive: ReactiveStatus {
                converged: status.converged,
                converge_time_s: status.converge_time_s,
                reengagements: status.reengagements,
                backoffs: status.backoff.as_ref().map_or(0, |b| b.count),
            },
            walking: status
                .walk
                .as_ref()
                .map(|w| WalkingStatus {
                    stalls: w.stall.as_ref().map_or(0, |s| s.count),
                    last_stall: w.stall.as_ref().map(|s| s.reason.clone()),
                    yielding_legs: (0..LEG_COUNT).filter(|k| w.yielding[*k]).collect(),
                    heat_speed_factor: w.heat_speed_factor,
                    stall_clock_factor: w.stall_clock_factor,
                })
                .unwrap_or_default(),
            stall_releases: self.guard.stalls(),
            power: PowerSnapshot {
                copper_loss_w: p.copper_loss_w,
                copper_loss_w_avg: p.copper_loss_w_avg,
                electrical_w: p.electrical_w,
                bus_voltage_v: p.bus_voltage_v,
                bus_current_a: p.bus_current_a,
                energy_j: p.energy_j,
                copper_energy_j: p.copper_energy_j,
                charge_c: p.charge_c,
            },
            legs,
            attitude: self.attitude,
            imu: self.imu_status(now_s, status),
            gcs: self.sup.gcs_at(now_s),
            loop_stats: LoopStats::default(),
            can: self.can_stats(c),
            params: Arc::clone(&self.params),
            events: self.sup.events(),
        }
    }
    /// Each leg's part of the snapshot.
    fn leg_snapshots(&self) -> Vec<LegSnapshot> {
        let tel = self.telemetry.legs();
        (0..LEG_COUNT)
            .map(|k| {
                let bits = self.health.axis_errors[k];
                let t = &tel[k];
                LegSnapshot {
                    index: k,
                    name: self.cfg.legs[k].name.clone(),
                    angle_rad: self.obs.angle_rad[k],
                    target_angle_rad: self.targets.angle_rad[k],
                    velocity_rad_s: self.obs.velocity_rad_s[k],
                    torque_nm: t.torque_nm,
                    current_a: t.current_a,
                    copper_loss_w: t.copper_loss_w,
                    copper_energy_j: t.copper_energy_j,
                    winding_temp_c: t.winding_temp_c,
                    temp_source: t.temp_source.name().to_string(),
                    current_limit_a: self.sent_current_limit_a[k],
                    limp: self.guard.limp()[k],
                    online: self.health.online[k],
                    bus: self.hw.link_of_leg(k).to_string(),
                    axis_state: self.hw.state_name(k).to_string(),
                    axis_errors: if bits == 0 {
                        Vec::new()
                    } else {
                        H::error_names(bits)
                    },
                }
            })
            .collect()
    }

    /// The attitude source's part of the snapshot.
    fn imu_status(&self, now_s: f64, status: &hexd_core::behavior::BehaviorStatus) -> ImuStatus {
        let shown = self.imu.shown();
        ImuStatus {
            source: self.cfg.imu.source.clone(),
            freshness: self.imu.freshness(),
            age_s: self.imu.age_s(now_s),
            roll_rate_rad_s: shown.map_or(0.0, |s| s.roll_rate_rad_s),
            pitch_rate_rad_s: shown.map_or(0.0, |s| s.pitch_rate_rad_s),
            tilt_rad: shown.map(|s| s.tilt_rad()),
            tilt_clock_factor: status.walk.as_ref().map_or(1.0, |w| w.tilt_clock_factor),
        }
    }

    /// The CAN counters' part of the snapshot: per bus, and the hardware's totals `c`.
    fn can_stats(&self, c: DriveCounters) -> CanStats {
        CanStats {
            buses: self
                .hw
                .link_counters()
                .into_iter()
                .map(|b| BusStats {
                    bus: b.bus,
                    legs: b.legs,
                    interface: b.counters.interface,
                    connected: b.counters.connected,
                    bus_load: b.counters.bus_load,
                    frames_sent: b.counters.frames_sent,
                    frames_received: b.counters.frames_received,
                    timeouts: b.counters.timeouts,
                    send_errors: b.counters.send_errors,
                    last_error: b.counters.last_error,
                })
                .collect(),
            interface: c.interface,
            frames_sent: c.frames_sent,
            frames_received: c.frames_received,
            malformed: c.malformed,
            unknown_ids: c.unknown_ids,
            timeouts: c.timeouts,
            send_errors: c.send_errors,
            bus_load: c.bus_load,
            connected: c.connected,
            error_frames: c.error_frames,
            last_error: c.last_error,
        }
    }
}
