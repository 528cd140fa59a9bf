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

fn shipped() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/xrhex.toml"))
        .expect("config/xrhex.toml")
}

#[test]
fn check_config_accepts_the_shipped_file() {
    let out = hexd()
        .args([
            "check-config",
            concat!(env!("CARGO_MANIFEST_DIR"), "/config/xrhex.toml"),
        ])
        .output()
        .expect("run hexd");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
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
