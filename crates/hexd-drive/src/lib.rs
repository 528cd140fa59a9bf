//! hexd's drive layer (`ARCHITECTURE.md` §1): the hardware interface the controller drives, the
//! ODrive CANSimple codec, the CAN transports and the axis manager. Uses hexd-core only (config,
//! model); knows neither the simulator nor the control loop — the in-process bus is a transport,
//! the simulator sits on top of it like a robot would.

pub mod drive;
