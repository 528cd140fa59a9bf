//! The built-in simulator: quasi-static plant on terrain, motor/thermal models, simulated ODrive
//! axes on an in-process CAN bus, and the socketcand server of `hexd sim-drive`.

pub mod bus;
pub mod plant;
pub mod terrain;
pub mod motor;
pub mod axis;
pub mod faults;
pub mod robot;
pub mod realtime;
pub mod socketcand_server;
