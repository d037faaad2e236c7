//! Dual-spool valve physics: the main-spool model of Eq. 1-3 of the paper, its parameters
//! (Table 2) and disturbances, and a fixed-step integrator accurate for the hydraulic mode.

pub mod params;

pub use params::ValveParams;
