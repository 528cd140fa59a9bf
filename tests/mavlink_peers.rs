//! The MAVLink endpoint with several peers at once, over real UDP sockets on 127.0.0.1 in front
//! of the real control loop in lockstep (`common::SimLoop`): the configured ground station is
//! the only one whose heartbeats hold the failsafe off, whose safety commands never wait for
//! another peer, and whom no flood evicts; another peer's interval, MAVFTP session or
//! future-dated signature changes nothing for the ground station; an unknown unsigned peer
//! draws a bounded number of datagrams. Each test is a robustness finding's regression test:
//! it failed before the change it names. Every wait is bounded.

mod common;

use common::{Options, SimLoop};
use hexd::config::Config;
use hexd::control::api::SystemState;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, FILE_TRANSFER_PROTOCOL_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd,
    MavMessage, MavModeFlag, MavState, MavType, PARAM_REQUEST_LIST_DATA,
};
use mavlink::{
    MAVLinkMessageRaw, MavHeader, MavlinkReader, MavlinkVersion, Message, SigningConfig,
    SigningData,
};
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::sync::oneshot;
use tokio::time::{Instant, timeout};

// ------------------------------------------------------------------ harness

struct Harness {
    server: SocketAddr,
    sim: SimLoop,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for Harness {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        self.task.abort();
    }
}

fn test_config() -> Config {
    let mut cfg = common::sim_config();
    cfg.mavlink.listen = "127.0.0.1:0".into();
    cfg
}

async fn start(cfg: Config) -> Harness {
    let options = Options {
        command_timeout: Duration::from_millis(500),
        ..Options::default()
    };
    let sim = SimLoop::standby_with(&cfg, options);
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

/// One peer: its own socket, system id and (optional) signing.
struct Peer {
    sock: UdpSocket,
    server: SocketAddr,
    system_id: u8,
    seq: u8,
    signing: Option<SigningData>,
}

const ACCEPTED: u8 = 0;
const TEMPORARILY_REJECTED: u8 = 1;
const ARM: u16 = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
const SET_MODE: u16 = MavCmd::MAV_CMD_DO_SET_MODE as u16;
const SET_INTERVAL: u16 = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16;

fn heartbeat(mavtype: MavType) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn command(command: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    })
}

impl Peer {
    async fn new(server: SocketAddr, system_id: u8) -> Peer {
        Peer {
            sock: UdpSocket::bind("127.0.0.1:0").await.unwrap(),
            server,
            system_id,
            seq: 0,
            signing: None,
        }
    }

    fn frame(&mut self, msg: &MavMessage, version: MavlinkVersion) -> Vec<u8> {
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = Vec::new();
        mavlink::write_versioned_msg_signed(&mut buf, version, header, msg, self.signing.as_ref())
            .unwrap();
        buf
    }

    async fn send(&mut self, msg: &MavMessage) {
        let b = self.frame(msg, MavlinkVersion::V2);
        self.sock.send_to(&b, self.server).await.unwrap();
    }

