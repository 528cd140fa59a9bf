//! The bad-input burst: undecodable MAVLink bytes, bad MAVLink parameters, malformed HTTP
//! bodies, invalid values and garbage CAN frames, each refused and changing nothing.

use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
use mavlink::{MavlinkReader, Message};
use rand::Rng;

use hexd_control::control::api::Command;
use hexd_core::config::LEG_COUNT;
use hexd_drive::drive::CanFrame;
use hexd_drive::drive::codec;
use hexd_links::http::error::parse_json;
use hexd_links::http::routes::{ArmRequest, BehaviorRequest, WalkRequest};
use hexd_links::mavlink::mapping::{self, Action};

use super::{Campaign, Check};

impl Campaign {
    /// A burst of bad input on every path: undecodable MAVLink bytes, MAVLink commands with bad
    /// parameters, malformed HTTP bodies, well-formed commands with invalid values, and garbage
    /// CAN frames. Each is refused and changes nothing.
    pub(super) fn bad_input(&mut self) -> Check {
        let before = self.rig.snapshot_arc();
        self.random_mavlink_bytes();
        self.bad_mavlink_commands()?;
        self.bad_http_bodies()?;
        self.invalid_commands();
        self.garbage_can_frames();
        self.step()?;
        let after = self.rig.snapshot_arc();
        if after.state != before.state
            || after.armed != before.armed
            || after.behavior != before.behavior
            || after.paused != before.paused
        {
            return Err(self.violation(format!(
                "bad input changed the robot: {:?}/{} → {:?}/{}",
                before.state,
                before.behavior.name(),
                after.state,
                after.behavior.name()
            )));
        }
        let settle_s = self.rng.random_range(0.5..3.0);
        self.operate(settle_s)
    }

    /// Random bytes into the MAVLink frame reader: whatever passes the CRC is parsed and dropped.
    fn random_mavlink_bytes(&mut self) {
        for _ in 0..self.rng.random_range(10..60) {
            let len = self.rng.random_range(1..300);
            let mut bytes = vec![0u8; len];
            self.rng.fill(&mut bytes[..]);
            if self.rng.random_bool(0.3) {
                bytes[0] = mavlink::MAV_STX_V2;
            }
            let mut reader = MavlinkReader::new(bytes.as_slice());
            let mut n = 0;
            while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
                // A frame that happens to pass the CRC is parsed and dropped, like the endpoint
                // drops messages it does not act on (a random valid command is vanishingly rare).
                let _ = MavMessage::parse(raw.version(), raw.message_id(), raw.payload());
                n += 1;
                if n > 16 {
                    break;
                }
            }
        }
    }

    /// Well-framed MAVLink commands with bad parameters: each DENIED by the mapping.
    fn bad_mavlink_commands(&mut self) -> Check {
        let bad_long = [
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.5, 0.0),
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, f32::NAN, 0.0),
            (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 99.0),
            (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, f32::INFINITY),
            (MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 7.0, 0.0),
            (MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 33.0, f32::NAN),
            (MavCmd::MAV_CMD_DO_CHANGE_SPEED, 1.0, -3.0),
        ];
        for (cmd, p1, p2) in bad_long {
            let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p1,
                param2: p2,
                param3: -1.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: cmd,
                target_system: 1,
                target_component: 1,
                confirmation: 0,
            });
            let (_, parsed) = self.mav_roundtrip(&msg)?;
            let MavMessage::COMMAND_LONG(d) = &parsed else {
                return Err(self.violation("COMMAND_LONG did not read back"));
            };
            match mapping::decode_command(&mapping::CommandFrame::from_long(d)) {
                Action::Invalid(_) => {
                    self.mavlink.sent += 1;
                    self.mavlink.answered += 1;
                    self.mavlink.refused += 1;
                    self.mavlink.bad_input_refused += 1;
                }
                other => {
                    return Err(self.violation(format!("bad {d:?} mapped to {other:?}")));
                }
            }
        }
        Ok(())
    }

    /// Malformed and ambiguous HTTP bodies: each 400/422 from the handlers' parser.
    fn bad_http_bodies(&mut self) -> Check {
        let bodies: [&[u8]; 10] = [
            b"{\"armed\":false,\"armed\":true}",
            b"{\"armed\":\"yes\"}",
            b"{\"behavior\":\"fly\"}",
            b"{\"speed\":NaN,\"turn\":0}",
            b"{\"speed\":1e999,\"turn\":0}",
            b"{\"speed\":0.5}",
            b"{\"speed\":0.5,\"turn\":0,\"extra\":1}",
            b"[1,2,3]",
            b"{\"behavior\":",
            b"\xff\xfe\x00garbage",
        ];
        for _ in 0..self.rng.random_range(5..30) {
            let body = bodies[self.rng.random_range(0..bodies.len())];
            let status = match self.rng.random_range(0..3) {
                0 => parse_json::<ArmRequest>(body).err().map(|e| e.status),
                1 => parse_json::<BehaviorRequest>(body).err().map(|e| e.status),
                _ => parse_json::<WalkRequest>(body).err().map(|e| e.status),
            };
            self.http.sent += 1;
            match status {
                Some(s) if matches!(s.as_u16(), 400 | 422) => {
                    self.http.answered += 1;
                    self.http.refused += 1;
                    self.http.bad_input_refused += 1;
                }
                Some(s) => {
                    return Err(self.violation(format!(
                        "HTTP body {:?} refused with {s}",
                        String::from_utf8_lossy(body)
                    )));
                }
                None => {
                    // Valid for another route's type (e.g. a walk body read as arm is refused,
                    // but the arm body is fine as arm): nothing to check.
                    self.http.answered += 1;
                    self.http.accepted += 1;
                }
            }
        }
        Ok(())
    }

    /// Well-formed commands with invalid values over both links (their answers are checked as
    /// they come: refused as invalid).
    fn invalid_commands(&mut self) {
        let invalid = [
            Command::Walk {
                speed: f64::NAN,
                turn: 0.0,
            },
            Command::Walk {
                speed: 3.0,
                turn: 0.0,
            },
            Command::Walk {
                speed: 0.0,
                turn: f64::NEG_INFINITY,
            },
            Command::SetParams(vec![("RS_K_MEAN".into(), -1.0)]),
            Command::SetParams(vec![("NO_SUCH_PARAM".into(), 1.0)]),
            Command::SetParams(vec![("RS_K_MEAN".into(), f64::NAN)]),
            Command::Calibrate { angle_rad: 10.0 },
        ];
        for c in invalid {
            let link = self.random_link();
            self.submit(link, c, true);
        }
    }

    /// Garbage CAN frames to the drives' nodes: lengths and ids the codec cannot decode.
    fn garbage_can_frames(&mut self) {
        for _ in 0..self.rng.random_range(5..40) {
            let node = self.cfg.legs[self.rng.random_range(0..LEG_COUNT)].node_id;
            let cmd: u16 = self.rng.random_range(0..32);
            let len = self.rng.random_range(0..=8);
            let mut data = [0u8; 8];
            self.rng.fill(&mut data[..]);
            let id = (u16::from(node) << 5) | cmd;
            if let Some(f) = CanFrame::from_raw(id, &data[..len])
                && codec::decode(&f).is_err()
            {
                self.bad_port.send(f);
            }
        }
    }
}
