//! hexd: behavior server for a RHex-class hexapod (see `ARCHITECTURE.md` in the repository).
//!
//! This package is the `hexd` binary (`main.rs`, the CLI) and `app` (wiring, lifecycle). The
//! layers below are the workspace's crates (`crates/`); Cargo enforces that each uses only the
//! crates it lists, so imports flow downward only:
//!
//! | rank | crate: modules | uses |
//! |---|---|---|
//! | 6 | `hexd` (this package): `app`, `main.rs` · `hexd-bench`: `bench` | everything below |
//! | 5 | `hexd-rig`: `rig` (a simulated robot wired to a controller in lockstep) | control, sim, record, drive, core |
//! | 4 | `hexd-links`: `http`, `mavlink`, `link_supervisor` | control, record, drive, core; only `http/sim.rs` reaches sim |
//! | 3 | `hexd-control`: `control` (loop, runner, clock, channels) · `hexd-sim`: `sim` | drive, core (control also record) — never each other |
//! | 2 | `hexd-drive`: `drive` · `hexd-record`: `record` | core — never each other |
//! | 0–3 | `hexd-core`: `config`, `model`, `params`, `behavior`, `telemetry`, `control::{supervisor, safety, api}` (pure) | nothing of hexd |
//!
//! Every layer module is re-exported here under its old name, so `hexd::config::Config`,
//! `hexd::control::api::Command`, `hexd::drive::codec` … are the same paths as before the split.

pub mod app;

pub use hexd_bench::bench;
pub use hexd_control::control;
pub use hexd_core::{behavior, config, model, params, telemetry};
pub use hexd_drive::drive;
pub use hexd_links::{http, link_supervisor, mavlink};
pub use hexd_record::record;
pub use hexd_rig::rig;
pub use hexd_sim::sim;
