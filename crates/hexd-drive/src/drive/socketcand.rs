//! The socketcand protocol (raw mode) and the TCP client transport.
//!
//! socketcand (github.com/linux-can/socketcand) carries CAN frames over TCP as ASCII elements
//! `< … >`. The parts hexd uses, as socketcand and python-can speak them:
//!
//! ```text
//! server: < hi >                              on connect
//! client: < open can0 >        server: < ok > (or < error … >)
//! client: < rawmode >          server: < ok >
//! server: < frame 123 1702500000.123456 0102AB >   a frame seen on the bus (id hex, time, data hex)
//! client: < send 123 3 01 02 AB >             put a frame on the bus (id hex, length, bytes hex)
//! client: < echo >             server: < echo >   keepalive
//! ```
//!
//! The first half of this file is pure (splitting a byte stream into elements, parsing and
//! formatting them) and is shared by the client below and by the simulator's server
//! (`sim::socketcand_server`). It never panics on any input (a proptest feeds it garbage).
//!
//! The client runs one I/O thread per connection so the control loop never touches the
//! network: `send` and `recv` only move frames through bounded channels. The thread does the
//! handshake, the `< echo >` keepalive, detects a dead or silent server, and reconnects with
//! exponential backoff, reporting the outage through [`LinkStatus`].

use super::error::DriveError;
use super::frame::CanFrame;
use super::transport::{CanTransport, LinkStatus};
use std::io::{ErrorKind, Read, Write};
use std::net::{Shutdown, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

// ───────────────────────────── protocol (pure) ─────────────────────────────

/// Longest element accepted. Real elements are < 64 bytes; anything longer is garbage and
/// is discarded instead of growing a buffer without bound.
pub const MAX_ELEMENT_LEN: usize = 256;

/// Why an element (or a stretch of the stream) could not be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    #[error("bytes outside < … >: {0:?}")]
    Garbage(String),
    #[error("element longer than {MAX_ELEMENT_LEN} bytes")]
    TooLong,
    #[error("element is not ASCII")]
    NotAscii,
    #[error("empty element")]
    Empty,
    #[error("unknown element {0:?}")]
    Unknown(String),
    #[error("bad frame {0:?}: {1}")]
    BadFrame(String, &'static str),
    #[error("extended (29-bit) ids are not used by CANSimple: {0:?}")]
    Extended(String),
}

/// Splits a TCP byte stream into the text between `<` and `>` of each element.
#[derive(Debug, Default)]
pub struct ElementSplitter {
    buf: Vec<u8>,
}

impl ElementSplitter {
    pub fn new() -> ElementSplitter {
        ElementSplitter::default()
    }

    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes waiting for the rest of an element.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// The next complete element's inner text (trimmed), or a problem with the stream; `None`
    /// when more bytes are needed.
    pub fn next_element(&mut self) -> Option<Result<String, ProtocolError>> {
        // Leading bytes before '<': whitespace is fine, anything else is garbage.
        let start = match self.buf.iter().position(|&b| b == b'<') {
            Some(p) => p,
            None => {
                let junk = self.buf.iter().any(|b| !b.is_ascii_whitespace());
                if junk && self.buf.len() > MAX_ELEMENT_LEN {
                    let text = lossy(&self.buf);
                    self.buf.clear();
                    return Some(Err(ProtocolError::Garbage(text)));
                }
                if !junk {
                    self.buf.clear();
                }
                return None;
            }
        };
        if self.buf[..start].iter().any(|b| !b.is_ascii_whitespace()) {
            let text = lossy(&self.buf[..start]);
            self.buf.drain(..start);
            return Some(Err(ProtocolError::Garbage(text)));
        }
        // Whitespace between elements is fine; drop it so the buffer starts at '<'.
        self.buf.drain(..start);
        let start = 0;
        // From '<': find the closing '>' — or another '<', which means the first element was
        // cut short (e.g. a truncated write); drop it and resynchronise on the new '<'.
        let rest = &self.buf[start + 1..];
        match rest.iter().position(|&b| b == b'>' || b == b'<') {
            Some(off) if rest[off] == b'<' => {
                let text = lossy(&self.buf[start..start + 1 + off]);
                self.buf.drain(..start + 1 + off);
                Some(Err(ProtocolError::Garbage(text)))
            }
            Some(off) => {
                let end = start + 1 + off; // index of '>'
                let inner = &self.buf[start + 1..end];
                let result = if end - start > MAX_ELEMENT_LEN {
                    Err(ProtocolError::TooLong)
                } else if !inner.is_ascii() {
                    Err(ProtocolError::NotAscii)
                } else {
                    let s = String::from_utf8_lossy(inner).trim().to_string();
                    if s.is_empty() {
                        Err(ProtocolError::Empty)
                    } else {
                        Ok(s)
                    }
                };
                self.buf.drain(..=end);
                Some(result)
            }
            None => {
                if self.buf.len() - start > MAX_ELEMENT_LEN {
                    self.buf.clear();
                    Some(Err(ProtocolError::TooLong))
                } else {
                    None
                }
            }
        }
    }
}

fn lossy(b: &[u8]) -> String {
    let s = String::from_utf8_lossy(b);
    s.chars().take(64).collect()
}

/// An element a server sends.
#[derive(Debug, Clone, PartialEq)]
pub enum ServerMsg {
    Hi,
    Ok,
    Echo,
    /// A frame seen on the bus, with the server's timestamp (s since the UNIX epoch).
    Frame {
        frame: CanFrame,
        timestamp_s: f64,
    },
    /// `< error … >`: the text after `error`.
    Error(String),
}

/// An element a client sends.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientMsg {
    Open(String),
    RawMode,
    Echo,
    Send(CanFrame),
    /// A socketcand command hexd's server does not implement (`bcmmode`, `add`, …).
    Unsupported(String),
}

