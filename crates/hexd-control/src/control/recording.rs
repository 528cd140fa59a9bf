//! The control loop's side of a recording: turns each cycle, command, event and raw CAN frame
//! into [`hexd_record::record`] records and hands them to the tap (never waiting; see
//! [`hexd_record::record::RecordTap`]).
//!
//! Commands from both links reach the loop through the one command channel
//! ([`super::controller::Controller::cycle`] takes them), so recording them here records every
//! command HTTP and MAVLink sent, with the supervisor's answer. The raw frames come from a
//! [`FrameTap`] on the `MotorBus`: it copies each frame into a buffer that is handed over, stamped
//! with the cycle's time, once per cycle.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use crate::control::api::{
    Command, CommandOutcome, CommandSource, RefusalKind, Severity, Snapshot, SystemState,
};
use hexd_core::behavior::LegTargets;
use hexd_core::config::LEG_COUNT;
use hexd_drive::drive::motor_bus::{FrameDirection, FrameTap, Freshness};
use hexd_record::record::{
    CommandRecord, Cycle, EventRecord, ImuRecord, LegObservation, LegPower, LegTarget, Observation,
    RawFrame, Record, RecordTap, Recorder, TapFollower, Targets, Telemetry,
};

/// Frames buffered per cycle before the tap stops copying (a flooded bus; counted as a drop by
/// the missing frames, the loop is not slowed).
const MAX_FRAMES_PER_CYCLE: usize = 8192;

/// Shared between the `MotorBus` tap (which fills it) and [`ControlRecording`] (which empties it
/// each cycle). Both run on the control thread, so the lock is never contended.
struct FrameBuffer {
    on: AtomicBool,
    frames: Mutex<Vec<RawFrame>>,
}

/// Recording state owned by the controller.
pub struct ControlRecording {
    follower: TapFollower,
    buffer: Arc<FrameBuffer>,
    last_event_id: Option<u64>,
}

impl ControlRecording {
    /// Follow `recorder`; returns the frame tap to install on the bus.
    pub fn new(recorder: &Arc<Recorder>) -> (ControlRecording, FrameTap) {
        let buffer = Arc::new(FrameBuffer {
            on: AtomicBool::new(false),
            frames: Mutex::new(Vec::with_capacity(256)),
        });
        let b = Arc::clone(&buffer);
        let tap: FrameTap = Box::new(move |dir, f| {
            if !b.on.load(Ordering::Relaxed) {
                return;
            }
            if let Ok(mut v) = b.frames.lock()
                && v.len() < MAX_FRAMES_PER_CYCLE
            {
                v.push(RawFrame::new(
                    f.raw_id(),
                    f.payload(),
                    dir == FrameDirection::Tx,
                ));
            }
        });
        (
            ControlRecording {
                follower: recorder.follower(),
                buffer,
                last_event_id: None,
            },
            tap,
        )
    }

    /// The recording's writer stopped on a write error (disk full, file-size limit …) since the
    /// last call: the reason, once per recording. The loop raises a warning event with it, so
    /// both links hear of it (STATUSTEXT, `/events`); the robot keeps running.
    pub fn take_failure(&mut self) -> Option<String> {
        self.follower.tap()?.take_failure()
    }

    /// A command and its answer.
    pub fn command(
        &mut self,
        now_s: f64,
        command: &Command,
        source: CommandSource,
        outcome: &CommandOutcome,
    ) {
        let Some(tap) = self.follower.tap() else {
            return;
        };
        let (name, args) = describe(command);
        let (refusal, reason) = match outcome {
            Ok(()) => (None, None),
            Err(r) => (Some(refusal_name(r.kind)), Some(r.reason.clone())),
        };
        tap.send(Record::Command(Box::new(CommandRecord {
            time_s: now_s,
            source: source_name(source),
            command: name,
            args,
            accepted: outcome.is_ok(),
            refusal,
            reason,
        })));
    }

