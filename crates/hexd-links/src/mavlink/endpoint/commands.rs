//! Commands: a decoded action run at once or queued for the supervisor's workers, and the
//! answer (COMMAND_ACK, PARAM_VALUE) once the supervisor replied.

use crate::mavlink::mapping::{self, Action};
use crate::mavlink::params as wire_params;
use crate::mavlink::queue::{self};
use crate::mavlink::telemetry::Streams;
use ::mavlink::MessageData;
use ::mavlink::dialects::ardupilotmega::{
    AVAILABLE_MODES_DATA, MESSAGE_INTERVAL_DATA, MavMessage, MavResult, MavSeverity,
};
use hexd_control::control::api::{BehaviorKind, Command};
use std::net::SocketAddr;
use std::time::Instant;

use super::{Done, Endpoint, Job, Peer, Reply, worker_slot};

impl Endpoint {
    pub(super) fn execute(
        &mut self,
        action: Action,
        command: u16,
        from: SocketAddr,
        sys: u8,
        comp: u8,
        now: Instant,
    ) {
        use MavResult::{
            MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_TEMPORARILY_REJECTED,
            MAV_RESULT_UNSUPPORTED,
        };
        let warn = MavSeverity::MAV_SEVERITY_WARNING;
        match action {
            Action::Supervisor { command: c, what } => {
                let job = Job {
                    command: c,
                    reply: Reply::Ack {
                        to: from,
                        command,
                        target_system: sys,
                        target_component: comp,
                        what,
                    },
                };
                if let Err(why) = self.submit(job, from, sys, now) {
                    self.ack(from, command, MAV_RESULT_TEMPORARILY_REJECTED, sys, comp);
                    self.text_to(from, warn, &format!("{what} refused: {why}"));
                }
            }
            Action::RequestMessage { msg_id, param2 } => {
                let snap = self.snapshot();
                let msgs = if msg_id == AVAILABLE_MODES_DATA::ID {
                    match param2 {
                        0.0 => (1..=BehaviorKind::ALL.len() as u8)
                            .filter_map(mapping::available_mode)
                            .collect(),
                        i if i.fract() == 0.0 && (1.0..=255.0).contains(&i) => {
                            mapping::available_mode(i as u8).into_iter().collect()
                        }
                        _ => Vec::new(),
                    }
                } else {
                    self.build(msg_id, &snap, now)
                };
                if msgs.is_empty() && !Self::ever_built(msg_id) {
                    // A message hexd never sends (MAVSDK asks for HOME_POSITION every 2 s until
                    // it has one): UNSUPPORTED, without a STATUSTEXT each time.
                    self.ack(from, command, MAV_RESULT_UNSUPPORTED, sys, comp);
                } else if msgs.is_empty() {
                    self.ack(from, command, MAV_RESULT_DENIED, sys, comp);
                    self.text_to(from, warn, &format!("message {msg_id} not available"));
                } else {
                    self.ack(from, command, MAV_RESULT_ACCEPTED, sys, comp);
                    for m in &msgs {
                        self.send_to(from, m);
                    }
                }
            }
            Action::SetInterval {
                msg_id,
                interval_us,
            } => match self
                .peers
                .entry(from)
                .or_insert_with(|| Peer::new(now))
                .streams
                .set_interval(msg_id, interval_us, now)
            {
                Ok(()) => self.ack(from, command, MAV_RESULT_ACCEPTED, sys, comp),
                Err(e) => {
                    self.ack(from, command, MAV_RESULT_DENIED, sys, comp);
                    self.text_to(from, warn, &format!("set interval refused: {e}"));
                }
            },
            Action::GetInterval(msg_id) => {
                let m = MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                    interval_us: self
                        .peers
                        .get(&from)
                        .map(|p| p.streams.interval_us(msg_id))
                        .unwrap_or_else(|| Streams::new(now).interval_us(msg_id)),
                    message_id: msg_id.min(u16::MAX as u32) as u16,
                });
                self.ack(from, command, MAV_RESULT_ACCEPTED, sys, comp);
                self.send_to(from, &m);
            }
            Action::ChangeSpeed(req) => {
                let speed = mapping::speed_fraction(req, self.nominal_walk_speed_m_s());
                let walk = Command::Walk {
                    speed,
                    turn: self.walk_cmd.1,
                };
                self.walk_cmd = (speed, self.walk_cmd.1);
                let action = Action::Supervisor {
                    command: walk,
                    what: "change speed",
                };
                self.execute(action, command, from, sys, comp, now);
            }
            Action::Invalid(reason) => {
                self.ack(from, command, MAV_RESULT_DENIED, sys, comp);
                self.text_to(from, warn, &reason);
            }
            Action::Refuse { result, reason } => {
                self.ack(from, command, result, sys, comp);
                self.text_to(from, warn, &reason);
            }
            Action::Unsupported => self.ack(from, command, MAV_RESULT_UNSUPPORTED, sys, comp),
        }
    }

    /// Queue a supervisor request from `from` (system `sys`) and start what can start. The
    /// ground station's requests have their own lane; another peer's are rate-limited.
    pub(super) fn submit(
        &mut self,
        job: Job,
        from: SocketAddr,
        sys: u8,
        now: Instant,
    ) -> Result<(), queue::Refused> {
        let gcs = self.identity.is_gcs_id(sys)
            || (self.verifier.is_some() && self.stations.get(from).is_some_and(|s| s.is_gcs()));
        let safety = queue::is_safety(&job.command);
        if !gcs
            && let Some(p) = self.peers.get_mut(&from)
            && !p.commands.allow(now)
        {
            self.stats.rate_limited += 1;
            return Err(queue::Refused::PeerFull);
        }
        if let Err((_, why)) = self.queue.push(from, gcs, safety, job) {
            self.stats.rate_limited += 1;
            return Err(why);
        }
        self.dispatch();
        Ok(())
    }

    /// Hand every request that can start to its worker.
    pub(super) fn dispatch(&mut self) {
        for (w, _, job) in self.queue.dispatch() {
            // Capacity 1 and one request per worker at a time: this fails only if the worker
            // is gone (it ends with the endpoint).
            if let Err(e) = self.workers[worker_slot(w)].try_send(job) {
                tracing::warn!(error = %e, "mavlink worker gone");
                self.queue.finished(w);
            }
        }
    }

    pub(super) fn on_done(&mut self, done: Done, now: Instant) {
        self.queue.finished(done.worker);
        self.dispatch();
        match done.reply {
            Reply::Ack {
                to,
                command,
                target_system,
                target_component,
                what,
            } => {
                let result = mapping::ack_result(&done.outcome);
                self.ack(to, command, result, target_system, target_component);
                if let Err(r) = &done.outcome {
                    self.text_to(
                        to,
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &mapping::refusal_text(what, r),
                    );
                }
            }
            Reply::Param { to, index, value } => {
                let snap = done.snapshot.unwrap_or_else(|| self.snapshot());
                match &done.outcome {
                    // Every station learns the new value, as ArduPilot does.
                    Ok(()) => {
                        if let Some(m) = wire_params::param_value_with(&snap.params, index, value) {
                            self.broadcast(&m, now);
                            if !self.targets(now).contains(&to) {
                                self.send_to(to, &m);
                            }
                        }
                    }
                    Err(r) => {
                        if let Some(m) = wire_params::param_value(&snap.params, index) {
                            self.send_to(to, &m);
                        }
                        self.text_to(
                            to,
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &mapping::refusal_text("param set", r),
                        );
                    }
                }
            }
        }
    }
}
