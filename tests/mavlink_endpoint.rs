//! The MAVLink endpoint on 127.0.0.1:0, driven by a Rust-side MAVLink client socket, against
//! the real control loop: supervisor, controller, drive layer and codec on the simulated drives,
//! in lockstep (`common::SimLoop`, shared with `tests/http_api.rs`). Every ACK result here is
//! the supervisor's own answer; the last test walks the transition table through both links and
//! checks they agree with each other and with the supervisor. Every wait is bounded.

mod common;

use common::{Answers, LinkOp, LinkState, Options, SimLoop};
use hexd::config::Config;
use hexd::control::api::{BehaviorKind, Command, CommandOutcome, RefusalKind};
use mavlink::dialects::ardupilotmega::{
    COMMAND_INT_DATA, COMMAND_LONG_DATA, FILE_TRANSFER_PROTOCOL_DATA, HEARTBEAT_DATA,
    MANUAL_CONTROL_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_LIST_DATA,
    MavAutopilot, MavCmd, MavMessage, MavMissionResult, MavMissionType, MavModeFlag, MavParamType,
    MavState, MavSysStatusSensor, MavType, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA,
    PARAM_SET_DATA, RC_CHANNELS_OVERRIDE_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, Message, SigningConfig, SigningData};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::sync::oneshot;
use tokio::time::{Instant, timeout};

// ------------------------------------------------------------------ harness

/// The endpoint on 127.0.0.1:0 in front of the shared double.
struct Harness {
    server: SocketAddr,
    sim: SimLoop,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl Harness {
    /// Every command the loop received, in order.
    fn commands(&self) -> Vec<Command> {
        self.sim.received()
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        self.task.abort();
    }
}

/// The simulated robot's configuration with the endpoint on an ephemeral loopback port.
fn test_config() -> Config {
    let mut cfg = common::sim_config();
    cfg.mavlink.listen = "127.0.0.1:0".into();
    cfg
}

/// The MAVLink link's bounded wait for the loop's answer.
const COMMAND_TIMEOUT: Duration = Duration::from_millis(500);

/// The endpoint in front of the real loop in standby (disarmed, sitting).
async fn start(cfg: Config) -> Harness {
    let options = Options {
        command_timeout: COMMAND_TIMEOUT,
        ..Options::default()
    };
    start_on(cfg.clone(), SimLoop::standby_with(&cfg, options)).await
}

/// The endpoint in front of `sim`.
async fn start_on(cfg: Config, sim: SimLoop) -> Harness {
    let link = sim.link();
    let socket = hexd::mavlink::bind(&cfg.mavlink).await.unwrap();
    let server = socket.local_addr().unwrap();
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let r = hexd::mavlink::run(cfg, socket, link, async {
            let _ = stop_rx.await;
        })
        .await;
        assert!(r.is_ok(), "{r:?}");
    });
    Harness {
        server,
        sim,
        stop: Some(stop_tx),
        task,
    }
}

// ------------------------------------------------------------------ client

/// One received frame: id, raw payload (for ids the dialect cannot hold) and the parse.
#[derive(Debug)]
struct Rx {
    id: u32,
    payload: Vec<u8>,
    signed: bool,
    msg: Option<MavMessage>,
}

impl Rx {
    /// COMMAND_ACK (command, result) read from the raw payload (zero-extended).
    fn ack(&self) -> Option<(u16, u8)> {
        if self.id != 77 {
            return None;
        }
        let mut p = [0u8; 10];
        let n = self.payload.len().min(10);
        p[..n].copy_from_slice(&self.payload[..n]);
        Some((u16::from_le_bytes([p[0], p[1]]), p[2]))
    }
}

struct Client {
    sock: UdpSocket,
    server: SocketAddr,
    seq: u8,
    signing: Option<SigningData>,
}

const ACCEPTED: u8 = 0;
const TEMPORARILY_REJECTED: u8 = 1;
const DENIED: u8 = 2;
const UNSUPPORTED: u8 = 3;
const FAILED: u8 = 4;

impl Client {
    async fn new(server: SocketAddr) -> Client {
        Client {
            sock: UdpSocket::bind("127.0.0.1:0").await.unwrap(),
            server,
            seq: 0,
            signing: None,
        }
    }

    async fn send(&mut self, msg: &MavMessage) {
        self.send_version(msg, MavlinkVersion::V2).await
    }

    async fn send_version(&mut self, msg: &MavMessage, version: MavlinkVersion) {
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = Vec::new();
        mavlink::write_versioned_msg_signed(&mut buf, version, header, msg, self.signing.as_ref())
            .unwrap();
        self.sock.send_to(&buf, self.server).await.unwrap();
    }

    async fn send_raw(&self, bytes: &[u8]) {
        self.sock.send_to(bytes, self.server).await.unwrap();
    }

    async fn heartbeat(&mut self) {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
        .await
    }

    async fn command(&mut self, command: MavCmd, p1: f32, p2: f32) {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            command,
            target_system: 1,
            target_component: 1,
            ..COMMAND_LONG_DATA::DEFAULT
        }))
        .await
    }

    /// COMMAND_LONG with all seven parameters (stock clients send NaN for "not given").
    async fn command7(&mut self, command: MavCmd, p: [f32; 7]) {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }))
        .await
    }

    /// The result of the next MISSION_ACK.
    async fn mission_ack(&self) -> Option<MavMissionResult> {
        self.wait(Duration::from_secs(2), |rx| match &rx.msg {
            Some(MavMessage::MISSION_ACK(d)) => Some(d.mavtype),
            _ => None,
        })
        .await
    }

    /// The PREARM_CHECK health bit of the next SYS_STATUS.
    async fn prearm_healthy(&self) -> Option<bool> {
        self.wait(Duration::from_secs(3), |rx| match &rx.msg {
            Some(MavMessage::SYS_STATUS(d)) => Some(
                d.onboard_control_sensors_health
                    .contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK),
            ),
            _ => None,
        })
        .await
    }

    /// Receive until `pred` matches or `within` passes.
    async fn wait<T>(&self, within: Duration, mut pred: impl FnMut(&Rx) -> Option<T>) -> Option<T> {
        let deadline = Instant::now() + within;
        let mut buf = vec![0u8; 65536];
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            let Ok(Ok((n, _))) = timeout(left, self.sock.recv_from(&mut buf)).await else {
                return None;
            };
            let mut r = MavlinkReader::new(&buf[..n]);
            while let Ok(raw) = r.read_any_raw_message::<MavMessage>() {
                let signed = match &raw {
                    mavlink::MAVLinkMessageRaw::V2(m) => m.incompatibility_flags() & 1 != 0,
                    _ => false,
                };
                let rx = Rx {
                    id: raw.message_id(),
                    payload: raw.payload().to_vec(),
                    signed,
                    msg: MavMessage::parse(raw.version(), raw.message_id(), raw.payload()).ok(),
                };
                if let Some(t) = pred(&rx) {
                    return Some(t);
                }
            }
        }
    }

    async fn ack_for(&self, command: u16) -> Option<u8> {
        self.wait(Duration::from_secs(2), |rx| {
            rx.ack().filter(|(c, _)| *c == command).map(|(_, r)| r)
        })
        .await
    }

    async fn custom_mode(&self) -> Option<u32> {
        self.wait(Duration::from_secs(3), |rx| match &rx.msg {
            Some(MavMessage::HEARTBEAT(h)) => Some(h.custom_mode),
            _ => None,
        })
        .await
    }

    /// The first STATUSTEXT (its 50-byte chunks joined, MAVLink 2 `id`/`chunk_seq`) that
    /// contains `contains`, within 2 s.
    async fn statustext(&self, contains: &str) -> Option<String> {
        self.text_where(Duration::from_secs(2), |t| t.contains(contains))
            .await
    }

    /// The first STATUSTEXT, chunks joined, for which `pred` holds (checked as chunks arrive).
    async fn text_where(
        &self,
        within: Duration,
        mut pred: impl FnMut(&str) -> bool,
    ) -> Option<String> {
        let mut texts: std::collections::HashMap<u16, String> = Default::default();
        self.wait(within, |rx| match &rx.msg {
            Some(MavMessage::STATUSTEXT(t)) => {
                let chunk = String::from_utf8_lossy(t.text.as_ref())
                    .trim_end_matches('\0')
                    .to_string();
                let text = texts.entry(t.id).or_default();
                if t.id == 0 || t.chunk_seq == 0 {
                    text.clear();
                }
                text.push_str(&chunk);
                let text = text.clone();
                pred(&text).then_some(text)
            }
            _ => None,
        })
        .await
    }
}

