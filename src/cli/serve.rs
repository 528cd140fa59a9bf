//! `hexd serve` and `hexd sim-drive`: the command-line overrides, the runtime, the links under
//! their supervisors, and the clean stop on SIGINT/SIGTERM.

use anyhow::Context;
use hexd::config::ValidConfig;
use hexd::link_supervisor::LinkExit;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use super::args::ServeArgs;
use super::config::load_with;
use super::report;

/// `hexd serve`: the config with the command line's overrides, then [`serve`].
pub(crate) fn serve_command(args: ServeArgs) -> ExitCode {
    let ServeArgs {
        config,
        sim,
        can_interface,
        http_listen,
        mavlink_listen,
        record,
        imu_stream,
        imu_source,
    } = args;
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

/// `hexd sim-drive`: the config with the `--terrain` override, then [`sim_drive`].
pub(crate) fn sim_drive_command(
    config: Option<PathBuf>,
    listen: String,
    terrain: Option<String>,
) -> ExitCode {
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
        join_links([("HTTP API", http), ("MAVLink endpoint", mav)]).await;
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

/// Await each link's supervisor exactly once, bounded; a link that does not finish in time is
/// aborted (the control thread's shutdown after it does not depend on it).
async fn join_links(links: [(&str, tokio::task::JoinHandle<Vec<LinkExit>>); 2]) {
    let bound = std::time::Duration::from_secs(3);
    let deadline = tokio::time::Instant::now() + bound;
    for (what, handle) in links {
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
