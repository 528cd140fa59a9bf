//! Reading the hardware and the attitude source into the cycle's observation, health and
//! telemetry (step 1 of the cycle), and saying when a CAN link or the IMU changes.

use super::{Controller, STARTUP_TIMEOUT_S};
use crate::control::api::{Attitude, Severity};
use hexd_core::config::LEG_COUNT;
use hexd_core::model::attitude::ImuFreshness;
use hexd_core::telemetry::LegInput;
use hexd_drive::drive::hardware::Hardware;
use hexd_drive::drive::motor_bus::Freshness;

impl<H: Hardware> Controller<H> {
    /// Read the hardware: the observation the behaviors see, the health the supervisor judges
    /// and the telemetry's inputs, all from one set of joint states.
    pub(super) fn observe(&mut self, now_s: f64, dt: f64) {
        self.observe_imu(now_s);
        let states = self.hw.read(now_s);
        let mut inputs = [LegInput::default(); LEG_COUNT];
        for (k, (input, j)) in inputs.iter_mut().zip(states.iter()).enumerate() {
            // No reading yet: the legs are taken to be where they were (at first, sitting).
            if let Some(a) = j.angle_rad {
                self.obs.angle_rad[k] = a;
                self.obs.velocity_rad_s[k] = j.velocity_rad_s;
            }
            self.obs.torque_nm[k] = j.torque_nm.unwrap_or(0.0);
            let online = j.freshness.online();
            let fresh = j.freshness == Freshness::Fresh;
            self.freshness[k] = j.freshness;
            self.obs.online[k] = fresh && j.armed && j.error_bits == 0;
            self.health.online[k] = online;
            self.health.stale[k] = !fresh;
            self.health.link_down[k] = j.link_down;
            self.health.axis_errors[k] = j.error_bits;
            self.health.closed_loop[k] = j.armed;
            self.current_a[k] = j.current_a.unwrap_or(0.0);
            *input = LegInput {
                iq_a: j.current_a.unwrap_or(0.0),
                motor_temp_c: j.motor_temp_c,
                bus_voltage_v: j.bus_voltage_v,
                bus_current_a: j.bus_current_a,
                online,
            };
        }
        self.obs.time_s = now_s;
        self.telemetry.update(&inputs, dt);
        for (t, leg) in self
            .health
            .winding_temp_c
            .iter_mut()
            .zip(self.telemetry.legs())
        {
            *t = leg.winding_temp_c;
        }
        self.obs.winding_temp_c = self.health.winding_temp_c;
        // The drives' mean bus reading (telemetry's), or the nominal bus before the first one.
        let bus_v = self.telemetry.totals().bus_voltage_v;
        let bus_v = if bus_v.is_finite() && bus_v > 0.0 {
            bus_v
        } else {
            self.cfg.motor.bus_voltage_v
        };
        self.stall_current_a = hexd_core::model::motor::stall_current_a(&self.cfg.motor, bus_v);
        for k in 0..LEG_COUNT {
            self.obs.current_limit_a[k] = self.sent_current_limit_a[k].min(self.stall_current_a);
        }
    }

    /// Read the attitude source, judge its freshness and say when it changes: a configured IMU
    /// that goes quiet (or never answers within [`STARTUP_TIMEOUT_S`]) is a warning on both
    /// links, and the walks slow to `imu.lost_speed` while it lasts.
    fn observe_imu(&mut self, now_s: f64) {
        if let Some(src) = &mut self.attitude_source
            && let Some((at_s, sample)) = src.read(now_s)
        {
            self.imu.sample(at_s.min(now_s), sample);
        }
        let (stale_s, lost_s) = (self.cfg.imu.stale_s, self.cfg.imu.lost_s);
        let changed = self.imu.judge(now_s, stale_s, lost_s);
        self.obs.body = self.imu.fresh();
        self.attitude = self.imu.shown().map(|s| Attitude {
            roll_rad: s.roll_rad,
            pitch_rad: s.pitch_rad,
            yaw_rad: s.yaw_rad,
        });
        if !self.imu_configured {
            return;
        }
        let lost = self.imu.freshness() == ImuFreshness::Lost;
        let started = self
            .start_time_s
            .is_some_and(|t| now_s - t >= STARTUP_TIMEOUT_S);
        if lost && !self.imu_lost_warned && (self.imu.heard() || started) {
            self.imu_lost_warned = true;
            let why = match self.imu.age_s(now_s) {
                Some(a) => format!("no attitude for {a:.2} s"),
                None => "no attitude heard since start".into(),
            };
            self.sup.note(
                now_s,
                Severity::Warning,
                format!(
                    "IMU lost ({}): {why}; walks slowed to {:.0} % and the tilt guard is off                      (upside down from the legs' load)",
                    self.cfg.imu.source,
                    self.cfg.imu.lost_speed * 100.0
                ),
            );
        } else if changed == Some(ImuFreshness::Fresh) && self.imu_lost_warned {
            self.imu_lost_warned = false;
            self.sup.note(
                now_s,
                Severity::Info,
                format!("IMU fresh again ({})", self.cfg.imu.source),
            );
        }
    }

    /// The most a walk may be commanded now: `imu.lost_speed` while a configured IMU is lost.
    pub(super) fn imu_speed_cap(&self) -> f64 {
        if self.imu_configured && self.imu.freshness() == ImuFreshness::Lost {
            self.cfg.imu.lost_speed
        } else {
            1.0
        }
    }

    /// Say when a bus's CAN link stops carrying frames (socketcand connection lost, SocketCAN
    /// bus-off) and when it carries them again, naming the bus and its legs. Those legs are then
    /// stale at once (held) and time out like silent drives, and the supervisor faults for them
    /// as for any axis gone; the other buses' legs carry on. This event says why.
    pub(super) fn watch_link(&mut self, now_s: f64) {
        for i in 0..self.can_link_up.len() {
            // Every cycle only the flag (no allocation on the loop's path); the details on a
            // change.
            if self.hw.link_connected(i) == self.can_link_up[i] {
                continue;
            }
            let Some(info) = self.hw.link_info(i) else {
                continue;
            };
            let link = info.status;
            if link.connected == self.can_link_up[i] {
                continue; // flipped back between the two reads
            }
            self.can_link_up[i] = link.connected;
            let (bus, iface, legs) = (info.name, info.interface, info.legs);
            let legs = legs
                .iter()
                .map(|&k| format!("{k} {}", self.cfg.legs[k].name))
                .collect::<Vec<_>>()
                .join(", ");
            if link.connected {
                self.sup.note(
                    now_s,
                    Severity::Info,
                    format!("CAN link {iface} (bus {bus}: legs {legs}) up again"),
                );
            } else {
                let why = link.last_error.unwrap_or_else(|| "no reason given".into());
                self.sup.note(
                    now_s,
                    Severity::Critical,
                    format!("CAN link {iface} (bus {bus}: legs {legs}) down: {why}"),
                );
            }
        }
    }
}