const SET_MODE: u16 = MavCmd::MAV_CMD_DO_SET_MODE as u16;
const ARM: u16 = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
const PAUSE: u16 = MavCmd::MAV_CMD_DO_PAUSE_CONTINUE as u16;

// ------------------------------------------------------------------ tests

#[tokio::test]
async fn heartbeat_modes_and_ack_results() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    // pymavlink starts with MAVLink 1: accept it.
    c.send_version(
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            ..HEARTBEAT_DATA::DEFAULT
        }),
        MavlinkVersion::V1,
    )
    .await;
    let hb = c
        .wait(Duration::from_secs(3), |rx| match &rx.msg {
            Some(MavMessage::HEARTBEAT(h)) => Some(h.clone()),
            _ => None,
        })
        .await
        .expect("heartbeat");
    assert_eq!(hb.custom_mode, 0);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_GROUND_ROVER);
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
    assert!(
        !hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );

    // Denied by the supervisor (disarmed) → DENIED plus the reason.
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 1.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(DENIED));
    let t = c.statustext("mode change refused").await.expect("reason");
    assert!(t.contains("disarmed: arm before stand"), "{t}");

    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        .await;
    assert_eq!(c.ack_for(ARM).await, Some(ACCEPTED));
    // Out of sit only into the open-loop stand: walk and reactive stand are DENIED (waiting
    // would not help; stand first), with the supervisor's reason.
    for (mode, first) in [(100.0, "walking starts"), (4.0, "reactive_stand starts")] {
        c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, mode).await;
        assert_eq!(c.ack_for(SET_MODE).await, Some(DENIED), "mode {mode}");
        let t = c
            .text_where(Duration::from_secs(2), |t| t.contains("stand first"))
            .await
            .expect("reason");
        assert!(t.contains(first), "{t}");
    }
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 1.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    // The supervisor's event arrives as a STATUSTEXT (ASCII arrows).
    assert!(
        c.statustext("behavior sit -> stand (mavlink)")
            .await
            .is_some()
    );
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    assert!(
        c.statustext("behavior stand -> reactive_stand (mavlink)")
            .await
            .is_some()
    );
    let hb = c
        .wait(Duration::from_secs(3), |rx| match &rx.msg {
            Some(MavMessage::HEARTBEAT(h)) if h.custom_mode == 4 => Some(h.clone()),
            _ => None,
        })
        .await
        .expect("heartbeat follows the mode");
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
    // Invalid parameter → DENIED without reaching the loop.
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 9.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(DENIED));
    // Walk, pause (→ reactive stand), continue (→ walk again).
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 100.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    c.command(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0, 0.0).await;
    assert_eq!(c.ack_for(PAUSE).await, Some(ACCEPTED));
    assert_eq!(c.custom_mode().await, Some(4));
    // A station that repeats the mode its HEARTBEAT shows (HOLD, 4) keeps the pause.
    for _ in 0..2 {
        c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0).await;
        assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    }
    assert!(h.sim.snapshot().paused, "a repeated HOLD must not un-pause");
    assert_eq!(c.custom_mode().await, Some(4));
    c.command(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0, 0.0).await;
    assert_eq!(c.ack_for(PAUSE).await, Some(ACCEPTED));
    assert_eq!(c.custom_mode().await, Some(100));
    // COMMAND_INT works the same.
    c.send(&MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param2: 1.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        ..COMMAND_INT_DATA::DEFAULT
    }))
    .await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    let cmds = h.commands();
    assert!(cmds.contains(&Command::Pause) && cmds.contains(&Command::Resume));
    assert!(
        !cmds.contains(&Command::SetBehavior(BehaviorKind::Sit)),
        "custom mode 9 must not reach the loop as anything"
    );
}