/// Parse a standard (11-bit) id in hex. Ids written with 8 digits or above 0x7FF are
/// extended ids, which CANSimple does not use.
fn parse_std_id(tok: &str, elem: &str) -> Result<u16, ProtocolError> {
    if tok.is_empty() || tok.len() > 8 || !tok.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(ProtocolError::BadFrame(elem.into(), "id is not hex"));
    }
    let id = u32::from_str_radix(tok, 16)
        .map_err(|_| ProtocolError::BadFrame(elem.into(), "id is not hex"))?;
    if tok.len() == 8 || id > 0x7FF {
        return Err(ProtocolError::Extended(elem.into()));
    }
    Ok(id as u16)
}

fn hex_byte(tok: &str) -> Option<u8> {
    if tok.is_empty() || tok.len() > 2 || !tok.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u8::from_str_radix(tok, 16).ok()
}

/// Parse the inner text of an element sent by a server.
pub fn parse_server(elem: &str) -> Result<ServerMsg, ProtocolError> {
    let mut toks = elem.split_ascii_whitespace();
    let Some(cmd) = toks.next() else {
        return Err(ProtocolError::Empty);
    };
    match cmd {
        "hi" => Ok(ServerMsg::Hi),
        "ok" => Ok(ServerMsg::Ok),
        "echo" => Ok(ServerMsg::Echo),
        "error" => Ok(ServerMsg::Error(toks.collect::<Vec<_>>().join(" "))),
        "frame" => {
            let id_tok = toks
                .next()
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "missing id"))?;
            let id = parse_std_id(id_tok, elem)?;
            let ts_tok = toks
                .next()
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "missing timestamp"))?;
            let timestamp_s: f64 = ts_tok
                .parse()
                .ok()
                .filter(|t: &f64| t.is_finite())
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "bad timestamp"))?;
            // Data: contiguous hex (socketcand); tolerate it split into several tokens.
            let hex: String = toks.collect();
            if !hex.len().is_multiple_of(2) || hex.len() > 16 {
                return Err(ProtocolError::BadFrame(elem.into(), "bad data length"));
            }
            let mut data = [0u8; 8];
            for (i, pair) in hex.as_bytes().chunks(2).enumerate() {
                let s = std::str::from_utf8(pair)
                    .map_err(|_| ProtocolError::BadFrame(elem.into(), "data is not hex"))?;
                data[i] = hex_byte(s)
                    .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "data is not hex"))?;
            }
            let frame = CanFrame::from_raw(id, &data[..hex.len() / 2])
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "bad frame"))?;
            Ok(ServerMsg::Frame { frame, timestamp_s })
        }
        _ => Err(ProtocolError::Unknown(elem.chars().take(64).collect())),
    }
}

