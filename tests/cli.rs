//! The `hexd` binary's command line: check-config on good and bad files, and --help texts.

use std::path::PathBuf;
use std::process::Command;

fn hexd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hexd"))
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hexd-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write temp config");
    p
}

/// The shipped X-RHex config.
const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/xrhex.toml");

fn shipped() -> String {
    std::fs::read_to_string(SHIPPED).expect("config/xrhex.toml")
}

/// Run `cmd`, which must succeed; its stdout.
fn stdout_of(cmd: &mut Command) -> String {
    let out = cmd.output().expect("run hexd");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn check_config_accepts_the_shipped_file() {
    let text = stdout_of(hexd().args(["check-config", SHIPPED]));
    // The resolved config is printed as TOML and parses back.
    let back = hexd::config::Config::from_toml_str(&text).expect("printed config parses");
    assert_eq!(back, hexd::config::Config::default());
}

fn check_bad(name: &str, text: &str, must_name: &[&str]) {
    let p = temp_file(name, text);
    let out = hexd()
        .arg("check-config")
        .arg(&p)
        .output()
        .expect("run hexd");
    assert_eq!(out.status.code(), Some(2), "exit status for {name}");
    let err = String::from_utf8_lossy(&out.stderr);
    for s in must_name {
        assert!(err.contains(s), "{name}: stderr should name {s:?}:\n{err}");
    }
}

#[test]
fn check_config_rejects_an_unknown_key() {
    let text = shipped().replace("mass_kg = 9.0", "mass_kg = 9.0\nmass_lbs = 20.0");
    check_bad(
        "unknown.toml",
        &text,
        &[
            "robot",
            "unknown field `mass_lbs`, expected one of",
            "`mass_kg`",
        ],
    );
}

#[test]
fn check_config_gives_the_reason_of_a_wrong_type() {
    let text = shipped().replace("mass_kg = 9.0", "mass_kg = \"heavy\"");
    assert_ne!(text, shipped());
    check_bad(
        "type.toml",
        &text,
        &[
            "robot.mass_kg",
            "invalid type: string \"heavy\", expected f64",
        ],
    );
}

#[test]
fn check_config_rejects_a_duplicate_node_id() {
    let mut cfg = hexd::config::Config::default();
    cfg.legs[3].node_id = 1;
    check_bad(
        "dup.toml",
        &cfg.to_toml(),
        &["legs[3].node_id: duplicate of legs[1]"],
    );
}

/// As reported by a robustness review: `check-config` accepted configs `serve` could not use.
/// Each is now refused (exit 2) with its key and reason.
#[test]
fn check_config_refuses_what_serve_cannot_use() {
    let base = hexd::config::Config::default();
    let cases: Vec<(&str, hexd::config::Config, &[&str])> = vec![
        (
            "rate-below-watchdog",
            {
                let mut c = base.clone();
                c.control.rate_hz = 1.0;
                c.sim.plant_rate_hz = 1.0;
                c
            },
            &["control.rate_hz", "watchdog"],
        ),
        (
            "no-feedback",
            {
                let mut c = base.clone();
                c.can.feedback_rate_hz = 0.001;
                c
            },
            &["can.feedback_rate_hz", "lost"],
        ),
        (
            "blank-token",
            {
                let mut c = base.clone();
                c.http.token = Some("          ".into());
                c
            },
            &["http.token", "trimmed"],
        ),
        (
            "zero-key",
            {
                let mut c = base.clone();
                c.mavlink.signing_key = Some("0".repeat(64));
                c
            },
            &["mavlink.signing_key", "all zeros"],
        ),
        (
            "gcs-id",
            {
                let mut c = base.clone();
                c.mavlink.system_id = 255;
                c
            },
            &["mavlink.system_id", "ground station"],
        ),
        (
            "multicast",
            {
                let mut c = base.clone();
                c.mavlink.listen = "239.1.2.3:14550".into();
                c
            },
            &["mavlink.listen", "multicast"],
        ),
        (
            "broadcast",
            {
                let mut c = base.clone();
                c.mavlink.listen = "255.255.255.255:14550".into();
                c
            },
            &["mavlink.listen", "broadcast"],
        ),
        (
            "proc",
            {
                let mut c = base.clone();
                c.record.dir = "/proc".into();
                c
            },
            &["record.dir", "cannot create files in /proc"],
        ),
    ];
    for (name, cfg, must) in cases {
        check_bad(&format!("{name}.toml"), &cfg.to_toml(), must);
    }
}

/// Numbers in messages print as typed: a u64 as the integer it is, a huge float in `{:e}` form.
#[test]
fn check_config_prints_numbers_as_typed() {
    check_bad(
        "big-u64.toml",
        "[can]\ndrive_timeout_ms = 2305843009213693952\n",
        &["found 2305843009213693952"],
    );
    check_bad(
        "big-float.toml",
        "[robot]\nmass_kg = 1e300\n",
        &["found 1e300"],
    );
}

#[test]
fn check_config_rejects_a_negative_mass() {
    let text = shipped().replace("mass_kg = 9.0", "mass_kg = -9.0");
    assert_ne!(
        text,
        shipped(),
        "the shipped file must contain `mass_kg = 9.0`"
    );
    check_bad(
        "neg.toml",
        &text,
        &["robot.mass_kg", "must be in 0.5..=100, found -"],
    );
}

#[test]
fn check_config_reports_a_missing_file() {
    let out = hexd()
        .args(["check-config", "/nonexistent/hexd.toml"])
        .output()
        .expect("run hexd");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/hexd.toml"));
}

#[test]
fn every_subcommand_explains_itself() {
    for sub in ["serve", "sim-drive", "bench", "check-config"] {
        let out = hexd().args([sub, "--help"]).output().expect("run hexd");
        assert!(out.status.success(), "{sub} --help");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.len() > 200, "{sub} --help is too short:\n{text}");
        assert!(text.contains("--config") || sub == "check-config", "{sub}");
    }
}