/// What MAVSDK 4.1.0 and QGroundControl send for their stock actions (as captured from MAVSDK on
/// the wire: NaN for parameters it does not set), against the real loop: hold stands, land sits,
/// kill disarms, termination is the emergency stop, navigation is refused with a reason, the
/// PREARM_CHECK bit says whether an arm would be accepted, and every command gets its ACK.
#[tokio::test]
async fn stock_client_actions_against_the_loop() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    let nan = f32::NAN;
    // Standby with every drive answering: armable.
    assert_eq!(c.prearm_healthy().await, Some(true));
    c.command7(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, nan, nan, nan, nan, nan, nan],
    )
    .await;
    assert_eq!(c.ack_for(ARM).await, Some(ACCEPTED));
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 129.0, 1.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    // A speed from a stand: accepted, and it starts nothing.
    c.command7(
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1.0, 0.3, -1.0, 0.0, nan, nan, nan],
    )
    .await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_DO_CHANGE_SPEED as u16).await,
        Some(ACCEPTED)
    );
    assert_eq!(h.sim.advance(0.5).await.behavior, BehaviorKind::Stand);
    // Navigation: UNSUPPORTED with the reason, the behavior unchanged.
    for cmd in [
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavCmd::MAV_CMD_MISSION_START,
    ] {
        c.command7(cmd, [nan, 1.0, nan, 0.0, 47.0, 8.0, 2.0]).await;
        assert_eq!(c.ack_for(cmd as u16).await, Some(UNSUPPORTED), "{cmd:?}");
        assert!(c.statustext("cannot navigate").await.is_some(), "{cmd:?}");
    }
    // Rover's RTL and GUIDED as modes: DENIED, naming Rover's mode.
    for (mode, name) in [(11.0, "RTL"), (15.0, "GUIDED"), (10.0, "AUTO")] {
        c.command(MavCmd::MAV_CMD_DO_SET_MODE, 129.0, mode).await;
        assert_eq!(c.ack_for(SET_MODE).await, Some(DENIED), "{name}");
        let want = format!("(ArduPilot Rover {name}) is not a hexd mode");
        assert!(c.statustext(&want).await.is_some(), "{name}");
    }
    assert_eq!(h.sim.advance(0.1).await.behavior, BehaviorKind::Stand);
    // A position target: ignored, and the sender is told why.
    c.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx: 0.5,
            target_system: 1,
            target_component: 1,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
        },
    ))
    .await;
    assert!(
        c.statustext("position target ignored").await.is_some(),
        "told"
    );
    // Missions: every list is empty, an upload and a guided goto (MISSION_ITEM_INT with
    // current = 2) are refused at once.
    c.send(&MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        },
    ))
    .await;
    let count = c
        .wait(Duration::from_secs(2), |rx| match &rx.msg {
            Some(MavMessage::MISSION_COUNT(d)) => Some(d.clone()),
            _ => None,
        })
        .await
        .expect("MISSION_COUNT");
    assert_eq!(
        (count.count, count.mission_type, count.target_system),
        (0, MavMissionType::MAV_MISSION_TYPE_FENCE, 255)
    );
    c.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 3,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    }))
    .await;
    assert_eq!(
        c.mission_ack().await,
        Some(MavMissionResult::MAV_MISSION_UNSUPPORTED)
    );
    c.send(&MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        x: 473_977_420,
        y: 85_455_940,
        seq: 0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        current: 2,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..MISSION_ITEM_INT_DATA::DEFAULT
    }))
    .await;
    assert_eq!(
        c.mission_ack().await,
        Some(MavMissionResult::MAV_MISSION_UNSUPPORTED)
    );
    // A message hexd never sends (MAVSDK's HOME_POSITION): UNSUPPORTED.
    c.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 242.0, 0.0).await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_REQUEST_MESSAGE as u16).await,
        Some(UNSUPPORTED)
    );
    // Hold (MAVSDK's PX4-style AUTO.LOITER too): the reactive stand.
    c.command7(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [129.0, 4.0, 3.0, nan, nan, nan, nan],
    )
    .await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    assert_eq!(c.custom_mode().await, Some(4));
    assert_eq!(
        h.sim.advance(0.1).await.behavior,
        BehaviorKind::ReactiveStand
    );
    // Land: sit.
    c.command7(MavCmd::MAV_CMD_NAV_LAND, [nan; 7]).await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_NAV_LAND as u16).await,
        Some(ACCEPTED)
    );
    assert_eq!(h.sim.advance(0.1).await.behavior, BehaviorKind::Sit);
    // Kill: disarmed at once.
    c.command7(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 21196.0, nan, nan, nan, nan, nan],
    )
    .await;
    assert_eq!(c.ack_for(ARM).await, Some(ACCEPTED));
    assert!(!h.sim.advance(0.1).await.armed);
    // Flight termination: "not activated" FAILED; activated: the emergency stop, which
    // holds until a disarm, and arming is not possible meanwhile.
    let term = MavCmd::MAV_CMD_DO_FLIGHTTERMINATION;
    c.command7(term, [0.0, nan, nan, nan, nan, nan, nan]).await;
    assert_eq!(c.ack_for(term as u16).await, Some(FAILED));
    c.command7(term, [1.0, nan, nan, nan, nan, nan, nan]).await;
    assert_eq!(c.ack_for(term as u16).await, Some(ACCEPTED));
    let s = h.sim.advance(0.1).await;
    assert_eq!(
        (s.state, s.armed, s.armable),
        (hexd::control::api::SystemState::Fault, false, false)
    );
    assert!(c.statustext("emergency stop (mavlink)").await.is_some());
    let unhealthy = c
        .wait(Duration::from_secs(3), |rx| match &rx.msg {
            Some(MavMessage::SYS_STATUS(d))
                if !d
                    .onboard_control_sensors_health
                    .contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK) =>
            {
                Some(())
            }
            _ => None,
        })
        .await;
    assert!(unhealthy.is_some(), "PREARM_CHECK unhealthy in fault");
    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        .await;
    assert_eq!(c.ack_for(ARM).await, Some(DENIED));
    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0)
        .await;
    assert_eq!(c.ack_for(ARM).await, Some(ACCEPTED));
    assert!(
        h.sim.advance_until(3.0, |s| s.armable).await,
        "armable once the disarm cleared the emergency stop"
    );
    // Standard modes: position hold is hold (from sit: the supervisor's answer, stand first),
    // anything hexd does not offer FAILED.
    c.command(MavCmd::MAV_CMD_DO_SET_STANDARD_MODE, 5.0, 0.0)
        .await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_DO_SET_STANDARD_MODE as u16).await,
        Some(FAILED)
    );
    let cmds = h.commands();
    assert!(
        !cmds
            .iter()
            .any(|c| matches!(c, Command::SetBehavior(b) if b.is_walk())),
        "no walk was ever asked for: {cmds:?}"
    );
}

#[tokio::test]
async fn a_loop_that_does_not_answer_gives_failed() {
    let cfg = test_config();
    let silent = SimLoop::standby_with(
        &cfg,
        Options {
            command_timeout: COMMAND_TIMEOUT,
            answers: Answers::Never,
            ..Options::default()
        },
    );
    let h = start_on(cfg, silent).await;
    let mut c = Client::new(h.server).await;
    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        .await;
    assert_eq!(c.ack_for(ARM).await, Some(FAILED));
    assert!(c.statustext("arm refused").await.is_some());
    // Heartbeats kept flowing meanwhile.
    assert!(c.custom_mode().await.is_some());
}

