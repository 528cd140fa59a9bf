//! The MAVLink endpoint: owns the UDP socket, keeps the station table, streams telemetry, turns
//! commands into `Command`s for the supervisor and answers each one.
//!
//! One task owns the socket and all state. Supervisor requests run on two worker tasks, one
//! request each at a time, so that a slow answer (bounded by `CommandSender`'s timeout) never
//! stops heartbeats, telemetry or the failsafe; which request runs next is [`super::queue`]'s
//! (the ground station's never wait for another peer's); their answers come back to the owner,
//! which sends the COMMAND_ACK / PARAM_VALUE.
//!
//! Per peer (source address) the endpoint keeps its own telemetry schedule (SET_MESSAGE_INTERVAL
//! changes only the asking station's streams), its own MAVFTP session, a command rate limit
//! and, for an unsigned peer that is not a configured ground station or static peer, a reply
//! credit: every datagram it sends lets hexd send it at most [`REPLY_CREDIT_PER_DATAGRAM`]
//! (at most [`REPLY_CREDIT_MAX`] banked), so a spoofed 17-byte HEARTBEAT or PARAM_REQUEST_LIST
//! cannot turn hexd into an amplifier.
//!
//! Where things are: this module holds the state, the task ([`run`]) and the sending helpers;
//! `inbound` what arrives (datagrams, frames, messages), `commands` the commands and their
//! answers, `periodic` what the endpoint sends by itself every tick.

use super::MavlinkError;
use super::mapping::{self, CommandAck};
use super::queue::{self, Queue, TokenBucket, Worker};
use super::signing::Verifier;
use super::stations::{GcsIdentity, Stations};
use super::telemetry::Streams;
use ::mavlink::dialects::ardupilotmega::{MavMessage, MavResult, MavSeverity, MavType};
use ::mavlink::{MavHeader, MavlinkVersion, Message, SigningConfig, SigningData};
use hexd_control::control::api::{Command, CommandOutcome, CommandSource, LinkHandle, Snapshot};
use hexd_core::config::Config;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

mod commands;
mod inbound;
mod periodic;

/// Counters of what the endpoint dropped (`malformed` is SYS_STATUS `errors_comm`,
/// `rejected_unsigned` is `errors_count1`; all are logged when the endpoint stops).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EndpointStats {
    pub datagrams: u64,
    pub frames: u64,
    /// Datagrams without one valid frame (garbage, bad CRC) plus frames that failed to parse.
    pub malformed: u64,
    /// Unsigned or badly signed frames while signing is on.
    pub rejected_unsigned: u64,
    /// Messages addressed to another system or component.
    pub ignored_other_target: u64,
    pub recv_errors: u64,
    pub send_errors: u64,
    /// Frames from newcomers not listed: the station table was full of ground stations still
    /// heartbeating.
    pub refused_stations: u64,
    /// Datagrams not sent because an unknown unsigned peer's reply credit was spent.
    pub reply_credit_dropped: u64,
    /// Requests refused by a peer's command rate limit or its share of the queue.
    pub rate_limited: u64,
}

/// Where an answer goes once the supervisor replied.
#[derive(Debug)]
enum Reply {
    Ack {
        to: SocketAddr,
        command: u16,
        target_system: u8,
        target_component: u8,
        what: &'static str,
    },
    Param {
        to: SocketAddr,
        index: usize,
        value: f64,
    },
}

#[derive(Debug)]
struct Job {
    command: Command,
    reply: Reply,
}

#[derive(Debug)]
struct Done {
    worker: Worker,
    reply: Reply,
    outcome: CommandOutcome,
    /// For PARAM_SET: the first snapshot published after the loop answered, so that a refused
    /// set is answered with the value the loop really holds (the snapshot at the time of the
    /// answer can still predate an earlier, accepted set handled in the same cycle).
    snapshot: Option<Arc<Snapshot>>,
}

