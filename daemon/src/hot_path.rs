//! `[hot_path]` of the bench TOML (issue 12): how long the core polls for Feedback(k) and the
//! daemon for Command(k) before each blocks as it does without polling; validated once at load.

use serde::{Deserialize, Serialize};

/// The largest budget either wait may poll for, us: the whole period at 1 kHz. A longer poll
/// only burns a CPU: the sample it waits for belongs to the cycle.
pub const MAX_SPIN_US: u32 = 1000;

/// `[hot_path]`. 0 = the blocking wait (no polling), the default on every machine: the bench
/// does not know which CPUs are its own (README, "The hot path without wake-ups").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HotPathSettings {
    /// The core polls for Feedback(k) this long after sending CycleStart(k), us (its
    /// `--spin-us`); it never polls past its feedback deadline. For a core with a CPU of its own
    /// (`core.cpu`, isolated).
    pub core_spin_us: u32,
    /// The daemon polls for Command(k) this long after publishing Feedback(k), us. Its bridge
    /// thread is SCHED_FIFO: while it polls nothing below it runs on its CPU (the emulator,
    /// the run's log writer), so only for a daemon with a CPU of its own (`bridge_cpu`).
    pub daemon_spin_us: u32,
}

impl HotPathSettings {
    /// The daemon's budget as a duration.
    pub fn daemon_spin(&self) -> std::time::Duration {
        std::time::Duration::from_micros(self.daemon_spin_us.into())
    }

    /// Each budget within 0..=`MAX_SPIN_US`; the error is (field, problem).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (field, v) in [
            ("hot_path.core_spin_us", self.core_spin_us),
            ("hot_path.daemon_spin_us", self.daemon_spin_us),
        ] {
            if v > MAX_SPIN_US {
                return Err((
                    field,
                    format!("{v} is not within 0..={MAX_SPIN_US} (us; 0: block at once)"),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budgets_beyond_the_limit_are_refused_by_name() {
        assert_eq!(HotPathSettings::default().validate(), Ok(()));
        let ok = HotPathSettings {
            core_spin_us: MAX_SPIN_US,
            daemon_spin_us: 20,
        };
        assert_eq!(ok.validate(), Ok(()));
        let bad = HotPathSettings {
            daemon_spin_us: MAX_SPIN_US + 1,
            ..ok
        };
        let (field, why) = bad.validate().unwrap_err();
        assert_eq!(field, "hot_path.daemon_spin_us");
        assert!(why.contains("1001"), "{why}");
    }
}
