//! Robustness finding: every numeric config key, at the minimum and the maximum `check-config`
//! accepts, starts the server stack (the real controller, drive layer and simulated drives in
//! lockstep, plus the MAVLink endpoint and the HTTP API on 127.0.0.1:0) to standby, or is
//! refused with a message naming the key. Before, 1e300 s station expiry panicked at start, a
//! 2⁶¹-slot command queue panicked in `mpsc::channel`, and 4e9 drive substeps hung `starting`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use hexd::config::{Config, NUMERIC_KEYS};
use hexd::control::api::{CommandSender, LinkHandle, Snapshot, SystemState};
use hexd::rig::LockstepRig;

/// Simulated seconds the drives get to answer (a 1 Hz loop needs a few cycles).
const STANDBY_SIM_S: f64 = 30.0;
/// Wall-clock bound per configuration.
const WALL_BOUND: Duration = Duration::from_secs(20);

/// Start the links on `cfg` with the loop's queue and snapshot channel sized as `App::start`
/// sizes them, check both answer, stop them. Errors are the links' own.
async fn links_start(cfg: &Config, snap: Arc<Snapshot>) -> Result<(), String> {
    let (cmd_tx, _cmd_rx) = tokio::sync::mpsc::channel(cfg.control.command_queue);
    let (snap_tx, snapshots) = tokio::sync::watch::channel(snap);
    let link = LinkHandle {
        commands: CommandSender::new(cmd_tx, hexd::app::COMMAND_TIMEOUT),
        snapshots,
    };
    let mut cfg = cfg.clone();
    cfg.mavlink.listen = "127.0.0.1:0".into();
    let socket = hexd::mavlink::bind(&cfg.mavlink)
        .await
        .map_err(|e| e.to_string())?;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .map_err(|e| e.to_string())?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let mav = tokio::spawn(hexd::mavlink::run(
        cfg.clone(),
        socket,
        link.clone(),
        stopped(stop_rx.clone()),
    ));
    let http = tokio::spawn(hexd::http::serve(
        cfg.clone(),
        listener,
        link,
        stopped(stop_rx.clone()),
    ));
    // The HTTP API answers (a status read, the cheapest route through every layer).
    let answered = async {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut s = tokio::net::TcpStream::connect(addr).await.ok()?;
        s.write_all(b"GET /api/v1/status HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            .await
            .ok()?;
        let mut buf = vec![0u8; 64];
        let n = s.read(&mut buf).await.ok()?;
        Some(String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 200"))
    };
    let ok = tokio::time::timeout(Duration::from_secs(5), answered).await;
    tokio::time::sleep(Duration::from_millis(20)).await;
    let mav_alive = !mav.is_finished();
    stop_tx.send_replace(true);
    drop(snap_tx);
    let mav_result = tokio::time::timeout(Duration::from_secs(5), mav).await;
    let http_result = tokio::time::timeout(Duration::from_secs(5), http).await;
    match (ok, mav_alive) {
        (Ok(Some(true)), true) => {}
        other => return Err(format!("links did not come up: {other:?}")),
    }
    match mav_result {
        Ok(Ok(Ok(()))) => {}
        other => return Err(format!("MAVLink endpoint ended badly: {other:?}")),
    }
    match http_result {
        Ok(Ok(Ok(()))) => {}
        other => return Err(format!("HTTP API ended badly: {other:?}")),
    }
    Ok(())
}

/// The outcome for one configuration: standby, or the refusal text.
fn start_stack(cfg: &Config, rt: &tokio::runtime::Runtime) -> Result<(), String> {
    if let Err(e) = cfg.validate() {
        return Err(format!("refused: {e}"));
    }
    if let Err(e) = hexd::drive::budget::check_budget(cfg) {
        return Err(format!("refused: {e}"));
    }
    let t0 = Instant::now();
    let mut rig = LockstepRig::new(cfg).map_err(|e| format!("refused: {e}"))?;
    let started = rig.run_until(
        |r| r.snapshot().state != SystemState::Starting || t0.elapsed() > WALL_BOUND,
        STANDBY_SIM_S,
    );
    let s = rig.snapshot_arc();
    if !started || s.state != SystemState::Standby {
        return Err(format!(
            "did not reach standby ({:?} after {:.1} sim s, {:?} wall): {:?}",
            s.state,
            rig.time_s(),
            t0.elapsed(),
            s.faults
        ));
    }
    rt.block_on(links_start(cfg, s))
}

#[test]
fn every_numeric_key_at_both_ends_starts_the_stack_or_is_refused_by_name() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let mut problems = Vec::new();
    let mut started = 0;
    let mut refused = 0;
    let t0 = Instant::now();
    for k in NUMERIC_KEYS {
        for v in [k.min, k.max] {
            let mut cfg = Config::default();
            // The quasi-static plant: this walks 150+ configurations to standby, and the rigid-body
            // plant at `sim.plant_rate_hz` = 20 kHz takes seconds each. What is checked is that
            // every accepted value starts the stack, which does not depend on the plant.
            cfg.sim.plant = hexd::config::PlantKind::QuasiStatic;
            (k.set)(&mut cfg, v);
            assert_eq!((k.get)(&cfg), v, "{} holds {v}", k.path);
            let t = Instant::now();
            match start_stack(&cfg, &rt) {
                Ok(()) => started += 1,
                Err(e) if e.starts_with("refused: ") => {
                    refused += 1;
                    // A refusal at the accepted edge must come from a consistency rule that
                    // names the key or the key it conflicts with — never a silent failure.
                    if !e.contains('.') {
                        problems.push(format!("{} = {v}: unclear refusal {e}", k.path));
                    }
                    eprintln!("{} = {v}: {e}", k.path);
                }
                Err(e) => problems.push(format!("{} = {v}: {e}", k.path)),
            }
            if t.elapsed() > Duration::from_secs(5) {
                eprintln!("{} = {v} took {:?}", k.path, t.elapsed());
            }
        }
    }
    eprintln!(
        "{} keys: {started} configurations reached standby, {refused} refused, {:?}",
        NUMERIC_KEYS.len(),
        t0.elapsed()
    );
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// Just outside each range is refused, naming the key.
#[test]
fn every_numeric_key_just_outside_its_range_is_refused_by_name() {
    for k in NUMERIC_KEYS {
        for v in [
            k.min - (k.min.abs() * 0.5).max(1.0),
            k.max + (k.max.abs() * 0.5).max(1.0),
        ] {
            let mut cfg = Config::default();
            (k.set)(&mut cfg, v);
            if (k.get)(&cfg) != v {
                continue; // not representable in the key's integer type (e.g. -1 for a u8)
            }
            let e = cfg.validate().expect_err(k.path);
            assert!(
                e.issues().iter().any(|i| i.path == k.path),
                "{} = {v}: {e}",
                k.path
            );
        }
    }
}

/// The issue's three values: refused by check-config's validation, with the key.
#[test]
fn the_values_that_crashed_serve_are_refused() {
    for (text, key) in [
        (
            "[mavlink]\nstation_expiry_s = 1e300\n",
            "mavlink.station_expiry_s",
        ),
        (
            "[control]\ncommand_queue = 2305843009213693952\n",
            "control.command_queue",
        ),
        ("[sim]\ndrive_substeps = 4000000000\n", "sim.drive_substeps"),
    ] {
        let e = Config::from_toml_str(text).expect_err(key);
        assert!(e.issues().iter().any(|i| i.path == key), "{key}: {e}");
    }
}

/// `config/xrhex.toml` documents every range, on the key's own line.
#[test]
fn the_shipped_file_documents_every_range() {
    let text = include_str!("../config/xrhex.toml");
    for k in NUMERIC_KEYS {
        let name = k.path.rsplit('.').next().unwrap_or(k.path);
        let want = hexd::config::range_text(k);
        assert!(
            text.lines()
                .any(|l| l.starts_with(&format!("{name} = ")) && l.contains(&want)),
            "{}: no line `{name} = … {want}`",
            k.path
        );
    }
}

/// Accepted ⇒ serve runs: a configuration `check-config` accepts (validation and the CAN
/// budget, as `serve` checks them) arms, stands and walks in the lockstep simulator. Each case
/// moves up to three numeric keys to random values inside their ranges (the config fuzz target's
/// property on the inputs it reaches; `fuzz/fuzz_targets/config_toml.rs` checks the loader
/// itself). The keys that describe the robot and its motors (`robot.*`, `motor.*`, `legs.*`)
/// and the simulator's own plant (`sim.*`) are left out: in `serve --sim` they change the
/// simulated machine too, and whether a robot with, say, a 100× torque constant can stand on
/// its drives' gains is physics, not something a config check can know (seen: 6.2 N·m/A stands
/// into VELOCITY_LIMIT_VIOLATION). The seed is fixed, so a run is reproducible.
mod accepted_configs_run {
    use super::*;
    use hexd::behavior::BehaviorKind;
    use hexd::config::PlantKind;
    use hexd::control::api::Command;
    use proptest::prelude::*;

    /// The numeric keys an operator tunes (not the machine's description, not the plant's).
    fn operator_keys() -> Vec<&'static hexd::config::NumericKey> {
        NUMERIC_KEYS
            .iter()
            .filter(|k| {
                !["robot.", "motor.", "legs", "sim."]
                    .iter()
                    .any(|p| k.path.starts_with(p))
            })
            .collect()
    }

    fn arm_stand_walk(cfg: &Config) -> Result<(), String> {
        let mut rig = LockstepRig::new(cfg).map_err(|e| format!("rig: {e}"))?;
        if !rig.run_until(|r| r.snapshot().state == SystemState::Standby, 5.0) {
            return Err(format!("no standby: {:?}", rig.snapshot().faults));
        }
        rig.command(Command::Arm(true))
            .map_err(|e| format!("arm refused: {}", e.reason))?;
        rig.command(Command::SetBehavior(BehaviorKind::Stand))
            .map_err(|e| format!("stand refused: {}", e.reason))?;
        rig.run_for(cfg.stand.duration_s + 1.0);
        let s = rig.snapshot_arc();
        if s.state != SystemState::Active || s.behavior != BehaviorKind::Stand {
            return Err(format!(
                "not standing: {:?} {:?} {:?}",
                s.state, s.behavior, s.faults
            ));
        }
        rig.command(Command::SetBehavior(BehaviorKind::Walk))
            .map_err(|e| format!("walk refused: {}", e.reason))?;
        rig.command(Command::Walk {
            speed: 0.3,
            turn: 0.0,
        })
        .map_err(|e| format!("walk speed refused: {}", e.reason))?;
        rig.run_for(2.0);
        let s = rig.snapshot_arc();
        if s.state != SystemState::Active || s.behavior != BehaviorKind::Walk {
            return Err(format!(
                "not walking: {:?} {:?} {:?}",
                s.state, s.behavior, s.faults
            ));
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 24,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x0c0f_19a5),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]
        #[test]
        fn a_config_check_config_accepts_arms_stands_and_walks(
            picks in proptest::collection::vec((0..operator_keys().len(), 0.0f64..=1.0), 1..=3)
        ) {
            let keys = operator_keys();
            let mut cfg = Config::default();
            cfg.sim.plant = PlantKind::QuasiStatic;
            for (i, f) in &picks {
                let k = keys[*i];
                (k.set)(&mut cfg, k.min + f * (k.max - k.min));
            }
            let accepted = cfg.validate().is_ok() && hexd::drive::budget::check_budget(&cfg).is_ok();
            if accepted {
                let changed: Vec<String> = picks
                    .iter()
                    .map(|(i, _)| format!("{} = {}", keys[*i].path, (keys[*i].show)(&cfg)))
                    .collect();
                if let Err(e) = arm_stand_walk(&cfg) {
                    prop_assert!(false, "accepted ({}) but: {e}", changed.join(", "));
                }
            }
        }
    }
}
