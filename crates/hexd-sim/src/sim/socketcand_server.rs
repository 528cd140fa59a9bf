//! `hexd sim-drive`: the simulated robot's CAN bus served over the socketcand protocol.
//!
//! Any socketcand client — a second hexd with `can.interface = "socketcand://HOST:PORT/can0"`,
//! python-can's `socketcand` interface, … — reaches the simulated drives as if they were on a
//! real bus behind a real socketcand: every frame the drives send goes to every client in raw
//! mode, and every frame a client sends goes onto the simulated bus *and* to the other clients
//! (a real bus shows each node's frames to all others, but not back to the sender).
//!
//! One owner per socket: each client connection is one task; the simulated bus is read by one
//! thread that fans frames out through a broadcast channel (a slow client loses frames — counted
//! and logged — instead of slowing the bus or the other clients).
//!
//! One channel per bus the legs name (`legs[k].bus`; `can0` unless the legs are split): each
//! client opens one of them, as with a real socketcand serving several interfaces, and sees
//! only that bus's traffic.
//!
//! Protocol subset (see `drive::socketcand`): `< hi >` greeting; `< open can0 >` → `< ok >`
//! (a channel the robot does not have → `< error … >`); `< rawmode >` → `< ok >`; `< send … >`; `< echo >` →
//! `< echo >`. Other socketcand commands (BCM, control and ISO-TP modes) get `< error … >`.

use crate::sim::realtime::RealtimeSim;
use crate::sim::robot::SimRobot;
use hexd_core::config::ValidConfig;
use hexd_drive::drive::CanFrame;
use hexd_drive::drive::error::DriveError;
use hexd_drive::drive::loopback::{LoopbackBus, LoopbackBuses, LoopbackPort};
use hexd_drive::drive::socketcand::{
    ClientMsg, ElementSplitter, ProtocolError, format_frame, parse_client,
};
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{broadcast, watch};
use tokio::task::JoinSet;

/// The CAN channel of a simulated robot whose legs name no bus.
pub const CHANNEL: &str = hexd_core::config::SIM_DEFAULT_BUS;
/// Clients served at once; more are told so and closed.
pub const MAX_CLIENTS: usize = 32;
/// Frames buffered per client before the oldest are dropped (≈ 1 s of the default traffic).
const FANOUT_CAPACITY: usize = 8192;
/// Pause after the raw-mode `< ok >` before frames flow. python-can reads the `< ok >` with a
/// single `recv` and compares it exactly, so a frame must not share its TCP segment.
const RAWMODE_SETTLE: Duration = Duration::from_millis(50);
/// How long shutdown waits for client tasks to close their sockets.
const CLOSE_TIMEOUT: Duration = Duration::from_secs(2);

/// A frame on the bus and who put it there (0 = the simulated drives, else a client id).
#[derive(Debug, Clone, Copy)]
struct BusFrame {
    origin: u64,
    frame: CanFrame,
    since_epoch: Duration,
}

fn now_since_epoch() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
}

/// Counters of a running server (for logs and tests).
#[derive(Debug, Default)]
pub struct ServerStats {
    pub clients_accepted: AtomicU64,
    pub frames_to_clients: AtomicU64,
    pub frames_from_clients: AtomicU64,
    /// Malformed or unsupported client elements.
    pub client_errors: AtomicU64,
    /// Frames a slow client missed.
    pub lagged_frames: AtomicU64,
}

