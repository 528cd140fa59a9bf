//! Robustness finding: the HTTP server bounds connections. Idle sockets, half request lines and
//! one-header-per-second clients stayed open indefinitely (before the token was checked), and
//! under `ulimit -n 128` 200 idle sockets made `/status` time out. Real server on 127.0.0.1:0,
//! raw TCP clients, every wait bounded. (The `ulimit -n 128` run of the whole binary is in
//! `tests/cli.rs`.)

use std::sync::Arc;
use std::time::{Duration, Instant};

use hexd::config::Config;
use hexd::control::api::{CommandRequest, CommandSender, LinkHandle, Snapshot};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::{mpsc, watch};

/// A link with a fixed snapshot (all these tests read is `/status` and `/telemetry`). The
/// returned senders keep both channels open.
fn link() -> (
    LinkHandle,
    watch::Sender<Arc<Snapshot>>,
    mpsc::Receiver<CommandRequest>,
) {
    let (tx, snapshots) = watch::channel(Arc::new(Snapshot::initial(&Config::default())));
    let (cmd_tx, cmd_rx) = mpsc::channel(4);
    let link = LinkHandle {
        commands: CommandSender::new(cmd_tx, Duration::from_secs(1)),
        snapshots,
    };
    (link, tx, cmd_rx)
}

struct Server {
    addr: std::net::SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<Result<(), hexd::http::HttpError>>,
    _keep: (watch::Sender<Arc<Snapshot>>, mpsc::Receiver<CommandRequest>),
}

impl Server {
    async fn start(cfg: Config) -> Server {
        cfg.validate().expect("valid test config");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().expect("addr");
        let (link, tx, rx) = link();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(hexd::http::serve(cfg, listener, link, async move {
            let _ = stop_rx.await;
        }));
        Server {
            addr,
            stop: Some(stop),
            task,
            _keep: (tx, rx),
        }
    }

    /// One `GET path` on a new connection: (status, body), or why not. Bounded by `within`.
    async fn get(&self, path: &str, within: Duration) -> Result<(u16, String), String> {
        let exchange = async {
            let mut s = TcpStream::connect(self.addr)
                .await
                .map_err(|e| format!("connect: {e}"))?;
            s.write_all(
                format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes(),
            )
            .await
            .map_err(|e| format!("write: {e}"))?;
            let mut text = Vec::new();
            s.read_to_end(&mut text)
                .await
                .map_err(|e| format!("read: {e}"))?;
            let text = String::from_utf8_lossy(&text).to_string();
            let status = text
                .split_whitespace()
                .nth(1)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| format!("no status in {text:?}"))?;
            let body = text
                .split_once("\r\n\r\n")
                .map(|(_, b)| b.to_string())
                .unwrap_or_default();
            Ok((status, body))
        };
        tokio::time::timeout(within, exchange)
            .await
            .map_err(|_| format!("no answer within {within:?}"))?
    }

    async fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        let r = tokio::time::timeout(Duration::from_secs(5), &mut self.task)
            .await
            .expect("serve returned within 5 s after the shutdown signal")
            .expect("join");
        assert!(r.is_ok(), "{r:?}");
    }
}

fn cfg_with(f: impl FnOnce(&mut hexd::config::HttpConfig)) -> Config {
    let mut cfg = Config::default();
    f(&mut cfg.http);
    cfg
}

/// Wait (bounded by `within`) until the server closes `s`: EOF or a reset. Returns the time
/// it took and anything the server wrote first.
async fn closed_within(s: &mut TcpStream, within: Duration) -> Option<(Duration, String)> {
    let t0 = Instant::now();
    let mut got = Vec::new();
    let mut buf = [0u8; 1024];
    let done = tokio::time::timeout(within, async {
        loop {
            match s.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => got.extend_from_slice(&buf[..n]),
            }
        }
    })
    .await;
    done.ok()
        .map(|()| (t0.elapsed(), String::from_utf8_lossy(&got).to_string()))
}

