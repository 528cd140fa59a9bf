//! What comes back: polling every bus, decoding each frame into the axis's feedback, the
//! axes' freshness, and the counters and link status per bus.

use crate::drive::codec::{self, AxisState, Message};
use crate::drive::frame::CanFrame;
use crate::drive::transport::{CanTransport, LinkStatus};
use hexd_core::config::LEG_COUNT;

use super::{
    AxisFeedback, BusCounters, BusLink, DriveCounters, FRESHNESS_LOG_GAP_S, FrameDirection,
    FrameTap, Freshness, MAX_FRAMES_PER_POLL, MotorBus, Returned,
};

impl MotorBus {
    /// Drain every received frame into the per-axis feedback, stamped `now_s`, and update each
    /// axis's [`Freshness`] (counting and logging on-the-bus → lost transitions and returns).
    ///
    /// Every bus is drained (at most [`MAX_FRAMES_PER_POLL`] frames each). The legs of a bus
    /// whose link is down are at best stale: nothing they report can arrive, so the last values
    /// are not servoed on even before the encoder gap shows it.
    pub fn poll(&mut self, now_s: f64) {
        for link in 0..self.links.len() {
            for _ in 0..MAX_FRAMES_PER_POLL {
                match self.links[link].transport.recv() {
                    Ok(Some(f)) => {
                        if let Some(tap) = &mut self.tap {
                            tap(FrameDirection::Rx, &f);
                        }
                        self.handle_frame_on(link, &f, now_s)
                    }
                    Ok(None) => break,
                    Err(e) => {
                        self.links[link].counters.last_error = Some(e.to_string());
                        break;
                    }
                }
            }
            let l = &mut self.links[link];
            l.connected = l.transport.is_connected();
        }
        for leg in 0..LEG_COUNT {
            let mut f = self.freshness_at(leg, now_s);
            if f == Freshness::Fresh && !self.links[self.link_of_leg[leg]].connected {
                f = Freshness::Stale;
            }
            if self.freshness[leg].online() && !f.online() {
                self.links[self.link_of_leg[leg]].counters.timeouts += 1;
            }
            self.freshness[leg] = f;
            self.log_freshness(leg, now_s);
        }
    }

    /// Log an axis leaving or rejoining the bus, at most once per [`FRESHNESS_LOG_GAP_S`]; the
    /// state after a quiet gap is logged then, so the log always ends on the truth.
    fn log_freshness(&mut self, leg: usize, now_s: f64) {
        let on = self.freshness[leg].online();
        let (logged, at) = self.logged[leg];
        if on == logged || at.is_some_and(|t| now_s - t < FRESHNESS_LOG_GAP_S) {
            return;
        }
        // The first heartbeat of each axis at start-up is not news.
        if on && at.is_none() {
            self.logged[leg] = (true, None);
            return;
        }
        if on {
            tracing::info!(
                leg,
                node = self.nodes[leg],
                "axis {leg} back on CAN bus {}",
                self.bus_of_leg(leg)
            );
        } else {
            tracing::warn!(
                leg,
                node = self.nodes[leg],
                "axis {leg} (node {} on CAN bus {}) lost: no heartbeat or encoder feedback for {:.0} ms",
                self.nodes[leg],
                self.bus_of_leg(leg),
                self.drive_timeout_s * 1000.0
            );
        }
        self.logged[leg] = (on, Some(now_s));
    }

    /// Let `tap` see every raw frame from now on (`None` removes it).
    pub fn set_frame_tap(&mut self, tap: Option<FrameTap>) {
        self.tap = tap;
    }

    /// Take one received frame as if it arrived on the first bus (public for tests and tools
    /// that inject frames).
    pub fn handle_frame(&mut self, f: &CanFrame, now_s: f64) {
        self.handle_frame_on(0, f, now_s);
    }

