//! Drive layer: the ODrive CANSimple codec, CAN transports and the axis manager (`MotorBus`).

pub mod budget;
pub mod codec;
pub mod error;
pub(crate) mod frame;
pub mod hardware;
pub mod loopback;
pub mod motor_bus;
mod open;
pub mod socketcand;
pub mod transport;

pub use error::DriveError;
pub use frame::CanFrame;
pub use open::{SOCKETCAND_OPEN_TIMEOUT, open, open_buses};
