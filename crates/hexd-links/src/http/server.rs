//! The HTTP accept loop and connection lifecycle.
//!
//! `axum::serve` sets no header-read timeout, no idle timeout and no connection limit: idle
//! sockets, half request lines and one-header-per-second clients stayed open forever, before the
//! token was ever checked, until the process ran out of file descriptors and `/status` stopped
//! answering. This loop serves the same router with three bounds (`[http]` in the config):
//!
//! * **`max_connections`**: at the limit a new connection closes the *oldest connection that has
//!   not sent a request yet* (an idle or slow-header socket, never one being answered), so a
//!   real client gets in even while someone holds the limit with idle sockets; when every open
//!   connection is busy the new one is answered 503 and closed at once.
//! * **`header_read_timeout_ms`**: the request head (request line and headers) must arrive within
//!   this, from connecting or from the end of the previous response (hyper's HTTP/1 timer).
//! * **`idle_timeout_ms`**: a connection on which no byte moved either way for this long is
//!   closed (a body that stopped arriving, a stream whose reader stopped reading).
//!
//! An accept error (EMFILE when the process is out of descriptors, ENOBUFS …) is logged and the
//! loop backs off briefly and continues; it never ends the server. Graceful shutdown stops
//! accepting, asks every connection to finish its in-flight request and close, and returns once
//! all have (open SSE streams end on the same signal, see [`super::HttpState::begin_shutdown`]).

use std::collections::{BTreeMap, HashMap};
use std::convert::Infallible;
use std::future::Future;
use std::io;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use axum::Router;
use axum::response::Response;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, watch};
use tokio::time::Instant;
use tower_service::Service;

use super::head_guard::HeadGuard;
use hexd_core::config::HttpConfig;

/// The connection bounds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConnLimits {
    pub max_connections: usize,
    /// Most connections from one IP address (`http.max_connections_per_client`).
    pub max_per_client: usize,
    pub header_read_timeout: Duration,
    pub idle_timeout: Duration,
    /// `http.token`, when set: connections beyond `max_connections` may still carry requests
    /// that present it ([`TOKEN_HEADROOM`]).
    pub token: Option<Arc<str>>,
}

impl ConnLimits {
    pub fn from_config(cfg: &HttpConfig) -> ConnLimits {
        ConnLimits {
            max_connections: cfg.max_connections.max(1),
            max_per_client: cfg.max_connections_per_client.max(1),
            header_read_timeout: Duration::from_millis(cfg.header_read_timeout_ms.max(1)),
            idle_timeout: Duration::from_millis(cfg.idle_timeout_ms.max(1)),
            token: cfg
                .token
                .as_deref()
                .filter(|t| !t.is_empty())
                .map(Arc::from),
        }
    }
}

/// Places beyond `max_connections` kept for requests with the token: when every place is held
/// by a busy connection (and none can be evicted), a new connection still gets one of these,
/// and its request is served only if it presents the token (else 503). Anonymous clients,
/// however many, can therefore never lock the operator out.
pub const TOKEN_HEADROOM: usize = 8;

/// Pause after an accept error that is not about one connection (EMFILE, ENFILE, ENOBUFS,
/// ENOMEM): the condition usually clears when connections close, and retrying at once would
/// spin the loop and flood the log.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(50);

/// How long an in-flight request may still take once shutdown began (the server's caller
/// gives the whole HTTP API 3 s).
const DRAIN_GRACE: Duration = Duration::from_secs(2);

/// Longest wait for an evicted connection to close before accepting the next one.
const EVICTION_WAIT: Duration = Duration::from_millis(100);

/// Where [`run`] gets its connections (a trait so tests can inject accept errors).
pub trait Accept: Send {
    fn accept(&mut self) -> impl Future<Output = io::Result<TcpStream>> + Send;
}

impl Accept for TcpListener {
    async fn accept(&mut self) -> io::Result<TcpStream> {
        TcpListener::accept(self).await.map(|(s, _)| s)
    }
}