#[tokio::test]
async fn unknown_and_unsupported_commands() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    // A command the dialect knows but hexd does not implement.
    c.command(MavCmd::MAV_CMD_NAV_WAYPOINT, 0.0, 0.0).await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_NAV_WAYPOINT as u16).await,
        Some(UNSUPPORTED)
    );
    // A command id the dialect does not know: build the frame by hand (COMMAND_LONG, id 76).
    for msg_id in [76u8, 75u8] {
        let mut payload = vec![0u8; if msg_id == 76 { 33 } else { 35 }];
        payload[28..30].copy_from_slice(&31999u16.to_le_bytes());
        payload[30] = 1;
        payload[31] = 1;
        let len = mavlink::utils::remove_trailing_zeroes(&payload);
        let mut frame = vec![0xFD, len as u8, 0, 0, 7, 255, 190, msg_id, 0, 0];
        frame.extend_from_slice(&payload[..len]);
        let crc = mavlink::calculate_crc(&frame[1..], MavMessage::extra_crc(msg_id as u32));
        frame.extend_from_slice(&crc.to_le_bytes());
        c.send_raw(&frame).await;
        assert_eq!(c.ack_for(31999).await, Some(UNSUPPORTED), "msg {msg_id}");
    }
    // REQUEST_MESSAGE: one AUTOPILOT_VERSION; SET_MESSAGE_INTERVAL on a non-stream: DENIED.
    c.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0, 0.0).await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_REQUEST_MESSAGE as u16).await,
        Some(ACCEPTED)
    );
    // The standard-modes protocol: all five mode names.
    c.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 435.0, 0.0).await;
    let mut names = std::collections::BTreeMap::new();
    c.wait(Duration::from_secs(2), |rx| {
        if let Some(MavMessage::AVAILABLE_MODES(m)) = &rx.msg {
            names.insert(m.custom_mode, m.mode_name.to_str().unwrap().to_string());
        }
        (names.len() == 5).then_some(())
    })
    .await
    .expect("AVAILABLE_MODES");
    assert_eq!(names[&4], "REACTIVE_STAND");
    c.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 148.0, 1000.0)
        .await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16).await,
        Some(DENIED)
    );
}

#[tokio::test]
async fn message_interval_changes_stream_rate() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    c.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 1.0, 50_000.0)
        .await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16).await,
        Some(ACCEPTED)
    );
    let mut n = 0;
    c.wait(Duration::from_millis(1000), |rx| {
        if matches!(rx.msg, Some(MavMessage::SYS_STATUS(_))) {
            n += 1;
        }
        None::<()>
    })
    .await;
    assert!(n >= 12, "SYS_STATUS at 20 Hz, got {n} in 1 s");
    c.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 1.0, -1.0)
        .await;
    assert_eq!(
        c.ack_for(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16).await,
        Some(ACCEPTED)
    );
    c.heartbeat().await;
    let got = c
        .wait(Duration::from_millis(1500), |rx| {
            matches!(rx.msg, Some(MavMessage::SYS_STATUS(_))).then_some(())
        })
        .await;
    assert!(got.is_none(), "SYS_STATUS disabled");
}

#[tokio::test]
async fn telemetry_carries_six_motors_and_power() {
    let h = start(test_config()).await;
    let snap = heat_apart_and_hold(&h.sim).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    let (mut t14, mut t58, mut volt) = (None, None, None);
    c.wait(Duration::from_secs(3), |rx| {
        match &rx.msg {
            Some(MavMessage::ESC_TELEMETRY_1_TO_4(d)) => t14 = Some(d.temperature),
            Some(MavMessage::ESC_TELEMETRY_5_TO_8(d)) => t58 = Some(d.temperature),
            Some(MavMessage::SYS_STATUS(d)) => volt = Some(d.voltage_battery),
            _ => {}
        }
        (t14.is_some() && t58.is_some() && volt.is_some()).then_some(())
    })
    .await
    .expect("telemetry");
    // °C per motor, in leg order; slots 6 and 7 do not exist.
    let c_of = |k: usize| snap.legs[k].winding_temp_c.round() as u8;
    assert_eq!(t14, Some([c_of(0), c_of(1), c_of(2), c_of(3)]));
    assert_eq!(t58, Some([c_of(4), c_of(5), 0, 0]));
    let mv = volt.expect("voltage") as f64;
    assert!(
        (mv - snap.power.bus_voltage_v * 1000.0).abs() <= 1.0,
        "{mv} mV, bus {} V",
        snap.power.bus_voltage_v
    );
}

/// Give each winding its own temperature (leg k at about 40 + 5·k °C, so a motor in the wrong
/// slot shows), let the drives report it, then hold the loop so the snapshot the endpoint
/// streams from stays the one returned.
async fn heat_apart_and_hold(sim: &SimLoop) -> std::sync::Arc<hexd::control::api::Snapshot> {
    sim.with(|rig| {
        for k in 0..6 {
            let t = rig.snapshot().legs[k].winding_temp_c;
            rig.sim_mut()
                .faults()
                .heat_motor(k, 40.0 + 5.0 * k as f64 - t);
        }
    })
    .await;
    sim.advance(0.5).await;
    sim.stall();
    tokio::time::sleep(Duration::from_millis(20)).await;
    let snap = sim.snapshot();
    for (k, l) in snap.legs.iter().enumerate() {
        let want = 40.0 + 5.0 * k as f64;
        assert!(
            (l.winding_temp_c - want).abs() < 2.0,
            "leg {k}: {} °C",
            l.winding_temp_c
        );
        assert!(l.online);
    }
    snap
}

/// The common-dialect per-motor messages QGroundControl reads: ESC_STATUS (10 Hz) and ESC_INFO
/// (1 Hz), each for index 0 (motors 0–3) and 4 (motors 4–5), temperatures in cdegC.
#[tokio::test]
async fn esc_status_and_esc_info_cover_six_motors_in_two_messages() {
    let h = start(test_config()).await;
    let snap = heat_apart_and_hold(&h.sim).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    let (mut status, mut info) = ([None, None], [None, None]);
    c.wait(Duration::from_secs(4), |rx| {
        match &rx.msg {
            Some(MavMessage::ESC_STATUS(d)) if d.index == 0 || d.index == 4 => {
                status[d.index as usize / 4] = Some(d.clone())
            }
            Some(MavMessage::ESC_INFO(d)) if d.index == 0 || d.index == 4 => {
                info[d.index as usize / 4] = Some(d.clone())
            }
            _ => {}
        }
        (status.iter().all(Option::is_some) && info.iter().all(Option::is_some)).then_some(())
    })
    .await
    .expect("ESC_STATUS and ESC_INFO for index 0 and 4");
    let [Some(i0), Some(i4)] = info else {
        unreachable!()
    };
    let cdeg = |k: usize| snap.legs[k].winding_temp_c * 100.0;
    let got: Vec<i16> = i0
        .temperature
        .iter()
        .chain(&i4.temperature[..2])
        .copied()
        .collect();
    for (k, t) in got.iter().enumerate() {
        assert!(
            (*t as f64 - cdeg(k)).abs() <= 1.0,
            "motor {k}: {t} cdegC, leg {} °C",
            cdeg(k) / 100.0
        );
    }
    assert_eq!(&i4.temperature[2..], &[0, 0], "slots 6-7 unused");
    assert_eq!((i0.count, i4.count), (6, 6));
    assert_eq!(i0.info, 0b1111, "motors 0-3 online");
    assert_eq!(i4.info, 0b0011, "motors 4-5 online, slots 6-7 unused");
    assert_eq!(i0.failure_flags, [0; 4]);
    let [Some(s0), Some(s4)] = status else {
        unreachable!()
    };
    let v = snap.power.bus_voltage_v as f32;
    assert!(v > 10.0);
    assert_eq!(s0.voltage, [v; 4]);
    assert_eq!(s4.voltage, [v, v, 0.0, 0.0]);
}