/// Parse the inner text of an element sent by a client.
pub fn parse_client(elem: &str) -> Result<ClientMsg, ProtocolError> {
    let mut toks = elem.split_ascii_whitespace();
    let Some(cmd) = toks.next() else {
        return Err(ProtocolError::Empty);
    };
    match cmd {
        "open" => {
            let ch = toks
                .next()
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "open needs a channel"))?;
            Ok(ClientMsg::Open(ch.chars().take(32).collect()))
        }
        "rawmode" => Ok(ClientMsg::RawMode),
        "echo" => Ok(ClientMsg::Echo),
        "send" => {
            let id_tok = toks
                .next()
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "missing id"))?;
            let id = parse_std_id(id_tok, elem)?;
            let len_tok = toks
                .next()
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "missing length"))?;
            let len = hex_byte(len_tok)
                .filter(|l| *l <= 8)
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "bad length"))?
                as usize;
            let mut data = [0u8; 8];
            let mut n = 0;
            for tok in toks {
                if n >= len {
                    return Err(ProtocolError::BadFrame(
                        elem.into(),
                        "more bytes than length",
                    ));
                }
                data[n] = hex_byte(tok)
                    .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "data is not hex"))?;
                n += 1;
            }
            if n != len {
                return Err(ProtocolError::BadFrame(
                    elem.into(),
                    "fewer bytes than length",
                ));
            }
            let frame = CanFrame::from_raw(id, &data[..len])
                .ok_or_else(|| ProtocolError::BadFrame(elem.into(), "bad frame"))?;
            Ok(ClientMsg::Send(frame))
        }
        "bcmmode" | "controlmode" | "isotpmode" | "add" | "update" | "delete" | "filter"
        | "subscribe" | "unsubscribe" | "statistics" => Ok(ClientMsg::Unsupported(cmd.to_string())),
        _ => Err(ProtocolError::Unknown(elem.chars().take(64).collect())),
    }
}

/// `< frame ID SECS.USECS DATA >` exactly as socketcand writes it: 3 hex digits for a
/// standard id (python-can infers "extended" from any other width), contiguous upper-case hex
/// data (empty for a zero-length frame).
pub fn format_frame(frame: &CanFrame, since_epoch: Duration) -> String {
    let mut s = format!(
        "< frame {:03X} {}.{:06} ",
        frame.raw_id(),
        since_epoch.as_secs(),
        since_epoch.subsec_micros()
    );
    for b in frame.payload() {
        s.push_str(&format!("{b:02X}"));
    }
    s.push_str(" >");
    s
}

/// `< send ID LEN B0 B1 … >`.
pub fn format_send(frame: &CanFrame) -> String {
    let mut s = format!("< send {:03X} {}", frame.raw_id(), frame.payload().len());
    for b in frame.payload() {
        s.push_str(&format!(" {b:02X}"));
    }
    s.push_str(" >");
    s
}

// ───────────────────────────── client transport ─────────────────────────────

/// Settings of the socketcand client.
#[derive(Debug, Clone)]
pub struct SocketcandConfig {
    pub host: String,
    pub port: u16,
    pub channel: String,
    /// First reconnect delay (doubles after every failed attempt)…
    pub reconnect_min: Duration,
    /// … up to this.
    pub reconnect_max: Duration,
    /// `< echo >` keepalive period.
    pub echo_interval: Duration,
    /// No byte from the server for this long (despite the echoes) → the link is dead.
    pub silence_timeout: Duration,
    /// TCP connect and handshake deadline per attempt.
    pub connect_timeout: Duration,
}

impl SocketcandConfig {
    pub fn new(host: &str, port: u16, channel: &str, cfg: &hexd_core::config::CanConfig) -> Self {
        SocketcandConfig {
            host: host.to_string(),
            port,
            channel: channel.to_string(),
            reconnect_min: Duration::from_millis(cfg.reconnect_min_ms.max(1)),
            reconnect_max: Duration::from_millis(cfg.reconnect_max_ms.max(cfg.reconnect_min_ms)),
            echo_interval: Duration::from_secs(1),
            silence_timeout: Duration::from_secs(3),
            connect_timeout: Duration::from_secs(2),
        }
    }

    fn addr(&self) -> String {
        format!("{}:{}", self.host, self.port)
    }
}

/// Frames buffered each way. At 200 Hz × 6 axes × 4 messages that is ~0.8 s of traffic.
const QUEUE_LEN: usize = 4096;

#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    connected: AtomicBool,
    /// Connection attempts that ended (successfully or not): lets `wait_connected` fail fast.
    attempts: AtomicU64,
    reconnects: AtomicU64,
    outages: AtomicU64,
    rx_dropped: AtomicU64,
    malformed: AtomicU64,
    last_error: Mutex<Option<String>>,
    /// Set when the last failure was the server's own `< error … >` during the handshake.
    server_refused: AtomicBool,
}

impl Shared {
    fn set_error(&self, e: String) {
        if let Ok(mut g) = self.last_error.lock() {
            *g = Some(e);
        }
    }
    fn error(&self) -> Option<String> {
        self.last_error.lock().ok().and_then(|g| g.clone())
    }
}

/// A socketcand client: `socketcand://HOST:PORT/CHANNEL`.
pub struct SocketcandTransport {
    name: String,
    addr: String,
    shared: Arc<Shared>,
    tx: SyncSender<CanFrame>,
    rx: Receiver<CanFrame>,
    thread: Option<JoinHandle<()>>,
}

