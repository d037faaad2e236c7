//! Dual-spool valve physics: the main-spool model of Eq. 1-3 of the paper, its parameters
//! (Table 2) and disturbances, and a fixed-step integrator accurate for the hydraulic mode.

pub mod disturbance;
pub mod emulator;
pub mod faults;
pub mod params;
pub mod plant;

pub use disturbance::Disturbance;
pub use params::{ParamsError, ValveParams};
pub use plant::{PlantConfig, PlantError, PlantState, SensorNoise, ValvePlant, DEFAULT_MAX_STEP_S};
