//! `hexd bench loop`: control-loop compute time per cycle and CAN bus load, in lockstep.
//!
//! The controller measures its own compute time each cycle (poll → supervisor → behavior →
//! safety → send → telemetry → snapshot; everything but the simulator), so these are the
//! numbers the real-time loop would see on this machine, minus scheduler noise. Three phases,
//! each measured after a settling period: open-loop standing, reactive standing and walking.
//! Lockstep overruns are cycles whose compute exceeded the control period (target: 0).
//!
//! The bus load is the drive layer's worst-case budget of the configured traffic and the frame
//! rate actually counted on the simulated bus while walking, for every bus (`legs[k].bus`).
//!
//! The three phases run twice: without a recording, then with every cycle, command, event and
//! CAN frame recorded to MCAP exactly as `serve` records (drop rather than wait, writer on its
//! own thread), so the table shows what recording costs the loop. Both runs are held to real
//! time (one cycle per period of wall-clock time, see [`Pacer`]), as `serve` runs.

use std::path::Path;

use serde::Serialize;

use hexd_control::control::api::{Command, SystemState};
use hexd_control::control::controller::percentile;
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::Config;
use hexd_drive::drive::CanFrame;
use hexd_drive::drive::budget;
use hexd_record::record::Recorder;
use hexd_rig::rig::{LockstepRig, RigError};
use std::sync::Arc;

/// Seconds measured per phase (after its settling time).
pub const PHASE_S: f64 = 5.0;

/// Timing of one phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopPhase {
    pub phase: String,
    pub cycles: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
    /// Median of one whole lockstep step (simulator + controller), µs — for scale only.
    pub lockstep_step_p50_us: f64,
}

/// One bus's load.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BusLoad {
    pub bus: String,
    pub axes: usize,
    /// Worst-case load of the configured traffic, fraction of the bitrate.
    pub worst_case_load: f64,
    pub worst_case_bits_per_s: f64,
    /// Frames per second counted on this simulated bus while walking (both directions).
    pub measured_frames_per_s: f64,
    /// The same as a worst-case load (every frame at its maximum stuffed length).
    pub measured_load: f64,
}

/// The `bench loop` result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopBench {
    pub rate_hz: f64,
    pub period_us: f64,
    pub phases: Vec<LoopPhase>,
    /// Cycles over all phases.
    pub cycles: u64,
    /// Cycles whose compute exceeded the period (lockstep; must be 0).
    pub overruns: u64,
    /// Each bus.
    pub buses: Vec<BusLoad>,
    /// Worst-case CAN bus load of the configured traffic on the most loaded bus, fraction of
    /// the bitrate.
    pub can_bus_load: f64,
    pub can_bits_per_s: f64,
    pub can_bitrate: u32,
    /// Frames per second counted on the most loaded simulated bus while walking (both
    /// directions).
    pub measured_frames_per_s: f64,
    /// The same as a worst-case bus load (every frame at its maximum stuffed length).
    pub measured_bus_load: f64,
    /// Highest control rate whose worst-case load stays within the drive layer's limit, Hz.
    pub max_control_rate_hz: f64,
    /// That limit, fraction of the bitrate.
    pub can_load_limit: f64,
    /// p99 target, µs.
    pub target_p99_us: f64,
    pub p99_target_met: bool,
    /// The same phases again with a recording running.
    pub recording: Option<RecordingRun>,
}

/// The loop's timing while recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingRun {
    pub phases: Vec<LoopPhase>,
    pub cycles: u64,
    pub overruns: u64,
    pub file: String,
    /// Kept (`--record`) or deleted after the run.
    pub kept: bool,
    pub messages: u64,
    pub bytes: u64,
    /// Records dropped because the writer was behind.
    pub dropped: u64,
    pub p99_target_met: bool,
}

fn must(rig: &mut LockstepRig, what: &str, cmd: Command) -> Result<(), RigError> {
    rig.command(cmd)
        .map_err(|r| RigError::Config(format!("bench loop: {what} refused: {}", r.reason)))
}

