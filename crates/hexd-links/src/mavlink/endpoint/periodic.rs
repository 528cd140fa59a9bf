//! What the endpoint sends by itself every tick: heartbeats and the telemetry streams, the
//! failsafe's and the motors' STATUSTEXTs, and the messages the streams are built from.

use crate::mavlink::mapping::{self, EscContext};
use crate::mavlink::telemetry::DEFAULT_STREAMS;
use ::mavlink::MessageData;
use ::mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, AUTOPILOT_VERSION_DATA, AVAILABLE_MODES_DATA,
    BATTERY_STATUS_DATA, CURRENT_MODE_DATA, ESC_INFO_DATA, ESC_STATUS_DATA,
    ESC_TELEMETRY_1_TO_4_DATA, ESC_TELEMETRY_5_TO_8_DATA, HEARTBEAT_DATA, MavMessage,
    MavProtocolCapability, NAMED_VALUE_FLOAT_DATA, SYS_STATUS_DATA,
};
use hexd_control::control::api::{Command, CommandSource, Snapshot};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::time::Instant;

use super::{Endpoint, MANUAL_TIMEOUT, MOTOR_TEXT_GAP, Peer, WALK_NOTIFY_GAP};

impl Endpoint {
    pub(super) fn on_tick(&mut self, now: Instant) {
        let snap = self.snapshot();
        self.integrate_phase_charge(&snap);

        // Supervisor events → STATUSTEXT, oldest first.
        let new_events: Vec<_> = snap
            .events
            .iter()
            .filter(|e| self.last_event_id.is_none_or(|last| e.id > last))
            .cloned()
            .collect();
        for e in new_events {
            self.last_event_id = Some(e.id);
            let id = self.next_text_id();
            for m in mapping::statustext(mapping::event_severity(e.severity), &e.text, id) {
                self.broadcast(&m, now);
            }
        }

        // Manual control went quiet: stop.
        if let Some(t) = self.last_manual
            && now.saturating_duration_since(t) >= MANUAL_TIMEOUT
        {
            self.last_manual = None;
            self.notify_walk(
                Command::Walk {
                    speed: 0.0,
                    turn: 0.0,
                },
                now,
            );
        }
        if let Some(walk) = self.pending_walk.take() {
            self.notify_walk(walk, now);
        }

        self.announce_motor_changes(&snap, now);

        // Ground-station link state: every heartbeat and every change of the station table goes
        // to the loop, whose supervisor times the failsafe (FS_GCS_TIMEOUT) in loop time.
        self.stations.expire(now);
        if let Some(state) = self.stations.link_changed(now)
            && !self
                .link
                .commands
                .try_notify(Command::GcsLink(state), CommandSource::Mavlink)
        {
            self.stations.forget_reported();
        }

        // A mode, arming or status change is announced at once rather than at the next 1 Hz
        // beat, so a ground station sees e.g. the failsafe's pause-and-stand without delay.
        let beat = (
            mapping::custom_mode(snap.behavior),
            snap.armed,
            mapping::system_status(&snap) as u8,
        );
        let changed = self.last_heartbeat.is_some_and(|b| b != beat);

        // Streams, each target on its own schedule; each message is built and encoded once.
        let targets = self.targets(now);
        {
            let stations = &self.stations;
            let statics = &self.static_peers;
            self.peers
                .retain(|a, _| stations.get(*a).is_some() || statics.contains(a));
        }
        let mut due: Vec<(SocketAddr, Vec<u32>)> = Vec::new();
        for t in &targets {
            let p = self.peers.entry(*t).or_insert_with(|| Peer::new(now));
            if changed && p.streams.is_enabled(HEARTBEAT_DATA::ID) {
                p.streams.reset(HEARTBEAT_DATA::ID, now);
            }
            let ids = p.streams.due(now);
            if !ids.is_empty() {
                due.push((*t, ids));
            }
        }
        let mut encoded: HashMap<u32, Vec<Vec<u8>>> = HashMap::new();
        for &(id, _, _) in DEFAULT_STREAMS {
            if !due.iter().any(|(_, ids)| ids.contains(&id)) {
                continue;
            }
            if id == HEARTBEAT_DATA::ID {
                self.last_heartbeat = Some(beat);
            }
            if id == ESC_TELEMETRY_1_TO_4_DATA::ID || id == ESC_INFO_DATA::ID {
                self.esc_counter = self.esc_counter.wrapping_add(1);
            }
            let frames = self
                .build(id, &snap, now)
                .iter()
                .filter_map(|m| self.encode(m))
                .collect();
            encoded.insert(id, frames);
        }
        for (t, ids) in due {
            for id in ids {
                for b in encoded.get(&id).into_iter().flatten() {
                    self.emit(t, b.clone());
                }
            }
        }
    }