/// Is `s` closed by the server (EOF or reset) right now, without waiting more than `grace`?
async fn is_closed(s: &mut TcpStream, grace: Duration) -> bool {
    let mut buf = [0u8; 64];
    matches!(
        tokio::time::timeout(grace, s.read(&mut buf)).await,
        Ok(Ok(0)) | Ok(Err(_))
    )
}

/// The test: 300 idle sockets (more than `max_connections`, default 64) and `/status`
/// still answers at once — not after the header timeout — because a new connection takes the
/// place of the oldest one that sent nothing; the server holds at most `max_connections`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_hundred_idle_sockets_leave_status_answering() {
    let cfg = Config::default();
    let max = cfg.http.max_connections;
    assert!(max < 300, "the test needs more idle sockets than the limit");
    let server = Server::start(cfg).await;
    let mut idle = Vec::new();
    for i in 0..300 {
        let s = tokio::time::timeout(Duration::from_secs(5), TcpStream::connect(server.addr))
            .await
            .unwrap_or_else(|_| panic!("connect {i} within 5 s"))
            .unwrap_or_else(|e| panic!("connect {i}: {e}"));
        idle.push(s);
    }
    let t0 = Instant::now();
    let (status, body) = server
        .get("/api/v1/status", Duration::from_secs(3))
        .await
        .expect("/status answers with 300 idle sockets open");
    assert_eq!(status, 200, "{body}");
    assert!(body.contains("\"state\""), "{body}");
    let took = t0.elapsed();
    // Well inside the 5 s header timeout: the answer did not wait for idle sockets to expire.
    assert!(took < Duration::from_secs(2), "/status took {took:?}");

    // The server keeps at most `max` of them: all but the newest `max` were closed.
    let mut closed = 0;
    for s in &mut idle {
        if is_closed(s, Duration::from_millis(20)).await {
            closed += 1;
        }
    }
    assert!(
        closed >= 300 - max,
        "only {closed} of 300 idle sockets were closed (limit {max})"
    );
    // … and still answers, repeatedly.
    for _ in 0..5 {
        let (status, _) = server
            .get("/api/v1/status", Duration::from_secs(3))
            .await
            .expect("/status again");
        assert_eq!(status, 200);
    }
    drop(idle);
    server.stop().await;
}

/// A request line cut off half-way is closed after `header_read_timeout_ms`.
#[tokio::test]
async fn a_half_request_line_is_closed_after_the_header_timeout() {
    let server = Server::start(cfg_with(|h| h.header_read_timeout_ms = 300)).await;
    let mut s = TcpStream::connect(server.addr).await.expect("connect");
    s.write_all(b"GET /api/v1/sta").await.expect("write");
    let (took, wrote) = closed_within(&mut s, Duration::from_secs(5))
        .await
        .expect("closed within 5 s");
    assert!(
        took >= Duration::from_millis(250) && took < Duration::from_secs(2),
        "closed after {took:?}"
    );
    assert!(
        wrote.is_empty() || wrote.starts_with("HTTP/1.1 408"),
        "{wrote:?}"
    );
    server.stop().await;
}

/// A client sending one header line every 100 ms keeps the connection busy but never finishes
/// its head: cut off at the header timeout, however steadily it sends.
#[tokio::test]
async fn a_slow_header_client_is_cut_off() {
    let server = Server::start(cfg_with(|h| h.header_read_timeout_ms = 500)).await;
    let s = TcpStream::connect(server.addr).await.expect("connect");
    let (mut rd, mut wr) = s.into_split();
    let t0 = Instant::now();
    let writer = tokio::spawn(async move {
        if wr
            .write_all(b"GET /api/v1/status HTTP/1.1\r\nHost: x\r\n")
            .await
            .is_err()
        {
            return;
        }
        for i in 0..100 {
            tokio::time::sleep(Duration::from_millis(100)).await;
            if wr
                .write_all(format!("X-Slow-{i}: 1\r\n").as_bytes())
                .await
                .is_err()
            {
                return;
            }
        }
    });
    let mut buf = [0u8; 256];
    let closed = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            match rd.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
        }
    })
    .await;
    let took = t0.elapsed();
    writer.abort();
    assert!(closed.is_ok(), "slow-header client still open after 5 s");
    assert!(
        took >= Duration::from_millis(400) && took < Duration::from_secs(2),
        "cut off after {took:?}"
    );
    server.stop().await;
}

