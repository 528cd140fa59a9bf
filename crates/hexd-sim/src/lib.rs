//! hexd's built-in simulator (`ARCHITECTURE.md` §5): plants, terrain, motor models, simulated
//! ODrive axes on an in-process CAN bus, the socketcand server. Uses hexd-core and hexd-drive
//! (the bus and the codec the simulated axes speak); never the control loop.

// Six legs are six parallel fixed-size arrays (angles, targets, torques, phases): indexing them
// by leg number reads like the paper's equations, which iterator zips of four arrays do not.
#![allow(clippy::needless_range_loop)]

pub mod sim;
