//! The control loop and its pure parts (supervisor, safety stage).

pub mod api;
pub mod clock;
pub mod controller;
pub mod imu;
pub(crate) mod recording;
pub mod runner;

// The pure parts live in hexd-core (no tokio there); here under their old paths.
pub use hexd_core::control::{current_guard, safety, supervisor};