/// Holds the lockstep run to real time (one cycle per control period of wall-clock time), so
/// that a recording's writer thread has the load it has under `serve` (200 cycles a second)
/// and not the lockstep's ~20 times that, which on a small machine would only measure two
/// threads fighting for a core.
struct Pacer {
    start: std::time::Instant,
    k: u32,
    dt: std::time::Duration,
}

impl Pacer {
    fn new(dt_s: f64) -> Pacer {
        Pacer {
            start: std::time::Instant::now(),
            k: 0,
            dt: std::time::Duration::from_secs_f64(dt_s),
        }
    }

    fn wait(&mut self) {
        self.k += 1;
        let due = self.start + self.dt * self.k;
        let now = std::time::Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

fn run_paced(rig: &mut LockstepRig, pacer: &mut Pacer, seconds: f64) {
    let n = ((seconds / rig.dt_s()).round() as u64).max(1);
    for _ in 0..n {
        pacer.wait();
        rig.step();
    }
}

fn measure(rig: &mut LockstepRig, pacer: &mut Pacer, phase: &str, seconds: f64) -> LoopPhase {
    let n = (seconds / rig.dt_s()).round() as usize;
    let mut us = Vec::with_capacity(n);
    let mut step_us = Vec::with_capacity(n);
    for _ in 0..n {
        pacer.wait();
        let t0 = std::time::Instant::now();
        let s = rig.step();
        step_us.push(t0.elapsed().as_secs_f64() * 1e6);
        us.push(s.loop_stats.cycle_time_us);
    }
    let mean = us.iter().sum::<f64>() / us.len().max(1) as f64;
    let max = us.iter().copied().fold(0.0, f64::max);
    LoopPhase {
        phase: phase.into(),
        cycles: n,
        p50_us: percentile(&mut us, 0.5),
        p99_us: percentile(&mut us, 0.99),
        max_us: max,
        mean_us: mean,
        lockstep_step_p50_us: percentile(&mut step_us, 0.5),
    }
}

/// Run the benchmark on `cfg` (terrain as configured), then again recording to `record` (or a
/// temporary file, deleted afterwards).
pub fn run(cfg: &Config, record: Option<&Path>) -> Result<LoopBench, RigError> {
    let mut bench = run_once(cfg, None)?;
    let (path, kept) = match record {
        Some(p) => (p.to_path_buf(), true),
        None => (
            std::env::temp_dir().join(format!("hexd-bench-loop-{}.mcap", std::process::id())),
            false,
        ),
    };
    if !kept {
        let _ = std::fs::remove_file(&path);
    }
    let rec = Recorder::new(
        &cfg.record,
        hexd_record::record::unix_now_ns(),
        hexd_record::record::Overflow::Drop,
    );
    rec.start_path(&path)
        .map_err(|e| RigError::Config(format!("bench loop --record: {e}")))?;
    let on = run_once(cfg, Some(&rec));
    let status = rec.stop();
    if !kept {
        let _ = std::fs::remove_file(&path);
    }
    let on = on?;
    let status = status.map_err(|e| RigError::Config(format!("bench loop recording: {e}")))?;
    let worst = on.phases.iter().map(|p| p.p99_us).fold(0.0, f64::max);
    bench.recording = Some(RecordingRun {
        phases: on.phases,
        cycles: on.cycles,
        overruns: on.overruns,
        file: path.display().to_string(),
        kept,
        messages: status.messages,
        bytes: status.bytes,
        dropped: status.dropped,
        p99_target_met: worst < on.target_p99_us,
    });
    Ok(bench)
}

fn run_once(cfg: &Config, recorder: Option<&Arc<Recorder>>) -> Result<LoopBench, RigError> {
    let mut rig = LockstepRig::standby_recorded(cfg, recorder)?;
    must(&mut rig, "arm", Command::Arm(true))?;
    must(&mut rig, "stand", Command::SetBehavior(BehaviorKind::Stand))?;
    let mut pacer = Pacer::new(rig.dt_s());
    run_paced(&mut rig, &mut pacer, cfg.stand.duration_s + 1.0);
    let overruns0 = rig.snapshot().loop_stats.overruns;
    let cycles0 = rig.cycles();
    let mut phases = vec![measure(&mut rig, &mut pacer, "standing", PHASE_S)];

    must(
        &mut rig,
        "reactive stand",
        Command::SetBehavior(BehaviorKind::ReactiveStand),
    )?;
    run_paced(&mut rig, &mut pacer, 1.0);
    phases.push(measure(&mut rig, &mut pacer, "reactive standing", PHASE_S));

    must(&mut rig, "walk", Command::SetBehavior(BehaviorKind::Walk))?;
    must(
        &mut rig,
        "walk speed",
        Command::Walk {
            speed: 1.0,
            turn: 0.0,
        },
    )?;
    run_paced(&mut rig, &mut pacer, 2.0 * cfg.walk.ramp_s + 1.0);
    let buses = rig.can_buses().clone();
    let frames0: Vec<u64> = buses.iter().map(|(_, b)| b.frames_sent()).collect();
    let t0 = rig.time_s();
    phases.push(measure(&mut rig, &mut pacer, "walking", PHASE_S));
    let elapsed = rig.time_s() - t0;
    let frame_bits = CanFrame::worst_case_bits(8) as f64;
    let budgets = budget::bus_budgets(cfg);
    let per_bus: Vec<BusLoad> = buses
        .iter()
        .zip(&frames0)
        .map(|((name, bus), f0)| {
            let fps = (bus.frames_sent() - f0) as f64 / elapsed;
            let b = budgets.iter().find(|b| b.bus == name);
            BusLoad {
                bus: name.to_string(),
                axes: b.map_or(0, |b| b.axes),
                worst_case_load: b.map_or(0.0, |b| b.load),
                worst_case_bits_per_s: b.map_or(0.0, |b| b.bits_per_s),
                measured_frames_per_s: fps,
                measured_load: fps * frame_bits / cfg.can.bitrate as f64,
            }
        })
        .collect();

    let s = rig.snapshot();
    if s.state != SystemState::Active {
        return Err(RigError::Config(format!(
            "bench loop: robot left active during the run: {:?}",
            s.faults
        )));
    }
    let b = budget::bus_budget(cfg);
    let busiest = per_bus
        .iter()
        .find(|l| l.bus == b.bus)
        .map_or(0.0, |l| l.measured_frames_per_s);
    let target = 100.0;
    let worst_p99 = phases.iter().map(|p| p.p99_us).fold(0.0, f64::max);
    Ok(LoopBench {
        rate_hz: cfg.control.rate_hz,
        period_us: 1e6 / cfg.control.rate_hz,
        cycles: rig.cycles() - cycles0,
        overruns: s.loop_stats.overruns - overruns0,
        phases,
        buses: per_bus,
        can_bus_load: b.load,
        can_bits_per_s: b.bits_per_s,
        can_bitrate: b.bitrate,
        measured_frames_per_s: busiest,
        measured_bus_load: busiest * frame_bits / b.bitrate as f64,
        max_control_rate_hz: budget::max_control_rate_hz(cfg),
        can_load_limit: budget::LOAD_LIMIT,
        target_p99_us: target,
        p99_target_met: worst_p99 < target,
        recording: None,
    })
}

impl LoopBench {
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "### Control loop, {:.0} Hz (period {:.0} µs), lockstep\n\n\
             | phase | cycles | p50 µs | p99 µs | max µs | mean µs | lockstep step p50 µs |\n\
             |---|---:|---:|---:|---:|---:|---:|\n",
            self.rate_hz, self.period_us
        );
        for p in &self.phases {
            s += &format!(
                "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
                p.phase, p.cycles, p.p50_us, p.p99_us, p.max_us, p.mean_us, p.lockstep_step_p50_us
            );
        }
        s += &format!(
            "\nOverruns: {} of {} cycles. p99 target < {:.0} µs: {}.\n\n\
             CAN bus load per bus ({} bit/s each; worst case of the configured traffic, and \
             measured on the simulated bus while walking, every frame at its worst-case length):\n\n\
             | bus | axes | worst case % | worst case bit/s | measured frames/s | measured % |\n\
             |---|---:|---:|---:|---:|---:|\n",
            self.overruns,
            self.cycles,
            self.target_p99_us,
            if self.p99_target_met {
                "met"
            } else {
                "NOT met"
            },
            self.can_bitrate,
        );
        for b in &self.buses {
            s += &format!(
                "| {} | {} | {:.1} | {:.0} | {:.0} | {:.1} |\n",
                b.bus,
                b.axes,
                b.worst_case_load * 100.0,
                b.worst_case_bits_per_s,
                b.measured_frames_per_s,
                b.measured_load * 100.0
            );
        }
        s += &format!(
            "\nHighest control rate within {:.0} % load on every bus: {:.1} Hz.\n",
            self.can_load_limit * 100.0,
            self.max_control_rate_hz
        );
        if let Some(r) = &self.recording {
            s += &format!(
                "\n### The same, recording to MCAP ({}{})\n\n\
                 | phase | cycles | p50 µs | p99 µs | max µs | mean µs | p99 off µs |\n\
                 |---|---:|---:|---:|---:|---:|---:|\n",
                r.file,
                if r.kept { "" } else { ", deleted after" }
            );
            for (p, off) in r.phases.iter().zip(&self.phases) {
                s += &format!(
                    "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
                    p.phase, p.cycles, p.p50_us, p.p99_us, p.max_us, p.mean_us, off.p99_us
                );
            }
            s += &format!(
                "\nOverruns while recording: {} of {} cycles (without: {}). p99 target < {:.0} µs: {}. \
                 Written: {} messages, {:.1} MB; dropped: {}.\n",
                r.overruns,
                r.cycles,
                self.overruns,
                self.target_p99_us,
                if r.p99_target_met { "met" } else { "NOT met" },
                r.messages,
                r.bytes as f64 / 1e6,
                r.dropped
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_has_every_phase_and_the_load() {
        let b = LoopBench {
            rate_hz: 200.0,
            period_us: 5000.0,
            phases: vec![LoopPhase {
                phase: "standing".into(),
                cycles: 10,
                p50_us: 12.5,
                p99_us: 30.24,
                max_us: 40.0,
                mean_us: 13.0,
                lockstep_step_p50_us: 300.0,
            }],
            cycles: 10,
            overruns: 0,
            buses: vec![
                BusLoad {
                    bus: "can0".into(),
                    axes: 3,
                    worst_case_load: 0.5,
                    worst_case_bits_per_s: 500_000.0,
                    measured_frames_per_s: 3000.0,
                    measured_load: 0.41,
                },
                BusLoad {
                    bus: "can1".into(),
                    axes: 3,
                    worst_case_load: 0.25,
                    worst_case_bits_per_s: 250_000.0,
                    measured_frames_per_s: 1500.0,
                    measured_load: 0.2,
                },
            ],
            can_bus_load: 0.5,
            can_bits_per_s: 500_000.0,
            can_bitrate: 1_000_000,
            measured_frames_per_s: 3000.0,
            measured_bus_load: 0.41,
            max_control_rate_hz: 234.0,
            can_load_limit: 0.8,
            target_p99_us: 100.0,
            p99_target_met: true,
            recording: None,
        };
        let md = b.to_markdown();
        assert!(
            md.contains("| standing | 10 | 12.5 | 30.2 | 40.0 |"),
            "{md}"
        );
        assert!(
            md.contains("| can0 | 3 | 50.0 | 500000 | 3000 | 41.0 |"),
            "{md}"
        );
        assert!(
            md.contains("| can1 | 3 | 25.0 | 250000 | 1500 | 20.0 |"),
            "{md}"
        );
        assert!(md.contains("234.0 Hz"), "{md}");
        assert!(md.contains("Overruns: 0 of 10"), "{md}");
    }
}
