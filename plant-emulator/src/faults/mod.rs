//! Fault injection for the plant emulator: a [`FaultPlan`] (TOML) and its injectors, the
//! transport wrapper [`FaultyTransport`], the valve-side [`ValveFaults`] and the crash; the
//! CANopen profiles' own faults (no boot, SDO abort, reset, heartbeat, EMCY, status word, TPDO)
//! are carried out by `crate::canopen_valve`.
//!
//! Hooking it into the emulator process: wrap its transport in
//! `FaultyTransport::new(transport, plan)`, pass each `ValveFeedback` through
//! [`ValveFaults::apply_feedback`] before sending it, and on each Sync call
//! [`ValveFaults::crash_due`] then [`crash_now`].

pub mod entries;
pub mod inject;
pub mod plan;
pub mod sensor;
pub mod transport;
pub mod valve;

pub use entries::{FaultEntries, PlanEntry, MAX_ENTRIES};
pub use inject::{FaultInjector, FaultStats, Verdict};
pub use plan::{
    AtCycleFault, CrashFault, CrashMode, CycleWindowFault, DelayFault, EmcyFault, FaultPlan,
    FaultPlanError, ForeignFault, LossFault, NoBootFault, NoiseFault, RateFault, SdoAbortFault,
    SdoAccess, SilenceFault, SkipAliveFault, StuckLvdtFault, Target, Window, WindowOverlap,
};
pub use transport::FaultyTransport;
pub use valve::{crash_now, SpoolFaultStats, ValveFaultStats, ValveFaults};

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_entries;