#[test]
fn bench_rejects_bad_terrain_and_seed_choices_before_running() {
    let cfg = SHIPPED;
    for (args, must) in [
        (&["stand", "--terrain", "lava"][..], "--terrain \"lava\""),
        (&["loop", "--terrain", "flat"][..], "--terrain applies to"),
        (
            &["stand", "--seeds", "3"][..],
            "--seeds applies to `bench walk` only",
        ),
        (
            &["walk", "--terrain", "flat", "--terrain", "rocks:1"][..],
            "take one --terrain",
        ),
        (
            &["stand", "--plants", "3"][..],
            "--plants, --trial and --seed apply to `bench robust`",
        ),
        (&["loop", "--plot", "x"][..], "--plot applies to"),
    ] {
        let out = hexd()
            .args(["bench", "--config", cfg])
            .args(args)
            .output()
            .expect("run hexd");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(must), "{args:?}: {err}");
    }
}

#[test]
fn bench_walk_runs_on_a_chosen_terrain_and_seed_count() {
    let json = std::env::temp_dir().join(format!("hexd-cli-walk-{}.json", std::process::id()));
    let stdout = stdout_of(
        hexd()
            .args([
                "bench",
                "walk",
                "--config",
                SHIPPED,
                "--terrain",
                "flat",
                "--seeds",
                "1",
                "--json",
            ])
            .arg(&json),
    );
    assert!(stdout.contains("over `flat`, 1 seeds per method"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("json");
    let _ = std::fs::remove_file(&json);
    assert_eq!(v["terrain"], "flat");
    let trials = v["trials"].as_array().expect("trials");
    assert_eq!(
        trials.len(),
        3,
        "one normal, one reactive and one stiff-walk baseline trial"
    );
    assert_eq!(trials.iter().filter(|t| t["stiff"] == true).count(), 1);
    for t in trials {
        assert_eq!(t["reached"], true, "{t}");
        let legs = t["leg_copper_j"].as_array().expect("per leg");
        let flight = t["leg_flight_copper_j"].as_array().expect("per leg");
        for (all, out_of_stance) in legs.iter().zip(flight) {
            let (a, f) = (all.as_f64().expect("J"), out_of_stance.as_f64().expect("J"));
            assert!(a > 0.0 && (0.0..=a).contains(&f), "{a} {f}");
        }
    }
}

/// The figures docs/results.md shows are what `bench --plot` draws now (regenerate them with
/// `UPDATE_FIGURES=1 cargo test --release --test cli figures`, or the commands in docs/results.md).
#[test]
fn bench_plot_writes_the_readme_figures() {
    let docs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/img");
    let dir = std::env::temp_dir().join(format!("hexd-cli-plot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let runs: [(&[&str], &[&str]); 2] = [
        (
            &["stand", "--terrain", "slope:19:0", "--terrain", "flat"],
            &["stand-slope_19_0.svg", "stand-flat.svg"],
        ),
        (&["walk", "--seeds", "1"], &["walk-step_0.092-seed1.svg"]),
    ];
    for (args, files) in runs {
        let out = hexd()
            .args(["bench", "--config", SHIPPED])
            .args(args)
            .arg("--plot")
            .arg(&dir)
            .output()
            .expect("run hexd");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {err}");
        for f in files {
            let path = dir.join(f);
            assert!(err.contains(&format!("wrote {}", path.display())), "{err}");
            let svg = std::fs::read_to_string(&path).expect("figure written");
            assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
            assert!(svg.contains("copper loss, W") && svg.contains("leg angle, °"));
            if *f == "stand-flat.svg" {
                continue; // drawn to check one figure per terrain; not in docs/results.md
            }
            let committed = docs.join(f);
            if std::env::var_os("UPDATE_FIGURES").is_some() {
                std::fs::write(&committed, &svg).expect("write docs/img");
            }
            let old = std::fs::read_to_string(&committed).unwrap_or_default();
            assert!(
                old == svg,
                "docs/img/{f} is stale: regenerate with `UPDATE_FIGURES=1 cargo test --release \
                 --test cli bench_plot`"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn serve_rejects_a_bad_can_interface_override_naming_the_key() {
    let out = hexd()
        .args(["serve", "--config", SHIPPED, "--can-interface", "vcan0"])
        .output()
        .expect("run hexd");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("can.interface") && err.contains("vcan0"),
        "{err}"
    );
}

/// `hexd serve --sim` from a folder without `config/xrhex.toml` runs on the built-in copy; its
/// log (stderr, not a terminal here) has no ANSI colour codes.
#[test]
fn serve_runs_from_any_folder_on_the_built_in_config_with_plain_logs() {
    use std::io::{BufRead, BufReader};
    use std::sync::mpsc;
    let dir = std::env::temp_dir().join(format!("hexd-cli-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    assert!(!dir.join("config/xrhex.toml").exists());
    let mut child = hexd()
        .current_dir(&dir)
        .args([
            "serve",
            "--sim",
            "--http-listen",
            "127.0.0.1:0",
            "--mavlink-listen",
            "127.0.0.1:0",
        ])
        .env_remove("RUST_LOG")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run hexd serve");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let mut lines = Vec::new();
    let mut ready = false;
    while let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) {
        match rx.recv_timeout(left) {
            Ok(line) => {
                ready = line.contains("drives online");
                lines.push(line);
                if ready {
                    break;
                }
            }
            Err(_) => break,
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    let log = lines.join("\n");
    assert!(ready, "no 'drives online' within 30 s:\n{log}");
    assert!(
        log.contains("configuration loaded") && log.contains("built-in config/xrhex.toml"),
        "{log}"
    );
    assert!(
        !log.contains('\u{1b}'),
        "ANSI escape codes in a piped log:\n{log}"
    );
}

// ---------------------------------------------------------------------------------------------
// `hexd serve --sim` as a process
// ---------------------------------------------------------------------------------------------

/// A running `hexd serve --sim` on ephemeral loopback ports (killed when dropped).
struct Serve {
    child: std::process::Child,
    http: std::net::SocketAddr,
    mavlink: std::net::SocketAddr,
    /// Everything the process logged so far (stdout), filled by a reader thread.
    log: std::sync::Arc<std::sync::Mutex<String>>,
}

/// Drop ANSI colour sequences from a log line.
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

fn field(line: &str, name: &str) -> Option<std::net::SocketAddr> {
    let rest = &line[line.find(&format!("{name}="))? + name.len() + 1..];
    rest.split_whitespace().next()?.parse().ok()
}

impl Serve {
    fn start(config_text: &str) -> Serve {
        Serve::start_limited(config_text, None)
    }

    /// [`Serve::start`] with at most `nofile` open file descriptors (`ulimit -n`) when given.
    fn start_limited(config_text: &str, nofile: Option<u64>) -> Serve {
        let limits: Vec<_> = nofile
            .map(|n| (libc::RLIMIT_NOFILE, n))
            .into_iter()
            .collect();
        Serve::start_with(config_text, &limits, &[])
    }

    /// [`Serve::start`] under resource limits (`setrlimit` in the child) with extra arguments.
    fn start_with(
        config_text: &str,
        limits: &[(libc::__rlimit_resource_t, u64)],
        extra_args: &[&std::ffi::OsStr],
    ) -> Serve {
        Serve::start_command(hexd(), config_text, limits, extra_args)
    }

    /// [`Serve::start_with`] where `cmd` runs the binary (itself, or a wrapper that ends by
    /// running it with the arguments that follow).
    fn start_command(
        mut cmd: Command,
        config_text: &str,
        limits: &[(libc::__rlimit_resource_t, u64)],
        extra_args: &[&std::ffi::OsStr],
    ) -> Serve {
        use std::io::BufRead;
        use std::os::unix::process::CommandExt;
        let p = temp_file(
            &format!("serve-{}.toml", std::process::id() ^ rand_suffix()),
            config_text,
        );
        let limits = limits.to_vec();
        if !limits.is_empty() {
            // SAFETY: setrlimit is async-signal-safe; the closure touches nothing else.
            unsafe {
                cmd.pre_exec(move || {
                    for &(resource, n) in &limits {
                        let lim = libc::rlimit {
                            rlim_cur: n as libc::rlim_t,
                            rlim_max: n as libc::rlim_t,
                        };
                        if libc::setrlimit(resource, &lim) != 0 {
                            return Err(std::io::Error::last_os_error());
                        }
                    }
                    Ok(())
                });
            }
        }
        let mut child = cmd
            .args(["serve", "--sim", "--config"])
            .arg(&p)
            .args([
                "--http-listen",
                "127.0.0.1:0",
                "--mavlink-listen",
                "127.0.0.1:0",
            ])
            .args(extra_args)
            .env("NO_COLOR", "1")
            .env("RUST_LOG", "info")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn hexd serve");
        let stdout = child.stdout.take().expect("stdout");
        let stderr = child.stderr.take().expect("stderr");
        let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        for reader in [
            Box::new(stdout) as Box<dyn std::io::Read + Send>,
            Box::new(stderr),
        ] {
            let log = log.clone();
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(reader)
                    .lines()
                    .map_while(Result::ok)
                {
                    let line = strip_ansi(&line);
                    if line.contains("hexd serving")
                        && let (Some(h), Some(m)) = (field(&line, "http"), field(&line, "mavlink"))
                    {
                        let _ = tx.send((h, m));
                    }
                    let mut l = log.lock().unwrap_or_else(|e| e.into_inner());
                    l.push_str(&line);
                    l.push('\n');
                }
            });
        }
        let (http, mavlink) = match rx.recv_timeout(std::time::Duration::from_secs(30)) {
            Ok(a) => a,
            Err(_) => {
                let _ = child.kill();
                panic!(
                    "hexd serve did not report its addresses in 30 s:\n{}",
                    log.lock().unwrap_or_else(|e| e.into_inner())
                );
            }
        };
        Serve {
            child,
            http,
            mavlink,
            log,
        }
    }

    fn log(&self) -> String {
        self.log.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// One HTTP/1.1 GET with `Connection: close`; (status, body). Bounded by `within`.
    fn get(&self, path: &str, within: std::time::Duration) -> Option<(u16, String)> {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect_timeout(&self.http, within).ok()?;
        s.set_read_timeout(Some(within)).ok()?;
        s.set_write_timeout(Some(within)).ok()?;
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
        )
        .ok()?;
        let mut text = String::new();
        s.read_to_string(&mut text).ok()?;
        let status = text.split_whitespace().nth(1)?.parse().ok()?;
        let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string())?;
        Some((status, body))
    }

    /// One HTTP/1.1 request with a JSON body and `Connection: close`; (status, body).
    fn send_json(
        &self,
        method: &str,
        path: &str,
        body: &str,
        within: std::time::Duration,
    ) -> Option<(u16, String)> {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect_timeout(&self.http, within).ok()?;
        s.set_read_timeout(Some(within)).ok()?;
        s.set_write_timeout(Some(within)).ok()?;
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n{body}",
            body.len()
        )
        .ok()?;
        let mut text = String::new();
        s.read_to_string(&mut text).ok()?;
        let status = text.split_whitespace().nth(1)?.parse().ok()?;
        let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string())?;
        Some((status, body))
    }

    /// Wait until the drives are up, then arm and stand (bounded).
    fn arm_and_stand(&self) {
        let t = std::time::Duration::from_secs(5);
        let t0 = std::time::Instant::now();
        loop {
            let got = self.send_json("PUT", "/api/v1/arm", r#"{"armed":true}"#, t);
            if got.as_ref().is_some_and(|(s, _)| *s == 200) {
                break;
            }
            assert!(
                t0.elapsed() < std::time::Duration::from_secs(20),
                "cannot arm: {got:?}\n{}",
                self.log()
            );
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        let got = self.send_json("PUT", "/api/v1/behavior", r#"{"behavior":"stand"}"#, t);
        assert_eq!(got.as_ref().map(|g| g.0), Some(200), "{got:?}");
    }

    /// Wait (bounded) until `GET path` answers `status`.
    fn wait_for_status(&self, path: &str, status: u16, within: std::time::Duration) -> bool {
        let t0 = std::time::Instant::now();
        while t0.elapsed() < within {
            if self
                .get(path, std::time::Duration::from_secs(2))
                .is_some_and(|(s, _)| s == status)
            {
                return true;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        false
    }

    /// SIGTERM, then wait (bounded) for the exit status.
    fn terminate(mut self, within: std::time::Duration) -> Option<std::process::ExitStatus> {
        // SAFETY: signalling our own child process by its pid.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let t0 = std::time::Instant::now();
        while t0.elapsed() < within {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some(st);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn rand_suffix() -> u32 {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(1);
    N.fetch_add(1, Ordering::SeqCst) << 20
}

/// A MAVLink v2 COMMAND_LONG frame from system 255 (a ground station) to system 1.
fn command_long(command: u16, p1: f32, p2: f32) -> Vec<u8> {
    use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
    // GET_MESSAGE_INTERVAL is deprecated but still what ground stations send.
    #[allow(deprecated)]
    let cmd = match command {
        511 => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        _ => MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
    };
    let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: cmd,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    });
    let header = mavlink::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut buf = Vec::new();
    mavlink::write_versioned_msg(&mut buf, mavlink::MavlinkVersion::V2, header, &msg)
        .expect("encode");
    buf
}

/// Robustness finding: one unauthenticated SET_MESSAGE_INTERVAL with a huge interval killed the whole
/// server (panic in the endpoint, then "JoinHandle polled after completion" in main, exit 101).
/// Now the interval is clamped, the endpoint keeps answering, HTTP keeps serving, and SIGTERM
/// ends the process cleanly (exit 0).
#[test]
fn huge_message_interval_does_not_kill_serve() {
    let mut cfg = hexd::config::Config::default();
    cfg.sim.plant_rate_hz = cfg.control.rate_hz;
    cfg.sim.drive_substeps = 2;
    cfg.can.drive_timeout_ms = 1000;
    let serve = Serve::start(&cfg.to_toml());
    assert!(
        serve.wait_for_status("/healthz", 200, std::time::Duration::from_secs(20)),
        "{}",
        serve.log()
    );
    let gcs = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    gcs.set_read_timeout(Some(std::time::Duration::from_millis(200)))
        .expect("timeout");
    for huge in [1e30_f32, 1e25] {
        gcs.send_to(&command_long(511, 1.0, huge), serve.mavlink)
            .expect("send");
    }
    // The endpoint still answers: a GET_MESSAGE_INTERVAL gets its COMMAND_ACK (id 77).
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut acked = false;
    let t0 = std::time::Instant::now();
    let mut buf = [0u8; 2048];
    while !acked && t0.elapsed() < std::time::Duration::from_secs(5) {
        gcs.send_to(&command_long(510, 1.0, 0.0), serve.mavlink)
            .expect("send");
        while let Ok((n, _)) = gcs.recv_from(&mut buf) {
            let mut r = mavlink::MavlinkReader::new(&buf[..n]);
            while let Ok(raw) =
                r.read_any_raw_message::<mavlink::dialects::ardupilotmega::MavMessage>()
            {
                if raw.message_id() == 77 && raw.payload().get(..2) == Some(&[254, 1][..]) {
                    acked = true;
                }
            }
        }
    }
    assert!(
        acked,
        "no COMMAND_ACK after the huge intervals:\n{}",
        serve.log()
    );
    assert_eq!(
        serve
            .get("/api/v1/status", std::time::Duration::from_secs(5))
            .map(|(s, _)| s),
        Some(200)
    );
    let log = serve.log();
    assert!(!log.contains("panicked"), "{log}");
    let status = serve.terminate(std::time::Duration::from_secs(20));
    assert_eq!(status.and_then(|s| s.code()), Some(0), "{log}");
}

/// A lighter simulator for the tests that only need `serve` up.
fn light_config() -> hexd::config::Config {
    let mut cfg = hexd::config::Config::default();
    cfg.sim.plant_rate_hz = cfg.control.rate_hz;
    cfg.sim.drive_substeps = 2;
    cfg.can.drive_timeout_ms = 1000;
    cfg
}

/// Open `n` idle TCP connections to `addr` (connect only, nothing sent), bounded per connect.
fn idle_sockets(addr: std::net::SocketAddr, n: usize) -> Vec<std::net::TcpStream> {
    (0..n)
        .map(|i| {
            std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_secs(5))
                .unwrap_or_else(|e| panic!("idle socket {i}: {e}"))
        })
        .collect()
}

/// As reported by a robustness review: under `ulimit -n 128`, 200 idle sockets made `/status` time out
/// ("Too many open files"). With the connection limit (64 by default) 300 idle sockets leave
/// `/status` answering at once, the server never runs out of descriptors, and it exits cleanly.
#[test]
fn under_ulimit_128_three_hundred_idle_sockets_leave_status_answering() {
    let serve = Serve::start_limited(&light_config().to_toml(), Some(128));
    assert!(
        serve.wait_for_status("/healthz", 200, std::time::Duration::from_secs(20)),
        "{}",
        serve.log()
    );
    let idle = idle_sockets(serve.http, 300);
    let t0 = std::time::Instant::now();
    let got = serve.get("/api/v1/status", std::time::Duration::from_secs(3));
    assert_eq!(got.map(|(s, _)| s), Some(200), "{}", serve.log());
    assert!(t0.elapsed() < std::time::Duration::from_secs(3));
    for _ in 0..3 {
        let got = serve.get("/api/v1/status", std::time::Duration::from_secs(3));
        assert_eq!(got.map(|(s, _)| s), Some(200), "{}", serve.log());
    }
    drop(idle);
    let log = serve.log();
    assert!(!log.contains("Too many open files"), "{log}");
    let status = serve.terminate(std::time::Duration::from_secs(20));
    assert_eq!(status.and_then(|s| s.code()), Some(0), "{log}");
}

/// With the limit set above what the descriptors allow, accepting fails with EMFILE: the accept
/// loop logs it, backs off and goes on, the header timeout reaps the idle sockets, and
/// `/status` answers again (before, an accept error could end nothing but also freed nothing).
#[test]
fn out_of_descriptors_the_accept_loop_keeps_going() {
    let mut cfg = light_config();
    cfg.http.max_connections = 10_000;
    // Every socket comes from this one client: its cap must not be what stops them first.
    cfg.http.max_connections_per_client = 10_000;
    cfg.http.header_read_timeout_ms = 500;
    let serve = Serve::start_limited(&cfg.to_toml(), Some(128));
    assert!(
        serve.wait_for_status("/healthz", 200, std::time::Duration::from_secs(20)),
        "{}",
        serve.log()
    );
    let idle = idle_sockets(serve.http, 300);
    // Bounded: ~100 descriptors free per 0.5 s header timeout, 300 sockets queued before us.
    assert!(
        serve.wait_for_status("/api/v1/status", 200, std::time::Duration::from_secs(15)),
        "{}",
        serve.log()
    );
    drop(idle);
    let log = serve.log();
    assert!(
        log.contains("HTTP accept failed"),
        "EMFILE never hit:\n{log}"
    );
    let status = serve.terminate(std::time::Duration::from_secs(20));
    assert_eq!(status.and_then(|s| s.code()), Some(0), "{log}");
}

// ---------------------------------------------------------------------------------------------
// recordings of a process that dies or hits its limits
// ---------------------------------------------------------------------------------------------

/// A fresh, empty temporary folder.
fn fresh_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "hexd-cli-{}-{}-{name}",
        std::process::id(),
        rand_suffix()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("after 1970")
        .as_nanos() as u64
}

/// Every message of a finished MCAP file through the `mcap` crate's indexed summary and its
/// stream reader: (message count, newest log time).
fn read_finished_mcap(path: &std::path::Path) -> (u64, u64) {
    let bytes = std::fs::read(path).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary readable")
        .expect("has a summary");
    let stats = summary.stats.expect("statistics");
    let mut n = 0u64;
    let mut newest = 0u64;
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("every message reads");
        n += 1;
        newest = newest.max(m.log_time);
    }
    assert_eq!(n, stats.message_count);
    assert_eq!(newest, stats.message_end_time);
    (n, newest)
}

/// As reported by a robustness review: SIGKILL 5 s into a recorded stand left a file the standard
/// readers refused (no summary, a torn chunk). Now `hexd record recover` turns what the killed
/// process left into a finished file, and it holds everything but about the last second.
#[test]
fn a_recording_killed_with_sigkill_recovers_losing_at_most_about_a_second() {
    let d = fresh_dir("sigkill");
    let path = d.join("crash.mcap");
    let mut serve = Serve::start_with(
        &light_config().to_toml(),
        &[],
        &["--record".as_ref(), path.as_os_str()],
    );
    serve.arm_and_stand();
    std::thread::sleep(std::time::Duration::from_secs(4));
    let killed_ns = unix_ns();
    serve.child.kill().expect("SIGKILL");
    let _ = serve.child.wait();
    let out = d.join("recovered.mcap");
    let st = hexd()
        .args(["record", "recover"])
        .arg(&path)
        .arg(&out)
        .output()
        .expect("run recover");
    let said = String::from_utf8_lossy(&st.stderr);
    assert!(st.status.success(), "{said}");
    assert!(said.contains("messages"), "{said}");
    let (n, newest_ns) = read_finished_mcap(&out);
    // Three messages a cycle at 500 Hz for 4 s and more: thousands.
    assert!(n > 3000, "{n} messages");
    let lost_s = killed_ns.saturating_sub(newest_ns) as f64 * 1e-9;
    assert!(lost_s < 1.6, "lost the last {lost_s:.2} s");
    // The recovered file keeps the command that armed the robot.
    let bytes = std::fs::read(&out).expect("read");
    let armed = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .filter_map(Result::ok)
        .any(|m| m.channel.topic == "/hexd/command" && m.data.windows(5).any(|w| w == b"\"arm\""));
    assert!(armed, "the arm command is in the recovery");
    let _ = std::fs::remove_dir_all(d);
}

/// A MAVLink v2 HEARTBEAT from the ground station (system 255, MAV_TYPE_GCS).
fn gcs_heartbeat() -> Vec<u8> {
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage, MavType};
    let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..HEARTBEAT_DATA::DEFAULT
    });
    let header = mavlink::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut buf = Vec::new();
    mavlink::write_versioned_msg(&mut buf, mavlink::MavlinkVersion::V2, header, &msg)
        .expect("encode");
    buf
}

/// A ground station on its own thread: heartbeats every 200 ms, and every STATUSTEXT's text
/// collected, until `stop`.
fn listening_gcs(
    mavlink: std::net::SocketAddr,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<Vec<String>> {
    std::thread::spawn(move || {
        let gcs = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
        gcs.set_read_timeout(Some(std::time::Duration::from_millis(50)))
            .expect("timeout");
        let mut texts = Vec::new();
        let mut last_hb = std::time::Instant::now() - std::time::Duration::from_secs(1);
        let mut buf = [0u8; 4096];
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            if last_hb.elapsed() >= std::time::Duration::from_millis(200) {
                let _ = gcs.send_to(&gcs_heartbeat(), mavlink);
                last_hb = std::time::Instant::now();
            }
            while let Ok((n, _)) = gcs.recv_from(&mut buf) {
                let mut r = mavlink::MavlinkReader::new(&buf[..n]);
                while let Ok(raw) =
                    r.read_any_raw_message::<mavlink::dialects::ardupilotmega::MavMessage>()
                {
                    if raw.message_id() == 253 {
                        let text = raw.payload().get(1..).unwrap_or_default();
                        let end = text.iter().position(|&b| b == 0).unwrap_or(text.len());
                        texts.push(String::from_utf8_lossy(&text[..end]).into_owned());
                    }
                }
            }
        }
        texts
    })
}

/// Wait (bounded) until `GET /api/v1/recording` shows the writer's error; the error.
fn wait_for_recording_error(serve: &Serve, within: std::time::Duration) -> String {
    let t0 = std::time::Instant::now();
    while t0.elapsed() < within {
        if let Some((200, body)) = serve.get("/api/v1/recording", std::time::Duration::from_secs(2))
        {
            let v: serde_json::Value = serde_json::from_str(&body).expect("JSON");
            if let Some(e) = v["error"].as_str() {
                return e.to_string();
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    panic!("the recording never failed:\n{}", serve.log());
}

/// As reported by a robustness review: under `RLIMIT_FSIZE` 512 KiB a recorded, armed stand was
/// killed by SIGXFSZ after about 4 s. Now the signal is ignored: the write fails with EFBIG, the
/// recording stops, the robot keeps standing armed, the log says so, a warning event reaches
/// both links (STATUSTEXT and `/events`), and what was written recovers to a readable file.
#[test]
fn a_file_size_limit_stops_the_recording_not_the_robot() {
    let d = fresh_dir("fsize");
    let path = d.join("limited.mcap");
    let mut serve = Serve::start_with(
        &light_config().to_toml(),
        &[(libc::RLIMIT_FSIZE, 256 * 1024)],
        &["--record".as_ref(), path.as_os_str()],
    );
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let gcs = listening_gcs(serve.mavlink, stop.clone());
    serve.arm_and_stand();
    let err = wait_for_recording_error(&serve, std::time::Duration::from_secs(30));
    assert!(err.contains("File too large"), "{err}");
    // Alive, armed, standing, and still answering a second later.
    std::thread::sleep(std::time::Duration::from_secs(1));
    assert!(
        serve.child.try_wait().expect("wait").is_none(),
        "the process died"
    );
    assert_standing_with_recording_warning(&serve, "File too large");
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let texts = gcs.join().expect("gcs thread");
    assert!(
        texts.iter().any(|t| t.starts_with("recording stopped")),
        "STATUSTEXTs: {texts:?}"
    );
    let log = serve.log();
    assert!(log.contains("recording stopped"), "{log}");
    let status = serve.terminate(std::time::Duration::from_secs(20));
    assert_eq!(status.and_then(|s| s.code()), Some(0), "{log}");
    let out = d.join("recovered.mcap");
    let rec = hexd()
        .args(["record", "recover"])
        .arg(&path)
        .arg(&out)
        .output()
        .expect("recover");
    assert!(
        rec.status.success(),
        "{}",
        String::from_utf8_lossy(&rec.stderr)
    );
    let (n, _) = read_finished_mcap(&out);
    assert!(n > 100, "{n}");
    let _ = std::fs::remove_dir_all(d);
}

/// The robot still armed and standing after its recording stopped on `os_error`, with a
/// warning event on `/events` that names it.
fn assert_standing_with_recording_warning(serve: &Serve, os_error: &str) {
    let (code, status) = serve
        .get("/api/v1/status", std::time::Duration::from_secs(3))
        .expect("status");
    assert_eq!(code, 200);
    assert!(status.contains(r#""armed":true"#), "{status}");
    assert!(status.contains(r#""behavior":"stand""#), "{status}");
    let (_, events) = serve
        .get("/api/v1/events", std::time::Duration::from_secs(3))
        .expect("events");
    let v: serde_json::Value = serde_json::from_str(&events).expect("JSON");
    let warned = v["events"].as_array().expect("events").iter().any(|e| {
        e["severity"] == "warning"
            && e["text"]
                .as_str()
                .is_some_and(|t| t.starts_with("recording stopped") && t.contains(os_error))
    });
    assert!(warned, "no warning event naming {os_error}: {events}");
}

/// Whether this machine lets a process mount a tmpfs of its own (`unshare`: a user and a mount
/// namespace, no privilege on the host needed where unprivileged user namespaces are allowed).
fn can_mount_private_tmpfs(dir: &std::path::Path) -> Result<(), String> {
    let out = Command::new("unshare")
        .args(["--user", "--map-root-user", "--mount", "--", "mount"])
        .args(["-t", "tmpfs", "-o", "size=65536", "hexd-probe"])
        .arg(dir)
        .output()
        .map_err(|e| format!("unshare: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

/// As reported by a robustness review: recording onto a full 1 MiB tmpfs, the loop was fine and
/// `GET /recording` showed the I/O error, but nothing else said so: no log line, no event, no
/// STATUSTEXT. Now a real ENOSPC (the process's own 1 MiB tmpfs, mounted in a private mount
/// namespace so the host sees nothing) stops the recording with a log line, a warning event on
/// `/events` and a STATUSTEXT to the ground station, while the robot keeps standing armed.
#[test]
fn a_full_disk_stops_the_recording_with_a_warning_on_both_links() {
    let d = fresh_dir("enospc");
    if let Err(why) = can_mount_private_tmpfs(&d) {
        // A container without user namespaces: the campaign's injected ENOSPC and the unit test
        // in hexd-record cover the same path there.
        eprintln!("skipped: this machine cannot mount a private tmpfs: {why}");
        let _ = std::fs::remove_dir_all(d);
        return;
    }
    // unshare … sh -c 'mount a 1 MiB tmpfs on $1; exec hexd <serve arguments>'.
    let mut cmd = Command::new("unshare");
    cmd.args(["--user", "--map-root-user", "--mount", "--", "sh", "-ec"])
        .arg(r#"mount -t tmpfs -o size=1048576 hexd-full "$1"; shift; exec "$@""#)
        .arg("sh")
        .arg(&d)
        .arg(env!("CARGO_BIN_EXE_hexd"));
    let path = d.join("full.mcap");
    let serve = Serve::start_command(
        cmd,
        &light_config().to_toml(),
        &[],
        &["--record".as_ref(), path.as_os_str()],
    );
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let gcs = listening_gcs(serve.mavlink, stop.clone());
    serve.arm_and_stand();
    let err = wait_for_recording_error(&serve, std::time::Duration::from_secs(30));
    assert!(err.contains("No space left on device"), "{err}");
    std::thread::sleep(std::time::Duration::from_secs(1));
    assert_standing_with_recording_warning(&serve, "No space left on device");
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let texts = gcs.join().expect("gcs thread");
    assert!(
        texts.iter().any(|t| t.starts_with("recording stopped")),
        "STATUSTEXTs: {texts:?}"
    );
    let log = serve.log();
    assert!(log.contains("recording stopped"), "no log line:\n{log}");
    let status = serve.terminate(std::time::Duration::from_secs(20));
    assert_eq!(status.and_then(|s| s.code()), Some(0), "{log}");
    let _ = std::fs::remove_dir_all(d);
}

/// `hexd config --print-default` is the shipped file byte for byte (it is generated from the
/// key declarations), and `hexd config` without a flag says what it needs.
#[test]
fn config_print_default_is_the_shipped_file() {
    let printed = stdout_of(hexd().args(["config", "--print-default"]));
    assert!(
        printed == shipped(),
        "hexd config --print-default differs from config/xrhex.toml"
    );
    let table = stdout_of(hexd().args(["config", "--print-table"]));
    assert!(table.contains("| `k_mean` |"), "{table}");
    let out = hexd().arg("config").output().expect("run hexd");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--print-default"));
}