    /// A walk command from a stream (MANUAL_CONTROL, RC override, their timeout): straight into
    /// the loop's queue, no answer.
    pub(super) fn notify_walk(&mut self, walk: Command, now: Instant) {
        if let Command::Walk { speed, turn } = walk {
            self.walk_cmd = (speed, turn);
        }
        // A stream as fast as a flood never fills the loop's queue: at most one walk per
        // WALK_NOTIFY_GAP goes in, the latest value, the rest at the next tick.
        if self
            .last_walk_notify
            .is_some_and(|t| now.saturating_duration_since(t) < WALK_NOTIFY_GAP)
        {
            self.pending_walk = Some(walk);
            return;
        }
        self.last_walk_notify = Some(now);
        self.pending_walk = None;
        self.link.commands.try_notify(walk, CommandSource::Mavlink);
    }

    /// Nominal full walking speed from the walk parameters now (DO_CHANGE_SPEED's m/s).
    pub(super) fn nominal_walk_speed_m_s(&self) -> f64 {
        let snap = self.snapshot();
        let w = &self.cfg.walk;
        mapping::nominal_walk_speed_m_s(
            self.cfg.robot.leg_length_m,
            self.param(&snap, "WALK_SWEEP").unwrap_or(w.sweep_rad),
            self.param(&snap, "WALK_DUTY").unwrap_or(w.duty),
            self.param(&snap, "WALK_PERIOD").unwrap_or(w.period_s),
        )
    }

    /// STATUSTEXT for every change of a motor's ESC_INFO facts (online, failure flags), at most
    /// one per motor per second: a motor that flaps is announced with its latest state.
    pub(super) fn announce_motor_changes(&mut self, snap: &Snapshot, now: Instant) {
        let facts = mapping::motor_facts(snap, &self.esc_context(snap, now));
        let Some(announced) = self.motor_announced.as_mut() else {
            // The first snapshot is the baseline; a station hears it when it connects.
            self.motor_announced = Some(facts.into_iter().map(|f| (f, None)).collect());
            return;
        };
        announced.resize(
            facts.len(),
            (
                mapping::MotorFacts {
                    online: true,
                    failures: ::mavlink::dialects::ardupilotmega::EscFailureFlags::empty(),
                },
                None,
            ),
        );
        let mut texts = Vec::new();
        for (i, (f, (old, at))) in facts.iter().zip(announced.iter_mut()).enumerate() {
            if f == old || at.is_some_and(|t| now.saturating_duration_since(t) < MOTOR_TEXT_GAP) {
                continue;
            }
            let name = snap.legs.get(i).map(|l| l.name.as_str()).unwrap_or("?");
            texts.extend(mapping::motor_change_texts(i, name, Some(*old), *f));
            *old = *f;
            *at = Some(now);
        }
        for (severity, text) in texts {
            let id = self.next_text_id();
            for m in mapping::statustext(severity, &text, id) {
                self.broadcast(&m, now);
            }
        }
    }

    /// A new station: tell it which motors are not nominal now (it missed the changes).
    pub(super) fn tell_motor_state(&mut self, to: SocketAddr, now: Instant) {
        let snap = self.snapshot();
        let texts: Vec<_> = mapping::motor_facts(&snap, &self.esc_context(&snap, now))
            .into_iter()
            .enumerate()
            .flat_map(|(i, f)| {
                let name = snap.legs.get(i).map(|l| l.name.as_str()).unwrap_or("?");
                mapping::motor_change_texts(i, name, None, f)
            })
            .collect();
        for (severity, text) in texts {
            self.text_to(to, severity, &text);
        }
    }

    /// Per-motor phase charge (|Iq| dt) over snapshot time; see [`EscContext`].
    pub(super) fn integrate_phase_charge(&mut self, snap: &Snapshot) {
        if let Some(t0) = self.last_snapshot_time_s {
            let dt = snap.time_s - t0;
            if dt > 0.0 && dt < 1.0 {
                for (q, leg) in self.phase_charge_mah.iter_mut().zip(&snap.legs) {
                    if leg.online && leg.current_a.is_finite() {
                        *q += leg.current_a.abs() * dt / 3.6;
                    }
                }
            }
        }
        self.last_snapshot_time_s = Some(snap.time_s);
    }

