//! hexd command line: `serve`, `sim-drive`, `bench`, `check-config`, `config`.

use anyhow::Context;
use clap::{Parser, Subcommand};
use hexd::config::{Config, ValidConfig};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

/// Behavior server for a RHex-class hexapod: drives six hip motors over CAN (ODrive CANSimple),
/// runs sit / stand / reactive stand / walk / reactive walk, and speaks MAVLink and HTTP/JSON.
#[derive(Parser, Debug)]
#[command(name = "hexd", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the behavior server: control loop, MAVLink endpoint and HTTP API.
    ///
    /// The motor drives are reached through `can.interface` (socketcan, socketcand or the
    /// built-in simulator). Stops cleanly on SIGINT/SIGTERM: legs to a safe pose, axes idle.
    Serve {
        /// Configuration file (TOML) [default: config/xrhex.toml if it exists, else the copy of
        /// it built into the binary].
        #[arg(long, short)]
        config: Option<PathBuf>,
        /// Use the built-in simulator regardless of `can.interface`.
        #[arg(long)]
        sim: bool,
        /// Override `can.interface`: `sim`, `socketcan:can0` or `socketcand://HOST:PORT/can0`
        /// (e.g. a `hexd sim-drive` or a CAN gateway on the network).
        #[arg(long, value_name = "IFACE", conflicts_with = "sim")]
        can_interface: Option<String>,
        /// Override `http.listen` (IP:PORT).
        #[arg(long, value_name = "ADDR")]
        http_listen: Option<String>,
        /// Override `mavlink.listen` (IP:PORT, UDP).
        #[arg(long, value_name = "ADDR")]
        mavlink_listen: Option<String>,
        /// Record everything into this MCAP file from the start (open it in Foxglove); stopped
        /// and finished at shutdown or by `POST /api/v1/recording`. Never overwrites a file.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// With --sim: also send the simulator's IMU as a MAVLink stream (ATTITUDE_QUATERNION
        /// and ATTITUDE at `imu.stream_rate_hz`) to this UDP address, `udp:HOST:PORT`: what an
        /// IMU board sends, for `imu.source = "mavlink:udp:…"`.
        #[arg(long, value_name = "udp:HOST:PORT")]
        imu_stream: Option<String>,
        /// Override `imu.source` (`none`, `sim`, `mavlink:udp:HOST:PORT`,
        /// `mavlink:serial:PORT:BAUD`).
        #[arg(long, value_name = "SOURCE")]
        imu_source: Option<String>,
    },
    /// Serve the simulated drives and robot over the socketcand protocol (TCP).
    ///
    /// A second hexd (`can.interface = "socketcand://HOST:PORT/can0"`), python-can or any
    /// socketcand client can then reach the simulated robot as if it were a real CAN bus.
    SimDrive {
        /// Configuration file (TOML) [default: config/xrhex.toml if it exists, else the copy of
        /// it built into the binary].
        #[arg(long, short)]
        config: Option<PathBuf>,
        /// TCP address to listen on.
        #[arg(long, default_value = "127.0.0.1:29536")]
        listen: String,
        /// Terrain, overriding `sim.terrain` (flat, slope:P:R, rocks:SEED, step:H, rubble:SEED, boulders:SEED).
        #[arg(long)]
        terrain: Option<String>,
    },
    /// Lockstep simulated experiments reproducing the paper's tables, and timing benchmarks.
    ///
    /// Deterministic: the same config gives the same numbers. Prints markdown tables.
    Bench {
        /// Which experiment.
        #[arg(value_enum)]
        which: BenchKind,
        /// Configuration file (TOML) [default: config/xrhex.toml if it exists, else the copy of
        /// it built into the binary].
        #[arg(long, short)]
        config: Option<PathBuf>,
        /// Also write the numbers as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// `stand`, `pause`, `walk`, `turn`, `thermal`, `robust-walk`: run on this terrain
        /// instead of the default (repeat for several rows; `walk`, `turn`, `thermal` and
        /// `robust-walk` take one; on `rocks:S`/`rubble:S`/`boulders:S` walk trial k walks field
        /// S+k−1, and robust-walk plant i field S+i). Same syntax as `sim.terrain`: flat,
        /// slope:P:R, rocks:SEED, step:H, rubble:SEED, boulders:SEED.
        #[arg(long)]
        terrain: Vec<String>,
        /// `walk`: number of seeds per method (seeds 1..=N; default 10, as the paper's Table IV).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1000))]
        seeds: Option<u64>,
        /// `robust`: number of randomised plants (default 50).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10000))]
        plants: Option<u64>,
        /// `robust`: run only trial N (0-based, as numbered in the table; repeat for several):
        /// the same plant as in the full run of the same --seed.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(0..10000))]
        trial: Vec<u64>,
        /// `robust`: seed of the plant draws (default 1); the same seed draws the same plants.
        /// `campaign`: seed of the commands, faults and simulator (default 1).
        /// `thermal`: `sim.seed` (the simulator's noise and homing errors, the IMU's draws).
        #[arg(long)]
        seed: Option<u64>,
        /// `campaign`: simulated hours of operation (default 1).
        #[arg(long)]
        hours: Option<f64>,
        /// `campaign`: the simulator's plant, `quasi_static` (default: fast) or `dynamic`.
        #[arg(long, value_enum)]
        plant: Option<CampaignPlant>,
        /// `stand`, `pause`, `walk`: also write SVG plots into this folder, one per terrain
        /// (`walk`: seed 1): copper loss and leg angles over time, open loop vs. reactive.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
        /// `stand`, `pause`, `walk`, `turn`, `loop`: record every lockstep run as MCAP (the
        /// first run to FILE, run n to FILE-n.mcap; each file's metadata names its run). Never
        /// overwrites. `loop` measures once without and once with the recording.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// `thermal`: simulated minutes of walking per method (default 10; 0.05..=120).
        #[arg(long)]
        minutes: Option<f64>,
        /// Override `imu.source` for the run: `sim` (the plant's attitude with the configured
        /// noise: gravity's upside-down check, and the walks' tilt guard where `walk.tilt_guard`
        /// is on) or `none` (no IMU: neither; the shipped config has none).
        #[arg(long, value_name = "SOURCE")]
        imu_source: Option<String>,
        /// `thermal`, `walk`: the commanded walking speed, a fraction of full speed (default 1;
        /// 0.1..=1).
        #[arg(long)]
        speed: Option<f64>,
        /// `report`: do not write; run the benches and fail if `docs/results.md` differs.
        #[arg(long)]
        check: bool,
    },
    /// Print the OpenAPI 3.1 spec of the HTTP API (YAML), as committed in `api/openapi.yaml`.
    Openapi,
    /// Recordings (MCAP files).
    Record {
        #[command(subcommand)]
        action: RecordCmd,
    },
    /// Validate a configuration file: print the resolved config, or every error (exit 2).
    ///
    /// Unknown keys, wrong types, out-of-range values and inconsistencies (e.g. duplicate node
    /// ids) are all reported with their key path, such as `legs[3].node_id: duplicate of legs[1]`.
    CheckConfig {
        /// Configuration file (TOML).
        file: PathBuf,
    },
    /// Print what the config key declarations generate: the default configuration or the key
    /// table of docs/configuration.md.
    #[command(group(clap::ArgGroup::new("what").required(true)))]
    Config {
        /// Print the default configuration with every key's doc, unit and range: the committed
        /// `config/xrhex.toml`, byte for byte.
        #[arg(long, group = "what")]
        print_default: bool,
        /// Print the key table of docs/configuration.md (markdown, its markers included).
        #[arg(long, group = "what")]
        print_table: bool,
    },
}

