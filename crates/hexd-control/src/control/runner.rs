//! The real-time runner: the [`Controller`] on its own std thread at `control.rate_hz`.
//!
//! Deadline-scheduled: cycle k starts at `start + k·period` (absolute deadlines, so sleep
//! jitter never accumulates into drift). A cycle that finishes after the next cycle's deadline
//! (it started late, computed too long, or both) counts as an overrun; when the loop falls a
//! whole period behind it skips the missed slots instead of running a burst of cycles back to
//! back (a burst would send stale-timed targets in quick succession).
//!
//! Commands come in on a bounded tokio mpsc (read with `try_recv`: the loop never awaits);
//! snapshots leave on a tokio `watch`. Stopping is graceful: the controller sits an armed robot
//! down over `sit.duration_s`, then every axis goes idle, then the thread ends.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, watch};

use super::api::{CommandRequest, Snapshot};
use super::clock::Clock;
use super::controller::{ControlError, Controller};

/// Longest a graceful shutdown may take beyond `sit.duration_s` before the axes are idled
/// regardless, s.
pub const SHUTDOWN_MARGIN_S: f64 = 2.0;

/// The control thread.
pub struct Runner {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Runner {
    /// Start the loop thread.
    pub fn spawn(
        controller: Controller,
        commands: mpsc::Receiver<CommandRequest>,
        snapshots: watch::Sender<Arc<Snapshot>>,
        clock: Box<dyn Clock>,
    ) -> Result<Runner, ControlError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let priority = controller.config().control.realtime_priority;
        let thread = std::thread::Builder::new()
            .name("hexd-control".into())
            .spawn(move || {
                if priority > 0 {
                    set_realtime_priority(priority);
                }
                run(controller, commands, snapshots, clock, &flag)
            })
            .map_err(|e| ControlError::Thread(e.to_string()))?;
        Ok(Runner {
            stop,
            thread: Some(thread),
        })
    }

    /// Ask the loop to shut down gracefully (returns at once).
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// True while the loop thread runs.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stop gracefully and wait up to `timeout` for the thread; false if it did not finish.
    pub fn stop(&mut self, timeout: Duration) -> bool {
        self.request_stop();
        let Some(t) = self.thread.take() else {
            return true;
        };
        let deadline = Instant::now() + timeout;
        while !t.is_finished() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
        if t.is_finished() {
            let _ = t.join();
            true
        } else {
            // Leave it detached: it still idles the axes when it gets there.
            tracing::error!("control thread did not stop within {timeout:?}");
            false
        }
    }
}

impl Drop for Runner {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(10));
    }
}

/// Put the calling thread on SCHED_FIFO at `priority`; a refusal (no CAP_SYS_NICE, no `rtprio`
/// limit) is a warning, not an error: the loop still runs, only with less protection from
/// other processes.
#[cfg(target_os = "linux")]
fn set_realtime_priority(priority: u8) {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param for the call.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        tracing::info!(priority, "control thread on SCHED_FIFO");
    } else {
        tracing::warn!(
            priority,
            error = %std::io::Error::last_os_error(),
            "control.realtime_priority: cannot switch the control thread to SCHED_FIFO; running on the normal scheduler"
        );
    }
}

#[cfg(not(target_os = "linux"))]
fn set_realtime_priority(priority: u8) {
    tracing::warn!(
        priority,
        "control.realtime_priority is only supported on Linux"
    );
}

