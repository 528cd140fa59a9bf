//! The control loop's pure parts: the supervisor, the safety stage and the types that cross
//! between the loop and the operator links (`api`). The loop itself (controller, runner, clock,
//! the links' channels) is `hexd_control::control`, which re-exports these under the same names.

pub mod api;
pub mod current_guard;
pub mod safety;
pub mod supervisor;
