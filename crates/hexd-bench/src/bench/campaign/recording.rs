//! The recording faults: a warm-up recording, and a recording that fails on a write error
//! (full disk, file-size limit) while the robot goes on.

use std::time::{Duration, Instant};

use hexd_control::control::api::Severity;

use super::{Campaign, Check, MAX_REACTION_CYCLES, release_freed_memory};

impl Campaign {
    /// One short recording before the warm-up ends: its writer thread's allocator arena, the
    /// compressor and the buffers exist from then on (later recordings reuse them), so the RSS
    /// invariant measures leaks, not the first recording's working set.
    pub(super) fn warm_up_recording(&mut self) -> Check {
        let path =
            std::env::temp_dir().join(format!("hexd-campaign-{}-warm-up.mcap", std::process::id()));
        let _ = std::fs::remove_file(&path);
        if let Err(e) = self.recorder.start_path(&path) {
            return Err(self.violation(format!("cannot start the recording: {e}")));
        }
        self.steps(0.5)?;
        let _ = self.recorder.stop();
        let _ = std::fs::remove_file(&path);
        release_freed_memory();
        Ok(())
    }

    /// A recording fails on a write error (`os_error`, as a full disk or the file-size limit
    /// makes it; injected on the writer): the robot goes on exactly as it was (state, arming,
    /// behavior), a warning event says so within two cycles of the writer stopping, and the
    /// episode's random operation goes on. The writer is a thread of its own: the campaign waits
    /// for it (wall clock, bounded) without stepping, so runs stay deterministic.
    pub(super) fn recording_write_error(&mut self, os_error: i32, hold_s: f64) -> Check {
        let path = std::env::temp_dir().join(format!(
            "hexd-campaign-{}-{}.mcap",
            std::process::id(),
            self.rig.cycles()
        ));
        let _ = std::fs::remove_file(&path);
        if let Err(e) = self.recorder.start_path(&path) {
            return Err(self.violation(format!("cannot start the recording: {e}")));
        }
        self.steps(0.2)?;
        let before = self.rig.snapshot_arc();
        let newest = before.events.last().map_or(0, |e| e.id);
        self.recorder.inject_write_error(os_error);
        // One cycle hands the writer a record, which fails; then wait for the writer to stop.
        self.step()?;
        let t0 = Instant::now();
        while self.recorder.status().recording {
            if t0.elapsed() > Duration::from_secs(10) {
                let _ = std::fs::remove_file(&path);
                return Err(self.violation("the recording writer did not stop on a write error"));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let mut warned = false;
        for _ in 0..MAX_REACTION_CYCLES {
            self.step()?;
            let s = self.rig.snapshot_arc();
            warned |= s.events.iter().any(|e| {
                e.id > newest
                    && e.severity == Severity::Warning
                    && e.text.starts_with("recording stopped")
            });
            if warned {
                break;
            }
        }
        let after = self.rig.snapshot_arc();
        let _ = self.recorder.stop();
        let _ = std::fs::remove_file(&path);
        release_freed_memory();
        if !warned {
            return Err(self.violation(format!(
                "no warning event within {MAX_REACTION_CYCLES} cycles of the recording's write error"
            )));
        }
        if (after.state, after.armed, after.behavior)
            != (before.state, before.armed, before.behavior)
        {
            return Err(self.violation(format!(
                "the recording's write error changed the robot: {:?}/{}/{:?} → {:?}/{}/{:?}",
                before.state,
                before.armed,
                before.behavior,
                after.state,
                after.armed,
                after.behavior
            )));
        }
        self.operate(hold_s)
    }
}