/// Fixed interval of the housekeeping tick (failsafe, events, manual-control timeout).
const TICK: Duration = Duration::from_millis(10);
/// MANUAL_CONTROL older than this → speed and turn back to zero.
const MANUAL_TIMEOUT: Duration = Duration::from_secs(1);
/// Shortest gap between two STATUSTEXTs about one motor.
const MOTOR_TEXT_GAP: Duration = Duration::from_secs(1);
/// Shortest gap between two STATUSTEXTs saying hexd cannot navigate (position targets stream,
/// mission items repeat).
const NAV_TEXT_GAP: Duration = Duration::from_secs(5);
/// Longest wait for the snapshot that follows a PARAM_SET answer (many control cycles).
const SNAPSHOT_WAIT: Duration = Duration::from_millis(250);
/// Datagrams hexd may send an unknown unsigned peer per datagram it received from it.
pub const REPLY_CREDIT_PER_DATAGRAM: u32 = 16;
/// Most reply credit an unknown unsigned peer can bank.
pub const REPLY_CREDIT_MAX: u32 = 64;
/// Shortest gap between two walk commands from streams (MANUAL_CONTROL, RC override) into the
/// loop's queue; a faster stream's latest value goes at the next tick.
const WALK_NOTIFY_GAP: Duration = Duration::from_millis(20);

/// What the endpoint keeps per peer (source address): bounded by the station table plus the
/// static peers.
#[derive(Debug)]
struct Peer {
    streams: Streams,
    ftp: super::ftp::Server,
    commands: TokenBucket,
    /// Datagrams hexd may still send (unknown unsigned peers only).
    credit: u32,
}

impl Peer {
    fn new(now: Instant) -> Peer {
        Peer {
            streams: Streams::new(now),
            ftp: super::ftp::Server::default(),
            commands: TokenBucket::new(queue::PEER_COMMAND_RATE_HZ, queue::PEER_COMMAND_BURST),
            credit: 0,
        }
    }
}

struct Endpoint {
    cfg: Config,
    system_id: u8,
    component_id: u8,
    mavtype: MavType,
    /// `mavlink.peers`: always sent telemetry, never credit-limited.
    static_peers: Vec<SocketAddr>,
    link: LinkHandle,
    /// Signs outgoing frames only (it never verifies, so nothing a peer sends moves its clock).
    signing: Option<SigningData>,
    /// Checks incoming signatures and timestamps against hexd's clock.
    verifier: Option<Verifier>,
    identity: GcsIdentity,
    stations: Stations,
    peers: HashMap<SocketAddr, Peer>,
    /// Whether the current datagram already earned its sender reply credit.
    credited: bool,
    stats: EndpointStats,
    sequence: u8,
    started: Instant,
    last_event_id: Option<u64>,
    last_snapshot_time_s: Option<f64>,
    phase_charge_mah: Vec<f64>,
    esc_counter: u16,
    last_manual: Option<Instant>,
    /// The last walk (speed, turn) this endpoint sent (MANUAL_CONTROL, RC override,
    /// DO_CHANGE_SPEED): a channel or command that changes one of them keeps the other.
    walk_cmd: (f64, f64),
    /// Per motor: the ESC_INFO facts last announced by STATUSTEXT and when (`None` until the
    /// first snapshot was seen).
    motor_announced: Option<Vec<(mapping::MotorFacts, Option<Instant>)>>,
    /// The id of the last STATUSTEXT that could have chunks ([`Endpoint::next_text_id`]).
    text_id: u16,
    /// When a sender was last told that hexd cannot navigate ([`Endpoint::nav_text`]).
    last_nav_text: Option<Instant>,
    /// (custom_mode, armed, system_status) of the last HEARTBEAT sent.
    last_heartbeat: Option<(u32, bool, u8)>,
    queue: Queue<Job>,
    /// The priority and the normal worker's inboxes (one request each at a time).
    workers: [mpsc::Sender<Job>; 2],
    /// A walk from a stream waiting for WALK_NOTIFY_GAP, and when the last one went.
    pending_walk: Option<Command>,
    last_walk_notify: Option<Instant>,
    out: Vec<(SocketAddr, Vec<u8>)>,
}

fn worker_slot(w: Worker) -> usize {
    match w {
        Worker::Priority => 0,
        Worker::Normal => 1,
    }
}

