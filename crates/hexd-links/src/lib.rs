//! hexd's operator links (`ARCHITECTURE.md` §1, §4): the HTTP/JSON API and its dashboard, the
//! MAVLink endpoint, and the link supervisor that restarts them. They talk to the control loop
//! through hexd-control's channels only; `http/sim.rs` (the simulator's own router, for
//! `serve --sim`) is the one module that uses hexd-sim.

pub mod http;
pub mod link_supervisor;
pub mod mavlink;