    /// Take one frame received on bus `link`. A frame from a node that is not on that bus is
    /// counted as an unknown id and ignored: a leg's feedback comes only from its own bus.
    fn handle_frame_on(&mut self, link: usize, f: &CanFrame, now_s: f64) {
        let Some(l) = self.links.get_mut(link) else {
            return;
        };
        let c = &mut l.counters;
        c.frames_received += 1;
        let (node, _) = codec::split_id(f.raw_id());
        let Some(leg) = self
            .leg_of_node
            .get(node as usize)
            .copied()
            .flatten()
            .filter(|&k| self.link_of_leg[k] == link)
        else {
            c.unknown_ids += 1;
            return;
        };
        let msg = match codec::decode(f) {
            Ok((_, m)) => m,
            Err(e) => {
                c.malformed += 1;
                tracing::trace!("dropped frame {:#05x}: {e}", f.raw_id());
                return;
            }
        };
        if !msg.is_feedback() {
            c.foreign_commands += 1;
            return;
        }
        if matches!(msg, Message::Heartbeat { .. }) {
            match self.feedback[leg].heartbeat_time_s {
                None => self.returned[leg] = Returned::First,
                Some(last) if now_s - last > self.drive_timeout_s => {
                    self.returned[leg] = Returned::AfterOutage
                }
                Some(_) => {}
            }
        }
        let fb = &mut self.feedback[leg];
        let t = Some(now_s);
        match msg {
            Message::Heartbeat {
                axis_error,
                axis_state,
                procedure_result,
                trajectory_done,
            } => {
                fb.axis_error = axis_error;
                // The heartbeat's Axis_Error is active_errors | disarm_reason (the DBC's
                // comment), so a newer heartbeat bounds what the last Get_Error said. The drive
                // sends Get_Error only when its errors change: when the one that said "cleared"
                // was lost on a lossy bus, the stale bits blocked every arm although the
                // heartbeats said 0 (found by the fault campaign at 13.3 simulated hours).
                fb.active_errors &= axis_error;
                fb.disarm_reason &= axis_error;
                fb.axis_state_raw = axis_state;
                fb.axis_state = AxisState::from_u32(axis_state as u32);
                fb.procedure_result = procedure_result;
                fb.trajectory_done = trajectory_done;
                fb.heartbeat_time_s = t;
            }
            Message::GetError {
                active_errors,
                disarm_reason,
            } => {
                fb.active_errors = active_errors;
                fb.disarm_reason = disarm_reason;
                fb.error_time_s = t;
            }
            Message::EncoderEstimates {
                pos_turns,
                vel_turns_s,
            } => {
                fb.pos_turns = pos_turns as f64;
                fb.vel_turns_s = vel_turns_s as f64;
                fb.encoder_time_s = t;
            }
            Message::Iq {
                setpoint_a,
                measured_a,
            } => {
                fb.iq_setpoint_a = setpoint_a as f64;
                fb.iq_measured_a = measured_a as f64;
                fb.iq_time_s = t;
            }
            Message::Temperature { fet_c, motor_c } => {
                fb.fet_temp_c = fet_c as f64;
                fb.motor_temp_c = motor_c as f64;
                fb.temperature_time_s = t;
            }
            Message::BusVoltageCurrent {
                voltage_v,
                current_a,
            } => {
                fb.bus_voltage_v = voltage_v as f64;
                fb.bus_current_a = current_a as f64;
                fb.bus_time_s = t;
            }
            Message::Torques {
                target_nm,
                estimate_nm,
            } => {
                fb.torque_target_nm = target_nm as f64;
                fb.torque_estimate_nm = estimate_nm as f64;
                fb.torque_time_s = t;
            }
            // Host commands were filtered out above.
            _ => {}
        }
    }

    /// The freshness of one axis at `now_s`: lost unless both its heartbeat and its encoder
    /// feedback are younger than `can.drive_timeout_ms`; stale while the encoder is older than
    /// `safety.stale_cycles` control cycles (at least that many feedback periods).
    pub fn freshness_at(&self, leg: usize, now_s: f64) -> Freshness {
        let Some(fb) = self.feedback.get(leg) else {
            return Freshness::Lost;
        };
        let within = |t: Option<f64>, max_age: f64| t.is_some_and(|t| now_s - t <= max_age);
        if !(within(fb.heartbeat_time_s, self.drive_timeout_s)
            && within(fb.encoder_time_s, self.drive_timeout_s))
        {
            Freshness::Lost
        } else if within(fb.encoder_time_s, self.stale_s) {
            Freshness::Fresh
        } else {
            Freshness::Stale
        }
    }

    /// Age of the last heartbeat of one leg's axis at `now_s`, s (`None`: never heard).
    pub fn heartbeat_age_s(&self, leg: usize, now_s: f64) -> Option<f64> {
        self.feedback
            .get(leg)
            .and_then(|f| f.heartbeat_time_s)
            .map(|t| now_s - t)
    }

    /// Age of the last encoder estimate of one leg's axis at `now_s`, s (`None`: never heard).
    /// Lets a supervisor tell "stale for a few cycles" (hold) from "gone" (fault).
    pub fn encoder_age_s(&self, leg: usize, now_s: f64) -> Option<f64> {
        self.feedback
            .get(leg)
            .and_then(|f| f.encoder_time_s)
            .map(|t| now_s - t)
    }

