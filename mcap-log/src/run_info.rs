//! What is written once per run: the metadata at the start (scenario, clock anchor, software,
//! host) and the summary at the end (metrics, verdict, counts).

use std::collections::BTreeMap;

use analysis::{Metrics, DEFAULT_TRANSIENT_S};
use timing::RunTiming;

/// Where the file's times come from: CLOCK_MONOTONIC and CLOCK_REALTIME read together at the
/// nominal time of cycle 0. Cycle k's nominal time is `+ k * period`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockAnchor {
    pub cycle0_monotonic_ns: u64,
    pub cycle0_unix_ns: u64,
}

impl ClockAnchor {
    /// Both clocks read now (for a run whose cycle 0 is now).
    pub fn now() -> Self {
        let mono = monotonic_now_ns();
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        Self {
            cycle0_monotonic_ns: mono,
            cycle0_unix_ns: unix,
        }
    }

    /// CLOCK_MONOTONIC ns mapped onto Unix-epoch ns (saturating at 0 and u64::MAX).
    pub fn to_unix_ns(&self, t_monotonic_ns: u64) -> u64 {
        let t = i128::from(self.cycle0_unix_ns) + i128::from(t_monotonic_ns)
            - i128::from(self.cycle0_monotonic_ns);
        t.clamp(0, i128::from(u64::MAX)) as u64
    }

    /// Unix-epoch ns mapped back onto CLOCK_MONOTONIC ns.
    pub fn to_monotonic_ns(&self, t_unix_ns: u64) -> u64 {
        let t = i128::from(self.cycle0_monotonic_ns) + i128::from(t_unix_ns)
            - i128::from(self.cycle0_unix_ns);
        t.clamp(0, i128::from(u64::MAX)) as u64
    }
}

/// CLOCK_MONOTONIC now, ns: the clock the core's `clock_nanosleep` deadlines use.
pub use timing::monotonic_ns as monotonic_now_ns;

/// The scenario a run executes.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// Free-form identifier (the file stem by convention).
    pub run_id: String,
    /// The paper's case number, 1..4.
    pub case: u8,
    /// Controller name as printed in tables ("C1", "C2", "C3", ...).
    pub controller: String,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// The control period in whole ns, as the log's time axis uses it (`RunTiming::period_ns`).
    pub period_ns: u64,
    /// Command delay delta in control periods (fractional delays allowed, as in `sim`).
    pub delay_periods: f64,
    /// Planned duration of the run.
    pub duration_s: f64,
    /// Cycles the run is to have (`RunTiming::cycles` of the duration).
    pub cycles: u64,
    /// Start-up window the metrics exclude.
    pub transient_s: f64,
    /// Axes (main spools) per cycle, 1..=`ipc_contract::MAX_AXES`: `/control` has one record
    /// per axis per cycle.
    pub axes: usize,
}

impl RunInfo {
    /// A run of `controller` on `case` at `timing` for `duration_s`: rate, period and cycle
    /// count all from the run's one timing; the default transient; one axis.
    pub fn new(
        run_id: &str,
        case: u8,
        controller: &str,
        timing: &RunTiming,
        delay_periods: f64,
        duration_s: f64,
    ) -> Self {
        Self {
            run_id: run_id.to_owned(),
            case,
            controller: controller.to_owned(),
            rate_hz: timing.rate_hz(),
            period_ns: timing.period_ns(),
            delay_periods,
            duration_s,
            cycles: timing.cycles_unchecked(duration_s),
            transient_s: DEFAULT_TRANSIENT_S,
            axes: 1,
        }
    }
}

impl Default for RunInfo {
    fn default() -> Self {
        Self {
            run_id: String::new(),
            case: 0,
            controller: String::new(),
            rate_hz: 0.0,
            period_ns: 0,
            delay_periods: 0.0,
            duration_s: 0.0,
            cycles: 0,
            transient_s: DEFAULT_TRANSIENT_S,
            axes: 1,
        }
    }
}

/// Which software wrote the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SoftwareInfo {
    pub version: String,
    /// `git rev-parse HEAD` at build time, "unknown" outside a git checkout.
    pub git_revision: String,
}

impl SoftwareInfo {
    /// This build of the daemon.
    pub fn current() -> Self {
        Self {
            version: env!("CARGO_PKG_VERSION").to_owned(),
            git_revision: crate::GIT_REVISION.to_owned(),
        }
    }
}

/// The machine the run happened on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostInfo {
    pub hostname: String,
    /// `uname -s -r -v -m` equivalent.
    pub kernel: String,
    /// `/sys/devices/system/clocksource/clocksource0/current_clocksource`.
    pub clock_source: String,
}