#[tokio::test]
async fn garbage_is_dropped_and_the_endpoint_keeps_answering() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    // Random bytes, a frame with a bad CRC, a truncated frame, an empty datagram.
    let mut rng = 0x1234_5678_u32;
    for _ in 0..20 {
        let len = (rng % 300) as usize + 1;
        let bytes: Vec<u8> = (0..len)
            .map(|_| {
                rng ^= rng << 13;
                rng ^= rng >> 17;
                rng ^= rng << 5;
                rng as u8
            })
            .collect();
        c.send_raw(&bytes).await;
    }
    let mut good = Vec::new();
    mavlink::write_v2_msg(
        &mut good,
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }),
    )
    .unwrap();
    let mut bad_crc = good.clone();
    let last = bad_crc.len() - 1;
    bad_crc[last] ^= 0xFF;
    c.send_raw(&bad_crc).await;
    c.send_raw(&good[..good.len() - 3]).await;
    c.send_raw(&[]).await;
    c.send_raw(&[0xFD]).await;
    // Still answers.
    c.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: 0,
        target_system: 1,
        target_component: 1,
        param_id: "".into(),
    }))
    .await;
    let v = c
        .wait(Duration::from_secs(2), |rx| match &rx.msg {
            Some(MavMessage::PARAM_VALUE(v)) => Some(v.clone()),
            _ => None,
        })
        .await
        .expect("answers after garbage");
    assert_eq!(v.param_index, 0);
    // The drops are counted (SYS_STATUS errors_comm).
    let errors = c
        .wait(Duration::from_secs(3), |rx| match &rx.msg {
            Some(MavMessage::SYS_STATUS(s)) if s.errors_comm > 0 => Some(s.errors_comm),
            _ => None,
        })
        .await
        .expect("SYS_STATUS");
    assert!(errors >= 23, "errors_comm {errors}");
}

#[tokio::test]
async fn parameters_list_set_and_refused_set() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.send(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }))
    .await;
    let n = hexd::params::PARAMS.len();
    let mut seen = std::collections::BTreeMap::new();
    c.wait(Duration::from_secs(2), |rx| {
        if let Some(MavMessage::PARAM_VALUE(v)) = &rx.msg {
            assert_eq!(v.param_count as usize, n);
            assert_eq!(v.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
            seen.insert(v.param_index, v.param_id.to_str().unwrap().to_string());
        }
        (seen.len() == n).then_some(())
    })
    .await
    .expect("all parameters");
    assert_eq!(seen[&0], hexd::params::PARAMS[0].name);

    let set = |name: &str, value: f32| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    };
    let value_of = |name: &'static str| {
        move |rx: &Rx| match &rx.msg {
            Some(MavMessage::PARAM_VALUE(v)) if v.param_id.to_str().unwrap() == name => {
                Some(v.param_value)
            }
            _ => None,
        }
    };
    c.send(&set("RS_K_MEAN", 1.5)).await;
    assert_eq!(
        c.wait(Duration::from_secs(2), value_of("RS_K_MEAN")).await,
        Some(1.5)
    );
    // An edge of the range that f32 cannot hold exactly is still settable.
    c.send(&set("WALK_DUTY", 0.9)).await;
    assert_eq!(
        c.wait(Duration::from_secs(2), value_of("WALK_DUTY")).await,
        Some(0.9)
    );
    // Out of range: refused, answered with the unchanged value and the reason.
    c.send(&set("RS_K_MEAN", 11.0)).await;
    assert_eq!(
        c.wait(Duration::from_secs(2), value_of("RS_K_MEAN")).await,
        Some(1.5)
    );
    assert!(c.statustext("param set refused").await.is_some());
    // Read back by name.
    c.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "RS_K_MEAN".into(),
    }))
    .await;
    assert_eq!(
        c.wait(Duration::from_secs(2), value_of("RS_K_MEAN")).await,
        Some(1.5)
    );
}

/// The loop answers a PARAM_SET during a cycle and publishes the new values only after it: a
/// refused set right after an accepted one must still be answered with the accepted value, not
/// with the snapshot of the cycle before.
#[tokio::test]
async fn refused_param_set_right_after_an_accepted_one_answers_the_new_value() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    let set = |value: f32| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: "RS_K_MEAN".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    };
    let value = |rx: &Rx| match &rx.msg {
        Some(MavMessage::PARAM_VALUE(v)) if v.param_id.to_str().unwrap() == "RS_K_MEAN" => {
            Some(v.param_value)
        }
        _ => None,
    };
    for (i, good) in [1.5f32, 2.5, 0.75, 3.0, 1.25].into_iter().enumerate() {
        c.send(&set(good)).await;
        assert_eq!(c.wait(Duration::from_secs(2), value).await, Some(good));
        c.send(&set(11.0)).await;
        assert_eq!(
            c.wait(Duration::from_secs(2), value).await,
            Some(good),
            "refused set #{i} answered with a stale value"
        );
    }
    drop(h);
}

#[tokio::test]
async fn messages_for_other_systems_are_ignored() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    c.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 7,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    }))
    .await;
    let got = c.wait(Duration::from_millis(600), |rx| rx.ack()).await;
    assert!(got.is_none(), "no ACK for system 7: {got:?}");
    assert!(!h.commands().contains(&Command::Arm(true)));
    // Broadcast target (0) is for us.
    c.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 0,
        target_component: 0,
        ..COMMAND_LONG_DATA::DEFAULT
    }))
    .await;
    assert_eq!(c.ack_for(ARM).await, Some(ACCEPTED));
}