/// Errors that concern only the connection being accepted: try the next one at once.
fn is_connection_error(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
            | io::ErrorKind::Interrupted
    )
}

/// Per-connection control shared between the table, the connection task and its service.
#[derive(Debug)]
struct ConnCtl {
    id: u64,
    /// The client's address (per-client caps).
    peer: IpAddr,
    /// Close now (evicted to make room).
    kill: Notify,
    /// This connection holds one of the places (false once evicted).
    counted: AtomicBool,
    /// Holds one of the [`TOKEN_HEADROOM`] places rather than one of `max_connections`.
    reserved: bool,
    /// Requests handed to the router, and responses finished (written or abandoned): the
    /// connection is busy while they differ, and only an idle one may be evicted.
    requests: AtomicU64,
    responses: AtomicU64,
    /// When its last response finished (ms on the table's clock), 0 before any request.
    idle_since_ms: AtomicU64,
    /// A request on it presented the token: evicted only after every anonymous one.
    authorised: AtomicBool,
    /// Notified (once) when the connection has closed and its descriptor is free.
    closed: Notify,
}

impl ConnCtl {
    fn busy(&self) -> bool {
        self.requests.load(Ordering::SeqCst) != self.responses.load(Ordering::SeqCst)
    }

    /// Eviction order, lowest first: connections that never sent a request (oldest first),
    /// then idle anonymous keep-alive ones, then idle authorised ones (longest idle first).
    /// `None` while a request is in flight.
    fn eviction_rank(&self) -> Option<(u8, u64, u64)> {
        if self.busy() {
            return None;
        }
        let class = if self.requests.load(Ordering::SeqCst) == 0 {
            0
        } else if !self.authorised.load(Ordering::SeqCst) {
            1
        } else {
            2
        };
        Some((class, self.idle_since_ms.load(Ordering::SeqCst), self.id))
    }
}

#[derive(Debug, Default)]
struct TableState {
    open: usize,
    reserved_open: usize,
    next_id: u64,
    /// Every counted connection.
    conns: BTreeMap<u64, Arc<ConnCtl>>,
    /// Counted connections per client address.
    per_client: HashMap<IpAddr, usize>,
}

impl TableState {
    /// The connection to evict (among `peer`'s only, when given), if any is idle.
    fn victim(&self, peer: Option<IpAddr>) -> Option<Arc<ConnCtl>> {
        self.conns
            .values()
            .filter(|c| !c.reserved && peer.is_none_or(|p| c.peer == p))
            .filter_map(|c| c.eviction_rank().map(|r| (r, c)))
            .min_by_key(|(r, _)| *r)
            .map(|(_, c)| c.clone())
    }

    fn release(&mut self, ctl: &ConnCtl) {
        self.conns.remove(&ctl.id);
        if ctl.reserved {
            self.reserved_open -= 1;
        } else {
            self.open -= 1;
        }
        if let Some(n) = self.per_client.get_mut(&ctl.peer) {
            *n -= 1;
            if *n == 0 {
                self.per_client.remove(&ctl.peer);
            }
        }
    }
}

/// The open connections, counted against `max_connections`, the per-client cap and the
/// token headroom.
#[derive(Debug)]
struct ConnTable {
    max: usize,
    max_per_client: usize,
    /// Token headroom places (0 without a token).
    headroom: usize,
    base: Instant,
    state: Mutex<TableState>,
}

/// What happened to a new connection.
enum Admission {
    Admitted(Arc<Slot>),
    /// Admitted in the place of an idle connection (the victim, told to close).
    AdmittedByEviction(Arc<Slot>, Arc<ConnCtl>),
    /// At the limit with every connection busy.
    Refused,
}