    /// The end of a cycle: observation, targets, telemetry, new events and this cycle's frames.
    pub fn cycle(
        &mut self,
        snap: &Snapshot,
        targets: &LegTargets,
        freshness: &[Freshness; LEG_COUNT],
        cycle_time_us: f64,
    ) {
        let Some(tap) = self.follower.tap() else {
            self.buffer.on.store(false, Ordering::Relaxed);
            return;
        };
        let tap = tap.clone();
        let new = self.follower.take_new_session();
        self.buffer.on.store(tap.can_frames, Ordering::Relaxed);
        let t = snap.time_s;
        tap.send(Record::Cycle(Box::new(cycle_record(
            snap,
            targets,
            freshness,
            cycle_time_us,
        ))));
        self.send_new_events(&tap, snap, new);
        let frames = match self.buffer.frames.lock() {
            Ok(mut v) if !v.is_empty() => {
                let n = v.len();
                std::mem::replace(&mut *v, Vec::with_capacity(n))
            }
            _ => return,
        };
        tap.send(Record::CanFrames { time_s: t, frames });
    }

    /// The events added since the last cycle (a new recording starts with the events of its
    /// first cycle, not the whole history).
    fn send_new_events(&mut self, tap: &RecordTap, snap: &Snapshot, new: bool) {
        let t = snap.time_s;
        let newest = snap.events.last().map(|e| e.id);
        if new {
            self.last_event_id = snap
                .events
                .iter()
                .rev()
                .find(|e| e.time_s < t)
                .map(|e| e.id);
        }
        for e in snap.events.iter() {
            if self.last_event_id.is_some_and(|id| e.id <= id) {
                continue;
            }
            tap.send(Record::Event(Box::new(EventRecord {
                time_s: e.time_s,
                id: e.id,
                severity: severity_name(e.severity),
                text: e.text.clone(),
            })));
        }
        if newest.is_some() {
            self.last_event_id = newest;
        }
    }
}

/// One cycle's record from its snapshot: the observation, the targets, the telemetry and the
/// IMU (when one is configured).
fn cycle_record(
    snap: &Snapshot,
    targets: &LegTargets,
    freshness: &[Freshness; LEG_COUNT],
    cycle_time_us: f64,
) -> Cycle {
    let t = snap.time_s;
    let legs = &snap.legs;
    let leg = |k: usize| legs.get(k);
    let observation = Observation {
        time_s: t,
        legs: std::array::from_fn(|k| match leg(k) {
            Some(l) => LegObservation {
                index: k,
                angle_rad: l.angle_rad,
                velocity_rad_s: l.velocity_rad_s,
                torque_nm: l.torque_nm,
                current_a: l.current_a,
                winding_temp_c: l.winding_temp_c,
                temp_source: temp_source_name(&l.temp_source),
                online: l.online,
                freshness: freshness_name(freshness[k]),
            },
            None => LegObservation {
                index: k,
                freshness: "lost",
                temp_source: "none",
                ..LegObservation::default()
            },
        }),
    };
    let targets = Targets {
        time_s: t,
        state: state_name(snap.state),
        behavior: snap.behavior.name(),
        armed: snap.armed,
        paused: snap.paused,
        walk_speed: snap.walk_speed,
        walk_turn: snap.walk_turn,
        legs: std::array::from_fn(|k| LegTarget {
            index: k,
            angle_rad: targets.angle_rad[k],
            velocity_rad_s: targets.velocity_rad_s[k],
        }),
    };
    let p = &snap.power;
    let telemetry = Telemetry {
        time_s: t,
        copper_loss_w: p.copper_loss_w,
        copper_loss_w_avg: p.copper_loss_w_avg,
        electrical_w: p.electrical_w,
        bus_voltage_v: p.bus_voltage_v,
        bus_current_a: p.bus_current_a,
        energy_j: p.energy_j,
        copper_energy_j: p.copper_energy_j,
        cycle_time_us,
        legs: std::array::from_fn(|k| LegPower {
            index: k,
            copper_loss_w: leg(k).map_or(0.0, |l| l.copper_loss_w),
            copper_energy_j: leg(k).map_or(0.0, |l| l.copper_energy_j),
        }),
    };
    let imu = (snap.imu.source != "none").then(|| ImuRecord {
        time_s: t,
        source: snap.imu.source.clone(),
        freshness: snap.imu.freshness.name(),
        age_s: snap.imu.age_s,
        roll_rad: snap.attitude.map(|a| a.roll_rad),
        pitch_rad: snap.attitude.map(|a| a.pitch_rad),
        yaw_rad: snap.attitude.map(|a| a.yaw_rad),
        roll_rate_rad_s: snap.imu.roll_rate_rad_s,
        pitch_rate_rad_s: snap.imu.pitch_rate_rad_s,
        tilt_clock_factor: snap.imu.tilt_clock_factor,
    });
    Cycle {
        observation,
        targets,
        telemetry,
        imu,
    }
}