/// The endpoint reports the ground station's heartbeats; the supervisor times their absence in
/// loop time and fires the failsafe once, no earlier than FS_GCS_TIMEOUT after the last one.
#[tokio::test]
async fn gcs_failsafe_fires_in_the_loop_after_the_timeout() {
    let mut cfg = test_config();
    cfg.mavlink.gcs_timeout_s = 0.5;
    let h = start(cfg).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        .await;
    assert_eq!(c.ack_for(ARM).await, Some(ACCEPTED));
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 1.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    c.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 101.0).await;
    assert_eq!(c.ack_for(SET_MODE).await, Some(ACCEPTED));
    // Keep the link alive for a while: no failsafe.
    for _ in 0..4 {
        c.heartbeat().await;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(!h.sim.snapshot().gcs.failsafe_active);
    c.heartbeat().await;
    let last_heartbeat = Instant::now();
    // Silence: the failsafe no earlier than the timeout (loop time never runs ahead of the wall
    // clock here) and within a bound that allows a loaded machine's slower loop.
    let lost_after = loop {
        if h.sim.snapshot().gcs.failsafe_active {
            break last_heartbeat.elapsed();
        }
        assert!(
            last_heartbeat.elapsed() < Duration::from_secs(5),
            "no failsafe"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    assert!(lost_after >= Duration::from_millis(450), "{lost_after:?}");
    // The robot pauses; the heartbeat shows it and the event comes as a STATUSTEXT.
    let (mut paused, mut text) = (false, false);
    c.wait(Duration::from_millis(1500), |rx| {
        match &rx.msg {
            Some(MavMessage::HEARTBEAT(hb)) if hb.custom_mode == 4 => paused = true,
            Some(MavMessage::STATUSTEXT(t)) => {
                text |= t
                    .text
                    .to_str()
                    .unwrap_or("")
                    .contains("GCS failsafe: pause-and-stand")
            }
            _ => {}
        }
        (paused && text).then_some(())
    })
    .await;
    assert!(paused, "pause-and-stand after heartbeat loss");
    assert!(text, "STATUSTEXT for the failsafe event");
    let s = h.sim.snapshot();
    assert_eq!(
        s.events
            .iter()
            .filter(|e| e.text.contains("GCS failsafe"))
            .count(),
        1,
        "once"
    );
    assert!(
        h.commands()
            .iter()
            .any(|c| matches!(c, Command::GcsLink(s) if s.connected))
    );
    // It is the supervisor's pause: the reactive walk is remembered for resume.
    assert!(s.paused, "{s:?}");
    assert_eq!(s.paused_behavior, Some(BehaviorKind::ReactiveWalk));
    // A new heartbeat clears the failsafe (the robot stays paused).
    c.heartbeat().await;
    let deadline = Instant::now() + Duration::from_secs(3);
    while h.sim.snapshot().gcs.failsafe_active {
        assert!(Instant::now() < deadline, "the heartbeat did not clear it");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(h.sim.snapshot().paused);
}

#[tokio::test]
async fn manual_control_walks_and_times_out() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.send(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 500,
        r: -250,
        target: 1,
        ..MANUAL_CONTROL_DATA::DEFAULT
    }))
    .await;
    let deadline = Instant::now() + Duration::from_secs(3);
    let zero = Command::Walk {
        speed: 0.0,
        turn: 0.0,
    };
    loop {
        let cmds = h.commands();
        let walk = cmds.iter().position(|c| {
            *c == Command::Walk {
                speed: 0.5,
                turn: 0.25,
            }
        });
        let stop = cmds.iter().rposition(|c| *c == zero);
        if let (Some(w), Some(s)) = (walk, stop) {
            assert!(s > w);
            break;
        }
        assert!(Instant::now() < deadline, "walk then zero: {cmds:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn signing_rejects_unsigned_and_signs_output() {
    let key = [0x42u8; 32];
    let mut cfg = test_config();
    cfg.mavlink.signing_key = Some(key.iter().map(|b| format!("{b:02x}")).collect());
    let h = start(cfg).await;
    let mut c = Client::new(h.server).await;
    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        .await;
    assert!(
        c.wait(Duration::from_millis(600), |rx| rx.ack())
            .await
            .is_none(),
        "unsigned command rejected"
    );
    // Badly signed: wrong key.
    c.signing = Some(SigningData::from_config(SigningConfig::new(
        [0x43; 32], 0, true, false,
    )));
    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        .await;
    assert!(
        c.wait(Duration::from_millis(600), |rx| rx.ack())
            .await
            .is_none(),
        "badly signed command rejected"
    );
    assert!(!h.commands().contains(&Command::Arm(true)));
    c.signing = Some(SigningData::from_config(SigningConfig::new(
        key, 0, true, false,
    )));
    c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        .await;
    let signed = c
        .wait(Duration::from_secs(2), |rx| {
            rx.ack().filter(|(c, _)| *c == ARM).map(|_| rx.signed)
        })
        .await;
    assert_eq!(signed, Some(true), "signed ACK");
    // The two rejected frames are counted (SYS_STATUS errors_count1).
    let rejected = c
        .wait(Duration::from_secs(3), |rx| match &rx.msg {
            Some(MavMessage::SYS_STATUS(s)) => Some(s.errors_count1),
            _ => None,
        })
        .await;
    assert_eq!(rejected, Some(2));
    // And the output verifies with the key.
    let verifier = SigningData::from_config(SigningConfig::new(key, 0, false, false));
    let mut buf = vec![0u8; 65536];
    let (n, _) = timeout(Duration::from_secs(3), c.sock.recv_from(&mut buf))
        .await
        .unwrap()
        .unwrap();
    let mut r = MavlinkReader::new(&buf[..n]);
    let raw = r.read_any_raw_message::<MavMessage>().unwrap();
    let mavlink::MAVLinkMessageRaw::V2(raw) = raw else {
        panic!("v2")
    };
    assert!(verifier.verify_signature(&raw));
}

async fn ftp_reply(c: &Client) -> Option<FILE_TRANSFER_PROTOCOL_DATA> {
    c.wait(Duration::from_secs(1), |rx| match &rx.msg {
        Some(MavMessage::FILE_TRANSFER_PROTOCOL(f)) => Some(f.clone()),
        _ => None,
    })
    .await
}

#[tokio::test]
async fn ftp_serves_the_parameter_file_at_once() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    let ftp = |seq: u16, opcode: u8, data: &[u8]| {
        let mut payload = [0u8; 251];
        payload[0..2].copy_from_slice(&seq.to_le_bytes());
        payload[2] = 1; // session
        payload[3] = opcode;
        payload[4] = data.len() as u8;
        payload[12..12 + data.len()].copy_from_slice(data);
        MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 1,
            target_component: 1,
            payload,
        })
    };
    let sent = Instant::now();
    // MAVProxy's first parameter request.
    c.send(&ftp(41, 4, b"@PARAM/param.pck?withdefaults=1"))
        .await;
    let open = ftp_reply(&c)
        .await
        .expect("an OpenFileRO answer within 1 s");
    assert_eq!((open.target_system, open.target_component), (255, 190));
    let p = open.payload;
    assert_eq!(u16::from_le_bytes([p[0], p[1]]), 42);
    assert_eq!((p[3], p[4], p[5]), (128, 4, 4), "ACK with the file size");
    let size = u32::from_le_bytes(p[12..16].try_into().unwrap()) as usize;
    c.send(&ftp(42, 15, &[])).await; // BurstReadFile from 0
    let mut file = Vec::new();
    loop {
        let r = ftp_reply(&c).await.expect("burst data").payload;
        assert_eq!(r[3], 128);
        file.extend_from_slice(&r[12..12 + r[4] as usize]);
        if r[6] == 1 {
            break;
        }
    }
    assert!(sent.elapsed() < Duration::from_millis(500));
    assert_eq!(file.len(), size);
    let count = hexd::params::values(&test_config()).len();
    assert_eq!(u16::from_le_bytes([file[0], file[1]]), 0x671b);
    assert_eq!(u16::from_le_bytes([file[4], file[5]]) as usize, count);
    // Any other file: NAK FileNotFound at once.
    c.send(&ftp(50, 4, b"@SYS/uarts.txt")).await;
    let p = ftp_reply(&c).await.expect("a NAK").payload;
    assert_eq!((p[3], p[5], p[12]), (129, 4, 10));
}