/// One worker: runs its requests one at a time and sends each answer back.
fn spawn_worker(
    worker: Worker,
    link: &LinkHandle,
    done_tx: mpsc::Sender<Done>,
) -> (mpsc::Sender<Job>, tokio::task::JoinHandle<()>) {
    let (tx, mut rx) = mpsc::channel::<Job>(1);
    let commands = link.commands.clone();
    let mut snapshots = link.snapshots.clone();
    let task = tokio::spawn(async move {
        while let Some(job) = rx.recv().await {
            let outcome = commands.request(job.command, CommandSource::Mavlink).await;
            // The loop answers during a cycle and publishes that cycle's snapshot after it:
            // the next snapshot from now on shows the parameters after this request.
            let snapshot = if matches!(job.reply, Reply::Param { .. }) {
                snapshots.mark_unchanged();
                let _ = tokio::time::timeout(SNAPSHOT_WAIT, snapshots.changed()).await;
                Some(snapshots.borrow().clone())
            } else {
                None
            };
            let done = Done {
                worker,
                reply: job.reply,
                outcome,
                snapshot,
            };
            if done_tx.send(done).await.is_err() {
                break;
            }
        }
    });
    (tx, task)
}

/// Parse the 64-hex-character key (validated by `Config::validate`, checked again here).
fn signing_key(hex: &str) -> Result<[u8; 32], MavlinkError> {
    let bad = || MavlinkError::Config {
        field: "mavlink.signing_key".into(),
        reason: "must be 64 hex characters".into(),
    };
    if hex.len() != 64 || !hex.is_ascii() {
        return Err(bad());
    }
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        *k = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(key)
}

/// The start-up line for an endpoint that anyone on the network can command: listening on all
/// interfaces without signing (the default), while HTTP is on loopback. `None` when it is
/// signed or on a specific address.
pub fn exposure_warning(cfg: &Config, addr: Option<SocketAddr>, signed: bool) -> Option<String> {
    let addr = addr?;
    if signed || !addr.ip().is_unspecified() {
        return None;
    }
    Some(format!(
        "MAVLink listens on all interfaces ({addr}) unsigned, while HTTP is on {}: anyone who can \
         reach UDP {} can arm and drive the robot. Sign it (mavlink.signing_key) or restrict it \
         (mavlink.listen = \"127.0.0.1:{}\" or a trusted interface's address)",
        cfg.http.listen,
        addr.port(),
        addr.port()
    ))
}