impl SocketcandTransport {
    /// Start the I/O thread; returns at once (the connection comes up in the background).
    pub fn start(cfg: SocketcandConfig) -> Result<SocketcandTransport, DriveError> {
        let name = format!("socketcand://{}/{}", cfg.addr(), cfg.channel);
        let addr = cfg.addr();
        let shared = Arc::new(Shared::default());
        let (tx, tx_rx) = mpsc::sync_channel::<CanFrame>(QUEUE_LEN);
        let (rx_tx, rx) = mpsc::sync_channel::<CanFrame>(QUEUE_LEN);
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("socketcand-io".into())
            .spawn(move || io_thread(cfg, sh, tx_rx, rx_tx))
            .map_err(|e| DriveError::Socketcand {
                addr: addr.clone(),
                reason: format!("cannot start I/O thread: {e}"),
            })?;
        Ok(SocketcandTransport {
            name,
            addr,
            shared,
            tx,
            rx,
            thread: Some(thread),
        })
    }

    /// Wait (bounded) until the first handshake succeeded. Fails fast with the reason when the
    /// first attempt fails — a refused connection, or the server's own `< error … >`.
    pub fn wait_connected(&self, timeout: Duration) -> Result<(), DriveError> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.shared.connected.load(Ordering::SeqCst) {
                return Ok(());
            }
            if self.shared.attempts.load(Ordering::SeqCst) > 0 || Instant::now() >= deadline {
                let reason = self
                    .shared
                    .error()
                    .unwrap_or_else(|| "no answer from the server".into());
                return Err(if self.shared.server_refused.load(Ordering::SeqCst) {
                    DriveError::ServerError {
                        addr: self.addr.clone(),
                        message: reason,
                    }
                } else {
                    DriveError::Socketcand {
                        addr: self.addr.clone(),
                        reason,
                    }
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl CanTransport for SocketcandTransport {
    fn send(&mut self, f: &CanFrame) -> Result<(), DriveError> {
        if !self.shared.connected.load(Ordering::SeqCst) {
            return Err(DriveError::Disconnected {
                name: self.name.clone(),
            });
        }
        match self.tx.try_send(*f) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => Err(DriveError::QueueFull {
                name: self.name.clone(),
            }),
            Err(TrySendError::Disconnected(_)) => Err(DriveError::Disconnected {
                name: self.name.clone(),
            }),
        }
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, DriveError> {
        match self.rx.try_recv() {
            Ok(f) => Ok(Some(f)),
            Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => Ok(None),
        }
    }

    fn is_connected(&self) -> bool {
        self.shared.connected.load(Ordering::SeqCst)
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn link_status(&self) -> LinkStatus {
        LinkStatus {
            connected: self.is_connected(),
            reconnects: self.shared.reconnects.load(Ordering::SeqCst),
            outages: self.shared.outages.load(Ordering::SeqCst),
            rx_dropped: self.shared.rx_dropped.load(Ordering::SeqCst),
            malformed: self.shared.malformed.load(Ordering::SeqCst),
            last_error: self.shared.error(),
            ..LinkStatus::default()
        }
    }
}

impl Drop for SocketcandTransport {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Connect, handshake, run; on failure back off and repeat, until stopped.
fn io_thread(
    cfg: SocketcandConfig,
    shared: Arc<Shared>,
    tx_rx: Receiver<CanFrame>,
    rx_tx: SyncSender<CanFrame>,
) {
    let mut backoff = cfg.reconnect_min;
    let mut ever_connected = false;
    while !shared.stop.load(Ordering::SeqCst) {
        match connect(&cfg, &shared) {
            Ok((stream, splitter)) => {
                // Frames queued while we were down are stale position targets: never send them.
                while tx_rx.try_recv().is_ok() {}
                if ever_connected {
                    shared.reconnects.fetch_add(1, Ordering::SeqCst);
                    tracing::info!("socketcand {}: reconnected", cfg.addr());
                }
                ever_connected = true;
                backoff = cfg.reconnect_min;
                shared.server_refused.store(false, Ordering::SeqCst);
                shared.connected.store(true, Ordering::SeqCst);
                shared.attempts.fetch_add(1, Ordering::SeqCst);
                let reason = session(&cfg, &shared, stream, splitter, &tx_rx, &rx_tx);
                shared.connected.store(false, Ordering::SeqCst);
                if shared.stop.load(Ordering::SeqCst) {
                    break;
                }
                shared.outages.fetch_add(1, Ordering::SeqCst);
                tracing::warn!("socketcand {}: link lost: {reason}", cfg.addr());
                shared.set_error(reason);
            }
            Err(reason) => {
                tracing::debug!("socketcand {}: {reason}", cfg.addr());
                shared.set_error(reason);
                shared.attempts.fetch_add(1, Ordering::SeqCst);
            }
        }
        // Back off (in small slices so a drop is not delayed).
        let until = Instant::now() + backoff;
        while Instant::now() < until && !shared.stop.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(10));
        }
        backoff = (backoff * 2).min(cfg.reconnect_max);
    }
}

/// Read the next server element during the handshake, within the deadline.
fn next_server_msg(
    stream: &mut TcpStream,
    splitter: &mut ElementSplitter,
    deadline: Instant,
    shared: &Shared,
) -> Result<ServerMsg, String> {
    let mut buf = [0u8; 512];
    loop {
        while let Some(el) = splitter.next_element() {
            match el.map(|e| parse_server(&e)) {
                Ok(Ok(ServerMsg::Frame { .. })) => continue, // not yet in raw mode: ignore
                Ok(Ok(m)) => return Ok(m),
                Ok(Err(e)) | Err(e) => return Err(format!("handshake: {e}")),
            }
        }
        if Instant::now() >= deadline {
            return Err("handshake timed out".into());
        }
        if shared.stop.load(Ordering::SeqCst) {
            return Err("stopped".into());
        }
        match stream.read(&mut buf) {
            Ok(0) => return Err("server closed the connection during the handshake".into()),
            Ok(n) => splitter.push(&buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(format!("handshake: {e}")),
        }
    }
}

fn expect(
    stream: &mut TcpStream,
    splitter: &mut ElementSplitter,
    deadline: Instant,
    shared: &Shared,
    want: ServerMsg,
    step: &str,
) -> Result<(), String> {
    match next_server_msg(stream, splitter, deadline, shared)? {
        m if m == want => Ok(()),
        ServerMsg::Error(text) => {
            shared.server_refused.store(true, Ordering::SeqCst);
            Err(format!("server refused {step}: < error {text} >"))
        }
        other => Err(format!("{step}: expected {want:?}, got {other:?}")),
    }
}

fn connect(
    cfg: &SocketcandConfig,
    shared: &Shared,
) -> Result<(TcpStream, ElementSplitter), String> {
    let addr = cfg
        .addr()
        .to_socket_addrs()
        .map_err(|e| format!("cannot resolve {}: {e}", cfg.addr()))?
        .next()
        .ok_or_else(|| format!("cannot resolve {}", cfg.addr()))?;
    let mut stream = TcpStream::connect_timeout(&addr, cfg.connect_timeout)
        .map_err(|e| format!("cannot connect to {addr}: {e}"))?;
    let io = |e: std::io::Error| format!("socket setup: {e}");
    stream.set_nodelay(true).map_err(io)?;
    stream
        .set_read_timeout(Some(Duration::from_millis(50)))
        .map_err(io)?;
    stream
        .set_write_timeout(Some(Duration::from_millis(500)))
        .map_err(io)?;
    let deadline = Instant::now() + cfg.connect_timeout;
    let mut splitter = ElementSplitter::new();
    expect(
        &mut stream,
        &mut splitter,
        deadline,
        shared,
        ServerMsg::Hi,
        "the greeting",
    )?;
    let w = |e: std::io::Error| format!("handshake write: {e}");
    stream
        .write_all(format!("< open {} >", cfg.channel).as_bytes())
        .map_err(w)?;
    expect(
        &mut stream,
        &mut splitter,
        deadline,
        shared,
        ServerMsg::Ok,
        &format!("`open {}`", cfg.channel),
    )?;
    stream.write_all(b"< rawmode >").map_err(w)?;
    expect(
        &mut stream,
        &mut splitter,
        deadline,
        shared,
        ServerMsg::Ok,
        "`rawmode`",
    )?;
    Ok((stream, splitter))
}

/// Run one established connection until it fails or the transport is dropped; returns why
/// it ended.
fn session(
    cfg: &SocketcandConfig,
    shared: &Arc<Shared>,
    stream: TcpStream,
    splitter: ElementSplitter,
    tx_rx: &Receiver<CanFrame>,
    rx_tx: &SyncSender<CanFrame>,
) -> String {
    let mut writer = stream;
    let reader = match writer.try_clone() {
        Ok(r) => r,
        Err(e) => return format!("cannot clone socket: {e}"),
    };
    let dead = Arc::new(Mutex::new(None::<String>));
    let last_rx = Arc::new(Mutex::new(Instant::now()));
    let rd = {
        let (shared, dead, last_rx, rx_tx) =
            (shared.clone(), dead.clone(), last_rx.clone(), rx_tx.clone());
        std::thread::Builder::new()
            .name("socketcand-rx".into())
            .spawn(move || reader_loop(reader, splitter, &shared, &dead, &last_rx, &rx_tx))
    };
    let rd = match rd {
        Ok(h) => h,
        Err(e) => return format!("cannot start reader: {e}"),
    };

    let mut next_echo = Instant::now() + cfg.echo_interval;
    let mut out = String::new();
    let reason = loop {
        if shared.stop.load(Ordering::SeqCst) {
            break "stopped".to_string();
        }
        if let Some(r) = dead.lock().ok().and_then(|g| g.clone()) {
            break r;
        }
        let silent = last_rx.lock().map(|t| t.elapsed()).unwrap_or_default();
        if silent > cfg.silence_timeout {
            break format!("server silent for {:.1} s", silent.as_secs_f64());
        }
        let wait = next_echo
            .saturating_duration_since(Instant::now())
            .min(Duration::from_millis(20));
        out.clear();
        match tx_rx.recv_timeout(wait) {
            Ok(f) => {
                out.push_str(&format_send(&f));
                // Coalesce whatever else is queued into one write.
                while let Ok(f) = tx_rx.try_recv() {
                    out.push_str(&format_send(&f));
                    if out.len() > 16 * 1024 {
                        break;
                    }
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break "transport dropped".to_string(),
        }
        if Instant::now() >= next_echo {
            out.push_str("< echo >");
            next_echo = Instant::now() + cfg.echo_interval;
        }
        if !out.is_empty()
            && let Err(e) = writer.write_all(out.as_bytes())
        {
            break format!("write failed: {e}");
        }
    };
    let _ = writer.shutdown(Shutdown::Both);
    let _ = rd.join();
    reason
}

fn reader_loop(
    mut stream: TcpStream,
    mut splitter: ElementSplitter,
    shared: &Shared,
    dead: &Mutex<Option<String>>,
    last_rx: &Mutex<Instant>,
    rx_tx: &SyncSender<CanFrame>,
) {
    let mut buf = [0u8; 4096];
    let set_dead = |r: String| {
        if let Ok(mut g) = dead.lock() {
            g.get_or_insert(r);
        }
    };
    loop {
        // Elements left over from the handshake are handled before the first read.
        while let Some(el) = splitter.next_element() {
            match el.and_then(|e| parse_server(&e)) {
                Ok(ServerMsg::Frame { frame, .. }) => {
                    if rx_tx.try_send(frame).is_err() {
                        shared.rx_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Ok(ServerMsg::Echo) | Ok(ServerMsg::Ok) | Ok(ServerMsg::Hi) => {}
                Ok(ServerMsg::Error(text)) => {
                    tracing::warn!("socketcand server: < error {text} >");
                    shared.set_error(format!("server: < error {text} >"));
                }
                Err(e) => {
                    tracing::debug!("socketcand: dropped {e}");
                    shared.malformed.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        if shared.stop.load(Ordering::SeqCst) || dead.lock().map(|g| g.is_some()).unwrap_or(true) {
            return;
        }
        match stream.read(&mut buf) {
            Ok(0) => {
                set_dead("server closed the connection".into());
                return;
            }
            Ok(n) => {
                if let Ok(mut t) = last_rx.lock() {
                    *t = Instant::now();
                }
                splitter.push(&buf[..n]);
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => {
                set_dead(format!("read failed: {e}"));
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn all(s: &mut ElementSplitter) -> Vec<Result<String, ProtocolError>> {
        let mut v = Vec::new();
        while let Some(e) = s.next_element() {
            v.push(e);
        }
        v
    }

    #[test]
    fn splits_elements_across_reads() {
        let mut s = ElementSplitter::new();
        s.push(b"< hi >< o");
        assert_eq!(all(&mut s), vec![Ok("hi".to_string())]);
        s.push(b"k >\n< frame 001 1.5 ");
        assert_eq!(all(&mut s), vec![Ok("ok".to_string())]);
        s.push(b"0102 >");
        assert_eq!(all(&mut s), vec![Ok("frame 001 1.5 0102".to_string())]);
        assert_eq!(s.pending(), 0);
    }

    #[test]
    fn splitter_recovers_from_garbage() {
        let mut s = ElementSplitter::new();
        s.push(b"xx< hi >< fra< ok >");
        let got = all(&mut s);
        assert!(matches!(got[0], Err(ProtocolError::Garbage(_))));
        assert_eq!(got[1], Ok("hi".to_string()));
        assert!(matches!(got[2], Err(ProtocolError::Garbage(_))));
        assert_eq!(got[3], Ok("ok".to_string()));
        // An element that never ends is dropped once it is too long.
        s.push(b"< ");
        s.push(&[b'a'; MAX_ELEMENT_LEN + 1]);
        assert_eq!(all(&mut s), vec![Err(ProtocolError::TooLong)]);
        s.push(b"<>< \xff >");
        assert_eq!(
            all(&mut s),
            vec![Err(ProtocolError::Empty), Err(ProtocolError::NotAscii)]
        );
    }

    #[test]
    fn parses_server_elements() {
        assert_eq!(parse_server("hi"), Ok(ServerMsg::Hi));
        assert_eq!(parse_server("ok"), Ok(ServerMsg::Ok));
        assert_eq!(parse_server("echo"), Ok(ServerMsg::Echo));
        assert_eq!(
            parse_server("error could not open bus"),
            Ok(ServerMsg::Error("could not open bus".into()))
        );
        assert_eq!(
            parse_server("frame 123 1680000000.250000 0102AB"),
            Ok(ServerMsg::Frame {
                frame: CanFrame::from_raw(0x123, &[1, 2, 0xAB]).unwrap(),
                timestamp_s: 1_680_000_000.25
            })
        );
        // Zero-length frame, as socketcand writes it (two spaces).
        assert_eq!(
            parse_server("frame 002 1.000000 "),
            Ok(ServerMsg::Frame {
                frame: CanFrame::from_raw(2, &[]).unwrap(),
                timestamp_s: 1.0
            })
        );
        for bad in [
            "frame",
            "frame 12G 1.0 00",
            "frame 123 x 00",
            "frame 123 1.0 0",
            "frame 123 1.0 000102030405060708",
            "frame 123 inf 00",
            "frame 123 1.0 zz",
            "bogus",
        ] {
            assert!(parse_server(bad).is_err(), "{bad}");
        }
        assert!(matches!(
            parse_server("frame 1FFFFFFF 1.0 00"),
            Err(ProtocolError::Extended(_))
        ));
        assert!(matches!(
            parse_server("frame 00000123 1.0 00"),
            Err(ProtocolError::Extended(_))
        ));
    }

    #[test]
    fn parses_client_elements() {
        assert_eq!(
            parse_client("open can0"),
            Ok(ClientMsg::Open("can0".into()))
        );
        assert_eq!(parse_client("rawmode"), Ok(ClientMsg::RawMode));
        assert_eq!(parse_client("echo"), Ok(ClientMsg::Echo));
        // python-can writes unpadded lower-case bytes and a hex length.
        assert_eq!(
            parse_client("send 027 8 8 0 0 0 0 0 0 0"),
            Ok(ClientMsg::Send(
                CanFrame::from_raw(0x27, &[8, 0, 0, 0, 0, 0, 0, 0]).unwrap()
            ))
        );
        assert_eq!(
            parse_client("send 002 0"),
            Ok(ClientMsg::Send(CanFrame::from_raw(2, &[]).unwrap()))
        );
        assert_eq!(
            parse_client("bcmmode"),
            Ok(ClientMsg::Unsupported("bcmmode".into()))
        );
        for bad in [
            "open",
            "send",
            "send 123",
            "send 123 2 01",
            "send 123 1 01 02",
            "send 123 9 0 0 0 0 0 0 0 0 0",
            "send 123 1 100",
            "send 800 0",
            "nonsense",
        ] {
            assert!(parse_client(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn formats_round_trip() {
        let f = CanFrame::from_raw(0x2C, &[0xDE, 0xAD, 0, 1]).unwrap();
        let s = format_frame(&f, Duration::new(1_702_500_000, 123_456_789));
        assert_eq!(s, "< frame 02C 1702500000.123456 DEAD0001 >");
        let mut sp = ElementSplitter::new();
        sp.push(s.as_bytes());
        let el = sp.next_element().unwrap().unwrap();
        assert_eq!(
            parse_server(&el),
            Ok(ServerMsg::Frame {
                frame: f,
                timestamp_s: 1_702_500_000.123456
            })
        );
        let s = format_send(&f);
        assert_eq!(s, "< send 02C 4 DE AD 00 01 >");
        sp.push(s.as_bytes());
        let el = sp.next_element().unwrap().unwrap();
        assert_eq!(parse_client(&el), Ok(ClientMsg::Send(f)));
        let empty = CanFrame::from_raw(0x7FF, &[]).unwrap();
        assert_eq!(
            format_frame(&empty, Duration::ZERO),
            "< frame 7FF 0.000000  >"
        );
    }

    /// Read from a fake server's socket until `want` has been seen (bounded).
    fn read_until(s: &mut TcpStream, want: &str) {
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut got = String::new();
        let mut buf = [0u8; 256];
        while !got.contains(want) {
            assert!(Instant::now() < deadline, "never got {want:?}, got {got:?}");
            match s.read(&mut buf) {
                Ok(0) => panic!("client closed while waiting for {want:?}"),
                Ok(n) => got.push_str(&String::from_utf8_lossy(&buf[..n])),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) => panic!("{e}"),
            }
        }
    }

    /// A hand-written server: handshake, then garbage, a malformed frame, an `< error >`, one
    /// good frame — and then silence (no echo answers), which the client must treat as a dead
    /// link and reconnect.
    #[test]
    fn client_survives_garbage_and_detects_a_silent_server() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let cfg = SocketcandConfig {
            host: "127.0.0.1".into(),
            port,
            channel: "can0".into(),
            reconnect_min: Duration::from_millis(10),
            reconnect_max: Duration::from_millis(50),
            echo_interval: Duration::from_millis(50),
            silence_timeout: Duration::from_millis(300),
            connect_timeout: Duration::from_secs(2),
        };
        let mut t = SocketcandTransport::start(cfg).unwrap();
        let (mut s, _) = listener.accept().unwrap();
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        s.write_all(b"< hi >").unwrap();
        read_until(&mut s, "< open can0 >");
        s.write_all(b"< ok >").unwrap();
        read_until(&mut s, "< rawmode >");
        s.write_all(b"< ok >").unwrap();
        t.wait_connected(Duration::from_secs(3)).unwrap();
        let good = CanFrame::from_raw(0x21, &[1, 2, 3]).unwrap();
        s.write_all(b"junk< frame 021 1.0 0 >< frame 1FFFFFFF 1.0 00 >< error bus off >")
            .unwrap();
        s.write_all(format_frame(&good, Duration::from_secs(5)).as_bytes())
            .unwrap();
        // The client keeps echoing meanwhile.
        read_until(&mut s, "< echo >");
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut got = Vec::new();
        while got.is_empty() && Instant::now() < deadline {
            while let Some(f) = t.recv().unwrap() {
                got.push(f);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(got, vec![good]);
        let st = t.link_status();
        assert!(st.connected);
        assert_eq!(st.malformed, 3, "{st:?}");
        assert!(
            st.last_error
                .as_deref()
                .is_some_and(|e| e.contains("bus off")),
            "{st:?}"
        );
        // Sending works and arrives in socketcand's format.
        t.send(&good).unwrap();
        read_until(&mut s, "< send 021 3 01 02 03 >");

        // Silence: the client gives up on this link and connects again.
        let (mut s2, _) = listener.accept().unwrap();
        let st = t.link_status();
        assert!(!st.connected);
        assert_eq!(st.outages, 1, "{st:?}");
        assert!(
            st.last_error
                .as_deref()
                .is_some_and(|e| e.contains("silent")),
            "{st:?}"
        );
        s2.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        s2.write_all(b"< hi >").unwrap();
        read_until(&mut s2, "< open can0 >");
        s2.write_all(b"< ok >").unwrap();
        read_until(&mut s2, "< rawmode >");
        s2.write_all(b"< ok >").unwrap();
        let deadline = Instant::now() + Duration::from_secs(3);
        while !t.is_connected() {
            assert!(Instant::now() < deadline, "no reconnect");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(t.link_status().reconnects, 1);
        drop(s);
    }

    proptest! {
        /// Any bytes, in any chunking: the splitter and parsers never panic, and the buffer
        /// stays bounded.
        #[test]
        fn garbage_never_panics(chunks in proptest::collection::vec(
            proptest::collection::vec(any::<u8>(), 0..64), 0..16)) {
            let mut s = ElementSplitter::new();
            for c in &chunks {
                s.push(c);
                while let Some(el) = s.next_element() {
                    if let Ok(e) = el {
                        let _ = parse_server(&e);
                        let _ = parse_client(&e);
                    }
                }
                prop_assert!(s.pending() <= MAX_ELEMENT_LEN + 64);
            }
        }

        /// Near-miss text (the protocol's own words, shuffled) never panics either.
        #[test]
        fn near_misses_never_panic(words in proptest::collection::vec(
            prop_oneof![Just("frame"), Just("send"), Just("open"), Just("error"), Just("7FF"),
                        Just("800"), Just("1.5"), Just("-1"), Just("ff"), Just("123"),
                        Just("0102030405060708"), Just("9"), Just("8"), Just("")], 0..12)) {
            let e = words.join(" ");
            let _ = parse_server(&e);
            let _ = parse_client(&e);
        }

        /// Every frame survives format → split → parse, both directions.
        #[test]
        fn frames_round_trip(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8),
                             secs in 0u64..4_000_000_000, us in 0u32..1_000_000) {
            let f = CanFrame::from_raw(id, &data).unwrap();
            let mut sp = ElementSplitter::new();
            sp.push(format_frame(&f, Duration::new(secs, us * 1000)).as_bytes());
            sp.push(format_send(&f).as_bytes());
            let a = sp.next_element().unwrap().unwrap();
            let b = sp.next_element().unwrap().unwrap();
            match parse_server(&a) {
                Ok(ServerMsg::Frame { frame, .. }) => prop_assert_eq!(frame, f),
                other => prop_assert!(false, "{:?}", other),
            }
            prop_assert_eq!(parse_client(&b), Ok(ClientMsg::Send(f)));
        }
    }
}
