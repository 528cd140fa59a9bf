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
    check_bad("unknown.toml", &text, &["robot", "mass_lbs"]);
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
