//! hexd's pure layers (`ARCHITECTURE.md` §1 in the repository): everything the control loop
//! computes without I/O. No tokio, axum, hyper, rapier3d, mavlink, socketcan, mcap or plotters in
//! its dependency tree (`cargo tree -p hexd-core -e normal`).
//!
//! Inside the crate, imports flow downward only:
//!
//! | rank | modules | may use |
//! |---|---|---|
//! | 3 | `control` (the supervisor, the safety stage, and the types that cross between the loop and the links) | everything below |
//! | 2 | `behavior` · `telemetry` | model, params, config — never each other |
//! | 1 | `model` · `params` | config |
//! | 0 | `config` | nothing |

// Six legs are six parallel fixed-size arrays (angles, targets, torques, phases): indexing them
// by leg number reads like the paper's equations, which iterator zips of four arrays do not.
#![allow(clippy::needless_range_loop)]

pub mod behavior;
pub mod config;
pub mod control;
pub mod model;
pub mod params;
pub mod telemetry;
