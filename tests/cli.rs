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

#[test]
fn check_config_rejects_a_negative_mass() {
    let text = shipped().replace("mass_kg = 9.0", "mass_kg = -9.0");
    assert_ne!(
        text,
        shipped(),
        "the shipped file must contain `mass_kg = 9.0`"
    );
    check_bad("neg.toml", &text, &["robot.mass_kg", "must be > 0"]);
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
            "takes one --terrain",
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
    assert_eq!(trials.len(), 2, "one normal and one reactive trial");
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

/// The figures the README shows are what `bench --plot` draws now (regenerate them with
/// `UPDATE_FIGURES=1 cargo test --release --test cli figures`, or the commands in the README).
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
                continue; // drawn to check one figure per terrain; not in the README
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
