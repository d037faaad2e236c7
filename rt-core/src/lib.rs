//! The hard-periodic core: the absolute-time control loop that runs one controller per axis
//! against the bench (CycleStart -> Feedback -> Command per cycle), its timer, and the core's half
//! of the ports.
//!
//! The bus is not known here: the daemon carries the samples to and from the CAN frames, and the
//! controller's command path is the `Actuator` the daemon describes in the core's arguments.

pub mod ports;
pub mod rt;