#[tokio::test]
async fn change_speed_and_rc_override_set_the_walk() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    let walks = |h: &Harness| -> Vec<(f64, f64)> {
        h.commands()
            .iter()
            .filter_map(|c| match c {
                Command::Walk { speed, turn } => Some((*speed, *turn)),
                _ => None,
            })
            .collect()
    };
    // Throttle 50 % (param2 -1 = no m/s given).
    c.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        param2: -1.0,
        param3: 50.0,
        command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    }))
    .await;
    let change_speed = MavCmd::MAV_CMD_DO_CHANGE_SPEED as u16;
    assert_eq!(c.ack_for(change_speed).await, Some(ACCEPTED));
    assert_eq!(walks(&h).last(), Some(&(0.5, 0.0)));
    // MAVProxy's `setspeed 0.231` (m/s): half the nominal full speed of the default walk
    // (0.461 m/s, api/mavlink.md).
    c.command(MavCmd::MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.231).await;
    assert_eq!(c.ack_for(change_speed).await, Some(ACCEPTED));
    let (speed, _) = *walks(&h).last().unwrap();
    assert!((speed - 0.5).abs() < 0.01, "{speed}");
    // Nothing to change: DENIED with a reason.
    c.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param2: -1.0,
        param3: -1.0,
        command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    }))
    .await;
    assert_eq!(c.ack_for(change_speed).await, Some(DENIED));
    // RC override: steering right on channel 1, throttle (channel 3) left as it was.
    c.send(&MavMessage::RC_CHANNELS_OVERRIDE(
        RC_CHANNELS_OVERRIDE_DATA {
            chan1_raw: 1750,
            chan3_raw: u16::MAX,
            target_system: 1,
            target_component: 1,
            ..RC_CHANNELS_OVERRIDE_DATA::DEFAULT
        },
    ))
    .await;
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        let w = walks(&h);
        if let Some(i) = w
            .iter()
            .position(|&(s, t)| (s - speed).abs() < 1e-9 && t == -0.5)
        {
            // ... and after 1 s without an override the walk stops.
            if w[i + 1..].contains(&(0.0, 0.0)) {
                break;
            }
        }
        assert!(Instant::now() < deadline, "override then stop: {w:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Robustness finding: SET_MESSAGE_INTERVAL with a huge interval (1e30 µs used to panic converting to
/// a `Duration`, 1e25 µs was ACKed and then panicked on `Instant` overflow) is clamped; the
/// endpoint keeps answering and streaming.
#[tokio::test]
async fn huge_message_interval_is_clamped_and_the_endpoint_survives() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    c.heartbeat().await;
    let sys_status = 1.0; // SYS_STATUS
    for huge in [1e30_f32, 1e25, f32::MAX] {
        c.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, sys_status, huge)
            .await;
        assert_eq!(
            c.ack_for(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16).await,
            Some(ACCEPTED),
            "{huge}"
        );
    }
    // Let the endpoint reschedule the stream a few times (the 1e25 case panicked here).
    tokio::time::sleep(Duration::from_millis(100)).await;
    #[allow(deprecated)]
    let get_interval = MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL;
    c.command(get_interval, sys_status, 0.0).await;
    let interval = c
        .wait(Duration::from_secs(2), |rx| match &rx.msg {
            Some(MavMessage::MESSAGE_INTERVAL(m)) => Some(m.interval_us),
            _ => None,
        })
        .await;
    assert_eq!(
        interval,
        Some(hexd::mavlink::telemetry::MAX_INTERVAL.as_micros() as i32)
    );
    assert!(
        c.custom_mode().await.is_some(),
        "still streaming heartbeats"
    );
    assert!(!h.task.is_finished(), "the endpoint task is still running");
}

/// Robustness finding: a PARAM_SET of ±inf is refused naming the value ("inf", "-inf"), not "NaN".
#[tokio::test]
async fn param_set_of_infinity_names_the_value() {
    let h = start(test_config()).await;
    let mut c = Client::new(h.server).await;
    for (value, shown) in [(f32::INFINITY, "= inf "), (f32::NEG_INFINITY, "= -inf ")] {
        c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: "RS_K_MEAN".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }))
        .await;
        // The refusal is longer than one STATUSTEXT: join the chunks.
        let mut text = String::new();
        c.wait(Duration::from_secs(2), |rx| {
            if let Some(MavMessage::STATUSTEXT(t)) = &rx.msg {
                text.push_str(t.text.to_str().unwrap_or("").trim_end_matches('\0'));
            }
            (text.contains("refused") && text.contains(']')).then_some(())
        })
        .await
        .expect("refusal text");
        assert!(text.contains(shown), "{text}");
        assert!(!text.contains("NaN"), "{text}");
    }
}

// ------------------------------------------------------------------ both links, one supervisor

/// The decided outcome of every command in every state (docs/behaviors.md "Behaviors and
/// transitions"): `A` accepted, `D` denied, `T` temporarily rejected. Columns in
/// [`LinkOp::ALL`] order: sit, stand, reactive_stand, walk, reactive_walk (the behavior
/// commands), arm, disarm, pause, resume, walk command (speed/turn).
const DECIDED: [(&str, &str); 10] = [
    //                  sit  stand rstand walk rwalk  arm disarm pause resume speed
    ("starting", "TTTTT TA TT A"),
    ("standby", "ADDDD AA DD A"),
    ("active/sit", "AADDD AA DD A"),
    ("active/stand", "AAAAA AA DD A"),
    ("active/reactive_stand", "AAAAA AA DD A"),
    ("active/walk", "DAAAA AA AD A"),
    ("active/reactive_walk", "DAAAA AA AD A"),
    ("active/paused walk", "AAAAA AA AA A"),
    ("active/hot", "ADADD AA DD A"),
    ("fault", "DDDDD DA DD A"),
];

fn decided(state: LinkState, op: LinkOp) -> char {
    let row = DECIDED
        .iter()
        .find(|(name, _)| *name == state.name())
        .unwrap_or_else(|| panic!("no row for {}", state.name()))
        .1;
    let cells: Vec<char> = row.chars().filter(|c| !c.is_whitespace()).collect();
    let col = LinkOp::ALL.iter().position(|o| *o == op).expect("op");
    cells[col]
}

fn letter(outcome: &CommandOutcome) -> char {
    match outcome {
        Ok(()) => 'A',
        Err(r) => match r.kind {
            RefusalKind::Denied => 'D',
            RefusalKind::TemporarilyRejected => 'T',
            RefusalKind::InvalidValue => 'I',
            RefusalKind::Unavailable => 'U',
        },
    }
}

