//! What comes in: datagrams, frames (signing, the station table, the peers' credit) and each
//! message, up to a command frame for [`super::commands`].
//!
//! `on_message` is long on purpose: it is the table of every message the endpoint answers, one
//! arm each, read side by side with `api/mavlink.md`.

use crate::mavlink::mapping::{self, CommandFrame};
use crate::mavlink::params as wire_params;
use crate::mavlink::signing::{self};
use crate::mavlink::stations::Heard;
use ::mavlink::dialects::ardupilotmega::{
    FILE_TRANSFER_PROTOCOL_DATA, MavMessage, MavMissionResult, MavMissionType, MavSeverity, MavType,
};
use ::mavlink::error::ParserError;
use ::mavlink::{MAVLinkMessageRaw, MavlinkReader, Message};
use hexd_control::control::api::Command;
use std::net::SocketAddr;
use std::time::Instant;

use super::{
    Endpoint, Job, NAV_TEXT_GAP, Peer, REPLY_CREDIT_MAX, REPLY_CREDIT_PER_DATAGRAM, Reply,
};

impl Endpoint {
    pub(super) fn on_datagram(&mut self, data: &[u8], from: SocketAddr, now: Instant) {
        self.stats.datagrams += 1;
        self.credited = false;
        let mut reader = MavlinkReader::new(data);
        let mut frames = 0u32;
        // The reader skips bytes that are not a CRC-valid frame and ends with EOF.
        while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
            frames += 1;
            self.on_frame(&raw, from, now);
        }
        if frames == 0 {
            self.stats.malformed += 1;
        }
    }

    pub(super) fn on_frame(&mut self, raw: &MAVLinkMessageRaw, from: SocketAddr, now: Instant) {
        self.stats.frames += 1;
        if let Some(verifier) = &mut self.verifier {
            let ok = match raw {
                MAVLinkMessageRaw::V1(_) => false,
                MAVLinkMessageRaw::V2(m) => verifier.verify(m, signing::timestamp_now()).is_ok(),
            };
            if !ok {
                self.stats.rejected_unsigned += 1;
                return;
            }
        }
        let Ok(sender_sys) = u8::try_from(raw.system_id()) else {
            self.stats.ignored_other_target += 1;
            return;
        };
        let sender_comp = raw.component_id();
        if sender_sys == self.system_id {
            // Our own frames looped back, or a misconfigured peer with our id.
            return;
        }
        let parsed = MavMessage::parse(raw.version(), raw.message_id(), raw.payload());
        let heard = match &parsed {
            Ok(MavMessage::HEARTBEAT(h)) => {
                if self
                    .identity
                    .counts(sender_sys, h.mavtype == MavType::MAV_TYPE_GCS)
                {
                    Heard::GcsHeartbeat
                } else {
                    Heard::NodeHeartbeat
                }
            }
            _ => Heard::Frame,
        };
        let new_station = !self.stations.live(now).any(|s| s.addr == from);
        if !self
            .stations
            .seen(from, sender_sys, sender_comp, heard, now)
        {
            self.stats.refused_stations += 1;
            return;
        }
        if !self.peers.contains_key(&from) {
            // Bounded by the table: drop what belongs to addresses no longer in it.
            if self.peers.len() > crate::mavlink::stations::MAX_STATIONS + self.static_peers.len() {
                let stations = &self.stations;
                let statics = &self.static_peers;
                self.peers
                    .retain(|a, _| stations.get(*a).is_some() || statics.contains(a));
            }
            self.peers.insert(from, Peer::new(now));
        }
        if !self.credited {
            self.credited = true;
            if let Some(p) = self.peers.get_mut(&from) {
                p.credit = (p.credit + REPLY_CREDIT_PER_DATAGRAM).min(REPLY_CREDIT_MAX);
            }
        }
        if new_station {
            // A HEARTBEAT at once, so a ground station detects the vehicle (and starts asking
            // for modes and parameters) without waiting for the 1 Hz beat.
            let hb = mapping::heartbeat(&self.snapshot(), self.mavtype);
            self.send_to(from, &hb);
            self.tell_motor_state(from, now);
        }
        match parsed {
            Ok(msg) => {
                let for_other_system = msg
                    .target_system_id()
                    .is_some_and(|t| t != 0 && t != self.system_id);
                let for_other_component = msg
                    .target_component_id()
                    .is_some_and(|t| t != 0 && t != self.component_id);
                if for_other_system || for_other_component {
                    self.stats.ignored_other_target += 1;
                    return;
                }
                self.on_message(msg, from, sender_sys, sender_comp, now);
            }
            // A command id (or frame) the compiled dialect does not know: read it by hand so the
            // sender still gets its COMMAND_ACK.
            Err(ParserError::InvalidEnum { .. }) if matches!(raw.message_id(), 75 | 76) => {
                match CommandFrame::from_raw(raw.message_id(), raw.payload()) {
                    Some(f) => self.on_command(f, from, sender_sys, sender_comp, now),
                    None => self.stats.malformed += 1,
                }
            }
            Err(e) => {
                self.stats.malformed += 1;
                tracing::debug!(error = %e, id = raw.message_id(), "unparsable mavlink frame");
            }
        }
    }

    pub(super) fn on_message(
        &mut self,
        msg: MavMessage,
        from: SocketAddr,
        sys: u8,
        comp: u8,
        now: Instant,
    ) {
        match msg {
            MavMessage::COMMAND_LONG(d) => {
                self.on_command(CommandFrame::from_long(&d), from, sys, comp, now)
            }
            MavMessage::COMMAND_INT(d) => {
                self.on_command(CommandFrame::from_int(&d), from, sys, comp, now)
            }
            // Deprecated in favour of DO_SET_MODE, but older ground stations still send it.
            #[allow(deprecated)]
            MavMessage::SET_MODE(d) => {
                let action = mapping::set_mode_action(d.custom_mode);
                self.execute(action, mapping::CMD_DO_SET_MODE, from, sys, comp, now);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                let snap = self.snapshot();
                for i in 0..snap.params.len() {
                    if let Some(m) = wire_params::param_value(&snap.params, i) {
                        self.send_to(from, &m);
                    }
                }
            }
            MavMessage::PARAM_REQUEST_READ(d) => {
                let snap = self.snapshot();
                let name = wire_params::name_from_wire(&d.param_id).unwrap_or_default();
                match wire_params::lookup(&snap.params, d.param_index, &name)
                    .and_then(|i| wire_params::param_value(&snap.params, i))
                {
                    Some(m) => self.send_to(from, &m),
                    None => self.text_to(
                        from,
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("unknown parameter {name} (index {})", d.param_index),
                    ),
                }
            }
            MavMessage::PARAM_SET(d) => {
                let snap = self.snapshot();
                let name = wire_params::name_from_wire(&d.param_id).unwrap_or_default();
                let Some(index) = wire_params::index_of(&snap.params, &name) else {
                    self.text_to(
                        from,
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("unknown parameter {name}"),
                    );
                    return;
                };
                let value = wire_params::value_from_wire(d.param_value);
                let job = Job {
                    command: Command::SetParams(vec![(name, value)]),
                    reply: Reply::Param {
                        to: from,
                        index,
                        value,
                    },
                };
                if self.submit(job, from, sys, now).is_err() {
                    // Busy: answer with the unchanged value, as for any refused set.
                    if let Some(m) = wire_params::param_value(&snap.params, index) {
                        self.send_to(from, &m);
                    }
                }
            }
            MavMessage::MANUAL_CONTROL(d) => {
                self.last_manual = Some(now);
                let walk = mapping::manual_control_walk(&d);
                self.notify_walk(walk, now);
            }
            MavMessage::RC_CHANNELS_OVERRIDE(d) => {
                if let Some(walk) = mapping::rc_override_walk(&d, self.walk_cmd) {
                    self.last_manual = Some(now);
                    self.notify_walk(walk, now);
                }
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(d) => {
                let snap = self.snapshot();
                let replies = self
                    .peers
                    .entry(from)
                    .or_insert_with(|| Peer::new(now))
                    .ftp
                    .handle(&d.payload, &snap.params);
                for payload in replies {
                    let m = MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                        target_network: 0,
                        target_system: sys,
                        target_component: comp,
                        payload,
                    });
                    self.send_to(from, &m);
                }
            }
            // Offboard / guided setpoints (MAVSDK's offboard plugin, QGroundControl's altitude
            // change): hexd cannot follow a position or velocity target. They are streams with
            // no answer, so the sender is told why at most every NAV_TEXT_GAP.
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
            | MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_) => self.nav_text(
                from,
                "position target ignored: hexd cannot navigate (no position estimate)",
                now,
            ),
            // The mission protocol: hexd holds no mission, fence or rally point. Downloads are
            // empty; uploads and guided gotos (a MISSION_ITEM with current = 2) are refused at
            // once rather than left to time out; a clear has nothing to clear.
            MavMessage::MISSION_REQUEST_LIST(d) => {
                let m = mapping::empty_mission_count(sys, comp, d.mission_type);
                self.send_to(from, &m);
            }
            MavMessage::MISSION_COUNT(d) => {
                let result = if d.count == 0 {
                    MavMissionResult::MAV_MISSION_ACCEPTED
                } else {
                    MavMissionResult::MAV_MISSION_UNSUPPORTED
                };
                let m = mapping::mission_ack(sys, comp, d.mission_type, result);
                self.send_to(from, &m);
                if d.count != 0 {
                    self.text_to(
                        from,
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "mission upload refused: hexd cannot navigate (no position estimate)",
                    );
                }
            }
            MavMessage::MISSION_CLEAR_ALL(d) => {
                let ok = MavMissionResult::MAV_MISSION_ACCEPTED;
                let m = mapping::mission_ack(sys, comp, d.mission_type, ok);
                self.send_to(from, &m);
            }
            MavMessage::MISSION_ITEM_INT(d) => {
                self.refuse_mission_item(from, sys, comp, d.mission_type, now)
            }
            #[allow(deprecated)]
            MavMessage::MISSION_ITEM(d) => {
                self.refuse_mission_item(from, sys, comp, d.mission_type, now)
            }
            // HEARTBEAT (already in the station table) and everything else: nothing to do.
            _ => {}
        }
    }

    /// A STATUSTEXT saying hexd cannot navigate, at most every NAV_TEXT_GAP (what it answers
    /// streams and repeated requests with).
    pub(super) fn nav_text(&mut self, to: SocketAddr, text: &str, now: Instant) {
        if self
            .last_nav_text
            .is_none_or(|t| now.saturating_duration_since(t) >= NAV_TEXT_GAP)
        {
            self.last_nav_text = Some(now);
            self.text_to(to, MavSeverity::MAV_SEVERITY_WARNING, text);
        }
    }

    pub(super) fn refuse_mission_item(
        &mut self,
        from: SocketAddr,
        sys: u8,
        comp: u8,
        mission_type: MavMissionType,
        now: Instant,
    ) {
        let no = MavMissionResult::MAV_MISSION_UNSUPPORTED;
        let m = mapping::mission_ack(sys, comp, mission_type, no);
        self.send_to(from, &m);
        self.nav_text(
            from,
            "mission item refused: hexd cannot navigate (no position estimate)",
            now,
        );
    }

    pub(super) fn on_command(
        &mut self,
        f: CommandFrame,
        from: SocketAddr,
        sys: u8,
        comp: u8,
        now: Instant,
    ) {
        if (f.target_system != 0 && f.target_system != self.system_id)
            || (f.target_component != 0 && f.target_component != self.component_id)
        {
            self.stats.ignored_other_target += 1;
            return;
        }
        let action = mapping::decode_command(&f);
        self.execute(action, f.command, from, sys, comp, now);
    }
}