impl ConnTable {
    fn new(max: usize, max_per_client: usize, headroom: usize) -> Arc<ConnTable> {
        Arc::new(ConnTable {
            max,
            max_per_client,
            headroom,
            base: Instant::now(),
            state: Mutex::new(TableState::default()),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, TableState> {
        // Only counters and maps live under the lock; a panic elsewhere cannot leave them torn.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn now_ms(&self) -> u64 {
        self.base.elapsed().as_millis().min(u128::from(u64::MAX)) as u64 + 1
    }

    fn admit(self: &Arc<Self>, peer: IpAddr) -> Admission {
        let mut st = self.lock();
        let client_full = st.per_client.get(&peer).copied().unwrap_or(0) >= self.max_per_client;
        let (victim, reserved) = if client_full {
            // The client's own idle connection makes room; another client's never does.
            match st.victim(Some(peer)) {
                Some(v) => (Some(v), false),
                None if st.reserved_open < self.headroom => (None, true),
                None => return Admission::Refused,
            }
        } else if st.open < self.max {
            (None, false)
        } else if let Some(v) = st.victim(None) {
            (Some(v), false)
        } else if st.reserved_open < self.headroom {
            (None, true)
        } else {
            return Admission::Refused;
        };
        if let Some(v) = &victim {
            // The victim's place passes to the new connection; it closes as soon as its task
            // sees the notification.
            v.counted.store(false, Ordering::SeqCst);
            st.release(v);
            v.kill.notify_one();
        }
        if reserved {
            st.reserved_open += 1;
        } else {
            st.open += 1;
        }
        *st.per_client.entry(peer).or_insert(0) += 1;
        let id = st.next_id;
        st.next_id += 1;
        let ctl = Arc::new(ConnCtl {
            id,
            peer,
            kill: Notify::new(),
            counted: AtomicBool::new(true),
            reserved,
            requests: AtomicU64::new(0),
            responses: AtomicU64::new(0),
            idle_since_ms: AtomicU64::new(0),
            authorised: AtomicBool::new(false),
            closed: Notify::new(),
        });
        st.conns.insert(id, ctl.clone());
        let slot = Arc::new(Slot {
            table: self.clone(),
            ctl,
        });
        match victim {
            Some(v) => Admission::AdmittedByEviction(slot, v),
            None => Admission::Admitted(slot),
        }
    }

    #[cfg(test)]
    fn open(&self) -> usize {
        let st = self.lock();
        st.open + st.reserved_open
    }
}

/// One connection's place in the table; given back on drop.
#[derive(Debug)]
struct Slot {
    table: Arc<ConnTable>,
    ctl: Arc<ConnCtl>,
}

impl Slot {
    /// A request was handed to the router; the guard marks its response finished when dropped.
    fn request_started(self: &Arc<Self>, authorised: bool) -> ResponseDone {
        if authorised {
            self.ctl.authorised.store(true, Ordering::SeqCst);
        }
        self.ctl.requests.fetch_add(1, Ordering::SeqCst);
        ResponseDone { slot: self.clone() }
    }

    fn started(&self) -> bool {
        self.ctl.requests.load(Ordering::SeqCst) > 0
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut st = self.table.lock();
        if self.ctl.counted.swap(false, Ordering::SeqCst) {
            st.release(&self.ctl);
        }
        // A permit stays stored if the accept loop is not waiting yet.
        self.ctl.closed.notify_one();
    }
}

/// Marks a connection's response finished when dropped: hyper drops a response body once it
/// has written it (or the connection went away).
#[derive(Debug)]
struct ResponseDone {
    slot: Arc<Slot>,
}

impl Drop for ResponseDone {
    fn drop(&mut self) {
        let ctl = &self.slot.ctl;
        ctl.idle_since_ms
            .store(self.slot.table.now_ms(), Ordering::SeqCst);
        ctl.responses.fetch_add(1, Ordering::SeqCst);
    }
}

/// A response body that keeps a [`ResponseDone`] until hyper is done with it.
struct TrackedBody {
    inner: axum::body::Body,
    _done: ResponseDone,
}

impl hyper::body::Body for TrackedBody {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<hyper::body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.get_mut().inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> hyper::body::SizeHint {
        self.inner.size_hint()
    }
}

/// When a byte last moved on a connection.
#[derive(Debug)]
struct Activity {
    base: Instant,
    last_ms: AtomicU64,
}

impl Activity {
    fn new() -> Activity {
        Activity {
            base: Instant::now(),
            last_ms: AtomicU64::new(0),
        }
    }

    fn touch(&self) {
        let ms = self.base.elapsed().as_millis().min(u128::from(u64::MAX)) as u64;
        self.last_ms.store(ms, Ordering::Relaxed);
    }

    /// Resolves once nothing moved for `limit`.
    async fn idle_for(&self, limit: Duration) {
        loop {
            let last = self.base + Duration::from_millis(self.last_ms.load(Ordering::Relaxed));
            let deadline = last + limit;
            if Instant::now() >= deadline {
                return;
            }
            tokio::time::sleep_until(deadline).await;
        }
    }
}

/// A TCP stream that records its activity and checks each request head before hyper reads it
/// ([`HeadGuard`]).
struct Tracked {
    inner: TcpStream,
    activity: Arc<Activity>,
    guard: HeadGuard,
    /// Checked bytes hyper has not read yet, from `ready_pos`.
    ready: Vec<u8>,
    ready_pos: usize,
    /// A refused head's answer being written, then the client's rest being discarded.
    refusing: Option<Refusing>,
}

impl Tracked {
    fn new(inner: TcpStream, activity: Arc<Activity>) -> Tracked {
        Tracked {
            inner,
            activity,
            guard: HeadGuard::default(),
            ready: Vec::new(),
            ready_pos: 0,
            refusing: None,
        }
    }
}

/// What a refused connection still sends, read and discarded before hyper sees the end.
const REFUSED_DRAIN_BYTES: usize = 256 * 1024;

/// A refused head's answer and the close after it.
struct Refusing {
    answer: Vec<u8>,
    written: usize,
    shut: bool,
    drained: usize,
}

impl Refusing {
    /// Write the answer, half-close, discard what follows; `Ready` = end of stream for hyper.
    fn poll(&mut self, io: &mut TcpStream, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        while self.written < self.answer.len() {
            match Pin::new(&mut *io).poll_write(cx, &self.answer[self.written..]) {
                Poll::Pending => return Poll::Pending,
                Poll::Ready(Ok(0)) | Poll::Ready(Err(_)) => return Poll::Ready(Ok(())),
                Poll::Ready(Ok(n)) => self.written += n,
            }
        }
        if !self.shut {
            self.shut = true;
            if Pin::new(&mut *io).poll_shutdown(cx).is_pending() {
                return Poll::Pending;
            }
        }
        let mut scratch = [0u8; 4096];
        while self.drained < REFUSED_DRAIN_BYTES {
            let mut rb = ReadBuf::new(&mut scratch);
            match Pin::new(&mut *io).poll_read(cx, &mut rb) {
                Poll::Pending => return Poll::Pending,
                Poll::Ready(Ok(())) if !rb.filled().is_empty() => {
                    self.drained += rb.filled().len();
                }
                Poll::Ready(_) => break,
            }
        }
        Poll::Ready(Ok(()))
    }
}

impl AsyncRead for Tracked {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        loop {
            if this.ready_pos < this.ready.len() {
                let n = buf.remaining().min(this.ready.len() - this.ready_pos);
                buf.put_slice(&this.ready[this.ready_pos..this.ready_pos + n]);
                this.ready_pos += n;
                if this.ready_pos == this.ready.len() {
                    this.ready.clear();
                    this.ready_pos = 0;
                }
                return Poll::Ready(Ok(()));
            }
            if let Some(r) = &mut this.refusing {
                return r.poll(&mut this.inner, cx);
            }
            let mut scratch = [0u8; 8192];
            let mut rb = ReadBuf::new(&mut scratch);
            match Pin::new(&mut this.inner).poll_read(cx, &mut rb) {
                Poll::Pending => return Poll::Pending,
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Ready(Ok(())) if rb.filled().is_empty() => {
                    // The client closed: hyper gets a head cut short as it was sent.
                    let partial = this.guard.take_partial_head();
                    if partial.is_empty() {
                        return Poll::Ready(Ok(()));
                    }
                    this.ready = partial;
                }
                Poll::Ready(Ok(())) => {
                    this.activity.touch();
                    if let Err(r) = this.guard.feed(rb.filled(), &mut this.ready) {
                        tracing::debug!("HTTP request refused ({}): {}", r.status, r.message);
                        this.refusing = Some(Refusing {
                            answer: r.response(),
                            written: 0,
                            shut: false,
                            drained: 0,
                        });
                    }
                }
            }
        }
    }
}

impl AsyncWrite for Tracked {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.inner).poll_write(cx, data);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            this.activity.touch();
        }
        r
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.inner).poll_write_vectored(cx, bufs);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            this.activity.touch();
        }
        r
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