fn describe(c: &Command) -> (&'static str, serde_json::Value) {
    use serde_json::json;
    match c {
        Command::SetBehavior(b) => ("set_behavior", json!({ "behavior": b.name() })),
        Command::Arm(a) => ("arm", json!({ "armed": a })),
        Command::Walk { speed, turn } => ("walk", json!({ "speed": speed, "turn": turn })),
        Command::Pause => ("pause", json!({})),
        Command::Resume => ("resume", json!({})),
        Command::SetParams(p) => {
            let m: serde_json::Map<String, serde_json::Value> =
                p.iter().map(|(k, v)| (k.clone(), json!(v))).collect();
            ("set_params", serde_json::Value::Object(m))
        }
        Command::GcsLink(l) => (
            "gcs_link",
            json!({ "connected": l.connected, "stations": l.stations, "failsafe_active": l.failsafe_active }),
        ),
        Command::GcsLost => ("gcs_lost", json!({})),
        Command::Estop => ("estop", json!({})),
        Command::Calibrate { angle_rad } => ("calibrate", json!({ "angle_rad": angle_rad })),
    }
}

fn source_name(s: CommandSource) -> &'static str {
    match s {
        CommandSource::Http => "http",
        CommandSource::Mavlink => "mavlink",
        CommandSource::Internal => "internal",
    }
}

fn refusal_name(k: RefusalKind) -> &'static str {
    match k {
        RefusalKind::Denied => "denied",
        RefusalKind::TemporarilyRejected => "temporarily_rejected",
        RefusalKind::InvalidValue => "invalid_value",
        RefusalKind::Unavailable => "unavailable",
    }
}

fn state_name(s: SystemState) -> &'static str {
    match s {
        SystemState::Starting => "starting",
        SystemState::Standby => "standby",
        SystemState::Active => "active",
        SystemState::Fault => "fault",
    }
}

fn severity_name(s: Severity) -> &'static str {
    match s {
        Severity::Info => "info",
        Severity::Warning => "warning",
        Severity::Critical => "critical",
        Severity::Emergency => "emergency",
    }
}

fn freshness_name(f: Freshness) -> &'static str {
    match f {
        Freshness::Fresh => "fresh",
        Freshness::Stale => "stale",
        Freshness::Lost => "lost",
    }
}

/// The snapshot carries the source as a string; the record wants a `'static` one.
fn temp_source_name(s: &str) -> &'static str {
    match s {
        "drive" => "drive",
        "model" => "model",
        _ => "other",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_command_has_a_name_and_object_args() {
        let cmds = [
            Command::SetBehavior(hexd_core::behavior::BehaviorKind::Walk),
            Command::Arm(true),
            Command::Walk {
                speed: 0.5,
                turn: -0.1,
            },
            Command::Pause,
            Command::Resume,
            Command::SetParams(vec![("STAND_ANGLE".into(), 0.1)]),
            Command::GcsLink(Default::default()),
            Command::GcsLost,
            Command::Estop,
            Command::Calibrate { angle_rad: 0.0 },
        ];
        let mut names = std::collections::BTreeSet::new();
        for c in &cmds {
            let (n, a) = describe(c);
            assert!(a.is_object(), "{n}");
            names.insert(n);
        }
        assert_eq!(names.len(), cmds.len());
        assert_eq!(describe(&cmds[0]).1["behavior"], "walk");
        assert_eq!(describe(&cmds[5]).1["STAND_ANGLE"], 0.1);
    }
}
