//! The state of the run in progress, in small parts: what was asked ([`RunRequest`]), where the
//! core is ([`CoreWatch`]), the counts ([`RunCounters`]), the safe-state latch and stuck-sensor
//! check ([`SafeLatch`]), the link to the valve ([`ValveLink`]), the capped events
//! ([`EventCaps`]), and how the run ended ([`EndReason`], [`verdict`]).

use std::fmt;

use analysis::{Metrics, MetricsAccumulator, DEFAULT_TRANSIENT_S};
use mcap_log::{CycleRecord, HotPathWaits, TimingRecord, Verdict};
use timing::RunTiming;

use super::profile::{MAX_AXES, MAX_STREAMS};
use super::supervision::{FrameGaps, StuckDetector, StuckParams};

/// What a run is asked to do, as the relay needs it (built once from the validated scenario).
#[derive(Debug, Clone, PartialEq)]
pub struct RunRequest {
    /// The run's name (its MCAP file's stem).
    pub name: String,
    /// The id every sample of the run's core carries.
    pub run_id: u64,
    pub timing: RunTiming,
    /// Cycles the run should have (`timing.cycles(duration_s)`).
    pub cycles: u64,
    pub duration_s: f64,
    pub case: u8,
    pub controller: &'static str,
    pub delay_periods: f64,
    /// Axes the run closes loops on: the device's profile must carry as many.
    pub axes: usize,
}

/// Where the run's core is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CorePhase {
    /// The device is being brought up; no core yet.
    BringUp,
    /// The relay asked the shell to start the core.
    Spawning,
    /// The core was started at `since_ns` and has sent no cycle of this run yet.
    Starting { since_ns: u64 },
    /// Cycles are coming.
    Cycling { since_ns: u64 },
    /// The core sent its FINAL command at `final_at_ns` (its final statistics are due).
    Finished { since_ns: u64, final_at_ns: u64 },
}

/// The run's core: phase and what happened to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreWatch {
    pub phase: CorePhase,
    /// Its process has exited (the shell saw it).
    pub exited: bool,
    /// Someone asked the run to stop.
    pub stop_requested: bool,
    /// It died, hung, exited early or never started: the run's verdict is an error.
    pub lost: bool,
}

impl CoreWatch {
    pub fn new() -> Self {
        Self {
            phase: CorePhase::BringUp,
            exited: false,
            stop_requested: false,
            lost: false,
        }
    }

    /// Whether the core sent a cycle of this run and has not finished: the window in which a
    /// silent core is a lost one.
    pub fn is_cycling(&self) -> bool {
        matches!(self.phase, CorePhase::Cycling { .. })
    }

    /// When the core was started (None: not yet).
    pub fn spawned_at_ns(&self) -> Option<u64> {
        match self.phase {
            CorePhase::Starting { since_ns }
            | CorePhase::Cycling { since_ns }
            | CorePhase::Finished { since_ns, .. } => Some(since_ns),
            CorePhase::BringUp | CorePhase::Spawning => None,
        }
    }
}

impl Default for CoreWatch {
    fn default() -> Self {
        Self::new()
    }
}

/// The counts of a run, as its summary and result report them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunCounters {
    pub cycles_logged: u64,
    /// Feedback frames that came after the next trigger (not forwarded).
    pub late_feedback: u64,
    /// Device frames failing a check.
    pub rejected: u64,
    /// Device frames that never came (from the cycle they answer; the alive counter for the
    /// heartbeat).
    pub lost: u64,
    /// Frames of other nodes.
    pub foreign: u64,
    /// UDP datagrams from strangers since the run started (the transport's count).
    pub foreign_datagrams: u64,
    /// Trips of the stuck-sensor check with the position within the sensor's range.
    pub sensor_stuck: u64,
    /// Trips of the same check with the position at the sensor's full scale (the spool beyond
    /// its range, not a frozen sensor).
    pub sensor_saturated: u64,
    pub alive_mismatches: u64,
    /// The core's SAFE_STATE commands plus the relay's own safe commands.
    pub safe_commands: u64,
    /// The core's counts (from its commands and statistics).
    pub missed_feedback: u64,
    pub overruns: u64,
    /// Commands the device could not carry (the safe command went instead).
    pub refused_commands: u64,
    /// Where each missed feedback of the core was lost (see [`MissedCauses`]).
    pub missed: MissedCauses,
    /// How the core's and the daemon's hot-path waits ended (polled or blocked).
    pub waits: HotPathWaits,
}

