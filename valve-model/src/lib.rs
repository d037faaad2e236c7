//! The paper's valve physics: Table 2's parameters, the main spool of Eq. 1-8 integrated with a
//! fixed-step RK4 accurate for the hydraulic mode, its disturbances and the LVDT's noise, and
//! (off by default) the effects the model leaves out (`unmodelled`).
//!
//! No bus here: the plant applies the pilot voltage it is given (within the valve's own range)
//! and reports the LVDT's unquantised reading; whoever carries the values (the emulator's bus
//! side, the offline simulation) quantises them as its device does.

pub mod disturbance;
pub mod params;
pub mod plant;
pub mod unmodelled;

pub use disturbance::Disturbance;
pub use params::{ParamsError, ValveParams};
pub use plant::{PlantConfig, PlantError, PlantState, SensorNoise, ValvePlant, DEFAULT_MAX_STEP_S};
pub use unmodelled::{
    CoulombFriction, DeadBand, LvdtFilter, PilotStage, Unmodelled, UnmodelledError,
};