fn run(
    mut controller: Controller,
    mut commands: mpsc::Receiver<CommandRequest>,
    snapshots: watch::Sender<Arc<Snapshot>>,
    clock: Box<dyn Clock>,
    stop: &AtomicBool,
) {
    let period = controller.period_s();
    let start = clock.now_s();
    let mut k: u64 = 0;
    let mut shutdown_started: Option<f64> = None;
    loop {
        let deadline = start + k as f64 * period;
        let mut now = clock.now_s();
        if now < deadline {
            clock.sleep_until(deadline);
            now = clock.now_s();
        }
        if now - deadline >= period {
            // Slots were missed (a stall before this cycle): one overrun, and skip them,
            // resuming on the grid at the current slot.
            controller.note_overrun();
            k = ((now - start) / period).floor() as u64;
        }
        let slot_deadline = start + k as f64 * period;

        if stop.load(Ordering::SeqCst) && shutdown_started.is_none() {
            shutdown_started = Some(now);
            controller.request_shutdown(now);
        }

        // A bug in a behavior must not leave the motors holding its last targets: idle them.
        let cycle = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            controller.cycle(now, &mut || commands.try_recv().ok())
        }));
        let snap = match cycle {
            Ok(snap) => snap,
            Err(_) => {
                tracing::error!("control cycle panicked: idling every axis and stopping the loop");
                controller.emergency_idle();
                break;
            }
        };
        // Overrun: this cycle finished after the next cycle's deadline.
        if clock.now_s() > slot_deadline + period {
            controller.note_overrun();
        }
        snapshots.send_replace(snap);

        if controller.shutdown_done() {
            break;
        }
        if let Some(t0) = shutdown_started {
            let limit = controller.config().sit.duration_s + SHUTDOWN_MARGIN_S;
            if now - t0 > limit {
                tracing::error!("graceful shutdown took longer than {limit:.1} s: idling the axes");
                controller.force_idle(now);
                snapshots.send_replace(controller.snapshot());
                break;
            }
        }
        k += 1;
    }
    // Answer whatever is still queued so no requester waits for its timeout.
    commands.close();
    while let Ok(req) = commands.try_recv() {
        if let Some(reply) = req.reply {
            let _ = reply.send(Err(super::api::Refusal {
                kind: super::api::RefusalKind::Unavailable,
                reason: "hexd is shutting down".into(),
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A test's config, validated as every constructor requires.
    fn valid(cfg: &Config) -> ValidConfig {
        ValidConfig::new(cfg.clone()).expect("valid test config")
    }
    use crate::control::api::{Command, CommandSource, RefusalKind, SystemState};
    use crate::control::clock::SteppedClock;
    use hexd_core::config::{CanInterface, Config, ValidConfig};
    use hexd_drive::drive;
    use hexd_drive::drive::loopback::LoopbackBus;
    use hexd_drive::drive::motor_bus::MotorBus;
    use tokio::sync::oneshot;

    fn wait(timeout: Duration, mut pred: impl FnMut() -> bool) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if pred() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        false
    }

    /// Drives that never answer, a clock that jumps to each deadline: the schedule itself.
    #[test]
    fn deadlines_do_not_drift_late_cycles_count_and_stop_is_clean() {
        let cfg = Config::default();
        let bus = LoopbackBus::new();
        let t = drive::open(&CanInterface::Sim, &cfg.can, Some(&bus)).unwrap();
        let ctl = Controller::new(&valid(&cfg), MotorBus::new(&valid(&cfg), t).unwrap()).unwrap();
        let (tx, rx) = mpsc::channel(8);
        let (stx, srx) = watch::channel(Arc::new(Snapshot::initial(&cfg)));
        let clock = SteppedClock::new();
        let mut runner = Runner::spawn(ctl, rx, stx, Box::new(clock.clone())).unwrap();
        assert!(wait(Duration::from_secs(20), || srx.borrow().time_s >= 4.0));
        let s = srx.borrow().clone();
        let period = 1.0 / cfg.control.rate_hz;
        // Cycle n ran at exactly start + n·period.
        let n = (s.time_s / period).round();
        assert!((s.time_s - n * period).abs() < 1e-9, "{}", s.time_s);
        assert_eq!(s.loop_stats.cycles, n as u64 + 1);
        assert_eq!(s.loop_stats.overruns, 0);
        // No drive answered: standby after the start-up timeout, legs named.
        assert_eq!(s.state, SystemState::Standby);
        assert!(
            s.warnings.iter().any(|w| w.contains("offline")),
            "{:?}",
            s.warnings
        );

        // A command is answered by the loop thread.
        let (reply, mut answer) = oneshot::channel();
        tx.try_send(CommandRequest {
            command: Command::Arm(true),
            source: CommandSource::Http,
            reply: Some(reply),
        })
        .unwrap();
        assert!(wait(Duration::from_secs(5), || !answer.is_empty()));
        let e = answer.try_recv().unwrap().unwrap_err();
        assert_eq!(e.kind, RefusalKind::Denied);
        assert!(e.reason.contains("offline"), "{}", e.reason);

        // A stall: the loop is late, counts it, and skips the missed slots instead of bursting.
        let (before, t_before) = {
            let b = srx.borrow();
            (b.loop_stats.cycles, b.time_s)
        };
        let late = wait(Duration::from_secs(5), || {
            clock.advance(1.0);
            std::thread::sleep(Duration::from_millis(2));
            srx.borrow().loop_stats.overruns > 0
        });
        assert!(late);
        let s = srx.borrow().clone();
        let cycles_run = s.loop_stats.cycles - before;
        let slots = (s.time_s - t_before) / period;
        assert!(
            (cycles_run as f64) < slots,
            "skipped slots: {cycles_run} cycles for {slots} slots"
        );

        assert!(runner.stop(Duration::from_secs(10)));
        assert!(!runner.is_running());
        // The queue is closed once the loop has stopped.
        let (reply, _rx) = oneshot::channel();
        assert!(
            tx.try_send(CommandRequest {
                command: Command::Arm(false),
                source: CommandSource::Http,
                reply: Some(reply),
            })
            .is_err()
        );
    }
}