/// The answer to a connection over the limit, written without reading its request.
const OVER_LIMIT: &[u8] = b"HTTP/1.1 503 Service Unavailable\r\n\
content-type: application/json\r\n\
connection: close\r\n\
retry-after: 1\r\n\
content-length: 79\r\n\r\n\
{\"error\":\"unavailable\",\"message\":\"too many connections (http.max_connections)\"}";

/// The answer to a request on a headroom place that did not present the token.
const HEADROOM_REFUSAL: &str = "{\"error\":\"unavailable\",\"message\":\"too many connections (http.max_connections): the places left are kept for requests with http.token\"}";

/// Serve `router` on connections from `listener` within `limits` until `shutdown` resolves;
/// then finish in-flight requests and return once every connection has closed.
pub async fn run<A: Accept>(
    mut listener: A,
    router: Router,
    limits: ConnLimits,
    shutdown: impl Future<Output = ()> + Send,
) {
    let headroom = if limits.token.is_some() {
        TOKEN_HEADROOM
    } else {
        0
    };
    let table = ConnTable::new(limits.max_connections, limits.max_per_client, headroom);
    let (drain_tx, drain_rx) = watch::channel(false);
    // Every connection task holds a clone; `closed()` resolves when the last one ended.
    let (done_tx, done_rx) = watch::channel(());
    tokio::pin!(shutdown);
    let mut last_report = None;
    let refusing = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let mut failures = 0u64;
    loop {
        let stream = tokio::select! {
            biased;
            _ = &mut shutdown => break,
            r = listener.accept() => r,
        };
        let stream = match stream {
            Ok(s) => s,
            Err(e) if is_connection_error(&e) => {
                tracing::debug!("HTTP accept: {e}");
                continue;
            }
            Err(e) => {
                // Once a second at most: out of descriptors, this repeats every back-off.
                failures += 1;
                if last_report.is_none_or(|t: Instant| t.elapsed() >= Duration::from_secs(1)) {
                    tracing::error!(
                        "HTTP accept failed: {e} ({failures} time(s) since the last report); retrying every {} ms",
                        ACCEPT_BACKOFF.as_millis()
                    );
                    last_report = Some(Instant::now());
                    failures = 0;
                }
                tokio::select! {
                    biased;
                    _ = &mut shutdown => break,
                    _ = tokio::time::sleep(ACCEPT_BACKOFF) => continue,
                }
            }
        };
        let _ = stream.set_nodelay(true);
        let peer = match stream.peer_addr() {
            Ok(a) => a.ip(),
            Err(_) => continue,
        };
        let slot = match table.admit(peer) {
            Admission::Admitted(s) => s,
            Admission::AdmittedByEviction(s, victim) => {
                tracing::debug!(
                    "HTTP connection limit ({} in all, {} per client) reached: closed an idle connection",
                    limits.max_connections,
                    limits.max_per_client
                );
                // Let the victim's descriptor go before accepting more: a burst of new
                // connections must not pile up closing ones past the descriptor limit.
                let _ = tokio::time::timeout(EVICTION_WAIT, victim.closed.notified()).await;
                s
            }
            Admission::Refused => {
                tracing::warn!(
                    "HTTP connection limit ({}) reached with every connection busy: refused one (503)",
                    limits.max_connections
                );
                // Best effort and never blocking: the answer fits any socket buffer.
                let _ = stream.try_write(OVER_LIMIT);
                // Closing with the request unread would reset the connection and could discard
                // the answer before the client reads it: read what it sent, briefly, first. A
                // flood of refusals gets closed at once beyond a few of these.
                if refusing.load(Ordering::SeqCst) < MAX_REFUSING {
                    refusing.fetch_add(1, Ordering::SeqCst);
                    let refusing = refusing.clone();
                    tokio::spawn(async move {
                        linger_close(stream).await;
                        refusing.fetch_sub(1, Ordering::SeqCst);
                    });
                }
                continue;
            }
        };
        let task = serve_connection(
            stream,
            slot,
            router.clone(),
            limits.clone(),
            drain_rx.clone(),
            done_rx.clone(),
        );
        tokio::spawn(task);
    }
    drop(listener);
    drain_tx.send_replace(true);
    drop(done_rx);
    done_tx.closed().await;
}

