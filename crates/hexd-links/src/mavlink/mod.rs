//! MAVLink operator link (ARCHITECTURE.md §4, `api/mavlink.md`).
//!
//! `mapping`, `ftp`, `params`, `queue`, `signing`, `stations` and `telemetry` are pure (messages ↔
//! `Command`/`Snapshot`, request lanes, signature checks, station table, stream schedule); `endpoint` owns the UDP socket and runs them.
//!
//! Inside this crate the external `mavlink` crate is `::mavlink` (this module shadows the name).

pub(crate) mod endpoint;
pub mod ftp;
pub mod imu;
pub mod mapping;
pub mod params;
pub mod queue;
pub mod signing;
pub mod stations;
pub mod telemetry;

pub use endpoint::{EndpointStats, REPLY_CREDIT_MAX, REPLY_CREDIT_PER_DATAGRAM, run};

/// Errors of the MAVLink link.
#[derive(Debug, thiserror::Error)]
pub enum MavlinkError {
    #[error("{field}: {reason}")]
    Config { field: String, reason: String },
    #[error("mavlink socket: {0}")]
    Io(#[from] std::io::Error),
}

/// Bind the UDP socket of `mavlink.listen`.
pub async fn bind(
    cfg: &hexd_core::config::MavlinkConfig,
) -> Result<tokio::net::UdpSocket, MavlinkError> {
    let addr: std::net::SocketAddr =
        cfg.listen
            .parse()
            .map_err(|e: std::net::AddrParseError| MavlinkError::Config {
                field: "mavlink.listen".into(),
                reason: e.to_string(),
            })?;
    Ok(tokio::net::UdpSocket::bind(addr).await?)
}