/// Why the core missed its feedback, counted where each cause is seen: every cycle the core
/// ran without its measurement is exactly one of these (the relay's unit tests and the fault
/// matrix check the sum against the core's own `missed_feedback`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MissedCauses {
    /// Cycles whose trigger the transport refused (it never reached the bus).
    pub triggers_unsent: u64,
    /// Triggers sent on the bus during the run.
    pub triggers_sent: u64,
    /// Feedback that reached the relay in time and was handed to the core, which had already
    /// given up on its cycle: the host was too late, not the bus.
    pub core_late: u64,
    /// Feedback frames of the run's triggers accepted (each cycle once, late ones included).
    pub feedback_accepted: u64,
    /// Feedback frames rejected by the checks (CRC, alive counter, range).
    pub feedback_rejected: u64,
    /// The ledger's number of the last trigger sent and of the last one whose feedback was
    /// accepted, and the feedback frames rejected since: what the run's end left unanswered.
    pub last_trigger_seq: u64,
    pub last_feedback_seq: Option<u64>,
    pub rejected_since_feedback: u64,
}

impl MissedCauses {
    /// Triggers sent whose feedback never reached the bench though later feedback did: dropped
    /// by the device, or lost on the way there or back.
    pub fn feedback_missing(&self) -> u64 {
        self.unanswered().saturating_sub(self.unanswered_at_end())
    }

    /// Of the triggers without feedback, those after the last feedback accepted: the run ended
    /// before their answer came (still in flight, or never to come).
    pub fn unanswered_at_end(&self) -> u64 {
        let after = match self.last_feedback_seq {
            Some(seq) => self.last_trigger_seq.saturating_sub(seq),
            None => self.triggers_sent,
        };
        after.saturating_sub(self.rejected_since_feedback)
    }

    fn unanswered(&self) -> u64 {
        self.triggers_sent
            .saturating_sub(self.feedback_accepted + self.feedback_rejected)
    }
}

/// The safe state as the relay keeps it: what the core commands, the latch, the re-arm, the
/// stale-feedback run, and the stuck-sensor check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeLatch {
    /// The core commands its safe state (SAFE_STATE without STALE).
    pub core_safe: bool,
    /// The valve stays disabled until re-armed (the core went safe, or the sensor stuck).
    pub latched: bool,
    /// Re-armed: the next feedback forwarded asks the core to reset its controller (it ran
    /// against a disabled valve while latched).
    pub reset_on_next_feedback: bool,
    /// The core's last command was a held one (STALE).
    pub stale: bool,
    /// One stuck-sensor check per axis.
    pub stuck: [StuckDetector; MAX_AXES],
}

impl SafeLatch {
    pub fn new(stuck: StuckParams) -> Self {
        Self {
            core_safe: false,
            latched: false,
            reset_on_next_feedback: false,
            stale: false,
            stuck: [StuckDetector::new(stuck); MAX_AXES],
        }
    }
}

/// The link to the device: when it was last heard, whether it is reported lost, and the
/// lost-frame accounting of its periodic streams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValveLink {
    pub last_rx_ns: u64,
    pub lost: bool,
    pub gaps: [FrameGaps; MAX_STREAMS],
    /// The ledger's number of the run's first trigger (frames answering earlier ones are not
    /// the run's).
    pub first_trigger_seq: Option<u64>,
}

impl ValveLink {
    pub fn new(now_ns: u64) -> Self {
        Self {
            last_rx_ns: now_ns,
            lost: false,
            gaps: [FrameGaps::default(); MAX_STREAMS],
            first_trigger_seq: None,
        }
    }
}

/// Conditions that can repeat every cycle: their events are capped per run (the counts are not).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Repeated {
    LateFeedback = 0,
    RejectedFrame = 1,
    AliveMismatch = 2,
    RefusedCommand = 3,
}

/// Per-kind cap on events logged for repetitive conditions; the rest are counted only.
pub const MAX_REPEATED_EVENTS: u64 = 100;

/// Events logged so far per [`Repeated`] kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EventCaps([u64; 4]);

impl EventCaps {
    /// Whether one more event of `kind` may be logged (and counts it).
    pub fn allow(&mut self, kind: Repeated) -> bool {
        let n = &mut self.0[kind as usize];
        if *n >= MAX_REPEATED_EVENTS {
            return false;
        }
        *n += 1;
        true
    }
}

/// A cycle's records, waiting for its command's send time (the last hop of its timing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendingCycle {
    /// One record per axis, `axes` of them used (axis 0 first).
    pub recs: [CycleRecord; MAX_AXES],
    pub axes: usize,
    pub timing: TimingRecord,
}

