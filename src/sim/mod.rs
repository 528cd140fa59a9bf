//! The built-in simulator: quasi-static plant on terrain, motor/thermal models, simulated ODrive
//! axes on an in-process CAN bus, and the socketcand server of `hexd sim-drive`.

pub mod bus;
pub mod motor;
pub mod axis;
