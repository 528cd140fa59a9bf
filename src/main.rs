//! hexd command line: `serve`, `sim-drive`, `bench`, `check-config`.

use anyhow::Context;
use clap::{Parser, Subcommand};
use hexd::config::Config;
use std::path::PathBuf;
use std::process::ExitCode;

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
        /// Configuration file (TOML).
        #[arg(long, short, default_value = "config/xrhex.toml")]
        config: PathBuf,
        /// Use the built-in simulator regardless of `can.interface`.
        #[arg(long)]
        sim: bool,
        /// Override `http.listen` (IP:PORT).
        #[arg(long, value_name = "ADDR")]
        http_listen: Option<String>,
        /// Override `mavlink.listen` (IP:PORT, UDP).
        #[arg(long, value_name = "ADDR")]
        mavlink_listen: Option<String>,
    },
    /// Serve the simulated drives and robot over the socketcand protocol (TCP).
    ///
    /// A second hexd (`can.interface = "socketcand://HOST:PORT/can0"`), python-can or any
    /// socketcand client can then reach the simulated robot as if it were a real CAN bus.
    SimDrive {
        /// Configuration file (TOML).
        #[arg(long, short, default_value = "config/xrhex.toml")]
        config: PathBuf,
        /// TCP address to listen on.
        #[arg(long, default_value = "127.0.0.1:29536")]
        listen: String,
        /// Terrain, overriding `sim.terrain` (flat, slope:P:R, rocks:SEED, step:H, rubble:SEED).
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
        /// Configuration file (TOML).
        #[arg(long, short, default_value = "config/xrhex.toml")]
        config: PathBuf,
        /// Also write the numbers as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Validate a configuration file: print the resolved config, or every error (exit 2).
    ///
    /// Unknown keys, wrong types, out-of-range values and inconsistencies (e.g. duplicate node
    /// ids) are all reported with their key path, such as `legs[3].node_id: duplicate of legs[1]`.
    CheckConfig {
        /// Configuration file (TOML).
        file: PathBuf,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum BenchKind {
    /// The paper's planar grasp analysis: γ₁/γ₂ bounds and decomposition errors over U².
    Analysis,
}

fn load(path: &PathBuf) -> Result<Config, ExitCode> {
    Config::load(path).map_err(|e| {
        eprintln!("{}: configuration error", path.display());
        for issue in e.issues() {
            eprintln!("  {issue}");
        }
        ExitCode::from(2)
    })
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt().with_env_filter(filter).init();
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::CheckConfig { file } => match load(&file) {
            Ok(cfg) => {
                print!("{}", cfg.to_toml());
                ExitCode::SUCCESS
            }
            Err(code) => code,
        },
        Cmd::Serve {
            config,
            sim,
            http_listen,
            mavlink_listen,
        } => {
            init_tracing();
            let mut cfg = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            if sim {
                cfg.can.interface = "sim".into();
            }
            if let Some(a) = http_listen {
                cfg.http.listen = a;
            }
            if let Some(a) = mavlink_listen {
                cfg.mavlink.listen = a;
            }
            if let Err(e) = cfg.validate() {
                eprintln!("{}: configuration error", config.display());
                for issue in e.issues() {
                    eprintln!("  {issue}");
                }
                return ExitCode::from(2);
            }
            report(serve(cfg))
        }
        Cmd::SimDrive {
            config,
            listen,
            terrain,
        } => {
            init_tracing();
            let mut cfg = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            if let Some(t) = terrain {
                cfg.sim.terrain = t;
                if let Err(e) = cfg.validate() {
                    for issue in e.issues() {
                        eprintln!("  {issue}");
                    }
                    return ExitCode::from(2);
                }
            }
            report(sim_drive(cfg, listen))
        }
        Cmd::Bench {
            which,
            config,
            json,
        } => {
            let cfg = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            report(bench(which, &cfg, json))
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

fn serve(cfg: Config) -> anyhow::Result<()> {
    let rt = runtime()?;
    rt.block_on(async move {
        tracing::info!(
            interface = %cfg.can.interface,
            http = %cfg.http.listen,
            mavlink = %cfg.mavlink.listen,
            rate_hz = cfg.control.rate_hz,
            "hexd would start the control loop, HTTP API and MAVLink endpoint (not wired yet)"
        );
        shutdown_signal().await;
        Ok(())
    })
}

fn sim_drive(cfg: Config, listen: String) -> anyhow::Result<()> {
    let rt = runtime()?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(&listen)
            .await
            .map_err(|e| anyhow::anyhow!("cannot listen on {listen}: {e}"))?;
        hexd::sim::socketcand_server::serve(cfg, listener, shutdown_signal()).await?;
        Ok(())
    })
}

fn bench(which: BenchKind, cfg: &Config, json: Option<PathBuf>) -> anyhow::Result<()> {
    let (markdown, value) = match which {
        BenchKind::Analysis => {
            let r = hexd::model::grasp::analysis_report(cfg, 121)?;
            (r.to_markdown(), serde_json::to_value(&r)?)
        }
    };
    println!("{markdown}");
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&value)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
