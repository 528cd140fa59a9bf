//! The built-in simulator: a dynamic (rapier3d multibody) or quasi-static plant on terrain, motor/thermal models, simulated ODrive
//! axes on an in-process CAN bus, and the socketcand server of `hexd sim-drive`.

pub(crate) mod axis;
pub(crate) mod boulders;
pub mod dynamic;
pub mod faults;
pub mod imu;
pub mod legs;
pub mod motor;
pub mod plant;
pub mod realtime;
pub mod robot;
pub mod socketcand_server;
pub mod terrain;
