//! hexd's drive layer (`ARCHITECTURE.md` §1): the hardware interface the controller drives, the
//! ODrive CANSimple codec, the CAN transports and the axis manager. Uses hexd-core only (config,
//! model); knows neither the simulator nor the control loop — the in-process bus is a transport,
//! the simulator sits on top of it like a robot would.

// Six legs are six parallel fixed-size arrays (angles, targets, torques, phases): indexing them
// by leg number reads like the paper's equations, which iterator zips of four arrays do not.
#![allow(clippy::needless_range_loop)]

pub mod drive;