    /// Receive until `pred` matches or `within` passes.
    async fn wait<T>(
        &self,
        within: Duration,
        mut pred: impl FnMut(u32, &[u8], Option<&MavMessage>) -> Option<T>,
    ) -> Option<T> {
        let deadline = Instant::now() + within;
        let mut buf = vec![0u8; 65536];
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            let Ok(Ok((n, _))) = timeout(left, self.sock.recv_from(&mut buf)).await else {
                return None;
            };
            let mut r = MavlinkReader::new(&buf[..n]);
            while let Ok(raw) = r.read_any_raw_message::<MavMessage>() {
                let msg = MavMessage::parse(raw.version(), raw.message_id(), raw.payload()).ok();
                if let Some(t) = pred(raw.message_id(), raw.payload(), msg.as_ref()) {
                    return Some(t);
                }
            }
        }
    }

    /// Datagrams and the ids of their frames received within `within`.
    async fn collect(&self, within: Duration) -> (usize, Vec<u32>) {
        let deadline = Instant::now() + within;
        let mut buf = vec![0u8; 65536];
        let (mut datagrams, mut ids) = (0, Vec::new());
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            let Ok(Ok((n, _))) = timeout(left, self.sock.recv_from(&mut buf)).await else {
                break;
            };
            datagrams += 1;
            let mut r = MavlinkReader::new(&buf[..n]);
            while let Ok(raw) = r.read_any_raw_message::<MavMessage>() {
                ids.push(raw.message_id());
            }
        }
        (datagrams, ids)
    }

    /// The result of the next COMMAND_ACK for `cmd`.
    async fn ack_for(&self, cmd: u16, within: Duration) -> Option<u8> {
        self.wait(within, |id, p, _| {
            (id == 77 && p.len() >= 3 && u16::from_le_bytes([p[0], p[1]]) == cmd).then(|| p[2])
        })
        .await
    }
}

// ------------------------------------------------------------------ tests