/// Connections over the limit that may be closed gently at once ([`linger_close`]).
const MAX_REFUSING: usize = 16;

/// Half-close, discard what the client sent (up to 16 KiB, 200 ms), then close.
async fn linger_close(mut stream: TcpStream) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let _ = stream.shutdown().await;
    let _ = tokio::time::timeout(Duration::from_millis(200), async {
        let mut buf = [0u8; 4096];
        let mut left = 16 * 1024usize;
        while left > 0 {
            match stream.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => left = left.saturating_sub(n),
            }
        }
    })
    .await;
}

async fn serve_connection(
    stream: TcpStream,
    slot: Arc<Slot>,
    router: Router,
    limits: ConnLimits,
    mut drain: watch::Receiver<bool>,
    _done: watch::Receiver<()>,
) {
    let activity = Arc::new(Activity::new());
    let io = TokioIo::new(Tracked::new(stream, activity.clone()));
    let svc_slot = slot.clone();
    let token = limits.token.clone();
    let service = hyper::service::service_fn(move |req: hyper::Request<Incoming>| {
        let authorised = token.as_deref().is_some_and(|t| {
            super::auth::bearer_token(req.headers())
                .is_some_and(|given| super::auth::token_matches(given, t.as_bytes()))
        });
        let done = svc_slot.request_started(authorised);
        let headroom_refused = svc_slot.ctl.reserved && !authorised;
        let mut router = router.clone();
        async move {
            let resp: Response = if headroom_refused {
                let mut r = Response::new(axum::body::Body::from(HEADROOM_REFUSAL));
                *r.status_mut() = axum::http::StatusCode::SERVICE_UNAVAILABLE;
                let h = r.headers_mut();
                h.insert(
                    axum::http::header::CONTENT_TYPE,
                    axum::http::HeaderValue::from_static("application/json"),
                );
                h.insert(
                    axum::http::header::CONNECTION,
                    axum::http::HeaderValue::from_static("close"),
                );
                h.insert(
                    axum::http::header::RETRY_AFTER,
                    axum::http::HeaderValue::from_static("1"),
                );
                r
            } else {
                match router.call(req).await {
                    Ok(r) => r,
                    Err(never) => match never {},
                }
            };
            let resp = resp.map(|inner| TrackedBody { inner, _done: done });
            Ok::<_, Infallible>(resp)
        }
    });
    let conn = hyper::server::conn::http1::Builder::new()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_read_timeout)
        .keep_alive(true)
        .serve_connection(io, service);
    tokio::pin!(conn);
    let mut draining = false;
    let mut drain_deadline = Instant::now();
    loop {
        tokio::select! {
            r = conn.as_mut() => {
                if let Err(e) = r {
                    tracing::debug!("HTTP connection ended: {e}");
                }
                break;
            }
            _ = slot.ctl.kill.notified() => {
                tracing::debug!("HTTP connection closed to make room (no request sent)");
                break;
            }
            _ = activity.idle_for(limits.idle_timeout) => {
                tracing::debug!(
                    "HTTP connection closed: idle for {} ms",
                    limits.idle_timeout.as_millis()
                );
                break;
            }
            _ = drain.wait_for(|d| *d), if !draining => {
                if !slot.started() {
                    // Nothing asked yet (idle, or a head still arriving): nothing to finish.
                    break;
                }
                draining = true;
                drain_deadline = Instant::now() + DRAIN_GRACE;
                conn.as_mut().graceful_shutdown();
            }
            _ = tokio::time::sleep_until(drain_deadline), if draining => {
                tracing::debug!("HTTP connection closed: still busy {DRAIN_GRACE:?} into the shutdown");
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: IpAddr = IpAddr::V4(std::net::Ipv4Addr::new(10, 0, 0, 1));
    const B: IpAddr = IpAddr::V4(std::net::Ipv4Addr::new(10, 0, 0, 2));

    fn admitted(a: Admission) -> Arc<Slot> {
        match a {
            Admission::Admitted(s) | Admission::AdmittedByEviction(s, _) => s,
            Admission::Refused => panic!("refused"),
        }
    }

    #[test]
    fn the_table_evicts_the_oldest_connection_without_a_request_then_refuses() {
        let t = ConnTable::new(2, 64, 0);
        let Admission::Admitted(a) = t.admit(A) else {
            panic!("first")
        };
        let Admission::Admitted(b) = t.admit(A) else {
            panic!("second")
        };
        assert_eq!(t.open(), 2);
        let busy_a = a.request_started(false);
        // `a` is busy, `b` has sent nothing: the third connection takes b's place.
        let Admission::AdmittedByEviction(c, _) = t.admit(A) else {
            panic!("third evicts")
        };
        assert!(!b.ctl.counted.load(Ordering::SeqCst));
        assert_eq!(t.open(), 2);
        drop(b);
        assert_eq!(
            t.open(),
            2,
            "an evicted connection gave its place away already"
        );
        let busy_c = c.request_started(false);
        assert!(matches!(t.admit(A), Admission::Refused));
        drop(busy_a);
        drop(a);
        assert_eq!(t.open(), 1);
        let Admission::Admitted(_d) = t.admit(A) else {
            panic!("room again")
        };
        drop(busy_c);
        drop(c);
        assert_eq!(t.open(), 1);
    }

    /// Keep-alive connections between requests are idle: at the limit the longest-idle
    /// anonymous one goes first, an authorised one only after every anonymous one.
    #[test]
    fn idle_keep_alive_connections_are_evicted_anonymous_first() {
        let t = ConnTable::new(3, 64, 0);
        let op = admitted(t.admit(A));
        let p1 = admitted(t.admit(B));
        let p2 = admitted(t.admit(B));
        drop(op.request_started(true));
        drop(p1.request_started(false));
        drop(p2.request_started(false));
        let Admission::AdmittedByEviction(n1, v) = t.admit(B) else {
            panic!("evicts an idle poller")
        };
        assert_eq!(v.id, p1.ctl.id, "the longest idle anonymous one");
        let busy = n1.request_started(false);
        let Admission::AdmittedByEviction(n2, v) = t.admit(B) else {
            panic!("evicts the next")
        };
        assert_eq!(v.id, p2.ctl.id);
        let busy2 = n2.request_started(false);
        let Admission::AdmittedByEviction(_n3, v) = t.admit(B) else {
            panic!("then the authorised idle one")
        };
        assert_eq!(v.id, op.ctl.id);
        drop((busy, busy2));
    }

    /// One client at its cap makes room among its own idle connections only, and is refused
    /// when they are all busy; another client still gets in.
    #[test]
    fn the_per_client_cap_evicts_only_the_clients_own() {
        let t = ConnTable::new(10, 2, 0);
        let a1 = admitted(t.admit(A));
        let a2 = admitted(t.admit(A));
        let b1 = admitted(t.admit(B));
        drop(b1.request_started(false));
        let g1 = a1.request_started(false);
        let Admission::AdmittedByEviction(a3, v) = t.admit(A) else {
            panic!("A's own idle connection makes room")
        };
        assert_eq!(v.id, a2.ctl.id);
        let g3 = a3.request_started(false);
        assert!(
            matches!(t.admit(A), Admission::Refused),
            "A is at its cap, busy"
        );
        assert!(matches!(t.admit(B), Admission::Admitted(_)), "B is not");
        drop((g1, g3));
    }

    /// With every place busy, the token headroom admits a few more connections (their
    /// requests are served only with the token, see `run`), then refuses.
    #[test]
    fn the_token_headroom_admits_beyond_the_limit_when_all_are_busy() {
        let t = ConnTable::new(1, 64, 2);
        let a = admitted(t.admit(A));
        let _g = a.request_started(false);
        let r1 = admitted(t.admit(A));
        assert!(r1.ctl.reserved);
        let r2 = admitted(t.admit(B));
        assert!(r2.ctl.reserved);
        assert!(matches!(t.admit(B), Admission::Refused));
        drop(r1);
        assert!(admitted(t.admit(B)).ctl.reserved);
    }

    #[test]
    fn the_over_limit_answer_is_well_formed() {
        let text = std::str::from_utf8(OVER_LIMIT).expect("ASCII");
        let (head, body) = text.split_once("\r\n\r\n").expect("head and body");
        let len: usize = head
            .lines()
            .find_map(|l| l.strip_prefix("content-length: "))
            .expect("length")
            .parse()
            .expect("number");
        assert_eq!(len, body.len());
        let v: serde_json::Value = serde_json::from_str(body).expect("JSON");
        assert_eq!(v["error"], "unavailable");
    }

    /// A listener that fails like a process out of descriptors before it accepts.
    struct Flaky {
        inner: TcpListener,
        failures: usize,
    }

    impl Accept for Flaky {
        async fn accept(&mut self) -> io::Result<TcpStream> {
            if self.failures > 0 {
                self.failures -= 1;
                return Err(io::Error::from_raw_os_error(libc::EMFILE));
            }
            TcpListener::accept(&self.inner).await.map(|(s, _)| s)
        }
    }

    #[tokio::test]
    async fn accept_errors_do_not_end_the_loop() {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let inner = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = inner.local_addr().expect("addr");
        let router = Router::new().route("/", axum::routing::get(|| async { "hi" }));
        let limits = ConnLimits::from_config(&HttpConfig::default());
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(run(
            Flaky { inner, failures: 5 },
            router,
            limits,
            async move {
                let _ = stop_rx.await;
            },
        ));
        let got = tokio::time::timeout(Duration::from_secs(5), async {
            let mut s = TcpStream::connect(addr).await.expect("connect");
            s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                .await
                .expect("write");
            let mut text = String::new();
            s.read_to_string(&mut text).await.expect("read");
            text
        })
        .await
        .expect("answered within 5 s after five EMFILE errors");
        assert!(got.starts_with("HTTP/1.1 200"), "{got}");
        let _ = stop_tx.send(());
        tokio::time::timeout(Duration::from_secs(5), server)
            .await
            .expect("stops")
            .expect("join");
    }
}
