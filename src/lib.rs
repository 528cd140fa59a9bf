//! hexd: behavior server for a RHex-class hexapod (see `ARCHITECTURE.md` in the repository).
//!
//! # Layers (imports flow downward only)
//!
//! | rank | modules | may use |
//! |---|---|---|
//! | 6 | `app`, `bench` | everything below (`main.rs`, the CLI, sits on top) |
//! | 5 | `rig` (a simulated robot wired to a controller in lockstep) | control, sim, drive, … |
//! | 4 | `http`, `mavlink`, `link_supervisor` (operator links) | control and below; only `http/sim.rs` (the simulator's own router) reaches `sim` |
//! | 3 | `control` (loop, supervisor, safety) · `sim` (plants, simulated drives) | behavior, telemetry, drive, params, model, config — never each other |
//! | 2 | `behavior` · `telemetry` · `record` (MCAP recordings: writer thread, schemas) · `drive` (hardware interface, CANSimple, transports) | model, params, config — never each other |
//! | 1 | `model` · `params` | config |
//! | 0 | `config` | nothing |
//!
//! `cargo test --test layering` checks it: it reads every file under `src/` and fails on a
//! `crate::` path that runs upward or sideways (test modules at the end of a file are exempt).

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
pub mod record;
pub mod rig;
pub mod sim;
pub mod telemetry;