/// With a long header timeout, a connection on which nothing moves is closed after
/// `idle_timeout_ms`; one that keeps a telemetry stream flowing is not.
#[tokio::test]
async fn an_idle_connection_is_closed_after_the_idle_timeout_a_flowing_stream_is_not() {
    let server = Server::start(cfg_with(|h| {
        h.header_read_timeout_ms = 60_000;
        h.request_timeout_ms = 500;
        h.idle_timeout_ms = 1_000;
    }))
    .await;
    let mut idle = TcpStream::connect(server.addr).await.expect("connect");
    let mut stream = TcpStream::connect(server.addr).await.expect("connect");
    stream
        .write_all(b"GET /api/v1/telemetry?rate_hz=5 HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .expect("write");
    let (took, _) = closed_within(&mut idle, Duration::from_secs(5))
        .await
        .expect("idle connection closed within 5 s");
    assert!(
        took >= Duration::from_millis(900) && took < Duration::from_secs(3),
        "closed after {took:?}"
    );
    // The stream, read for 2.5 s (2.5× the idle timeout), keeps delivering.
    let mut text = String::new();
    let mut buf = [0u8; 8192];
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(2500) {
        match tokio::time::timeout(Duration::from_secs(1), stream.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 => text.push_str(&String::from_utf8_lossy(&buf[..n])),
            other => panic!("telemetry stream stalled or closed: {other:?}"),
        }
    }
    assert!(text.starts_with("HTTP/1.1 200"), "{text:.200}");
    assert!(text.matches("event: snapshot").count() >= 8, "{text:.400}");
    drop(stream);
    server.stop().await;
}

/// At the limit with every connection busy (two open telemetry streams), a new connection gets
/// a JSON 503 and is closed; once one stream ends there is room again.
#[tokio::test]
async fn over_the_limit_with_every_connection_busy_is_503() {
    let server = Server::start(cfg_with(|h| h.max_connections = 2)).await;
    let mut streams = Vec::new();
    for _ in 0..2 {
        let mut s = TcpStream::connect(server.addr).await.expect("connect");
        s.write_all(b"GET /api/v1/telemetry?rate_hz=10 HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .expect("write");
        let mut buf = [0u8; 64];
        let n = tokio::time::timeout(Duration::from_secs(3), s.read(&mut buf))
            .await
            .expect("stream head within 3 s")
            .expect("read");
        assert!(buf[..n].starts_with(b"HTTP/1.1 200"));
        streams.push(s);
    }
    let (status, body) = server
        .get("/api/v1/status", Duration::from_secs(3))
        .await
        .expect("an answer");
    assert_eq!(status, 503, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).expect("JSON");
    assert_eq!(v["error"], "unavailable");
    drop(streams.pop());
    let t0 = Instant::now();
    loop {
        match server.get("/api/v1/status", Duration::from_secs(3)).await {
            Ok((200, _)) => break,
            other if t0.elapsed() > Duration::from_secs(3) => {
                panic!("no room after a stream ended: {other:?}")
            }
            _ => tokio::time::sleep(Duration::from_millis(20)).await,
        }
    }
    drop(streams);
    server.stop().await;
}

/// Graceful shutdown still returns promptly with idle and half-sent connections open (they
/// are closed, not waited for until their timeouts).
#[tokio::test]
async fn shutdown_does_not_wait_for_idle_connections() {
    let server = Server::start(cfg_with(|h| h.header_read_timeout_ms = 60_000)).await;
    let _idle = TcpStream::connect(server.addr).await.expect("connect");
    let mut half = TcpStream::connect(server.addr).await.expect("connect");
    half.write_all(b"GET /api/v1/status HTTP/1.1\r\nHo")
        .await
        .expect("write");
    tokio::time::sleep(Duration::from_millis(100)).await;
    let t0 = Instant::now();
    server.stop().await;
    assert!(t0.elapsed() < Duration::from_secs(5));
}