#[derive(Subcommand, Debug)]
enum RecordCmd {
    /// Copy what a recording that did not finish (crash, SIGKILL, power cut, full disk) holds
    /// into a new, finished MCAP file that every MCAP reader opens. Never overwrites OUT.
    ///
    /// A recording closes and syncs a chunk every second, so at most about the last second is
    /// lost; a finished file is copied whole.
    Recover {
        /// The unfinished recording.
        input: PathBuf,
        /// The new file.
        output: PathBuf,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum BenchKind {
    /// The paper's planar grasp analysis: γ₁/γ₂ bounds and decomposition errors over U².
    Analysis,
    /// Table II: open-loop stand vs. reactive stand on six terrains.
    Stand,
    /// Table III: walk, then open-loop stand vs. pause-and-stand on three terrains.
    Pause,
    /// Table IV: normal vs. reactive walk over a 9.2 cm step, 10 seeds each.
    Walk,
    /// Control-loop cycle time (median, p99) at `control.rate_hz` and the CAN bus load.
    Loop,
    /// Lockstep simulator speed: simulated seconds per wall-clock second.
    Sim,
    /// The reactive stand with the default gains on randomised plants and terrains.
    Robust,
    /// The walk and the reactive walk with the default gains on randomised plants, over Table
    /// IV's step (the plants of `robust`; --plants, --trial, --seed as there; default 5 plants).
    RobustWalk,
    /// Turning: yaw rate and forward speed at turn ±1, speed 0 and 1.
    Turn,
    /// Fault campaign: simulated hours of random operator commands on both links and random
    /// faults, invariants checked every cycle; exits non-zero on a violation.
    Campaign,
    /// Minutes of full-speed walking (stiff walk, walk, reactive walk): the windings' heat.
    Thermal,
    /// Write `docs/results.md` and its figures from the quick deterministic benches (run from
    /// the checkout); with --check, fail if the committed page differs.
    Report,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum CampaignPlant {
    QuasiStatic,
    Dynamic,
}

/// The shipped config, compiled in: `serve`, `sim-drive` and `bench` without `--config` use it
/// when `config/xrhex.toml` is not in the working directory (e.g. after `cargo install`).
const BUILTIN_CONFIG: &str = include_str!("../config/xrhex.toml");
const DEFAULT_CONFIG_PATH: &str = "config/xrhex.toml";

fn load(path: &Path) -> Result<ValidConfig, ExitCode> {
    load_with(Some(path), |_| {})
}

/// Load `path` (or the default: `config/xrhex.toml`, else the built-in copy), apply
/// command-line overrides, and validate the result; every error is printed with its key path
/// (exit code 2).
fn load_with(
    path: Option<&Path>,
    overrides: impl FnOnce(&mut Config),
) -> Result<ValidConfig, ExitCode> {
    let default = Path::new(DEFAULT_CONFIG_PATH);
    let (path, builtin) = match path {
        Some(p) => (p, false),
        None => (default, !default.exists()),
    };
    let shown = if builtin {
        format!("built-in {DEFAULT_CONFIG_PATH}")
    } else {
        path.display().to_string()
    };
    let config_error = |e: hexd::config::ConfigError| {
        eprintln!("{shown}: configuration error");
        for issue in e.issues() {
            eprintln!("  {issue}");
        }
        ExitCode::from(2)
    };
    let mut cfg = if builtin {
        Config::parse_toml(BUILTIN_CONFIG)
    } else {
        Config::read(path)
    }
    .map_err(config_error)?;
    overrides(&mut cfg);
    // Validated once, with the overrides: the file's own problems and theirs alike.
    let cfg = ValidConfig::new(cfg).map_err(config_error)?;
    tracing::info!(config = %shown, "configuration loaded");
    Ok(cfg)
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Colour only on a terminal: journald, docker logs and files get plain text.
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Openapi => {
            print!("{}", hexd::http::openapi_yaml());
            ExitCode::SUCCESS
        }
        Cmd::Record {
            action: RecordCmd::Recover { input, output },
        } => match hexd::record::recover(&input, &output) {
            Ok(r) => {
                eprintln!(
                    "{}: {} messages, {} metadata record(s) copied into {}{}",
                    input.display(),
                    r.messages,
                    r.metadata,
                    output.display(),
                    match (&r.stopped_at, r.input_complete) {
                        (_, true) => " (the input was complete)".to_string(),
                        (Some(why), false) =>
                            format!(" (the input ends in an unfinished record: {why})"),
                        (None, false) => " (the input had no summary)".to_string(),
                    }
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("record recover: {e}");
                ExitCode::FAILURE
            }
        },
        Cmd::Config {
            print_default,
            print_table,
        } => {
            if print_default {
                print!("{}", hexd::config::default_toml());
            }
            if print_table {
                print!("{}", hexd::config::key_table_markdown());
            }
            ExitCode::SUCCESS
        }
        Cmd::CheckConfig { file } => match load(&file) {
            Ok(cfg) => {
                // The CAN budget of every bus, as `serve` checks it at start.
                match hexd::drive::budget::check_budget(&cfg) {
                    Ok(budgets) => {
                        let buses = cfg.buses();
                        for (b, spec) in budgets.iter().zip(&buses) {
                            eprintln!(
                                "CAN bus {} ({}, legs {:?}): worst-case load {:.1} % of {} bit/s{}",
                                b.bus,
                                spec.interface,
                                spec.legs,
                                b.load * 100.0,
                                b.bitrate,
                                if b.load > hexd::drive::budget::LOAD_WARN {
                                    format!(
                                        " (warning: above {:.0} %)",
                                        hexd::drive::budget::LOAD_WARN * 100.0
                                    )
                                } else {
                                    String::new()
                                }
                            );
                        }
                        // What `serve` checks beyond the config itself.
                        if let Err(why) = hexd::record::check_dir(&cfg.record.dir) {
                            eprintln!("{}: configuration error", file.display());
                            eprintln!("  record.dir: {why}");
                            return ExitCode::from(2);
                        }
                        print!("{}", cfg.to_toml());
                        ExitCode::SUCCESS
                    }
                    Err(e) => {
                        eprintln!("{}: configuration error", file.display());
                        eprintln!("  can: {e}");
                        ExitCode::from(2)
                    }
                }
            }
            Err(code) => code,
        },
        Cmd::Serve {
            config,
            sim,
            can_interface,
            http_listen,
            mavlink_listen,
            record,
            imu_stream,
            imu_source,
        } => {
            init_tracing();
            let cfg = match load_with(config.as_deref(), |cfg| {
                if sim {
                    cfg.can.interface = "sim".into();
                    // The simulator's IMU too, unless the config names a real source.
                    if cfg.imu.source == "none" {
                        cfg.imu.source = "sim".into();
                    }
                }
                if let Some(i) = can_interface {
                    cfg.can.interface = i;
                }
                if let Some(a) = http_listen {
                    cfg.http.listen = a;
                }
                if let Some(a) = mavlink_listen {
                    cfg.mavlink.listen = a;
                }
                if let Some(s) = imu_source {
                    cfg.imu.source = s;
                }
            }) {
                Ok(c) => c,
                Err(code) => return code,
            };
            let imu_stream = match imu_stream.map(|s| {
                s.strip_prefix("udp:")
                    .map(str::to_string)
                    .ok_or_else(|| format!("--imu-stream {s:?}: must be udp:HOST:PORT"))
            }) {
                None => None,
                Some(Ok(a)) => Some(a),
                Some(Err(e)) => {
                    eprintln!("hexd serve: {e}");
                    return ExitCode::from(2);
                }
            };
            report(serve(cfg, record, imu_stream))
        }
        Cmd::SimDrive {
            config,
            listen,
            terrain,
        } => {
            init_tracing();
            let cfg = match load_with(config.as_deref(), |cfg| {
                if let Some(t) = terrain {
                    cfg.sim.terrain = t;
                }
            }) {
                Ok(c) => c,
                Err(code) => return code,
            };
            report(sim_drive(cfg, listen))
        }
        Cmd::Bench {
            which,
            config,
            json,
            terrain,
            seeds,
            plants,
            trial,
            seed,
            hours,
            plant,
            plot,
            record,
            minutes,
            speed,
            check,
            imu_source,
        } => {
            // `thermal --seed S`: the simulator's seed (noise, homing errors, the IMU's draws).
            let thermal_seed = seed.filter(|_| matches!(which, BenchKind::Thermal));
            let seed = if thermal_seed.is_some() { None } else { seed };
            let cfg = match load_with(config.as_deref(), |cfg| {
                if let Some(s) = imu_source {
                    cfg.imu.source = s;
                }
                if let Some(s) = thermal_seed {
                    cfg.sim.seed = s;
                }
            }) {
                Ok(c) => c,
                Err(code) => return code,
            };
            if matches!(which, BenchKind::Report) {
                if !terrain.is_empty()
                    || seeds.is_some()
                    || plants.is_some()
                    || !trial.is_empty()
                    || seed.is_some()
                    || hours.is_some()
                    || plant.is_some()
                    || plot.is_some()
                    || record.is_some()
                    || minutes.is_some()
                    || speed.is_some()
                    || json.is_some()
                {
                    eprintln!("hexd bench: `report` takes --config and --check only");
                    return ExitCode::from(2);
                }
                return report(bench_report(&cfg, config.as_deref(), check));
            }
            if check {
                eprintln!("hexd bench: --check applies to `bench report` only");
                return ExitCode::from(2);
            }
            if matches!(which, BenchKind::Campaign) {
                if !terrain.is_empty()
                    || seeds.is_some()
                    || plants.is_some()
                    || !trial.is_empty()
                    || plot.is_some()
                {
                    eprintln!(
                        "hexd bench: `campaign` takes --hours, --seed, --plant and --json only"
                    );
                    return ExitCode::from(2);
                }
                return report(campaign(&cfg, hours, seed, plant, json));
            }
            if hours.is_some() || plant.is_some() {
                eprintln!("hexd bench: --hours and --plant apply to `bench campaign` only");
                return ExitCode::from(2);
            }
            let choice = match BenchChoice::new(
                which, terrain, seeds, plants, trial, seed, plot, record, minutes, speed,
            ) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("hexd bench: {e}");
                    return ExitCode::from(2);
                }
            };
            report(bench(which, &cfg, &choice, json))
        }
    }
}

fn report(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hexd: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
    tracing::info!("shutdown requested");
}

fn serve(
    cfg: ValidConfig,
    record: Option<PathBuf>,
    imu_stream: Option<String>,
) -> anyhow::Result<()> {
    // As `check-config` checks it: a folder recordings cannot be written to fails now, not when
    // an operator starts one.
    hexd::record::check_dir(&cfg.record.dir).map_err(|why| anyhow::anyhow!("record.dir: {why}"))?;
    // Bind both sockets before starting the loop so a taken port fails fast with the address.
    let rt = runtime()?;
    let (http_listener, mav_socket) = rt.block_on(async {
        let http = tokio::net::TcpListener::bind(&cfg.http.listen)
            .await
            .with_context(|| format!("http.listen: cannot listen on {}", cfg.http.listen))?;
        let mav = hexd::mavlink::bind(&cfg.mavlink)
            .await
            .with_context(|| format!("mavlink.listen: cannot bind {}", cfg.mavlink.listen))?;
        anyhow::Ok((http, mav))
    })?;
    let http_addr = http_listener.local_addr()?;
    let mav_addr = mav_socket.local_addr()?;
    let mut app = hexd::app::App::start_recording(cfg.clone(), false, record.as_deref())
        .context("cannot start hexd")?;
    if let Some(to) = &imu_stream {
        app.start_imu_stream(to).context("--imu-stream")?;
    }
    if let Some(path) = &record {
        tracing::info!(
            "recording to {} (MCAP; open it in Foxglove)",
            path.display()
        );
    }
    tracing::info!(http = %http_addr, mavlink = %mav_addr, "hexd serving");

    // Each link is restarted when it fails (panic or error); only a signal ends them. The
    // sockets stay bound across restarts: every run gets a duplicate of the same socket.
    let http_std = http_listener.into_std()?;
    let mav_std = mav_socket.into_std()?;
    rt.block_on(async {
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
            let _ = rx.wait_for(|s| *s).await;
        };
        let backoff = hexd::link_supervisor::Backoff::default();
        let http = {
            let (cfg, link, sim, rx) = (cfg.clone(), app.link(), app.sim_handle(), stop_rx.clone());
            let recorder = app.recorder();
            tokio::spawn(hexd::link_supervisor::supervise(
                "HTTP API",
                backoff,
                stop_rx.clone(),
                move || {
                    let listener = http_std
                        .try_clone()
                        .and_then(tokio::net::TcpListener::from_std);
                    let run = (cfg.clone(), link.clone(), sim.clone(), stopped(rx.clone()));
                    let recorder = Arc::clone(&recorder);
                    async move {
                        let (cfg, link, sim, stop) = run;
                        let listener = listener.context("http.listen: cannot reuse the socket")?;
                        hexd::http::serve_with(
                            cfg.into_inner(),
                            listener,
                            link,
                            hexd::http::sim::router(sim)
                                .merge(hexd::http::recording::router(Some(recorder))),
                            stop,
                        )
                        .await?;
                        anyhow::Ok(())
                    }
                },
            ))
        };
        let mav = {
            let (cfg, link, rx) = (cfg.clone(), app.link(), stop_rx.clone());
            tokio::spawn(hexd::link_supervisor::supervise(
                "MAVLink endpoint",
                backoff,
                stop_rx.clone(),
                move || {
                    let socket = mav_std
                        .try_clone()
                        .and_then(tokio::net::UdpSocket::from_std);
                    let run = (cfg.clone(), link.clone(), stopped(rx.clone()));
                    async move {
                        let (cfg, link, stop) = run;
                        let socket = socket.context("mavlink.listen: cannot reuse the socket")?;
                        hexd::mavlink::run(cfg.into_inner(), socket, link, stop).await?;
                        anyhow::Ok(())
                    }
                },
            ))
        };
        shutdown_signal().await;
        let _ = stop_tx.send(true);
        // Each handle is awaited exactly once, bounded; a link that does not finish in time
        // is aborted (the control thread's shutdown below does not depend on it).
        let bound = std::time::Duration::from_secs(3);
        let deadline = tokio::time::Instant::now() + bound;
        for (what, handle) in [("HTTP API", http), ("MAVLink endpoint", mav)] {
            let abort = handle.abort_handle();
            match tokio::time::timeout_at(deadline, handle).await {
                Ok(Ok(exits)) if !exits.is_empty() => {
                    tracing::warn!("{what} was restarted {} time(s)", exits.len())
                }
                Ok(Ok(_)) => {}
                Ok(Err(e)) => tracing::error!("{what} supervisor ended abnormally: {e}"),
                Err(_) => {
                    tracing::warn!("{what} did not stop within {bound:?}; aborted");
                    abort.abort();
                }
            }
        }
    });
    // Sit down, idle the axes and join the control thread (blocking, outside the runtime),
    // bounded: a stalled loop is left behind after its grace, the axes are idled without it
    // and the exit status says so.
    let result = app
        .shutdown_checked()
        .map_err(|e| anyhow::Error::from(e).context("unclean shutdown"));
    rt.shutdown_timeout(std::time::Duration::from_secs(1));
    result
}