impl HostInfo {
    /// Reads this machine's facts; anything unreadable becomes "unknown".
    pub fn detect() -> Self {
        let read = |path: &str| {
            std::fs::read_to_string(path)
                .map(|s| s.trim().to_owned())
                .ok()
                .filter(|s| !s.is_empty())
        };
        let kernel = match (
            read("/proc/sys/kernel/ostype"),
            read("/proc/sys/kernel/osrelease"),
            read("/proc/sys/kernel/version"),
        ) {
            (Some(os), Some(release), Some(version)) => {
                format!("{os} {release} {version} {}", std::env::consts::ARCH)
            }
            _ => "unknown".to_owned(),
        };
        Self {
            hostname: read("/proc/sys/kernel/hostname").unwrap_or_else(|| "unknown".to_owned()),
            kernel,
            clock_source: read("/sys/devices/system/clocksource/clocksource0/current_clocksource")
                .unwrap_or_else(|| "unknown".to_owned()),
        }
    }
}

/// Everything the log records at its start.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetadata {
    pub run: RunInfo,
    pub clock: ClockAnchor,
    /// The whole bench configuration, as the TOML text it was loaded from.
    pub config_toml: String,
    /// Controller parameters (gains, observer bandwidths, ...), a JSON object.
    pub controller_params: serde_json::Value,
    /// Plant parameters (nominal model, emulator truth if known), a JSON object.
    pub plant_params: serde_json::Value,
    pub software: SoftwareInfo,
    pub host: HostInfo,
    /// Anything else worth keeping (transport, interface name, ...).
    pub extra: BTreeMap<String, String>,
}

impl RunMetadata {
    /// Metadata for `run` on this machine and this build, with cycle 0 now.
    pub fn new(run: RunInfo) -> Self {
        Self {
            run,
            clock: ClockAnchor::now(),
            config_toml: String::new(),
            controller_params: serde_json::Value::Object(Default::default()),
            plant_params: serde_json::Value::Object(Default::default()),
            software: SoftwareInfo::current(),
            host: HostInfo::detect(),
            extra: BTreeMap::new(),
        }
    }
}

/// The verdict of a run (the four outcomes of issue 6's test plans).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Verdict {
    Pass,
    Fail,
    Inconclusive,
    Error,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
            Verdict::Inconclusive => "inconclusive",
            Verdict::Error => "error",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "pass" => Verdict::Pass,
            "fail" => Verdict::Fail,
            "inconclusive" => Verdict::Inconclusive,
            "error" => Verdict::Error,
            _ => return None,
        })
    }
}

/// What the daemon knows at the end of a run (the `spoolbench.summary` metadata record).
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    pub metrics: Metrics,
    pub verdict: Verdict,
    /// Why the run ended ("completed", "sigint", "sigterm", "fault: ...").
    pub end_reason: String,
    pub lost_frames: u64,
    pub late_frames: u64,
    pub rejected_frames: u64,
    pub overruns: u64,
    pub missed_feedback: u64,
    pub cycles_expected: u64,
    pub cycles_logged: u64,
    /// Frames on the bus that are not ours (unknown identifiers, another node's Sync or
    /// PilotCommand), counted during the run.
    pub foreign_frames: u64,
    /// Trips of the stuck-sensor check (`[supervision] stuck_*`) with the frozen position
    /// within the sensor's range.
    pub sensor_stuck: u64,
    /// Trips of the same check with the frozen position at the sensor's full scale: the spool
    /// beyond the sensor's range (a loop gone unstable), not a stuck sensor.
    pub sensor_saturated: u64,
    /// Valve frames whose alive counter disagrees with the cycle they answer (E2E check).
    pub alive_mismatches: u64,
    /// Commands of the core that did not fit the bus's pilot range, refused by the daemon (the
    /// valve got the safe command instead); 0 when the core drives the bus's actuator.
    pub refused_commands: u64,
    /// Where the core's `missed_feedback` came from, each counted where it is seen: cycles
    /// whose trigger never reached the bus, feedback handed to the core after it gave up on
    /// the cycle (the host too late), feedback that came after the next trigger
    /// (`late_frames`), feedback rejected by the checks, triggers whose feedback never came
    /// (though later feedback did), and triggers still unanswered when the run ended. They add
    /// up to `missed_feedback`.
    /// Triggers (Syncs) the run put on the bus.
    pub triggers_sent: u64,
    pub missed_triggers_unsent: u64,
    pub missed_core_late: u64,
    pub missed_feedback_rejected: u64,
    pub missed_feedback_missing: u64,
    pub missed_at_end: u64,
    /// How the hot path's two polled waits ended (`[hot_path]` of the bench TOML).
    pub waits: HotPathWaits,
}

/// How the waits of the hot path ended (issue 12), each counted where it happens: the core's
/// wait for Feedback(k) (from its statistics) and the daemon's for Command(k). "spun": the
/// sample came while the waiter polled for it; "blocked": after its poll budget, in the
/// ordinary blocking wait (every one of them at budget 0). Absent in older logs: 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HotPathWaits {
    pub core_spun: u64,
    pub core_blocked: u64,
    pub daemon_spun: u64,
    pub daemon_blocked: u64,
}
