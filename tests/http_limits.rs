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

    /// One request on a new connection (`Connection: close`), with a bearer token and a JSON
    /// body when given: (status, body), or why not. Bounded by `within`.
    async fn get_with(
        &self,
        method: &str,
        path: &str,
        token: Option<&str>,
        body: Option<&str>,
        within: Duration,
    ) -> Result<(u16, String), String> {
        let exchange = async {
            let mut s = TcpStream::connect(self.addr)
                .await
                .map_err(|e| format!("connect: {e}"))?;
            let mut req = format!("{method} {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n");
            if let Some(t) = token {
                req.push_str(&format!("Authorization: Bearer {t}\r\n"));
            }
            let body = body.unwrap_or_default();
            if !body.is_empty() {
                req.push_str(&format!(
                    "Content-Type: application/json\r\nContent-Length: {}\r\n",
                    body.len()
                ));
            }
            req.push_str("\r\n");
            req.push_str(body);
            s.write_all(req.as_bytes())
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

/// The issue's test: 300 idle sockets (more than `max_connections`, default 64) and `/status`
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

/// Send `raw` on a new connection and read the answer until the server closes: (status, body).
async fn raw_exchange(addr: std::net::SocketAddr, raw: &[u8]) -> (u16, String) {
    let mut s = TcpStream::connect(addr).await.expect("connect");
    let _ = s.write_all(raw).await;
    let (_, text) = closed_within(&mut s, Duration::from_secs(5))
        .await
        .expect("answered and closed within 5 s");
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no status in {text:?}"));
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, body)
}

/// As reported by a robustness review: hyper's own answers to requests it cannot parse had empty
/// bodies (400 for an invalid UTF-8 path, a Content-Length of 2^64 or two of them; 414; 431),
/// and a request with both Content-Length and Transfer-Encoding was accepted. Each is now
/// refused with the API's JSON error over a real socket, and the 413 is JSON too.
#[tokio::test]
async fn every_malformed_request_gets_a_json_error() {
    let server = Server::start(Config::default()).await;
    let long_uri = format!("GET /{} HTTP/1.1\r\nHost: x\r\n\r\n", "a".repeat(20_000));
    let big_head = format!(
        "GET / HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
        "b".repeat(40_000)
    );
    let cases: Vec<(&str, Vec<u8>, u16, &str)> = vec![
        (
            "invalid UTF-8 path",
            b"GET /api/v1/\xff\xfe HTTP/1.1\r\nHost: x\r\n\r\n".to_vec(),
            400,
            "bad_request",
        ),
        (
            "Content-Length 2^64",
            b"PUT /api/v1/arm HTTP/1.1\r\nHost: x\r\nContent-Length: 18446744073709551616\r\n\r\n"
                .to_vec(),
            400,
            "bad_request",
        ),
        (
            "duplicate Content-Length",
            b"PUT /api/v1/arm HTTP/1.1\r\nHost: x\r\nContent-Length: 2\r\nContent-Length: 3\r\n\r\n{}"
                .to_vec(),
            400,
            "bad_request",
        ),
        (
            "Content-Length and Transfer-Encoding",
            b"PUT /api/v1/arm HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n"
                .to_vec(),
            400,
            "bad_request",
        ),
        ("URI too long", long_uri.into_bytes(), 414, "uri_too_long"),
        (
            "head too large",
            big_head.into_bytes(),
            431,
            "header_fields_too_large",
        ),
        (
            "body too large",
            b"PUT /api/v1/arm HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: 1000000\r\n\r\n"
                .to_vec(),
            413,
            "payload_too_large",
        ),
    ];
    for (what, raw, status, code) in cases {
        let (got, body) = raw_exchange(server.addr, &raw).await;
        assert_eq!(got, status, "{what}: {body}");
        let v: serde_json::Value =
            serde_json::from_str(&body).unwrap_or_else(|e| panic!("{what}: {e}: {body:?}"));
        assert_eq!(v["error"], code, "{what}: {body}");
        assert!(
            v["message"].as_str().is_some_and(|m| !m.is_empty()),
            "{what}"
        );
    }
    // The connection-level checks leave good keep-alive traffic alone: two requests, one with a
    // chunked body, on one connection.
    let mut s = TcpStream::connect(server.addr).await.expect("connect");
    s.write_all(
        b"GET /api/v1/status HTTP/1.1\r\nHost: x\r\n\r\n\
PUT /api/v1/nothing HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n2\r\n{}\r\n0\r\n\r\n\
GET /api/v1/status HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    )
    .await
    .expect("write");
    let (_, text) = closed_within(&mut s, Duration::from_secs(5))
        .await
        .expect("closed");
    assert_eq!(text.matches("HTTP/1.1 200").count(), 2, "{text}");
    assert_eq!(text.matches("HTTP/1.1 404").count(), 1, "{text}");
    server.stop().await;
}

/// One keep-alive exchange on `s`: send `req`, read one response whose body is `Content-Length`
/// long; its status.
async fn keep_alive_request(s: &mut TcpStream, req: &str) -> Option<u16> {
    s.write_all(req.as_bytes()).await.ok()?;
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = tokio::time::timeout(Duration::from_secs(3), s.read(&mut buf))
            .await
            .ok()?
            .ok()?;
        if n == 0 {
            return None;
        }
        got.extend_from_slice(&buf[..n]);
        let text = String::from_utf8_lossy(&got).to_string();
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let len: usize = head
                .lines()
                .find_map(|l| {
                    l.to_ascii_lowercase()
                        .strip_prefix("content-length: ")
                        .map(str::to_string)
                })
                .and_then(|v| v.trim().parse().ok())
                .unwrap_or(0);
            if body.len() >= len {
                return head.split_whitespace().nth(1)?.parse().ok();
            }
        }
    }
}

