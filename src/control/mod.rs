//! The control loop and its pure parts (supervisor, safety stage).

pub mod api;