fn sim_drive(cfg: ValidConfig, listen: String) -> anyhow::Result<()> {
    let rt = runtime()?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(&listen)
            .await
            .map_err(|e| anyhow::anyhow!("cannot listen on {listen}: {e}"))?;
        hexd::sim::socketcand_server::serve(cfg, listener, shutdown_signal()).await?;
        Ok(())
    })
}

/// The experiment's terrains and seeds, checked before anything runs.
struct BenchChoice {
    terrains: Vec<String>,
    seeds: u64,
    plants: usize,
    /// `robust --trial`: only these trials (empty: 0..plants).
    trials: Vec<usize>,
    plant_seed: u64,
    plot: Option<PathBuf>,
    record: Option<PathBuf>,
    minutes: f64,
    speed: f64,
}

impl BenchChoice {
    // One argument per CLI option it checks: a struct of the same options would only move them.
    #[allow(clippy::too_many_arguments)]
    fn new(
        which: BenchKind,
        terrains: Vec<String>,
        seeds: Option<u64>,
        plants: Option<u64>,
        trials: Vec<u64>,
        plant_seed: Option<u64>,
        plot: Option<PathBuf>,
        record: Option<PathBuf>,
        minutes: Option<f64>,
        speed: Option<f64>,
    ) -> Result<Self, String> {
        if record.is_some()
            && !matches!(
                which,
                BenchKind::Stand
                    | BenchKind::Pause
                    | BenchKind::Walk
                    | BenchKind::Turn
                    | BenchKind::Loop
            )
        {
            return Err(
                "--record applies to `bench stand`, `pause`, `walk`, `turn` and `loop` only".into(),
            );
        }
        if (plants.is_some() || plant_seed.is_some() || !trials.is_empty())
            && !matches!(which, BenchKind::Robust | BenchKind::RobustWalk)
        {
            return Err(
                "--plants, --trial and --seed apply to `bench robust` (and --seed to `campaign`) only"
                    .into(),
            );
        }
        if plants.is_some() && !trials.is_empty() {
            return Err("--trial picks its trials: give it or --plants, not both".into());
        }
        if plot.is_some() && !matches!(which, BenchKind::Stand | BenchKind::Pause | BenchKind::Walk)
        {
            return Err("--plot applies to `bench stand`, `pause` and `walk` only".into());
        }
        let takes_terrain = matches!(
            which,
            BenchKind::Stand
                | BenchKind::Pause
                | BenchKind::Walk
                | BenchKind::Turn
                | BenchKind::Thermal
                | BenchKind::RobustWalk
        );
        if !terrains.is_empty() && !takes_terrain {
            return Err(
                "--terrain applies to `bench stand`, `pause`, `walk`, `turn`, `thermal` and `robust-walk` only"
                    .into(),
            );
        }
        if matches!(
            which,
            BenchKind::Walk | BenchKind::Turn | BenchKind::Thermal | BenchKind::RobustWalk
        ) && terrains.len() > 1
        {
            return Err(
                "`bench walk`, `turn`, `thermal` and `robust-walk` take one --terrain".into(),
            );
        }
        if minutes.is_some() && !matches!(which, BenchKind::Thermal) {
            return Err("--minutes applies to `bench thermal` only".into());
        }
        if let Some(m) = minutes
            && !(0.05..=120.0).contains(&m)
        {
            return Err(format!("--minutes {m}: must be in 0.05..=120"));
        }
        if speed.is_some() && !matches!(which, BenchKind::Thermal | BenchKind::Walk) {
            return Err("--speed applies to `bench thermal` and `walk` only".into());
        }
        if let Some(v) = speed
            && !(0.1..=1.0).contains(&v)
        {
            return Err(format!("--speed {v}: must be in 0.1..=1"));
        }
        if seeds.is_some() && !matches!(which, BenchKind::Walk) {
            return Err("--seeds applies to `bench walk` only".into());
        }
        for t in &terrains {
            hexd::config::TerrainSpec::parse(t).map_err(|e| format!("--terrain {t:?}: {e}"))?;
        }
        Ok(BenchChoice {
            terrains,
            seeds: seeds.unwrap_or(hexd::bench::paper::WALK_SEEDS),
            plants: plants.map(|p| p as usize).unwrap_or(match which {
                BenchKind::RobustWalk => hexd::bench::robust::DEFAULT_WALK_PLANTS,
                _ => hexd::bench::robust::DEFAULT_PLANTS,
            }),
            trials: {
                let mut t: Vec<usize> = trials.into_iter().map(|t| t as usize).collect();
                t.sort_unstable();
                t.dedup();
                t
            },
            plant_seed: plant_seed.unwrap_or(1),
            plot,
            record,
            minutes: minutes.unwrap_or(hexd::bench::thermal::DEFAULT_MINUTES),
            speed: speed.unwrap_or(1.0),
        })
    }

