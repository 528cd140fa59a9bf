//! Bringing the drives up: the start-up (every joint heard, or the timeout) with its set-up
//! retries, the configuration of an axis that (re)joins its link, and a failed drive set-up's
//! warning.

use super::{Controller, SETUP_RETRY_S, STARTUP_TIMEOUT_S};
use crate::control::api::{Severity, SystemState};
use hexd_core::behavior::compliance::DriveGains;
use hexd_core::config::LEG_COUNT;
use hexd_drive::drive::DriveError;
use hexd_drive::drive::hardware::Hardware;

impl<H: Hardware> Controller<H> {
    /// An axis heard for the first time, or again after an outage longer than the drive
    /// timeout, gets its configuration at once: a rebooted ODrive without saved settings runs
    /// on firmware defaults (vel_limit 2 turn/s, 10 A), too weak and slow to stand, and an
    /// operator re-arming after the offline fault must get the configured drive back. Said as an
    /// event unless it is part of the start-up (which also retries the set-up).
    pub(super) fn reconfigure_returned(&mut self, now_s: f64) {
        let starting = self.sup.state() == SystemState::Starting;
        for (leg, rejoined) in self.hw.configure_rejoined().into_iter().enumerate() {
            let Some(rejoined) = rejoined else { continue };
            // Either way the axis holds the `[drive]` gains and current limit again (the
            // set-up sent them): the guard's limit goes out anew on the next cycle.
            self.sent_gains[leg] = DriveGains::of_drive(&self.cfg);
            self.sent_current_limit_a[leg] = self.cfg.drive.current_limit_a;
            let name = &self.cfg.legs[leg].name;
            match (rejoined.after_outage, starting) {
                (true, _) => self.sup.note(
                    now_s,
                    Severity::Warning,
                    format!(
                        "leg {leg} ({name}) back on the bus after an outage: drive configuration sent again"
                    ),
                ),
                (false, false) => self.sup.note(
                    now_s,
                    Severity::Info,
                    format!("leg {leg} ({name}) first heard after start-up: drive configured"),
                ),
                _ => {}
            }
            self.drive_result(now_s, "set-up", rejoined.result);
        }
    }

    pub(super) fn startup(&mut self, now_s: f64) {
        if self.sup.state() != SystemState::Starting {
            return;
        }
        let started = self.start_time_s.unwrap_or(now_s);
        let all = self.health.online.iter().all(|&o| o);
        if all || now_s - started >= STARTUP_TIMEOUT_S {
            if !all {
                let missing: Vec<String> = (0..LEG_COUNT)
                    .filter(|&k| !self.health.online[k])
                    .map(|k| format!("leg {k} ({})", self.cfg.legs[k].name))
                    .collect();
                self.sup.note(
                    now_s,
                    Severity::Critical,
                    format!(
                        "start-up: no feedback from {} after {STARTUP_TIMEOUT_S} s",
                        missing.join(", ")
                    ),
                );
            }
            self.sup.drives_ready(now_s);
        } else if now_s - self.last_setup_s >= SETUP_RETRY_S {
            self.last_setup_s = now_s;
            self.setup_ok = self.hw.setup().is_ok();
        }
    }

    pub(super) fn drive_result(&mut self, now_s: f64, what: &str, r: Result<(), DriveError>) {
        match r {
            Ok(()) => self.drive_error_latched = false,
            Err(e) => {
                if !self.drive_error_latched {
                    self.sup.note(
                        now_s,
                        Severity::Warning,
                        format!("drive {what} failed: {e}"),
                    );
                }
                self.drive_error_latched = true;
            }
        }
    }
}
