//! hexd: behavior server for a RHex-class hexapod (see DESIGN.md).

// Six legs are six parallel fixed-size arrays (angles, targets, torques, phases): indexing them
// by leg number reads like the paper's equations, which iterator zips of four arrays do not.
#![allow(clippy::needless_range_loop)]

pub mod app;
pub mod behavior;
pub mod bench;
pub mod config;
pub mod control;
pub mod drive;
pub mod http;
pub mod link_supervisor;
pub mod mavlink;
pub mod model;
pub mod params;
pub mod rig;
pub mod sim;
pub mod telemetry;