    /// The chosen terrains, or the paper's when none were given.
    fn terrains_or(&self, paper: &[&str]) -> Vec<String> {
        if self.terrains.is_empty() {
            paper.iter().map(|t| t.to_string()).collect()
        } else {
            self.terrains.clone()
        }
    }
}

/// `hexd bench campaign`: the table (and JSON); a violated invariant is a non-zero exit naming
/// the cycle, the fault and the state.
fn campaign(
    cfg: &Config,
    hours: Option<f64>,
    seed: Option<u64>,
    plant: Option<CampaignPlant>,
    json: Option<PathBuf>,
) -> anyhow::Result<()> {
    let mut cfg = cfg.clone();
    cfg.sim.plant = match plant.unwrap_or(CampaignPlant::QuasiStatic) {
        CampaignPlant::QuasiStatic => hexd::config::PlantKind::QuasiStatic,
        CampaignPlant::Dynamic => hexd::config::PlantKind::Dynamic,
    };
    let r = hexd::bench::campaign::run(&cfg, hours.unwrap_or(1.0), seed.unwrap_or(1))?;
    println!("{}", r.markdown());
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&r)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    match &r.violation {
        Some(v) => Err(anyhow::anyhow!("campaign failed: {v}")),
        None => Ok(()),
    }
}

