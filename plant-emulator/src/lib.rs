//! The plant emulator: the valve as the bench sees it on the bus — the physics of `valve-model`
//! behind the valve's state machine, command watchdog, bus timing model and injected faults.
//!
//! The `spoolbench-plant-emulator` process (`src/bin`) runs [`emulator::Emulator`] (our own
//! frames) or [`canopen_bus::CanopenBus`] (a CiA 401 I/O module, or a CiA 408 valve per spool,
//! each a [`canopen_valve::CanopenValve`], as `[device] profile` says) on a transport; the bus side quantises what the plant reports, as the
//! profile's signals do.

pub mod canopen_bus;
pub mod canopen_valve;
pub mod emulator;
pub mod faults;