/// Run the simulated robot of `cfg` in real time and serve its bus on `listener` until
/// `shutdown` completes; then close every client and stop the simulation.
pub async fn serve(
    cfg: ValidConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
) -> Result<(), DriveError> {
    let buses = LoopbackBuses::new(cfg.buses().into_iter().map(|b| b.name));
    let robot = SimRobot::on_buses(&cfg, &buses).map_err(|e| DriveError::Sim(e.to_string()))?;
    let sim = RealtimeSim::spawn(robot);
    if !sim.is_running() {
        return Err(DriveError::Sim("cannot start the simulation thread".into()));
    }
    tracing::info!(
        "sim-drive: {} on terrain {}, socketcand on {} (channels {})",
        cfg.robot.name,
        cfg.sim.terrain,
        listener
            .local_addr()
            .map(|a| a.to_string())
            .unwrap_or_default(),
        buses.names().join(", ")
    );
    let result = serve_buses(&buses, listener, shutdown, Arc::new(ServerStats::default())).await;
    // Joining the simulation thread takes at most one simulated step.
    let _ = tokio::task::spawn_blocking(move || sim.stop()).await;
    result
}

/// Serve an existing simulated bus (whoever runs the robot on it) as channel [`CHANNEL`] until
/// `shutdown`.
pub async fn serve_bus(
    bus: &LoopbackBus,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
    stats: Arc<ServerStats>,
) -> Result<(), DriveError> {
    let buses = LoopbackBuses::from_buses(vec![(CHANNEL.to_string(), bus.clone())]);
    serve_buses(&buses, listener, shutdown, stats).await
}

/// One served channel: the server's port on that bus and the fan-out of what it carries.
struct Channel {
    name: String,
    port: Arc<LoopbackPort>,
    fanout: broadcast::Sender<BusFrame>,
}