    /// Heartbeats older than this make an axis offline, s (`can.drive_timeout_ms`).
    pub fn drive_timeout_s(&self) -> f64 {
        self.drive_timeout_s
    }

    /// Each axis's freshness as of the last `poll`.
    pub fn freshness(&self) -> [Freshness; LEG_COUNT] {
        self.freshness
    }

    /// The latest feedback of one leg's axis. Panics only on a leg index ≥ 6 (a programming
    /// error, not bus input).
    pub fn feedback(&self, leg: usize) -> &AxisFeedback {
        &self.feedback[leg]
    }

    /// All six.
    pub fn all_feedback(&self) -> &[AxisFeedback; LEG_COUNT] {
        &self.feedback
    }

    /// Node id of each leg.
    pub fn nodes(&self) -> [u8; LEG_COUNT] {
        self.nodes
    }

    /// Encoder feedback older than this is stale, s.
    pub fn stale_after_s(&self) -> f64 {
        self.stale_s
    }

    fn link_counters(l: &BusLink) -> DriveCounters {
        let link: LinkStatus = l.transport.link_status();
        let mut c = l.counters.clone();
        c.connected = link.connected;
        c.reconnects = link.reconnects;
        c.outages = link.outages;
        c.error_frames = link.error_frames;
        c.malformed += link.malformed;
        if link.last_error.is_some() {
            c.last_error = link.last_error;
        }
        c
    }

    /// The counters of the whole robot (every bus summed; connected only if every bus is; the
    /// load of the most loaded bus; the interfaces joined by `, `), with the transports' link
    /// health merged in.
    pub fn counters(&self) -> DriveCounters {
        let mut all = DriveCounters {
            connected: true,
            ..DriveCounters::default()
        };
        let mut names = Vec::with_capacity(self.links.len());
        for l in &self.links {
            let c = Self::link_counters(l);
            names.push(c.interface);
            all.frames_sent += c.frames_sent;
            all.frames_received += c.frames_received;
            all.malformed += c.malformed;
            all.unknown_ids += c.unknown_ids;
            all.foreign_commands += c.foreign_commands;
            all.timeouts += c.timeouts;
            all.send_errors += c.send_errors;
            all.bus_load = all.bus_load.max(c.bus_load);
            all.connected &= c.connected;
            all.reconnects += c.reconnects;
            all.outages += c.outages;
            all.error_frames += c.error_frames;
            if c.last_error.is_some() {
                all.last_error = c.last_error;
            }
        }
        all.interface = names.join(", ");
        all
    }

    /// The counters of each bus, in the order of [`Config::buses`].
    pub fn bus_counters(&self) -> Vec<BusCounters> {
        self.links
            .iter()
            .map(|l| BusCounters {
                bus: l.name.clone(),
                legs: l.legs.clone(),
                counters: Self::link_counters(l),
            })
            .collect()
    }

    /// Link health of the first bus's transport (the only one on a single-bus robot).
    pub fn link_status(&self) -> LinkStatus {
        self.links
            .first()
            .map(|l| l.transport.link_status())
            .unwrap_or_default()
    }

    /// Link health of bus `i` (in [`Config::buses`] order).
    pub fn bus_link_status(&self, i: usize) -> Option<LinkStatus> {
        self.links.get(i).map(|l| l.transport.link_status())
    }

    /// Number of buses.
    pub fn bus_count(&self) -> usize {
        self.links.len()
    }

    /// Name of bus `i`, its transport's name and its legs.
    pub fn bus_info(&self, i: usize) -> Option<(&str, String, &[usize])> {
        self.links
            .get(i)
            .map(|l| (l.name.as_str(), l.transport.name(), l.legs.as_slice()))
    }

    /// Whether bus `i`'s transport can carry frames now (no allocation: read every cycle).
    pub fn bus_connected(&self, i: usize) -> bool {
        self.links
            .get(i)
            .is_some_and(|l| l.transport.is_connected())
    }

    /// The bus name of a leg.
    pub fn bus_of_leg(&self, leg: usize) -> &str {
        self.link_of_leg
            .get(leg)
            .and_then(|&i| self.links.get(i))
            .map_or("", |l| l.name.as_str())
    }

    /// Per leg: its bus's link was down at the last poll.
    pub fn link_down(&self) -> [bool; LEG_COUNT] {
        std::array::from_fn(|k| !self.links[self.link_of_leg[k]].connected)
    }

    /// The first bus's transport (e.g. to inspect it in tests).
    pub fn transport(&self) -> &dyn CanTransport {
        self.links[0].transport.as_ref()
    }
}