/// As reported by a robustness review: 64 keep-alive connections polling `/healthz` (no token
/// needed) held every place, and `/status` and the operator's authorised `PUT /arm` got 503.
/// Now an idle keep-alive connection is evicted for a new one: with 64 pollers open (and still
/// polling), the operator's requests all get through.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixty_four_keep_alive_pollers_never_lock_out_the_operator() {
    let token = "operator-secret-token";
    let server = Server::start(cfg_with(|h| h.token = Some(token.into()))).await;
    let mut pollers = Vec::new();
    for _ in 0..64 {
        let mut s = TcpStream::connect(server.addr).await.expect("connect");
        // Answered (this test's link has no running loop, so `/healthz` says 503 "stalled";
        // what matters is that each poller got its answer and stays open).
        let st = keep_alive_request(&mut s, "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n").await;
        assert!(st.is_some());
        pollers.push(s);
    }
    for round in 0..4 {
        let (status, body) = server
            .get_with(
                "GET",
                "/api/v1/status",
                Some(token),
                None,
                Duration::from_secs(3),
            )
            .await
            .expect("an answer");
        assert_eq!(status, 200, "round {round}: {body}");
        // The robot's link answers nothing here (no control loop): a real command is still
        // admitted, authorised and forwarded, and only then times out at the loop.
        let (status, body) = server
            .get_with(
                "PUT",
                "/api/v1/arm",
                Some(token),
                Some(r#"{"armed":false}"#),
                Duration::from_secs(5),
            )
            .await
            .expect("an answer");
        assert_ne!(status, 401, "round {round}: {body}");
        let v: serde_json::Value = serde_json::from_str(&body).expect("JSON");
        assert_ne!(
            v["message"].as_str().unwrap_or_default(),
            "too many connections (http.max_connections)",
            "round {round}"
        );
        // The pollers keep polling; those that were evicted reconnect, as a client does.
        for p in pollers.iter_mut().take(8) {
            if keep_alive_request(p, "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
                .await
                .is_none()
            {
                *p = TcpStream::connect(server.addr).await.expect("reconnect");
            }
        }
    }
    drop(pollers);
    server.stop().await;
}

/// With every place held by a busy connection, the token headroom still serves a request that
/// presents the token, and answers an anonymous one 503 (JSON) rather than taking the place.
#[tokio::test]
async fn the_token_headroom_serves_the_operator_when_every_place_is_busy() {
    let token = "operator-secret-token";
    let server = Server::start(cfg_with(|h| {
        h.token = Some(token.into());
        h.max_connections = 2;
    }))
    .await;
    let mut streams = Vec::new();
    for _ in 0..2 {
        let mut s = TcpStream::connect(server.addr).await.expect("connect");
        s.write_all(
            format!(
                "GET /api/v1/telemetry?rate_hz=10 HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n\r\n"
            )
            .as_bytes(),
        )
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
        .get("/healthz", Duration::from_secs(3))
        .await
        .expect("an answer");
    assert_eq!(status, 503, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).expect("JSON");
    assert_eq!(v["error"], "unavailable");
    for _ in 0..3 {
        let (status, body) = server
            .get_with(
                "GET",
                "/api/v1/status",
                Some(token),
                None,
                Duration::from_secs(3),
            )
            .await
            .expect("an answer");
        assert_eq!(status, 200, "{body}");
    }
    drop(streams);
    server.stop().await;
}
