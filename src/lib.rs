//! hexd: behavior server for a RHex-class hexapod (see DESIGN.md).

pub mod app;
pub mod behavior;
pub mod bench;
pub mod config;
pub mod control;
pub mod drive;
pub mod http;
pub mod mavlink;
pub mod model;
pub mod params;
pub mod sim;
pub mod telemetry;