/// The contract between the links (ARCHITECTURE.md §4, `api/mavlink.md` "ACK results"): what
/// HTTP answers (status, error code) for a supervisor answer, and the MAVLink ACK for the same.
fn http_and_mav_for(outcome: &CommandOutcome) -> ((u16, Option<&'static str>), u8) {
    match letter(outcome) {
        'A' => ((200, None), ACCEPTED),
        'D' => ((409, Some("denied")), DENIED),
        'T' => ((409, Some("temporarily_rejected")), TEMPORARILY_REJECTED),
        'I' => ((422, Some("invalid_value")), DENIED),
        _ => ((503, Some("unavailable")), FAILED),
    }
}

/// The double for a table case: the state's rig, cycling (slowly while starting, so it stays
/// starting).
fn table_loop(state: LinkState) -> SimLoop {
    let options = Options {
        tick: if state == LinkState::Starting {
            Duration::from_millis(20)
        } else {
            Duration::from_millis(5)
        },
        command_timeout: COMMAND_TIMEOUT,
        ..Options::default()
    };
    SimLoop::from_rig(state.rig(), options)
}

/// The HTTP request for `op`.
fn http_request(op: LinkOp) -> axum::http::Request<axum::body::Body> {
    use axum::http::{Method, header};
    let (method, uri, body) = match op {
        LinkOp::Behavior(b) => (
            Method::PUT,
            "/api/v1/behavior",
            Some(serde_json::json!({"behavior": b.name()})),
        ),
        LinkOp::Arm => (
            Method::PUT,
            "/api/v1/arm",
            Some(serde_json::json!({"armed": true})),
        ),
        LinkOp::Disarm => (
            Method::PUT,
            "/api/v1/arm",
            Some(serde_json::json!({"armed": false})),
        ),
        LinkOp::Pause => (Method::POST, "/api/v1/pause", None),
        LinkOp::Resume => (Method::POST, "/api/v1/resume", None),
        LinkOp::Walk => (
            Method::PUT,
            "/api/v1/walk",
            Some(serde_json::json!({"speed": 0.5, "turn": 0.0})),
        ),
    };
    let b = axum::http::Request::builder().method(method).uri(uri);
    match body {
        Some(v) => b
            .header(header::CONTENT_TYPE, "application/json")
            .body(axum::body::Body::from(v.to_string())),
        None => b.body(axum::body::Body::empty()),
    }
    .expect("request")
}

/// The MAVLink command for `op` (the custom modes of ARCHITECTURE.md §4), its id, and the word
/// the endpoint's refusal STATUSTEXT starts with.
fn mav_command(op: LinkOp) -> (COMMAND_LONG_DATA, u16, &'static str) {
    let cmd = |command: MavCmd, p1: f32, p2: f32, p3: f32| COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param3: p3,
        command,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    };
    match op {
        LinkOp::Behavior(b) => {
            let mode = match b {
                BehaviorKind::Sit => 0.0,
                BehaviorKind::Stand => 1.0,
                BehaviorKind::ReactiveStand => 4.0,
                BehaviorKind::Walk => 100.0,
                BehaviorKind::ReactiveWalk => 101.0,
            };
            (
                cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, mode, 0.0),
                SET_MODE,
                "mode change",
            )
        }
        LinkOp::Arm => (
            cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0),
            ARM,
            "arm",
        ),
        LinkOp::Disarm => (
            cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, 0.0),
            ARM,
            "disarm",
        ),
        LinkOp::Pause => (
            cmd(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0, 0.0, 0.0),
            PAUSE,
            "pause",
        ),
        LinkOp::Resume => (
            cmd(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0, 0.0, 0.0),
            PAUSE,
            "continue",
        ),
        // Throttle 50 %, turn unchanged (0): the same Walk { 0.5, 0 } as the HTTP body.
        LinkOp::Walk => (
            cmd(MavCmd::MAV_CMD_DO_CHANGE_SPEED, 1.0, -1.0, 50.0),
            MavCmd::MAV_CMD_DO_CHANGE_SPEED as u16,
            "change speed",
        ),
    }
}

/// What the state looks like after a command: (state, behavior, armed, paused).
fn summary(s: &hexd::control::api::Snapshot) -> (String, String, bool, bool) {
    (
        format!("{:?}", s.state).to_lowercase(),
        s.behavior.name().to_string(),
        s.armed,
        s.paused,
    )
}

/// The transition table: every (state, command) pair through HTTP and through MAVLink, each against its own
/// real loop built to that state, and the supervisor asked directly. The supervisor's answer is
/// the decided one; HTTP and MAVLink both give it — the same kind (HTTP status and error code ↔
/// COMMAND_ACK result), the same reason (HTTP `message` ↔ the refusal STATUSTEXT), and after an
/// accepted command the same resulting state.
#[tokio::test]
async fn both_links_give_the_supervisors_answer_for_every_state_and_command() {
    use tower::ServiceExt;
    let http_cfg = Config::default().http;
    let mut cases = 0;
    for state in LinkState::ALL {
        for op in LinkOp::ALL {
            let case = format!("{} / {}", state.name(), op.name());
            // The supervisor, directly.
            let direct = common::supervisor_answer(state, op);
            assert_eq!(letter(&direct), decided(state, op), "{case}: {direct:?}");
            let ((status, code), ack) = http_and_mav_for(&direct);
            let reason = direct.as_ref().err().map(|r| r.reason.clone());

            // HTTP.
            let sim = table_loop(state);
            let app = hexd::http::router(hexd::http::HttpState::new(&http_cfg, sim.link()));
            let resp = timeout(Duration::from_secs(10), app.oneshot(http_request(op)))
                .await
                .expect("HTTP answered")
                .expect("infallible");
            let http_status = resp.status().as_u16();
            let body = timeout(
                Duration::from_secs(10),
                axum::body::to_bytes(resp.into_body(), 1 << 20),
            )
            .await
            .expect("body")
            .expect("body");
            let v: serde_json::Value = serde_json::from_slice(&body).expect("JSON");
            assert_eq!(http_status, status, "{case}: HTTP {v}");
            if status == 200 {
                assert!(v["behavior"].is_string(), "{case}: the snapshot: {v}");
            } else {
                assert_eq!(v["error"].as_str(), code, "{case}: {v}");
                assert_eq!(v["message"].as_str(), reason.as_deref(), "{case}: {v}");
            }
            let http_after = summary(&*sim.advance(0.2).await);
            drop(sim);

            // MAVLink.
            let h = start_on(test_config(), table_loop(state)).await;
            let mut c = Client::new(h.server).await;
            let (msg, id, what) = mav_command(op);
            c.send(&MavMessage::COMMAND_LONG(msg)).await;
            assert_eq!(c.ack_for(id).await, Some(ack), "{case}: ACK");
            if let Some(reason) = &reason {
                let want = format!("{what} refused: {}", reason.replace('→', "->"));
                assert!(want.is_ascii(), "{want}");
                let got = c
                    .text_where(Duration::from_secs(2), |t| t.len() >= want.len())
                    .await;
                assert_eq!(got.as_deref(), Some(want.as_str()), "{case}: STATUSTEXT");
            }
            // Both links leave the robot in the same state.
            let mav_after = summary(&*h.sim.advance(0.2).await);
            assert_eq!(mav_after, http_after, "{case}: state after");
            cases += 1;
        }
    }
    assert_eq!(cases, 100);
}
