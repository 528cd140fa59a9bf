//! hexd: behavior server for a RHex-class hexapod (see DESIGN.md).

pub mod behavior;
pub mod config;
pub mod control;
pub mod drive;
pub mod model;
pub mod params;
pub mod sim;
pub mod telemetry;