/// Serve existing simulated buses, each as the channel of its name, until `shutdown`.
pub async fn serve_buses(
    buses: &LoopbackBuses,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
    stats: Arc<ServerStats>,
) -> Result<(), DriveError> {
    let stop_pump = Arc::new(AtomicBool::new(false));
    let mut channels = Vec::with_capacity(buses.len());
    let mut pumps = Vec::with_capacity(buses.len());
    for (name, bus) in buses.iter() {
        let port = Arc::new(bus.attach());
        let (fanout, _) = broadcast::channel::<BusFrame>(FANOUT_CAPACITY);
        let (p, f, stop) = (port.clone(), fanout.clone(), stop_pump.clone());
        let pump = std::thread::Builder::new()
            .name(format!("sim-drive-pump-{name}"))
            .spawn(move || pump_bus(&p, &f, &stop));
        match pump {
            Ok(t) => pumps.push(t),
            Err(e) => {
                stop_pump.store(true, Ordering::SeqCst);
                return Err(DriveError::Io(format!("cannot start the bus pump: {e}")));
            }
        }
        channels.push(Channel {
            name: name.to_string(),
            port,
            fanout,
        });
    }
    let channels = Arc::new(channels);
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut clients = JoinSet::new();
    let mut next_id = 1u64;
    tokio::pin!(shutdown);
    let result = loop {
        tokio::select! {
            _ = &mut shutdown => break Ok(()),
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    // Reap finished client tasks so the count is current.
                    while clients.try_join_next().is_some() {}
                    let id = next_id;
                    next_id += 1;
                    stats.clients_accepted.fetch_add(1, Ordering::Relaxed);
                    if clients.len() >= MAX_CLIENTS {
                        tracing::warn!("sim-drive: refusing {peer}: {MAX_CLIENTS} clients already");
                        clients.spawn(refuse(stream));
                        continue;
                    }
                    tracing::info!("sim-drive: client {id} connected from {peer}");
                    clients.spawn(client(
                        stream,
                        id,
                        channels.clone(),
                        stop_rx.clone(),
                        stats.clone(),
                    ));
                }
                Err(e) => {
                    // EMFILE and friends: log, breathe, keep serving the connected clients.
                    tracing::warn!("sim-drive: accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
        }
    };
    let _ = stop_tx.send(true);
    drop(listener);
    let _ = tokio::time::timeout(CLOSE_TIMEOUT, async {
        while clients.join_next().await.is_some() {}
    })
    .await;
    clients.abort_all();
    stop_pump.store(true, Ordering::SeqCst);
    let _ = tokio::task::spawn_blocking(move || {
        for p in pumps {
            let _ = p.join();
        }
    })
    .await;
    result
}

/// Move every frame the simulated drives put on the bus into the fan-out, stamped with the
/// wall clock. A blocking thread: `LoopbackPort` waits on a condvar, not on an async waker.
fn pump_bus(port: &LoopbackPort, fanout: &broadcast::Sender<BusFrame>, stop: &AtomicBool) {
    let mut batch = Vec::with_capacity(64);
    while !stop.load(Ordering::SeqCst) {
        let Some(first) = port.recv_timeout(Duration::from_millis(20)) else {
            continue;
        };
        batch.clear();
        batch.push(first);
        port.drain_into(&mut batch);
        let t = now_since_epoch();
        for &frame in &batch {
            // No receiver (no client in raw mode) is fine: the frame is just not watched.
            let _ = fanout.send(BusFrame {
                origin: 0,
                frame,
                since_epoch: t,
            });
        }
    }
}

async fn refuse(mut stream: TcpStream) {
    let _ = stream.write_all(b"< error too many clients >").await;
    let _ = stream.shutdown().await;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// Connected, no bus opened yet.
    NoBus,
    /// `open` done.
    Bus,
    /// `rawmode` done: frames flow to the client.
    Raw,
}

/// One client connection, until it closes, fails, or the server shuts down.
async fn client(
    stream: TcpStream,
    id: u64,
    channels: Arc<Vec<Channel>>,
    mut stop: watch::Receiver<bool>,
    stats: Arc<ServerStats>,
) {
    let mut session = Session {
        id,
        open: None,
        mode: Mode::NoBus,
    };
    let _ = stream.set_nodelay(true);
    let (mut rd, mut wr) = stream.into_split();
    if wr.write_all(b"< hi >").await.is_err() {
        return;
    }
    let mut splitter = ElementSplitter::new();
    let mut frames: Option<broadcast::Receiver<BusFrame>> = None;
    let mut buf = [0u8; 4096];
    let mut out = String::with_capacity(4096);
    let reason: String = loop {
        tokio::select! {
            _ = stop.changed() => break "server shutting down".into(),
            n = rd.read(&mut buf) => {
                let n = match n {
                    Ok(0) => break "client closed".into(),
                    Ok(n) => n,
                    Err(e) => break format!("read failed: {e}"),
                };
                splitter.push(&buf[..n]);
                out.clear();
                let mut enter_raw = false;
                while let Some(el) = splitter.next_element() {
                    let msg = el.and_then(|e| parse_client(&e));
                    enter_raw |= session.answer(msg, &channels, &stats, &mut out);
                }
                if !out.is_empty() && wr.write_all(out.as_bytes()).await.is_err() {
                    break "write failed".into();
                }
                if enter_raw && let Some(c) = session.open.and_then(|i| channels.get(i)) {
                    tokio::time::sleep(RAWMODE_SETTLE).await;
                    frames = Some(c.fanout.subscribe());
                }
            }
            got = recv_frame(&mut frames), if frames.is_some() => {
                out.clear();
                forward_frames(got, &mut frames, id, &stats, &mut out);
                if !out.is_empty() && wr.write_all(out.as_bytes()).await.is_err() {
                    break "write failed".into();
                }
            }
        }
    };
    let _ = wr.shutdown().await;
    tracing::info!("sim-drive: client {id} gone ({reason})");
}

/// One client's place in the protocol: the channel it opened (index into `channels`) and its
/// mode.
struct Session {
    id: u64,
    open: Option<usize>,
    mode: Mode,
}

impl Session {
    /// Carries out one element the client sent, its answer appended to `out`; true when it
    /// entered raw mode (then the caller subscribes it to the bus's frames).
    fn answer(
        &mut self,
        msg: Result<ClientMsg, ProtocolError>,
        channels: &[Channel],
        stats: &ServerStats,
        out: &mut String,
    ) -> bool {
        let id = self.id;
        let mut enter_raw = false;
        match (msg, self.mode) {
            (Ok(ClientMsg::Echo), _) => out.push_str("< echo >"),
            (Ok(ClientMsg::Open(ch)), Mode::NoBus) => {
                match channels.iter().position(|c| c.name == ch) {
                    Some(i) => {
                        self.open = Some(i);
                        self.mode = Mode::Bus;
                        out.push_str("< ok >");
                    }
                    None => {
                        stats.client_errors.fetch_add(1, Ordering::Relaxed);
                        let have: Vec<&str> = channels.iter().map(|c| c.name.as_str()).collect();
                        out.push_str(&format!(
                            "< error no such CAN interface {ch}: this server has {} >",
                            have.join(" ")
                        ));
                    }
                }
            }
            (Ok(ClientMsg::Open(_)), _) => {
                stats.client_errors.fetch_add(1, Ordering::Relaxed);
                out.push_str("< error a bus is already open >");
            }
            (Ok(ClientMsg::RawMode), Mode::Bus) => {
                self.mode = Mode::Raw;
                enter_raw = true;
                out.push_str("< ok >");
            }
            (Ok(ClientMsg::RawMode), Mode::Raw) => out.push_str("< ok >"),
            (Ok(ClientMsg::Send(frame)), Mode::Bus | Mode::Raw) => {
                if let Some(c) = self.open.and_then(|i| channels.get(i)) {
                    stats.frames_from_clients.fetch_add(1, Ordering::Relaxed);
                    c.port.send(frame);
                    let _ = c.fanout.send(BusFrame {
                        origin: id,
                        frame,
                        since_epoch: now_since_epoch(),
                    });
                }
            }
            (Ok(ClientMsg::RawMode | ClientMsg::Send(_)), Mode::NoBus) => {
                stats.client_errors.fetch_add(1, Ordering::Relaxed);
                out.push_str("< error open a bus first >");
            }
            (Ok(ClientMsg::Unsupported(cmd)), _) => {
                stats.client_errors.fetch_add(1, Ordering::Relaxed);
                out.push_str(&format!(
                    "< error {cmd} is not supported by hexd sim-drive >"
                ));
            }
            (Err(e), _) => {
                stats.client_errors.fetch_add(1, Ordering::Relaxed);
                tracing::debug!("sim-drive: client {id}: {e}");
                out.push_str("< error could not parse command >");
            }
        }
        enter_raw
    }
}

/// Writes the bus frame `got` and whatever else is already waiting on `frames` (the other
/// nodes' frames only) into `out`, counting lagged ones.
fn forward_frames(
    got: Result<BusFrame, broadcast::error::RecvError>,
    frames: &mut Option<broadcast::Receiver<BusFrame>>,
    id: u64,
    stats: &ServerStats,
    out: &mut String,
) {
    let mut pending = Some(got);
    while let Some(got) = pending.take() {
        match got {
            Ok(bf) => {
                if bf.origin != id {
                    out.push_str(&format_frame(&bf.frame, bf.since_epoch));
                    stats.frames_to_clients.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(broadcast::error::RecvError::Lagged(n)) => {
                stats.lagged_frames.fetch_add(n, Ordering::Relaxed);
                tracing::warn!("sim-drive: client {id} too slow, {n} frames dropped");
            }
            Err(broadcast::error::RecvError::Closed) => break,
        }
        // Batch whatever else is already waiting into the same write.
        if out.len() < 16 * 1024
            && let Some(rx) = frames.as_mut()
        {
            match rx.try_recv() {
                Ok(bf) => pending = Some(Ok(bf)),
                Err(broadcast::error::TryRecvError::Lagged(n)) => {
                    pending = Some(Err(broadcast::error::RecvError::Lagged(n)))
                }
                Err(_) => {}
            }
        }
    }
}

async fn recv_frame(
    rx: &mut Option<broadcast::Receiver<BusFrame>>,
) -> Result<BusFrame, broadcast::error::RecvError> {
    match rx {
        Some(rx) => rx.recv().await,
        None => std::future::pending().await,
    }
}
