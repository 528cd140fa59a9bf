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

use super::MavlinkError;
use super::mapping::{self, Action, CommandAck, CommandFrame, EscContext};
use super::params as wire_params;
use super::queue::{self, Queue, TokenBucket, Worker};
use super::signing::{self, Verifier};
use super::stations::{GcsIdentity, Heard, Stations};
use super::telemetry::{DEFAULT_STREAMS, Streams};
use ::mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, AUTOPILOT_VERSION_DATA, AVAILABLE_MODES_DATA,
    BATTERY_STATUS_DATA, CURRENT_MODE_DATA, ESC_INFO_DATA, ESC_STATUS_DATA,
    ESC_TELEMETRY_1_TO_4_DATA, ESC_TELEMETRY_5_TO_8_DATA, FILE_TRANSFER_PROTOCOL_DATA,
    HEARTBEAT_DATA, MESSAGE_INTERVAL_DATA, MavMessage, MavMissionResult, MavMissionType,
    MavProtocolCapability, MavResult, MavSeverity, MavType, NAMED_VALUE_FLOAT_DATA,
    SYS_STATUS_DATA,
};
use ::mavlink::error::ParserError;
use ::mavlink::{
    MAVLinkMessageRaw, MavHeader, MavlinkReader, MavlinkVersion, Message, MessageData,
    SigningConfig, SigningData,
};
use hexd_control::control::api::{
    BehaviorKind, Command, CommandOutcome, CommandSource, LinkHandle, Snapshot,
};
use hexd_core::config::Config;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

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

    // ---------------------------------------------------------------- input

    fn on_datagram(&mut self, data: &[u8], from: SocketAddr, now: Instant) {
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

    fn on_frame(&mut self, raw: &MAVLinkMessageRaw, from: SocketAddr, now: Instant) {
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
            if self.peers.len() > super::stations::MAX_STATIONS + self.static_peers.len() {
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

    fn on_message(&mut self, msg: MavMessage, from: SocketAddr, sys: u8, comp: u8, now: Instant) {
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
    fn nav_text(&mut self, to: SocketAddr, text: &str, now: Instant) {
        if self
            .last_nav_text
            .is_none_or(|t| now.saturating_duration_since(t) >= NAV_TEXT_GAP)
        {
            self.last_nav_text = Some(now);
            self.text_to(to, MavSeverity::MAV_SEVERITY_WARNING, text);
        }
    }

    fn refuse_mission_item(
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

    fn on_command(&mut self, f: CommandFrame, from: SocketAddr, sys: u8, comp: u8, now: Instant) {
        if (f.target_system != 0 && f.target_system != self.system_id)
            || (f.target_component != 0 && f.target_component != self.component_id)
        {
            self.stats.ignored_other_target += 1;
            return;
        }
        let action = mapping::decode_command(&f);
        self.execute(action, f.command, from, sys, comp, now);
    }

    fn execute(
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
    fn submit(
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
    fn dispatch(&mut self) {
        for (w, _, job) in self.queue.dispatch() {
            // Capacity 1 and one request per worker at a time: this fails only if the worker
            // is gone (it ends with the endpoint).
            if let Err(e) = self.workers[worker_slot(w)].try_send(job) {
                tracing::warn!(error = %e, "mavlink worker gone");
                self.queue.finished(w);
            }
        }
    }

    fn on_done(&mut self, done: Done, now: Instant) {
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

    // ---------------------------------------------------------------- periodic

    fn on_tick(&mut self, now: Instant) {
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
    fn notify_walk(&mut self, walk: Command, now: Instant) {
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
    fn nominal_walk_speed_m_s(&self) -> f64 {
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
    fn announce_motor_changes(&mut self, snap: &Snapshot, now: Instant) {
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
    fn tell_motor_state(&mut self, to: SocketAddr, now: Instant) {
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
    fn integrate_phase_charge(&mut self, snap: &Snapshot) {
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

    fn esc_context(&self, snap: &Snapshot, now: Instant) -> EscContext {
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
    fn ever_built(id: u32) -> bool {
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
    fn build(&self, id: u32, snap: &Snapshot, now: Instant) -> Vec<MavMessage> {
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

    fn autopilot_version(&self) -> MavMessage {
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
