//! The bench's one clock (CLOCK_MONOTONIC in ns, shared by every process on a host) and the
//! timing of a run (rate -> period, cycle count, t_k), validated once against one range.

pub mod clock;
pub mod run_timing;

pub use clock::monotonic_ns;
pub use run_timing::{
    RunTiming, TimingError, MAX_RATE_HZ, MAX_RATE_MHZ, MILLIHERTZ_PER_HZ, MIN_RATE_HZ, MIN_RATE_MHZ,
};