/// Run the endpoint on `socket` until `shutdown` completes.
pub async fn run(
    cfg: Config,
    socket: UdpSocket,
    link: LinkHandle,
    shutdown: impl std::future::Future<Output = ()> + Send,
) -> Result<(), MavlinkError> {
    let peers = cfg
        .mavlink
        .peers
        .iter()
        .enumerate()
        .map(|(i, p)| {
            p.parse::<SocketAddr>().map_err(|e| MavlinkError::Config {
                field: format!("mavlink.peers[{i}]"),
                reason: e.to_string(),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let key = match &cfg.mavlink.signing_key {
        Some(k) => Some(signing_key(k)?),
        None => None,
    };
    let signing = key.map(|k| SigningData::from_config(SigningConfig::new(k, 0, true, false)));
    let verifier = key.map(Verifier::new);
    let (done_tx, mut done_rx) = mpsc::channel::<Done>(4);
    let (priority_tx, priority_task) = spawn_worker(Worker::Priority, &link, done_tx.clone());
    let (normal_tx, normal_task) = spawn_worker(Worker::Normal, &link, done_tx);

    let now = Instant::now();
    let initial = link.snapshots.borrow().clone();
    let mut ep = Endpoint {
        system_id: cfg.mavlink.system_id,
        component_id: cfg.mavlink.component_id,
        mavtype: mapping::mav_type(&cfg.mavlink.vehicle_type),
        peers: peers.iter().map(|p| (*p, Peer::new(now))).collect(),
        static_peers: peers,
        signing,
        verifier,
        identity: GcsIdentity::from_config(&cfg.mavlink),
        credited: false,
        // Validated by the config's range; checked again so that no number can panic the link.
        stations: Stations::new(
            Duration::try_from_secs_f64(cfg.mavlink.station_expiry_s)
                .unwrap_or(Duration::from_secs(10)),
        ),
        stats: EndpointStats::default(),
        sequence: 0,
        started: now,
        last_event_id: initial.events.last().map(|e| e.id),
        last_snapshot_time_s: None,
        phase_charge_mah: vec![0.0; initial.legs.len()],
        esc_counter: 0,
        last_manual: None,
        walk_cmd: (0.0, 0.0),
        motor_announced: None,
        text_id: 0,
        last_nav_text: None,
        last_heartbeat: None,
        queue: Queue::default(),
        workers: [priority_tx, normal_tx],
        pending_walk: None,
        last_walk_notify: None,
        out: Vec::new(),
        link,
        cfg,
    };
    tracing::info!(
        addr = ?socket.local_addr().ok(),
        system_id = ep.system_id,
        signing = ep.signing.is_some(),
        "mavlink endpoint running"
    );
    if let Some(text) = exposure_warning(&ep.cfg, socket.local_addr().ok(), ep.signing.is_some()) {
        tracing::warn!("{text}");
    }

    enum Ev {
        Shutdown,
        Datagram(usize, SocketAddr),
        RecvError(std::io::Error),
        Done(Done),
        Tick,
    }
    let mut buf = vec![0u8; 65_536];
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let ev = tokio::select! {
            _ = &mut shutdown => Ev::Shutdown,
            r = socket.recv_from(&mut buf) => match r {
                Ok((n, addr)) => Ev::Datagram(n, addr),
                Err(e) => Ev::RecvError(e),
            },
            Some(done) = done_rx.recv() => Ev::Done(done),
            _ = tick.tick() => Ev::Tick,
        };
        let now = Instant::now();
        match ev {
            Ev::Shutdown => break,
            Ev::Datagram(n, addr) => ep.on_datagram(&buf[..n], addr, now),
            // On Linux an ICMP "port unreachable" for an earlier send shows up here; the socket
            // is still fine, so count it and go on.
            Ev::RecvError(e) => {
                ep.stats.recv_errors += 1;
                tracing::debug!(error = %e, "mavlink recv error");
                // Never spin on a socket that keeps failing.
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            Ev::Done(done) => ep.on_done(done, now),
            Ev::Tick => ep.on_tick(now),
        }
        for (to, bytes) in ep.out.drain(..) {
            if let Err(e) = socket.send_to(&bytes, to).await {
                ep.stats.send_errors += 1;
                tracing::debug!(%to, error = %e, "mavlink send error");
            }
        }
    }
    priority_task.abort();
    normal_task.abort();
    tracing::info!(stats = ?ep.stats, "mavlink endpoint stopped");
    Ok(())
}

impl Endpoint {
    fn snapshot(&self) -> Arc<Snapshot> {
        self.link.snapshots.borrow().clone()
    }

    fn param(&self, snap: &Snapshot, name: &str) -> Option<f64> {
        snap.params.iter().find(|p| p.name == name).map(|p| p.value)
    }

    fn time_boot_ms(&self, now: Instant) -> u32 {
        now.saturating_duration_since(self.started).as_millis() as u32
    }

    // ---------------------------------------------------------------- output

    fn header(&mut self) -> MavHeader {
        let h = MavHeader {
            system_id: self.system_id as u32,
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        h
    }

    fn encode(&mut self, msg: &MavMessage) -> Option<Vec<u8>> {
        let header = self.header();
        let mut bytes = Vec::with_capacity(64);
        match ::mavlink::write_versioned_msg_signed(
            &mut bytes,
            MavlinkVersion::V2,
            header,
            msg,
            self.signing.as_ref(),
        ) {
            Ok(_) => Some(bytes),
            Err(e) => {
                tracing::warn!(error = %e, msg = msg.message_name(), "cannot encode");
                None
            }
        }
    }

    /// Every live station plus the static peers, without duplicates.
    fn targets(&self, now: Instant) -> Vec<SocketAddr> {
        let mut t: Vec<SocketAddr> = self.stations.live(now).map(|s| s.addr).collect();
        for p in &self.static_peers {
            if !t.contains(p) {
                t.push(*p);
            }
        }
        t
    }

    /// An unsigned peer that is neither a configured ground station nor a static peer: what
    /// hexd sends it is bounded by the datagrams it sends ([`Peer::credit`]).
    fn credit_limited(&self, to: SocketAddr) -> bool {
        self.verifier.is_none()
            && !self.static_peers.contains(&to)
            && !self
                .stations
                .get(to)
                .is_some_and(|s| self.identity.is_gcs_id(s.system_id))
    }

    /// Take one datagram of `to`'s reply credit: false (counted) if it has none left.
    fn reserve(&mut self, to: SocketAddr) -> bool {
        if !self.credit_limited(to) {
            return true;
        }
        match self.peers.get_mut(&to) {
            Some(p) if p.credit > 0 => {
                p.credit -= 1;
                true
            }
            _ => {
                self.stats.reply_credit_dropped += 1;
                false
            }
        }
    }

    /// Queue one datagram for `to`, within its reply credit.
    fn emit(&mut self, to: SocketAddr, bytes: Vec<u8>) {
        if self.reserve(to) {
            self.out.push((to, bytes));
        }
    }

    fn send_to(&mut self, to: SocketAddr, msg: &MavMessage) {
        // Credit first: a flood's answers that cannot go are not even encoded.
        if self.reserve(to)
            && let Some(b) = self.encode(msg)
        {
            self.out.push((to, b));
        }
    }

    fn broadcast(&mut self, msg: &MavMessage, now: Instant) {
        let targets = self.targets(now);
        if targets.is_empty() {
            return;
        }
        if let Some(b) = self.encode(msg) {
            for t in targets {
                self.emit(t, b.clone());
            }
        }
    }

    /// A fresh STATUSTEXT id (never 0) for a text that may need chunks: receivers join chunks
    /// by id, so two long texts in a row must not share one.
    fn next_text_id(&mut self) -> u16 {
        self.text_id = self.text_id.wrapping_add(1).max(1);
        self.text_id
    }

    fn text_to(&mut self, to: SocketAddr, severity: MavSeverity, text: &str) {
        let id = self.next_text_id();
        for m in mapping::statustext(severity, text, id) {
            self.send_to(to, &m);
        }
    }

    fn ack(
        &mut self,
        to: SocketAddr,
        command: u16,
        result: MavResult,
        target_system: u8,
        target_component: u8,
    ) {
        let ack = CommandAck {
            command,
            result,
            target_system,
            target_component,
        };
        if !self.reserve(to) {
            return;
        }
        let header = self.header();
        let mut bytes = Vec::with_capacity(32);
        match ::mavlink::write_versioned_msg_with_dialect_signed(
            &mut bytes,
            MavlinkVersion::V2,
            header,
            &mapping::AckDialect,
            &ack,
            self.signing.as_ref(),
        ) {
            Ok(_) => self.out.push((to, bytes)),
            Err(e) => tracing::warn!(error = %e, "cannot encode COMMAND_ACK"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_open_unsigned_endpoint_is_called_out() {
        let cfg = Config::default();
        let any: SocketAddr = "0.0.0.0:14550".parse().unwrap();
        let text = exposure_warning(&cfg, Some(any), false).unwrap();
        assert!(
            text.contains("all interfaces (0.0.0.0:14550) unsigned"),
            "{text}"
        );
        assert!(text.contains("HTTP is on 127.0.0.1:8080"), "{text}");
        assert!(text.contains("mavlink.signing_key"), "{text}");
        assert!(
            text.contains("mavlink.listen = \"127.0.0.1:14550\""),
            "{text}"
        );
        assert_eq!(exposure_warning(&cfg, Some(any), true), None, "signed");
        let local: SocketAddr = "127.0.0.1:14550".parse().unwrap();
        assert_eq!(
            exposure_warning(&cfg, Some(local), false),
            None,
            "restricted"
        );
    }

    #[test]
    fn signing_key_parses_hex() {
        let k = signing_key(&"0f".repeat(32)).unwrap();
        assert_eq!(k, [0x0f; 32]);
        assert!(signing_key("00").is_err());
        assert!(signing_key(&"zz".repeat(32)).is_err());
        assert!(signing_key(&"é".repeat(32)).is_err());
    }
}