/// Robustness finding: walking, the ground station (255) heartbeats, then stops, while another
/// node (system id 2, MAV_TYPE_GROUND_ROVER) keeps heartbeating: no failsafe in 12 s and
/// `gcs.connected` stayed true. Only the ground station's heartbeats count now; the rover is
/// listed among the stations.
#[tokio::test]
async fn another_nodes_heartbeats_do_not_mask_the_gcs_failsafe() {
    let mut cfg = test_config();
    cfg.mavlink.gcs_timeout_s = 0.5;
    let h = start(cfg).await;
    let mut gcs = Peer::new(h.server, 255).await;
    gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    gcs.send(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0))
        .await;
    assert_eq!(
        gcs.ack_for(ARM, Duration::from_secs(2)).await,
        Some(ACCEPTED)
    );
    for mode in [1.0, 101.0] {
        gcs.send(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, mode))
            .await;
        assert_eq!(
            gcs.ack_for(SET_MODE, Duration::from_secs(2)).await,
            Some(ACCEPTED)
        );
    }
    gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    let last_gcs_heartbeat = Instant::now();
    let mut rover = Peer::new(h.server, 2).await;
    let fired_after = loop {
        rover.send(&heartbeat(MavType::MAV_TYPE_GROUND_ROVER)).await;
        let s = h.sim.snapshot();
        if s.gcs.failsafe_active {
            break last_gcs_heartbeat.elapsed();
        }
        assert!(
            last_gcs_heartbeat.elapsed() < Duration::from_secs(5),
            "no failsafe while a rover heartbeats: {:?}",
            s.gcs
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(fired_after >= Duration::from_millis(450), "{fired_after:?}");
    // The rover keeps beating: still no ground station, the failsafe stays, the rover listed.
    for _ in 0..10 {
        rover.send(&heartbeat(MavType::MAV_TYPE_GROUND_ROVER)).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let s = h.sim.snapshot();
    assert!(s.gcs.failsafe_active && !s.gcs.connected, "{:?}", s.gcs);
    assert!(s.gcs.stations >= 1, "{:?}", s.gcs);
    assert!(s.paused, "the failsafe's pause-and-stand");
    // A ground-station heartbeat from the GCS id, but of a rover's type, does not count either;
    // a MAV_TYPE_GCS heartbeat from the GCS id clears it.
    gcs.send(&heartbeat(MavType::MAV_TYPE_GROUND_ROVER)).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(h.sim.snapshot().gcs.failsafe_active);
    gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    let deadline = Instant::now() + Duration::from_secs(3);
    while h.sim.snapshot().gcs.failsafe_active {
        assert!(
            Instant::now() < deadline,
            "the GCS heartbeat did not clear it"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(h.sim.snapshot().gcs.connected);
}

/// `mavlink.extra_gcs_system_ids` admits a second ground station (here MAVSDK's default 245):
/// its heartbeats hold the failsafe off like the first one's.
#[tokio::test]
async fn a_second_ground_station_is_allowed_by_configuration() {
    let mut cfg = test_config();
    cfg.mavlink.gcs_timeout_s = 0.5;
    cfg.mavlink.extra_gcs_system_ids = vec![245];
    let h = start(cfg).await;
    let mut second = Peer::new(h.server, 245).await;
    for _ in 0..20 {
        second.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let s = h.sim.snapshot();
    assert!(s.gcs.connected && !s.gcs.failsafe_active, "{:?}", s.gcs);
    // Silence: it times out like the first.
    let deadline = Instant::now() + Duration::from_secs(5);
    while !h.sim.snapshot().gcs.failsafe_active {
        assert!(Instant::now() < deadline, "no failsafe");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Robustness finding: heartbeats from 200 rotating source ports (about 2 k/s) evicted the
/// ground station from the table: it got 0 streamed messages in 6 s against 247. It keeps its
/// place now, whatever system id and type the flood claims.
#[tokio::test]
async fn rotating_source_ports_never_evict_the_ground_station() {
    let h = start(test_config()).await;
    let mut gcs = Peer::new(h.server, 255).await;
    gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    let mut flood = Vec::new();
    for i in 0..200u16 {
        let sys = if i % 2 == 0 { 255 } else { 2 };
        flood.push(Peer::new(h.server, sys).await);
    }
    let frames: Vec<Vec<u8>> = flood
        .iter_mut()
        .enumerate()
        .map(|(i, p)| {
            let t = if i % 4 < 2 {
                MavType::MAV_TYPE_GCS
            } else {
                MavType::MAV_TYPE_GROUND_ROVER
            };
            p.frame(&heartbeat(t), MavlinkVersion::V2)
        })
        .collect();
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let flooder = {
        let (stop, sent, server) = (Arc::clone(&stop), Arc::clone(&sent), h.server);
        tokio::spawn(async move {
            // 20 datagrams every 10 ms: 2 k/s over the 200 ports.
            let mut k = 0usize;
            while !stop.load(Ordering::Relaxed) {
                for _ in 0..20 {
                    let i = k % flood.len();
                    let _ = flood[i].sock.send_to(&frames[i], server).await;
                    k += 1;
                }
                sent.fetch_add(20, Ordering::Relaxed);
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
    };
    // The ground station heartbeats at 1 Hz and counts what it is streamed over 3 s.
    let mut streamed = 0;
    for _ in 0..3 {
        gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
        let (_, ids) = gcs.collect(Duration::from_secs(1)).await;
        streamed += ids.iter().filter(|&&id| id == 30).count(); // ATTITUDE, 10 Hz
    }
    stop.store(true, Ordering::Relaxed);
    let _ = timeout(Duration::from_secs(2), flooder).await;
    assert!(sent.load(Ordering::Relaxed) > 1000, "the flood ran");
    assert!(
        streamed >= 15,
        "ATTITUDE frames during the flood: {streamed}"
    );
}

/// Robustness finding: 20 k/s DO_SET_MODE from another station, and the ground station's
/// DISARM was TEMPORARILY_REJECTED twice, accepted on the third try about 0.65 s later. It has
/// a lane of its own now: never refused as busy, answered at once.
#[tokio::test]
async fn the_ground_stations_disarm_never_waits_behind_a_flood() {
    let h = start(test_config()).await;
    let mut gcs = Peer::new(h.server, 255).await;
    gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    gcs.send(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0))
        .await;
    assert_eq!(
        gcs.ack_for(ARM, Duration::from_secs(2)).await,
        Some(ACCEPTED)
    );
    let mut other = Peer::new(h.server, 2).await;
    let frame = other.frame(
        &command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 1.0),
        MavlinkVersion::V2,
    );
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    // The flood runs on an OS thread of its own with a blocking socket, so it keeps its rate
    // whatever the runtime that serves the endpoint is doing (on the runtime's own thread the
    // endpoint's work throttled it to a few thousand a second).
    let flooder = {
        let (stop, sent, server) = (Arc::clone(&stop), Arc::clone(&sent), h.server);
        let sock = other.sock.into_std().unwrap();
        sock.set_nonblocking(false).unwrap();
        std::thread::spawn(move || {
            // 10 k/s, paced by the clock (a late wake-up catches up), so a busy machine does
            // not thin the flood out. Not the finding's 20 k/s: on a loaded 2-core machine the
            // endpoint drains about 10 k/s, and beyond what it drains the kernel drops every
            // sender's datagrams alike, the ground station's too, before hexd sees them.
            let t0 = std::time::Instant::now();
            let mut n = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let due = (t0.elapsed().as_secs_f64() * 10_000.0) as u64;
                while n < due {
                    let _ = sock.send_to(&frame, server);
                    n += 1;
                }
                sent.store(n, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };
    // The commands start once the flood is under way (5,000 datagrams, half a second at its
    // pace; longer on a loaded machine, where the flooder's thread gets less of a core).
    let flood_wait = Instant::now();
    while sent.load(Ordering::Relaxed) < 5_000 {
        assert!(
            flood_wait.elapsed() < Duration::from_secs(20),
            "the flood never got going: {} datagrams",
            sent.load(Ordering::Relaxed)
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // A datagram can be lost in a flood (the socket's buffer): a ground station resends after
    // a short wait, as QGroundControl does. What it must never get is "busy". One attempt can
    // find the old shared queue with room by chance, so the ground station disarms and re-arms
    // six times and ends disarmed: every one of the eleven commands must be accepted.
    let mut answers = Vec::new();
    let mut slowest = Duration::ZERO;
    for k in 0..11 {
        let arm = if k % 2 == 0 { 0.0 } else { 1.0 };
        let t0 = Instant::now();
        let mut answer = None;
        for _ in 0..8 {
            gcs.send(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm, 0.0))
                .await;
            answer = gcs.ack_for(ARM, Duration::from_millis(300)).await;
            if answer.is_some() {
                break;
            }
        }
        slowest = slowest.max(t0.elapsed());
        answers.push(answer);
        if answer != Some(ACCEPTED) {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    flooder.join().unwrap();
    assert!(
        !answers.contains(&Some(TEMPORARILY_REJECTED)),
        "refused as busy: {answers:?}"
    );
    assert!(sent.load(Ordering::Relaxed) > 5_000, "the flood ran");
    assert_eq!(
        answers,
        vec![Some(ACCEPTED); 11],
        "each answered within {slowest:?}"
    );
    assert!(!h.sim.snapshot().armed);
    assert_ne!(h.sim.snapshot().state, SystemState::Active);
}

/// Robustness finding: HEARTBEAT interval −1 from any peer stopped every station's heartbeat
/// (the GCS got 1 in 4 s). Each station has its own schedule now.
#[tokio::test]
async fn one_stations_message_interval_leaves_the_others_alone() {
    let h = start(test_config()).await;
    let mut gcs = Peer::new(h.server, 255).await;
    let mut other = Peer::new(h.server, 255).await;
    gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    other.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    other
        .send(&command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 0.0, -1.0))
        .await;
    assert_eq!(
        other.ack_for(SET_INTERVAL, Duration::from_secs(2)).await,
        Some(ACCEPTED)
    );
    // Drain what was already on its way, then count over 2.5 s on both.
    let _ = gcs.collect(Duration::from_millis(100)).await;
    let _ = other.collect(Duration::from_millis(100)).await;
    let (g, o) = tokio::join!(
        gcs.collect(Duration::from_millis(2500)),
        other.collect(Duration::from_millis(2500))
    );
    let beats = |ids: &[u32]| ids.iter().filter(|&&id| id == 0).count();
    assert!(beats(&g.1) >= 2, "the GCS's heartbeats: {}", beats(&g.1));
    assert_eq!(beats(&o.1), 0, "the asking station's heartbeat is off");
    assert!(o.1.contains(&30), "its other streams run");
}

fn ftp(seq: u16, session: u8, opcode: u8, size: u8, data: &[u8]) -> MavMessage {
    let mut payload = [0u8; 251];
    payload[0..2].copy_from_slice(&seq.to_le_bytes());
    payload[2] = session;
    payload[3] = opcode;
    payload[4] = size.max(data.len() as u8);
    payload[12..12 + data.len()].copy_from_slice(data);
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system: 1,
        target_component: 1,
        payload,
    })
}

async fn ftp_reply(p: &Peer) -> Option<[u8; 251]> {
    p.wait(Duration::from_secs(1), |_, _, m| match m {
        Some(MavMessage::FILE_TRANSFER_PROTOCOL(f)) => Some(f.payload),
        _ => None,
    })
    .await
}

/// Robustness finding: one global MAVFTP session: another peer's OpenFileRO or ResetSessions
/// made the ground station's session fail with InvalidSession. Sessions are per peer now.
#[tokio::test]
async fn another_peers_mavftp_leaves_the_ground_stations_session_alone() {
    let h = start(test_config()).await;
    let mut gcs = Peer::new(h.server, 255).await;
    let mut other = Peer::new(h.server, 254).await;
    gcs.send(&ftp(1, 0, 4, 0, b"@PARAM/param.pck")).await;
    let open = ftp_reply(&gcs).await.expect("OpenFileRO answered");
    assert_eq!(open[3], 128, "ACK");
    for (seq, opcode, data) in [(7u16, 4u8, &b"@PARAM/param.pck"[..]), (8, 2, &[][..])] {
        other.send(&ftp(seq, 3, opcode, 0, data)).await;
        let r = ftp_reply(&other).await.expect("answered");
        assert_eq!(r[3], 128, "the other peer's own request: ACK");
        // The ground station reads on in its session.
        gcs.send(&ftp(2 + seq, 0, 5, 100, &[])).await;
        let r = ftp_reply(&gcs).await.expect("ReadFile answered");
        assert_eq!(
            (r[3], r[12]),
            (128, 0x1b),
            "after the other peer's opcode {opcode}: {:?}",
            &r[..13]
        );
    }
}

/// A signed frame from `sys` dated `ts` (signing ticks), re-signed after the re-dating.
fn signed_frame_dated(key: [u8; 32], sys: u8, msg: &MavMessage, ts: u64) -> Vec<u8> {
    let signer = SigningData::from_config(SigningConfig::new(key, 0, true, false));
    let mut bytes = Vec::new();
    let header = MavHeader {
        system_id: sys.into(),
        component_id: 190,
        sequence: 0,
    };
    mavlink::write_versioned_msg_signed(&mut bytes, MavlinkVersion::V2, header, msg, Some(&signer))
        .unwrap();
    let mut r = MavlinkReader::new(&bytes[..]);
    let MAVLinkMessageRaw::V2(mut m) = r.read_any_raw_message::<MavMessage>().unwrap() else {
        panic!("v2")
    };
    m.signature_timestamp_bytes_mut()
        .copy_from_slice(&ts.to_le_bytes()[..6]);
    let mut sig = [0u8; 6];
    m.calculate_signature(&key, &mut sig);
    m.signature_value_mut().copy_from_slice(&sig);
    m.raw_bytes().to_vec()
}

fn signing_now() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    (us - 1_420_070_400 * 1_000_000) / 10
}

/// Robustness finding: one correctly signed frame dated +1 year was accepted; after it every
/// new stream with a correct clock was rejected until restart, and hexd's own outgoing
/// timestamps ran a year ahead. Now it is refused, a new stream is accepted, and hexd's
/// timestamps stay on its clock.
#[tokio::test]
async fn a_future_dated_signed_frame_poisons_nothing() {
    let key = [0x42u8; 32];
    let mut cfg = test_config();
    cfg.mavlink.signing_key = Some(key.iter().map(|b| format!("{b:02x}")).collect());
    let h = start(cfg).await;
    let year = 365 * 24 * 3600 * 100_000u64;
    let attacker = Peer::new(h.server, 250).await;
    let poison = signed_frame_dated(
        key,
        250,
        &heartbeat(MavType::MAV_TYPE_GCS),
        signing_now() + year,
    );
    attacker.sock.send_to(&poison, h.server).await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    // A new stream with a correct clock.
    let mut gcs = Peer::new(h.server, 255).await;
    gcs.signing = Some(SigningData::from_config(SigningConfig::new(
        key, 0, true, false,
    )));
    gcs.send(&heartbeat(MavType::MAV_TYPE_GCS)).await;
    gcs.send(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0))
        .await;
    let stamp = gcs
        .wait(Duration::from_secs(2), |id, p, _| {
            (id == 77 && u16::from_le_bytes([p[0], p[1]]) == ARM).then_some(())
        })
        .await;
    assert!(stamp.is_some(), "the correct new stream is answered");
    // hexd's own timestamps: its clock, not the poison's.
    let mut buf = vec![0u8; 65536];
    let (n, _) = timeout(Duration::from_secs(2), gcs.sock.recv_from(&mut buf))
        .await
        .unwrap()
        .unwrap();
    let mut r = MavlinkReader::new(&buf[..n]);
    let MAVLinkMessageRaw::V2(raw) = r.read_any_raw_message::<MavMessage>().unwrap() else {
        panic!("v2")
    };
    let ahead_s = (raw.signature_timestamp() as f64 - signing_now() as f64) / 1e5;
    assert!(
        ahead_s.abs() < 60.0,
        "hexd's timestamps are {ahead_s} s off"
    );
    // The attacker got nothing: its frame was refused, so it is no station.
    let (n, _) = attacker.collect(Duration::from_millis(300)).await;
    assert_eq!(n, 0);
}

/// Robustness finding: one spoofable 17-byte MAVLink 1 HEARTBEAT drew 403 datagrams (21 KB)
/// over 11 s, and a 14-byte PARAM_REQUEST_LIST about 22 KB. An unknown unsigned peer now gets
/// at most `REPLY_CREDIT_PER_DATAGRAM` datagrams per datagram it sends.
#[tokio::test]
async fn an_unknown_unsigned_peer_draws_a_bounded_reply() {
    let h = start(test_config()).await;
    let mut victim = Peer::new(h.server, 77).await;
    let hb = victim.frame(&heartbeat(MavType::MAV_TYPE_GCS), MavlinkVersion::V1);
    assert_eq!(hb.len(), 17);
    victim.sock.send_to(&hb, h.server).await.unwrap();
    let (n, _) = victim.collect(Duration::from_secs(3)).await;
    assert!(
        n <= hexd::mavlink::REPLY_CREDIT_PER_DATAGRAM as usize,
        "{n} datagrams for one heartbeat"
    );
    assert!(n >= 1, "it is still answered");
    let mut victim = Peer::new(h.server, 78).await;
    let list = victim.frame(
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }),
        MavlinkVersion::V1,
    );
    victim.sock.send_to(&list, h.server).await.unwrap();
    let (n, _) = victim.collect(Duration::from_secs(2)).await;
    assert!(
        n <= hexd::mavlink::REPLY_CREDIT_PER_DATAGRAM as usize,
        "{n} datagrams for one PARAM_REQUEST_LIST"
    );
    // The configured ground station still gets the whole list.
    let mut gcs = Peer::new(h.server, 255).await;
    gcs.send(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }))
    .await;
    let (_, ids) = gcs.collect(Duration::from_secs(1)).await;
    let values = ids.iter().filter(|&&id| id == 22).count();
    assert_eq!(values, hexd::params::values(&test_config()).len());
}