    pub(super) fn esc_context(&self, snap: &Snapshot, now: Instant) -> EscContext {
        let frac = self.param(snap, "TEMP_WARN_FRAC").unwrap_or(0.8);
        EscContext {
            gear_ratio: self.cfg.motor.gear_ratio,
            temp_warn_c: frac * self.cfg.motor.max_temp_c,
            phase_charge_mah: self.phase_charge_mah.clone(),
            time_usec: now.saturating_duration_since(self.started).as_micros() as u64,
            counter: self.esc_counter,
        }
    }

    /// The messages [`Endpoint::build`] (or REQUEST_MESSAGE's AVAILABLE_MODES) can produce,
    /// when their data is there: the ids of `build`'s match, kept beside it. A REQUEST_MESSAGE
    /// for any other id is UNSUPPORTED rather than "not available now".
    pub(super) fn ever_built(id: u32) -> bool {
        matches!(
            id,
            HEARTBEAT_DATA::ID
                | SYS_STATUS_DATA::ID
                | BATTERY_STATUS_DATA::ID
                | ESC_TELEMETRY_1_TO_4_DATA::ID
                | ESC_TELEMETRY_5_TO_8_DATA::ID
                | ESC_STATUS_DATA::ID
                | ESC_INFO_DATA::ID
                | ATTITUDE_DATA::ID
                | ATTITUDE_QUATERNION_DATA::ID
                | NAMED_VALUE_FLOAT_DATA::ID
                | AUTOPILOT_VERSION_DATA::ID
                | CURRENT_MODE_DATA::ID
                | AVAILABLE_MODES_DATA::ID
        )
    }

    /// The message(s) for a message id (streams and REQUEST_MESSAGE); empty if not available.
    pub(super) fn build(&self, id: u32, snap: &Snapshot, now: Instant) -> Vec<MavMessage> {
        let ms = self.time_boot_ms(now);
        let six = snap.legs.len() > 4;
        match id {
            HEARTBEAT_DATA::ID => vec![mapping::heartbeat(snap, self.mavtype)],
            SYS_STATUS_DATA::ID => vec![mapping::sys_status(
                snap,
                self.stats.malformed,
                self.stats.rejected_unsigned,
            )],
            BATTERY_STATUS_DATA::ID => vec![mapping::battery_status(snap)],
            ESC_TELEMETRY_1_TO_4_DATA::ID => {
                vec![mapping::esc_telemetry(
                    snap,
                    &self.esc_context(snap, now),
                    0,
                )]
            }
            ESC_TELEMETRY_5_TO_8_DATA::ID if six => {
                vec![mapping::esc_telemetry(
                    snap,
                    &self.esc_context(snap, now),
                    4,
                )]
            }
            ESC_STATUS_DATA::ID => {
                let ctx = self.esc_context(snap, now);
                let mut v = vec![mapping::esc_status(snap, &ctx, 0)];
                if six {
                    v.push(mapping::esc_status(snap, &ctx, 4));
                }
                v
            }
            ESC_INFO_DATA::ID => {
                let ctx = self.esc_context(snap, now);
                let mut v = vec![mapping::esc_info(snap, &ctx, 0)];
                if six {
                    v.push(mapping::esc_info(snap, &ctx, 4));
                }
                v
            }
            ATTITUDE_DATA::ID => mapping::attitude(snap, ms).into_iter().collect(),
            ATTITUDE_QUATERNION_DATA::ID => {
                mapping::attitude_quaternion(snap, ms).into_iter().collect()
            }
            NAMED_VALUE_FLOAT_DATA::ID => vec![mapping::cu_loss(snap, ms)],
            AUTOPILOT_VERSION_DATA::ID => vec![self.autopilot_version()],
            CURRENT_MODE_DATA::ID => vec![mapping::current_mode(snap)],
            _ => Vec::new(),
        }
    }

    pub(super) fn autopilot_version(&self) -> MavMessage {
        let v = |s: &str| s.parse::<u32>().unwrap_or(0).min(255);
        let version = (v(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
            | (v(env!("CARGO_PKG_VERSION_MINOR")) << 16)
            | (v(env!("CARGO_PKG_VERSION_PATCH")) << 8);
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            uid: 0,
            flight_sw_version: version,
            middleware_sw_version: 0,
            os_sw_version: 0,
            board_version: 0,
            vendor_id: 0,
            product_id: 0,
            flight_custom_version: [0; 8],
            middleware_custom_version: [0; 8],
            os_custom_version: [0; 8],
            uid2: [0; 18],
        })
    }
}