/// `hexd bench report [--check]`: `docs/results.md` and `docs/img/` of the current directory.
fn bench_report(cfg: &Config, config: Option<&Path>, check: bool) -> anyhow::Result<()> {
    use hexd::bench::report;
    let docs = Path::new("docs");
    anyhow::ensure!(
        docs.is_dir(),
        "no docs/ here: run `hexd bench report` from the root of the checkout"
    );
    let default = Path::new(DEFAULT_CONFIG_PATH);
    let text = match config {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?
        }
        None if default.exists() => std::fs::read_to_string(default)
            .with_context(|| format!("cannot read {}", default.display()))?,
        None => BUILTIN_CONFIG.to_string(),
    };
    // The commit the numbers are of; a tree with changes says so.
    let commit = std::process::Command::new("git")
        .args(["describe", "--always", "--dirty"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map_or_else(|| "unknown".to_string(), |s| s.trim().to_string());
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let started = std::time::Instant::now();
    let r = report::generate(cfg, &text, &commit, workers)?;
    let page = docs.join("results.md");
    if check {
        let committed = std::fs::read_to_string(&page)
            .with_context(|| format!("cannot read {}", page.display()))?;
        if let Some((line, was, now)) = report::first_difference(&r.markdown, &committed) {
            anyhow::bail!(
                "{} is stale from line {line}:\n  committed: {was}\n  now:       {now}\nrun `cargo run --release -- bench report` and commit the result",
                page.display()
            );
        }
        eprintln!(
            "{} matches the benches ({:.0} s)",
            page.display(),
            started.elapsed().as_secs_f64()
        );
        return Ok(());
    }
    std::fs::write(&page, &r.markdown)
        .with_context(|| format!("cannot write {}", page.display()))?;
    for path in hexd::bench::plot::write_all(&docs.join("img"), &r.figures)? {
        eprintln!("wrote {}", path.display());
    }
    eprintln!(
        "wrote {} ({:.0} s)",
        page.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn bench(
    which: BenchKind,
    cfg: &Config,
    choice: &BenchChoice,
    json: Option<PathBuf>,
) -> anyhow::Result<()> {
    use hexd::bench::{loop_bench, paper};
    // The same numbers twice: markdown for people, JSON for scripts.
    fn both<T: serde::Serialize>(t: &T, md: String) -> anyhow::Result<(String, serde_json::Value)> {
        Ok((md, serde_json::to_value(t)?))
    }
    let plot = choice.plot.is_some();
    if !matches!(which, BenchKind::Loop) {
        hexd::bench::record_runs(choice.record.clone());
    }
    let mut figures = Vec::new();
    let (markdown, value) = match which {
        BenchKind::Analysis => {
            let r = hexd::model::grasp::analysis_report(cfg, 121)?;
            let st = hexd::model::stability::stability_report(cfg);
            let ws = hexd::model::stability::walk_stability_report(cfg);
            let md = format!(
                "{}\n{}\n{}",
                r.to_markdown(),
                st.to_markdown(),
                ws.to_markdown()
            );
            both(
                &serde_json::json!({ "grasp": r, "stability": st, "walk_stability": ws }),
                md,
            )?
        }
        BenchKind::Stand => {
            let (t, c) =
                paper::bench_stand_traced(cfg, &choice.terrains_or(&paper::STAND_TERRAINS), plot)?;
            figures = c;
            both(&t, t.markdown())?
        }
        BenchKind::Pause => {
            let (t, c) =
                paper::bench_pause_traced(cfg, &choice.terrains_or(&paper::PAUSE_TERRAINS), plot)?;
            figures = c;
            both(&t, t.markdown())?
        }
        BenchKind::Walk => {
            let terrains = choice.terrains_or(&[paper::WALK_TERRAIN]);
            let (t, c) =
                paper::bench_walk_traced(cfg, &terrains[0], choice.seeds, choice.speed, plot)?;
            figures.extend(c);
            both(&t, t.markdown())?
        }
        BenchKind::Loop => {
            let r = loop_bench::run(cfg, choice.record.as_deref())?;
            both(&r, r.to_markdown())?
        }
        BenchKind::Sim => hexd::bench::sim_speed::run(cfg),
        BenchKind::Campaign => anyhow::bail!("`bench campaign` runs through `campaign`"),
        BenchKind::Report => anyhow::bail!("`bench report` runs through `bench_report`"),
        BenchKind::Thermal => {
            let terrains = choice.terrains_or(&["rocks:1"]);
            let t = hexd::bench::thermal::bench_thermal(
                cfg,
                &terrains[0],
                choice.minutes,
                choice.speed,
            )?;
            both(&t, t.markdown())?
        }
        BenchKind::Turn => {
            let terrains = choice.terrains_or(&["flat"]);
            let t = paper::bench_turn_on(cfg, &terrains[0])?;
            both(&t, t.markdown())?
        }
        BenchKind::Robust | BenchKind::RobustWalk => {
            use std::io::IsTerminal;
            let tty = std::io::stderr().is_terminal();
            let started = std::time::Instant::now();
            let progress = |done: usize, total: usize| {
                let width = 30;
                let filled = done * width / total.max(1);
                let bar = format!(
                    "[{}{}] {done}/{total} plants, {:.0} s",
                    "#".repeat(filled),
                    " ".repeat(width - filled),
                    started.elapsed().as_secs_f64()
                );
                if tty {
                    eprint!("\r{bar}");
                    if done == total {
                        eprintln!();
                    }
                } else {
                    eprintln!("{bar}");
                }
            };
            let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
            let all: Vec<usize> = (0..choice.plants).collect();
            let only = if choice.trials.is_empty() {
                &all
            } else {
                &choice.trials
            };
            if matches!(which, BenchKind::RobustWalk) {
                let t = hexd::bench::robust::walk_trials(
                    cfg,
                    choice.terrains.first().map(String::as_str),
                    only,
                    choice.plant_seed,
                    workers,
                    &progress,
                )?;
                both(&t, t.markdown())?
            } else {
                let t = hexd::bench::robust::run_trials(
                    cfg,
                    only,
                    choice.plant_seed,
                    workers,
                    &progress,
                )?;
                both(&t, t.markdown())?
            }
        }
    };
    println!("{markdown}");
    for path in hexd::bench::recorded_files() {
        eprintln!("recorded {}", path.display());
    }
    if let Some(dir) = &choice.plot {
        for path in hexd::bench::plot::write_all(dir, &figures)? {
            eprintln!("wrote {}", path.display());
        }
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&value)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
