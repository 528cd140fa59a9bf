//! Drive layer: the ODrive CANSimple codec, CAN transports and the axis manager (`MotorBus`).

pub mod codec;
pub mod frame;

pub use frame::CanFrame;