/// Why a run ended; its text is the run's `end_reason`.
#[derive(Debug, Clone, PartialEq)]
pub enum EndReason {
    /// The core ran its cycles and sent its final statistics.
    Completed,
    /// The core ended (FINAL) but its final statistics never came.
    CompletedWithoutStats,
    /// Stopped on request.
    Stopped,
    /// The daemon shut down.
    Shutdown,
    /// The core died or hung during the run.
    CoreLost(String),
    /// The run could not go on: the core did not start, overran, exited early; the device was
    /// not ready.
    Error(String),
    /// The daemon itself failed.
    DaemonError(String),
}

impl EndReason {
    /// Whether the run's verdict is an error whatever its numbers.
    pub fn is_error(&self) -> bool {
        matches!(
            self,
            EndReason::CoreLost(_) | EndReason::Error(_) | EndReason::DaemonError(_)
        )
    }
}

impl fmt::Display for EndReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EndReason::Completed => f.write_str("completed"),
            EndReason::CompletedWithoutStats => {
                f.write_str("completed (no final statistics from the core)")
            }
            EndReason::Stopped => f.write_str("stopped"),
            EndReason::Shutdown => f.write_str("stopped: daemon shutdown"),
            EndReason::CoreLost(why) => write!(f, "core lost: {why}"),
            EndReason::Error(why) => write!(f, "error: {why}"),
            EndReason::DaemonError(why) => write!(f, "daemon error: {why}"),
        }
    }
}

/// The run's verdict: an error if the core was lost or the run could not go on, a failure if
/// the loop was unstable, inconclusive if cycles were missed or are missing, else a pass.
pub fn verdict(
    reason: &EndReason,
    core_lost: bool,
    metrics: &Metrics,
    counts: &RunCounters,
    cycles_expected: u64,
) -> Verdict {
    if core_lost || reason.is_error() {
        Verdict::Error
    } else if !metrics.stable {
        Verdict::Fail
    } else if counts.missed_feedback > 0 || counts.cycles_logged < cycles_expected {
        Verdict::Inconclusive
    } else {
        Verdict::Pass
    }
}

/// Everything the relay keeps about the run in progress.
#[derive(Debug, Clone)]
pub struct RunState {
    pub req: RunRequest,
    pub core: CoreWatch,
    pub counts: RunCounters,
    pub safe: SafeLatch,
    pub valve: ValveLink,
    pub caps: EventCaps,
    pub metrics: MetricsAccumulator,
    /// The last cycle logged.
    pub last_cycle: Option<u64>,
    pub pending: Option<PendingCycle>,
    /// The transport's count of strangers' datagrams when the run started.
    pub foreign_datagrams_base: u64,
    /// Set when the run's last (safe) command was queued: the run ends when it has been sent.
    pub ending: Option<EndReason>,
    /// Set when that command has been sent: the device's end-of-run steps run, then the run
    /// is summarised (its log stays open for them).
    pub closing: bool,
}

impl RunState {
    pub fn new(
        req: RunRequest,
        stuck: StuckParams,
        foreign_datagrams_base: u64,
        now_ns: u64,
    ) -> Self {
        Self {
            req,
            core: CoreWatch::new(),
            counts: RunCounters::default(),
            safe: SafeLatch::new(stuck),
            valve: ValveLink::new(now_ns),
            caps: EventCaps::default(),
            metrics: MetricsAccumulator::new(DEFAULT_TRANSIENT_S),
            last_cycle: None,
            pending: None,
            foreign_datagrams_base,
            ending: None,
            closing: false,
        }
    }

    /// The cycle an event without one of its own belongs to: the last logged.
    pub fn cycle_now(&self) -> u64 {
        self.last_cycle.unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_events_are_capped_per_kind() {
        let mut caps = EventCaps::default();
        let allowed = (0..250)
            .filter(|_| caps.allow(Repeated::LateFeedback))
            .count();
        assert_eq!(allowed as u64, MAX_REPEATED_EVENTS);
        assert!(caps.allow(Repeated::RefusedCommand));
    }

    #[test]
    fn end_reasons_read_as_before_and_say_which_are_errors() {
        assert_eq!(EndReason::Completed.to_string(), "completed");
        assert_eq!(EndReason::CoreLost("x".into()).to_string(), "core lost: x");
        assert_eq!(EndReason::Error("y".into()).to_string(), "error: y");
        assert!(EndReason::DaemonError("z".into()).is_error());
        assert!(!EndReason::Shutdown.is_error());
    }
}
