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

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::future::Future;
use std::io;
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

use hexd_core::config::HttpConfig;

/// The three connection bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnLimits {
    pub max_connections: usize,
    pub header_read_timeout: Duration,
    pub idle_timeout: Duration,
}

impl ConnLimits {
    pub fn from_config(cfg: &HttpConfig) -> ConnLimits {
        ConnLimits {
            max_connections: cfg.max_connections.max(1),
            header_read_timeout: Duration::from_millis(cfg.header_read_timeout_ms.max(1)),
            idle_timeout: Duration::from_millis(cfg.idle_timeout_ms.max(1)),
        }
    }
}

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
    /// Close now (evicted to make room).
    kill: Notify,
    /// This connection holds one of the `max_connections` places (false once evicted).
    counted: AtomicBool,
    /// A request head arrived: no longer evictable.
    started: AtomicBool,
    /// Notified (once) when the connection has closed and its descriptor is free.
    closed: Notify,
}

#[derive(Debug, Default)]
struct TableState {
    open: usize,
    next_id: u64,
    /// Connections that have not sent a request yet, oldest first.
    fresh: BTreeMap<u64, Arc<ConnCtl>>,
}

/// The open connections, counted against `max_connections`.
#[derive(Debug)]
struct ConnTable {
    max: usize,
    state: Mutex<TableState>,
}

/// What happened to a new connection.
enum Admission {
    Admitted(Arc<Slot>),
    /// Admitted in the place of the oldest connection that had sent no request (the victim,
    /// told to close).
    AdmittedByEviction(Arc<Slot>, Arc<ConnCtl>),
    /// At the limit with every connection busy.
    Refused,
}

impl ConnTable {
    fn new(max: usize) -> Arc<ConnTable> {
        Arc::new(ConnTable {
            max,
            state: Mutex::new(TableState::default()),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, TableState> {
        // Only counters and a map live under the lock; a panic elsewhere cannot leave them torn.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn admit(self: &Arc<Self>) -> Admission {
        let mut st = self.lock();
        let evicted = if st.open < self.max {
            st.open += 1;
            None
        } else if let Some((_, victim)) = st.fresh.pop_first() {
            // The victim's place passes to the new connection; it closes as soon as its task
            // sees the notification.
            victim.counted.store(false, Ordering::SeqCst);
            victim.kill.notify_one();
            Some(victim)
        } else {
            return Admission::Refused;
        };
        let id = st.next_id;
        st.next_id += 1;
        let ctl = Arc::new(ConnCtl {
            id,
            kill: Notify::new(),
            counted: AtomicBool::new(true),
            started: AtomicBool::new(false),
            closed: Notify::new(),
        });
        st.fresh.insert(id, ctl.clone());
        let slot = Arc::new(Slot {
            table: self.clone(),
            ctl,
        });
        match evicted {
            Some(victim) => Admission::AdmittedByEviction(slot, victim),
            None => Admission::Admitted(slot),
        }
    }

    #[cfg(test)]
    fn open(&self) -> usize {
        self.lock().open
    }
}

/// One connection's place in the table; given back on drop.
#[derive(Debug)]
struct Slot {
    table: Arc<ConnTable>,
    ctl: Arc<ConnCtl>,
}

impl Slot {
    fn mark_started(&self) {
        if !self.ctl.started.swap(true, Ordering::SeqCst) {
            self.table.lock().fresh.remove(&self.ctl.id);
        }
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut st = self.table.lock();
        st.fresh.remove(&self.ctl.id);
        if self.ctl.counted.swap(false, Ordering::SeqCst) {
            st.open -= 1;
        }
        // A permit stays stored if the accept loop is not waiting yet.
        self.ctl.closed.notify_one();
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

/// A TCP stream that records its activity.
struct Tracked {
    inner: TcpStream,
    activity: Arc<Activity>,
}

impl AsyncRead for Tracked {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let r = Pin::new(&mut this.inner).poll_read(cx, buf);
        if matches!(r, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            this.activity.touch();
        }
        r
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

/// Serve `router` on connections from `listener` within `limits` until `shutdown` resolves;
/// then finish in-flight requests and return once every connection has closed.
pub async fn run<A: Accept>(
    mut listener: A,
    router: Router,
    limits: ConnLimits,
    shutdown: impl Future<Output = ()> + Send,
) {
    let table = ConnTable::new(limits.max_connections);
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
        let slot = match table.admit() {
            Admission::Admitted(s) => s,
            Admission::AdmittedByEviction(s, victim) => {
                tracing::debug!(
                    "HTTP connection limit ({}) reached: closed the oldest connection that had sent no request",
                    limits.max_connections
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
            limits,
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
    let io = TokioIo::new(Tracked {
        inner: stream,
        activity: activity.clone(),
    });
    let svc_slot = slot.clone();
    let service = hyper::service::service_fn(move |req: hyper::Request<Incoming>| {
        svc_slot.mark_started();
        let mut router = router.clone();
        async move {
            let resp: Result<Response, Infallible> = router.call(req).await;
            resp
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
                if !slot.ctl.started.load(Ordering::SeqCst) {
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

    #[test]
    fn the_table_evicts_the_oldest_connection_without_a_request_then_refuses() {
        let t = ConnTable::new(2);
        let Admission::Admitted(a) = t.admit() else {
            panic!("first")
        };
        let Admission::Admitted(b) = t.admit() else {
            panic!("second")
        };
        assert_eq!(t.open(), 2);
        a.mark_started();
        // `a` is busy, `b` has sent nothing: the third connection takes b's place.
        let Admission::AdmittedByEviction(c, _) = t.admit() else {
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
        c.mark_started();
        assert!(matches!(t.admit(), Admission::Refused));
        drop(a);
        assert_eq!(t.open(), 1);
        let Admission::Admitted(_d) = t.admit() else {
            panic!("room again")
        };
        drop(c);
        assert_eq!(t.open(), 1);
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
