//! hexd's lockstep rig (`ARCHITECTURE.md` §1): a simulated robot (hexd-sim) wired to the real
//! controller (hexd-control) over the in-process bus, stepped together in simulated time.

pub mod rig;
