//! The control loop and its pure parts (supervisor, safety stage).

pub mod api;
pub mod clock;
pub mod controller;
pub mod current_guard;
pub mod recording;
pub mod runner;
pub mod safety;
pub mod supervisor;
