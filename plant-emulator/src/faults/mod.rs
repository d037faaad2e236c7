//! Fault injection for the plant emulator: a [`FaultPlan`] (TOML) and its injectors, the
//! transport wrapper [`FaultyTransport`], the valve-side [`ValveFaults`] and the crash.
//!
//! Hooking it into the emulator process: wrap its transport in
//! `FaultyTransport::new(transport, plan)`, pass each `ValveFeedback` through
//! [`ValveFaults::apply_feedback`] before sending it, and on each Sync call
//! [`ValveFaults::crash_due`] then [`crash_now`].

pub mod inject;
pub mod plan;
pub mod transport;
pub mod valve;

pub use inject::{FaultInjector, FaultStats, Verdict};
pub use plan::{
    CrashFault, CrashMode, DelayFault, FaultPlan, FaultPlanError, ForeignFault, LossFault,
    NoiseFault, RateFault, SilenceFault, SkipAliveFault, StuckLvdtFault, Target, Window,
};
pub use transport::FaultyTransport;
pub use valve::{crash_now, ValveFaultStats, ValveFaults};

#[cfg(test)]
mod tests;
