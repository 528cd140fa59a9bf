//! The flooding peer: another station's DO_SET_MODE flood through the endpoint's own request
//! queue while the ground station makes the robot safe.

use std::net::SocketAddr;

use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
use rand::Rng;
use tokio::sync::oneshot;

use hexd_control::control::api::{
    Command, CommandOutcome, CommandSource, RefusalKind, SystemState,
};
use hexd_core::behavior::BehaviorKind;
use hexd_links::mavlink::mapping::{self, Action};
use hexd_links::mavlink::queue::{self as mav_queue, Queue, TokenBucket, Worker};

use super::{Campaign, Check, FLOOD_RATE_HZ, MAX_REACTION_CYCLES, OTHER_SYSTEM_ID, Violation};

impl Campaign {
    /// The flooding peer: another station's DO_SET_MODE at [`FLOOD_RATE_HZ`] through the
    /// endpoint's own request queue for `hold_s`, and, at a random moment, the ground
    /// station's disarm, emergency stop, pause or sit. What the queue starts goes to the loop
    /// as the endpoint's workers send it; each is answered in the cycle that takes it.
    pub(super) fn flood(&mut self, hold_s: f64) -> Check {
        let flooder = SocketAddr::from(([127, 0, 0, 1], 14553));
        let dt = self.rig.dt_s();
        let per_cycle = (FLOOD_RATE_HZ * dt).ceil().max(1.0) as usize;
        let cycles = (hold_s / dt).round().max(2.0) as u64;
        let safe_at = self.rng.random_range(0..cycles / 2);
        let safe = [
            Command::Arm(false),
            Command::Estop,
            Command::Pause,
            Command::SetBehavior(BehaviorKind::Sit),
        ][self.rng.random_range(0..4)]
        .clone();
        // The endpoint's per-peer rate limit on the flooder, on simulated time.
        let mut bucket = TokenBucket::new(
            mav_queue::PEER_COMMAND_RATE_HZ,
            mav_queue::PEER_COMMAND_BURST,
        );
        // (gcs, command) queued; (worker, gcs, answer) in flight.
        let mut q: Queue<(bool, Command)> = Queue::default();
        let mut flight: Vec<(Worker, bool, oneshot::Receiver<CommandOutcome>)> = Vec::new();
        let mut gcs_sent: Option<u64> = None;
        let mut gcs_done = false;
        let mut refused = 0u64;
        for k in 0..cycles {
            // The flood: one frame through the reader and the mapping, the rest its copies.
            let command = self.flood_command()?;
            let now = self.now_instant();
            for _ in 0..per_cycle {
                let safety = mav_queue::is_safety(&command);
                if !bucket.allow(now)
                    || q.push(flooder, false, safety, (false, command.clone()))
                        .is_err()
                {
                    refused += 1;
                }
            }
            if k == safe_at {
                let gcs = self.gcs_addr;
                if q.push(gcs, true, true, (true, safe.clone())).is_err() {
                    return Err(self.violation(format!(
                        "the ground station's {safe:?} was refused during a flood"
                    )));
                }
                gcs_sent = Some(self.rig.cycles());
            }
            for (w, _, (gcs, command)) in q.dispatch() {
                if gcs && gcs_sent != Some(self.rig.cycles()) {
                    return Err(self.violation(format!(
                        "the ground station's {safe:?} waited behind the flood"
                    )));
                }
                let rx = self.rig.submit(command, CommandSource::Mavlink);
                self.mavlink.sent += 1;
                flight.push((w, gcs, rx));
            }
            self.step()?;
            for (w, gcs, mut rx) in std::mem::take(&mut flight) {
                let outcome = match rx.try_recv() {
                    Ok(o) => o,
                    Err(_) => {
                        return Err(
                            self.violation("a flooded request was not answered in its cycle")
                        );
                    }
                };
                q.finished(w);
                self.mavlink.answered += 1;
                if outcome.is_ok() {
                    self.mavlink.accepted += 1;
                } else {
                    self.mavlink.refused += 1;
                }
                if !gcs {
                    continue;
                }
                gcs_done = true;
                let waited = self.rig.cycles() - gcs_sent.unwrap_or(0);
                let s = self.rig.snapshot_arc();
                let landed = match (&safe, &outcome) {
                    (Command::Arm(false), Ok(())) => !s.armed,
                    (Command::Estop, Ok(())) => s.state == SystemState::Fault,
                    (Command::Arm(false) | Command::Estop, Err(_)) => false,
                    // Pause and sit: the supervisor's own answer (the flood may have changed
                    // the behavior first); never "busy" or "unavailable".
                    (_, Err(r)) => !matches!(
                        r.kind,
                        RefusalKind::Unavailable | RefusalKind::TemporarilyRejected
                    ),
                    (_, Ok(())) => true,
                };
                if !landed || waited > MAX_REACTION_CYCLES {
                    return Err(self.violation(format!(
                        "the ground station's {safe:?} during a flood: {outcome:?} after {waited} cycles"
                    )));
                }
                self.note_reaction(waited);
                self.mark_detected();
            }
        }
        if !gcs_done {
            return Err(self.violation(format!(
                "the ground station's {safe:?} was not answered during the flood"
            )));
        }
        if refused == 0 {
            return Err(self.violation("the flood was never refused: no flood"));
        }
        Ok(())
    }

    /// The flooding peer's DO_SET_MODE, one frame through the reader and the mapping. It asks for
    /// the mode the robot is in: what is measured is the queue, not how the behaviors take a mode
    /// change every 50 ms (the most the rate limit lets through).
    fn flood_command(&mut self) -> Result<Command, Violation> {
        let mode = self.rig.snapshot().behavior;
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            param2: mapping::custom_mode(mode) as f32,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 1,
            ..COMMAND_LONG_DATA::DEFAULT
        });
        let mut header = self.mav_header();
        header.system_id = OTHER_SYSTEM_ID;
        let (_, parsed) = self.mav_roundtrip_as(header, &msg)?;
        let Some(command) = (match &parsed {
            MavMessage::COMMAND_LONG(d) => {
                match mapping::decode_command(&mapping::CommandFrame::from_long(d)) {
                    Action::Supervisor { command, .. } => Some(command),
                    _ => None,
                }
            }
            _ => None,
        }) else {
            return Err(self.violation(format!("{parsed:?} did not map to a command")));
        };
        Ok(command)
    }
}
