//! The links in the loop: MAVLink frames written and read back through the dialect and the
//! endpoint's mapping, HTTP bodies through the handlers' parser, the answers counted per link,
//! and the random operator commands.

#[allow(deprecated)]
use mavlink::dialects::ardupilotmega::SET_MODE_DATA;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MANUAL_CONTROL_DATA, MavCmd, MavMessage, MavModeFlag,
};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, Message};
use rand::Rng;

use hexd_control::control::api::{Command, CommandOutcome, CommandSource, SystemState};
use hexd_core::behavior::BehaviorKind;
use hexd_links::http::error::parse_json;
use hexd_links::http::routes::{ArmRequest, BehaviorRequest, WalkRequest};
use hexd_links::mavlink::mapping::{self, Action};

use super::{Campaign, Check, Link, Pending, Violation};

impl Campaign {
    pub(super) fn mav_header(&mut self) -> MavHeader {
        self.mav_seq = self.mav_seq.wrapping_add(1);
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.mav_seq,
        }
    }

    /// Write a MAVLink 2 frame as a ground station would and read it back with the endpoint's
    /// frame reader and dialect parser.
    pub(super) fn mav_roundtrip(
        &mut self,
        msg: &MavMessage,
    ) -> Result<(MavHeader, MavMessage), Violation> {
        let header = self.mav_header();
        self.mav_roundtrip_as(header, msg)
    }

    /// [`Campaign::mav_roundtrip`] with a given header (another peer's system id).
    pub(super) fn mav_roundtrip_as(
        &mut self,
        header: MavHeader,
        msg: &MavMessage,
    ) -> Result<(MavHeader, MavMessage), Violation> {
        let mut buf = Vec::with_capacity(64);
        if let Err(e) = mavlink::write_v2_msg(&mut buf, header, msg) {
            return Err(self.violation(format!("cannot encode {}: {e}", msg.message_name())));
        }
        let mut reader = MavlinkReader::new(buf.as_slice());
        let parsed = reader
            .read_any_raw_message::<MavMessage>()
            .ok()
            .and_then(|raw| {
                MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload()).ok()
            });
        match parsed {
            Some(m) => Ok((header, m)),
            None => Err(self.violation(format!(
                "the frame reader did not read back a {}",
                msg.message_name()
            ))),
        }
    }

    pub(super) fn submit(&mut self, link: Link, command: Command, expect_invalid: bool) {
        let what = format!("{link:?} {command:?}");
        let source = match link {
            Link::Http => CommandSource::Http,
            Link::Mavlink => CommandSource::Mavlink,
        };
        if let Command::Walk { speed, turn } = command
            && !expect_invalid
        {
            self.last_walk = (speed, turn);
        }
        let rx = self.rig.submit(command, source);
        match link {
            Link::Http => self.http.sent += 1,
            Link::Mavlink => self.mavlink.sent += 1,
        }
        self.pending.push(Pending {
            link,
            rx,
            expect_invalid,
            what,
        });
    }

    /// An HTTP command: its JSON body through the handlers' parser into their command.
    pub(super) fn http_command(&mut self, command: &Command) -> Check {
        let body = match command {
            Command::SetBehavior(b) => format!("{{\"behavior\":\"{}\"}}", b.name()),
            Command::Arm(a) => format!("{{\"armed\":{a}}}"),
            Command::Walk { speed, turn } => {
                serde_json::json!({ "speed": speed, "turn": turn }).to_string()
            }
            other => {
                // Bodiless routes (POST /pause, /resume) and the rest go straight in.
                self.submit(Link::Http, other.clone(), false);
                return Ok(());
            }
        };
        let parsed = match command {
            Command::SetBehavior(_) => parse_json::<BehaviorRequest>(body.as_bytes())
                .map(|r| Command::SetBehavior(r.behavior)),
            Command::Arm(_) => {
                parse_json::<ArmRequest>(body.as_bytes()).map(|r| Command::Arm(r.armed))
            }
            _ => parse_json::<WalkRequest>(body.as_bytes()).map(|r| Command::Walk {
                speed: r.speed,
                turn: r.turn,
            }),
        };
        // serde_json's default float parser may be one ulp off on 17-digit numbers (its
        // `float_roundtrip` feature is not enabled); a walk speed one ulp off is the same.
        let same = |a: &Command, b: &Command| match (a, b) {
            (
                Command::Walk { speed, turn },
                Command::Walk {
                    speed: s2,
                    turn: t2,
                },
            ) => (speed - s2).abs() <= 1e-12 && (turn - t2).abs() <= 1e-12,
            _ => a == b,
        };
        match parsed {
            Ok(c) if same(&c, command) => {
                self.submit(Link::Http, c, false);
                Ok(())
            }
            Ok(c) => Err(self.violation(format!("HTTP body {body} parsed as {c:?}"))),
            Err(e) => Err(self.violation(format!("HTTP body {body} refused: {}", e.message))),
        }
    }

    /// A MAVLink command: the frame a ground station sends for it, through the endpoint's
    /// reader, parser and mapping. (SET_MODE is deprecated in favour of DO_SET_MODE, but ground
    /// stations still send it and the endpoint answers it.)
    #[allow(deprecated)]
    pub(super) fn mavlink_command(&mut self, command: &Command) -> Check {
        let long = |cmd: MavCmd, p1: f32, p2: f32| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p1,
                param2: p2,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: cmd,
                target_system: 1,
                target_component: 1,
                confirmation: 0,
            })
        };
        let msg = match command {
            Command::SetBehavior(b) => {
                if self.rng.random_bool(0.5) {
                    long(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        1.0,
                        mapping::custom_mode(*b) as f32,
                    )
                } else {
                    MavMessage::SET_MODE(SET_MODE_DATA {
                        custom_mode: mapping::custom_mode(*b),
                        target_system: 1,
                        base_mode: MavModeFlag::empty(),
                    })
                }
            }
            Command::Arm(a) => long(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                if *a { 1.0 } else { 0.0 },
                0.0,
            ),
            Command::Pause => long(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0, 0.0),
            Command::Resume => long(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0, 0.0),
            Command::Walk { speed, turn } => MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x: (speed * 1000.0).round() as i16,
                y: 0,
                z: 500,
                r: (-turn * 1000.0).round() as i16,
                buttons: 0,
                target: 1,
                ..Default::default()
            }),
            other => {
                self.submit(Link::Mavlink, other.clone(), false);
                return Ok(());
            }
        };
        let (_, parsed) = self.mav_roundtrip(&msg)?;
        let mapped = match &parsed {
            MavMessage::COMMAND_LONG(d) => {
                match mapping::decode_command(&mapping::CommandFrame::from_long(d)) {
                    Action::Supervisor { command, .. } => Some(command),
                    other => return Err(self.violation(format!("{d:?} mapped to {other:?}"))),
                }
            }
            MavMessage::SET_MODE(d) => match mapping::set_mode_action(d.custom_mode) {
                Action::Supervisor { command, .. } => Some(command),
                other => return Err(self.violation(format!("{d:?} mapped to {other:?}"))),
            },
            MavMessage::MANUAL_CONTROL(d) => Some(mapping::manual_control_walk(d)),
            _ => None,
        };
        match mapped {
            Some(c) => {
                self.submit(Link::Mavlink, c, false);
                Ok(())
            }
            None => Err(self.violation(format!("{parsed:?} did not map to a command"))),
        }
    }

    pub(super) fn send(&mut self, link: Link, command: Command) -> Check {
        match link {
            Link::Http => self.http_command(&command),
            Link::Mavlink => self.mavlink_command(&command),
        }
    }

    pub(super) fn random_link(&mut self) -> Link {
        if self.rng.random_bool(0.5) {
            Link::Http
        } else {
            Link::Mavlink
        }
    }

    /// Send one command over a random link and run the cycle that takes it; its answer.
    pub(super) fn command_now(&mut self, command: Command) -> Result<CommandOutcome, Violation> {
        let link = self.random_link();
        self.send(link, command.clone())?;
        // Take the answer before `step` counts it, to return it.
        let Some(mut p) = self.pending.pop() else {
            return Err(self.violation("no command pending"));
        };
        self.gcs_tick()?;
        self.rig.step();
        let outcome = match p.rx.try_recv() {
            Ok(o) => o,
            Err(_) => return Err(self.violation(format!("{} was not answered", p.what))),
        };
        let counts = match link {
            Link::Http => &mut self.http,
            Link::Mavlink => &mut self.mavlink,
        };
        counts.answered += 1;
        if outcome.is_ok() {
            counts.accepted += 1;
        } else {
            counts.refused += 1;
        }
        self.check_answers()?;
        self.check_reactions()?;
        self.check_limits()?;
        Ok(outcome)
    }

    pub(super) fn must(&mut self, command: Command) -> Check {
        match self.command_now(command.clone())? {
            Ok(()) => Ok(()),
            Err(r) => Err(self.violation(format!("{command:?} refused: {}", r.reason))),
        }
    }

    pub(super) fn random_command(&mut self) -> Command {
        let r: f64 = self.rng.random();
        let behaviors = [
            BehaviorKind::Sit,
            BehaviorKind::Stand,
            BehaviorKind::ReactiveStand,
            BehaviorKind::Walk,
            BehaviorKind::ReactiveWalk,
        ];
        if self.rig.snapshot().state == SystemState::Fault {
            // An operator clears a fault by disarming.
            return Command::Arm(false);
        }
        if r < 0.35 {
            let speed = (self.rng.random_range(-1.0..=1.0f64) * 100.0).round() / 100.0;
            let turn = (self.rng.random_range(-1.0..=1.0f64) * 100.0).round() / 100.0;
            Command::Walk { speed, turn }
        } else if r < 0.65 {
            Command::SetBehavior(behaviors[self.rng.random_range(0..behaviors.len())])
        } else if r < 0.73 {
            Command::Pause
        } else if r < 0.81 {
            Command::Resume
        } else if r < 0.93 {
            Command::Arm(true)
        } else if r < 0.96 {
            Command::Arm(false)
        } else {
            // A valid parameter write: a value inside its range.
            let params = self.rig.snapshot_arc().params.clone();
            let tunable: Vec<_> = params
                .iter()
                .filter(|p| p.name.starts_with("RS_") || p.name.starts_with("RW_"))
                .collect();
            if tunable.is_empty() {
                return Command::Pause;
            }
            let p = tunable[self.rng.random_range(0..tunable.len())];
            let v = (p.value * self.rng.random_range(0.8..1.2)).clamp(p.min, p.max);
            Command::SetParams(vec![(p.name.clone(), v)])
        }
    }
}
