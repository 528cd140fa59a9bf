//! Drive layer: the ODrive CANSimple codec, CAN transports and the axis manager (`MotorBus`).

pub mod budget;
pub mod codec;
pub mod error;
pub mod frame;
pub mod hardware;
pub mod loopback;
pub mod motor_bus;
pub mod socketcand;
pub mod transport;

pub use error::DriveError;
pub use frame::CanFrame;
