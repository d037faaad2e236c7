//! The plain records the daemon hands to the run log, one struct per channel (the run's metadata
//! and summary are in `run_info`).
//!
//! Times: records carry `t_monotonic_ns`, CLOCK_MONOTONIC in ns as the daemon reads it; the
//! writer maps it onto wall-clock time with the run's [`crate::ClockAnchor`] (see the module docs of
//! [`crate`]).

use analysis::MetricsAccumulator;
use ipc_contract::DurationHistogram;
use ipc_contract::{command_flags, AxisCommand, Command, CoreStats};
use timing::RunTiming;

/// One control cycle of one axis of the core, as the daemon received it (`/control`: one record
/// per axis per cycle, axis 0 first).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CycleRecord {
    /// The core's cycle counter, 0 at the first cycle of the run.
    pub cycle: u64,
    /// Bench time of the cycle, `cycle * period_s`.
    pub t_s: f64,
    /// Reference position x1d(t_k).
    pub ref_position_m: f64,
    /// Reference velocity dx1d/dt(t_k).
    pub ref_velocity_m_s: f64,
    /// Measured position the controller used in this cycle (the quantised bus value).
    pub position_m: f64,
    /// Tracking error `position_m - ref_position_m`.
    pub error_m: f64,
    /// Observer estimate x2 hat (spool velocity); NaN when the controller has no observer.
    pub x2_hat_m_s: f64,
    /// Observer estimate x3 hat (spool acceleration); NaN when the controller has no observer.
    pub x3_hat_m_s2: f64,
    /// Observer estimate x4 hat = D hat, the lumped disturbance of Eq. 8; NaN when none.
    pub x4_hat_m_s3: f64,
    /// The true lumped disturbance D when the bench knows it (an emulated plant), else NaN.
    pub true_disturbance_m_s3: f64,
    /// Pilot voltage computed in this cycle.
    pub pilot_command_v: f64,
    /// Whether the controller output was enabled (false: the safe command was sent).
    pub enabled: bool,
    /// Whether the feedback of this cycle was missing and the previous position was reused.
    pub stale: bool,
    /// What the core decided in this cycle, as `spoolbench replay` needs it; `None` in a log
    /// written before it was recorded.
    pub core: Option<CoreCycle>,
    /// The axis (main spool) the record is of, 0-based (0 in a one-axis run, and in a log
    /// written before axes were logged).
    pub axis: u8,
}

/// The core's own view of one cycle (the command sample's flags and counters), logged so that
/// the controller's behaviour can be replayed from the log alone. In a run of several axes the
/// flags and the miss count are the record's axis's own (the command's are their union and
/// maximum): each axis is replayed with its own misses and safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CoreCycle {
    /// The `ipc_contract::command_flags` (STALE, SAFE_STATE, RECOVERED, ...): the command's in
    /// a one-axis run, the axis's in a run of several.
    pub flags: u32,
    /// Grid points the core skipped after overruns since the start of the run.
    pub skipped_total: u64,
    /// Misses in a row at the end of this cycle (0 when it had feedback): the axis's own in a
    /// run of several axes.
    pub consecutive_missed: u32,
}

impl CycleRecord {
    /// The record of the core's command sample for cycle k of a run at `timing`. `t_s` is t_k
    /// exactly as the offline simulation computes it ([`RunTiming::t_s`]); `error_m` is
    /// `position - reference` (the metrics' sign, the opposite of `Command::err_m`); the true
    /// disturbance is unknown here (NaN: set it when the plant emulator reports it).
    pub fn from_command(cmd: &Command, timing: &RunTiming) -> Self {
        Self::from_command_axis(cmd, 0, timing)
    }

    /// The record of axis `axis` of the command sample (as [`CycleRecord::from_command`]; the
    /// valve's one enable, the axis's own stale flag); an axis the command does not carry gives
    /// its safe values.
    pub fn from_command_axis(cmd: &Command, axis: usize, timing: &RunTiming) -> Self {
        let a = cmd.axes().get(axis).copied().unwrap_or(AxisCommand::SAFE);
        Self {
            cycle: cmd.cycle,
            t_s: timing.t_s(cmd.cycle),
            ref_position_m: a.ref_position_m,
            ref_velocity_m_s: a.ref_vel_m_s,
            position_m: a.position_m,
            error_m: a.position_m - a.ref_position_m,
            x2_hat_m_s: a.est_vel_m_s,
            x3_hat_m_s2: a.est_acc_m_s2,
            x4_hat_m_s3: a.est_dist_m_s3,
            true_disturbance_m_s3: f64::NAN,
            pilot_command_v: a.pilot_v,
            enabled: cmd.enable,
            stale: a.flags & command_flags::STALE != 0,
            // a one-axis record keeps the command's own fields, as logs always had them
            core: Some(if cmd.axes().len() > 1 {
                CoreCycle {
                    flags: a.flags,
                    skipped_total: cmd.skipped_total,
                    consecutive_missed: a.consecutive_missed,
                }
            } else {
                CoreCycle {
                    flags: cmd.flags,
                    skipped_total: cmd.skipped_total,
                    consecutive_missed: cmd.consecutive_missed,
                }
            }),
            axis: axis as u8,
        }
    }

    /// Adds this cycle to run metrics, the one rule shared by the daemon's live summary and
    /// `spoolbench report`: a cycle without a measurement (stale, NaN position) is left out
    /// (it is counted as stale instead); every other cycle counts, NaN or not.
    pub fn push_metrics(&self, acc: &mut MetricsAccumulator) {
        if self.stale && self.position_m.is_nan() {
            return;
        }
        acc.push(
            self.t_s,
            self.ref_position_m,
            self.position_m,
            self.disturbance_pair(),
        );
    }

    /// The disturbance pair `(true D, D hat)` for [`analysis::MetricsAccumulator::push`]:
    /// present only when both are known (NaN is the "not available" marker of the core's
    /// `Estimates::NONE` and of `true_disturbance_m_s3`).
    pub fn disturbance_pair(&self) -> Option<(f64, f64)> {
        (!self.true_disturbance_m_s3.is_nan() && !self.x4_hat_m_s3.is_nan())
            .then_some((self.true_disturbance_m_s3, self.x4_hat_m_s3))
    }
}

/// Core timing, per cycle or per statistics batch (`/timing`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimingRecord {
    /// When the daemon received the batch, CLOCK_MONOTONIC ns.
    pub t_monotonic_ns: u64,
    /// Last cycle covered by the batch.
    pub cycle: u64,
    /// Number of cycles the batch covers (1 for per-cycle records).
    pub cycles_in_batch: u32,
    /// Wake-up latency of the last cycle of the batch (actual wake - deadline).
    pub wake_latency_ns: u64,
    /// Largest wake-up latency in the batch.
    pub wake_latency_max_ns: u64,
    /// Execution time of the last cycle of the batch (wake to end of work).
    pub exec_ns: u64,
    /// Largest execution time in the batch.
    pub exec_max_ns: u64,
    /// Overruns since the start of the run.
    pub overruns_total: u64,
    /// Cycles without fresh feedback since the start of the run.
    pub missed_feedback_total: u64,
    /// The cycle's stamps along the round trip (per-cycle records; none for a batch).
    pub hops: HopStamps,
}

/// One cycle's CLOCK_MONOTONIC stamps along the round trip, in path order (issue 8); 0 = not
/// available (no feedback in the cycle, a batch record, a log written before they existed).
/// Consecutive differences are the hops: core wake-up, CycleStart -> Sync on the bus, bus +
/// valve, daemon, iceoryx2 to the core, controller, iceoryx2 to the daemon, daemon + CAN send.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HopStamps {
    /// t_k, the cycle's scheduled start (core).
    pub t_sched_ns: u64,
    /// The core thread woke up.
    pub t_wake_ns: u64,
    /// The daemon handed Sync(k) to its transport (just before the send call).
    pub t_sync_tx_ns: u64,
    /// ValveFeedback(k) received by the daemon (the transport's receive stamp).
    pub t_can_rx_ns: u64,
    /// Just before the daemon published the Feedback sample.
    pub t_ipc_tx_ns: u64,
    /// The core took Feedback(k) from its subscriber.
    pub t_feedback_rx_ns: u64,
    /// Just before the core published Command(k).
    pub t_cmd_tx_ns: u64,
    /// The daemon took Command(k) from its subscriber.
    pub t_cmd_rx_ns: u64,
    /// The daemon handed PilotCommand(k) to its transport (just before the send call).
    pub t_pilot_tx_ns: u64,
}

impl HopStamps {
    /// Names of the stamps in path order (as in the `/timing` schema).
    pub const NAMES: [&'static str; 9] = [
        "t_sched_ns",
        "t_wake_ns",
        "t_sync_tx_ns",
        "t_can_rx_ns",
        "t_ipc_tx_ns",
        "t_feedback_rx_ns",
        "t_cmd_tx_ns",
        "t_cmd_rx_ns",
        "t_pilot_tx_ns",
    ];

    /// The stamps in path order (see [`Self::NAMES`]).
    pub fn path(&self) -> [u64; 9] {
        [
            self.t_sched_ns,
            self.t_wake_ns,
            self.t_sync_tx_ns,
            self.t_can_rx_ns,
            self.t_ipc_tx_ns,
            self.t_feedback_rx_ns,
            self.t_cmd_tx_ns,
            self.t_cmd_rx_ns,
            self.t_pilot_tx_ns,
        ]
    }

    /// Every stamp present (a cycle with feedback, logged by a daemon that has them).
    pub fn complete(&self) -> bool {
        self.path().iter().all(|&t| t != 0)
    }

    /// The first pair of consecutive stamps (by index into [`Self::NAMES`]) where the later
    /// one is earlier, if any; stamps that are 0 are skipped.
    pub fn first_disorder(&self) -> Option<(usize, usize)> {
        let p = self.path();
        let mut prev: Option<usize> = None;
        for (i, &t) in p.iter().enumerate() {
            if t == 0 {
                continue;
            }
            if let Some(j) = prev {
                if t < p[j] {
                    return Some((j, i));
                }
            }
            prev = Some(i);
        }
        None
    }
}

impl TimingRecord {
    /// The per-cycle timing carried by the core's command sample (a batch of one cycle),
    /// stamped with the time the core sent it.
    pub fn from_command(cmd: &Command) -> Self {
        Self {
            t_monotonic_ns: cmd.t_cmd_tx_ns,
            cycle: cmd.cycle,
            cycles_in_batch: 1,
            wake_latency_ns: cmd.wake_latency_ns,
            wake_latency_max_ns: cmd.wake_latency_ns,
            exec_ns: cmd.exec_ns,
            exec_max_ns: cmd.exec_ns,
            overruns_total: cmd.overruns_total,
            missed_feedback_total: cmd.missed_feedback_total,
            // the core's own stamps; the daemon adds its own (`IpcSide::hop_stamps`)
            hops: HopStamps {
                t_sched_ns: cmd.t_sched_ns,
                t_wake_ns: cmd.t_wake_ns,
                t_feedback_rx_ns: cmd.t_feedback_rx_ns,
                t_cmd_tx_ns: cmd.t_cmd_tx_ns,
                ..HopStamps::default()
            },
        }
    }
}

/// What a histogram snapshot counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum HistogramKind {
    WakeLatency,
    Exec,
    FeedbackRoundTrip,
}

impl HistogramKind {
    pub(crate) fn code(self) -> u8 {
        match self {
            HistogramKind::WakeLatency => 0,
            HistogramKind::Exec => 1,
            HistogramKind::FeedbackRoundTrip => 2,
        }
    }
    pub(crate) fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(HistogramKind::WakeLatency),
            1 => Some(HistogramKind::Exec),
            2 => Some(HistogramKind::FeedbackRoundTrip),
            _ => None,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            HistogramKind::WakeLatency => "wake_latency",
            HistogramKind::Exec => "exec",
            HistogramKind::FeedbackRoundTrip => "feedback_rtt",
        }
    }
}

/// A cumulative histogram snapshot since the start of the run (`/timing/histogram`).
///
/// Sparse: bin `i` counts `counts[i]` samples in `[bin_lower_ns[i], bin_upper_ns[i])`; empty
/// bins may be left out. The three vectors have the same length.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HistogramRecord {
    pub t_monotonic_ns: u64,
    /// Last cycle counted.
    pub cycle: u64,
    pub kind: HistogramKind,
    /// Samples in the histogram (the sum of `counts` when no bin was left out).
    pub total_count: u64,
    pub sum_ns: u64,
    /// Exact extremes (0 when empty).
    pub min_ns: u64,
    pub max_ns: u64,
    pub bin_lower_ns: Vec<u64>,
    pub bin_upper_ns: Vec<u64>,
    pub counts: Vec<u64>,
}

impl HistogramRecord {
    /// The `q` quantile (0..=1) of the samples, ns: the upper edge of the bucket holding that
    /// rank (the core's buckets are up to 3 % wide), never above the exact maximum; 0 if empty.
    pub fn quantile_upper_ns(&self, q: f64) -> u64 {
        let total: u64 = self.counts.iter().sum();
        if total == 0 {
            return 0;
        }
        let need = ((q * total as f64).ceil() as u64).max(1);
        let mut cum = 0;
        for (i, &n) in self.counts.iter().enumerate() {
            cum += n;
            if cum >= need {
                return self.bin_upper_ns[i].min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// The three histograms of a core statistics sample (wake latency, execution time,
    /// feedback round trip), stamped `t_monotonic_ns` (when the daemon received it).
    pub fn from_core_stats(t_monotonic_ns: u64, stats: &CoreStats) -> [Self; 3] {
        let s = &stats.stats;
        [
            (HistogramKind::WakeLatency, &s.wake_latency),
            (HistogramKind::Exec, &s.exec),
            (HistogramKind::FeedbackRoundTrip, &s.feedback_rtt),
        ]
        .map(|(kind, h)| Self::from_duration_histogram(t_monotonic_ns, stats.cycle, kind, h))
    }

    /// A sparse snapshot of the core's fixed-bucket histogram (non-empty buckets only).
    pub fn from_duration_histogram(
        t_monotonic_ns: u64,
        cycle: u64,
        kind: HistogramKind,
        h: &DurationHistogram,
    ) -> Self {
        let mut rec = HistogramRecord {
            t_monotonic_ns,
            cycle,
            kind,
            total_count: h.count,
            sum_ns: h.sum_ns,
            min_ns: if h.count == 0 { 0 } else { h.min_ns },
            max_ns: h.max_ns,
            bin_lower_ns: Vec::new(),
            bin_upper_ns: Vec::new(),
            counts: Vec::new(),
        };
        for (i, &n) in h.buckets.iter().enumerate().filter(|(_, &n)| n > 0) {
            let (low, high) = DurationHistogram::bucket_range(i);
            rec.bin_lower_ns.push(low);
            rec.bin_upper_ns.push(high);
            rec.counts.push(n);
        }
        rec
    }
}

/// Whether the daemon received or sent a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    Rx,
    Tx,
}

impl Direction {
    pub(crate) fn code(self) -> u8 {
        match self {
            Direction::Rx => 0,
            Direction::Tx => 1,
        }
    }
    pub(crate) fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Direction::Rx),
            1 => Some(Direction::Tx),
            _ => None,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Direction::Rx => "rx",
            Direction::Tx => "tx",
        }
    }
}

/// Largest CAN FD payload, bytes.
pub const MAX_FRAME_DATA: usize = 64;

/// One raw CAN frame as it crossed the daemon's transport (`/can/frames`). The payload is held
/// inline so that logging a frame does not allocate on the daemon's CAN path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRecord {
    /// Receive or send time, CLOCK_MONOTONIC ns (the socket timestamp if the transport has one).
    pub t_monotonic_ns: u64,
    pub direction: Direction,
    /// Identifier without flag bits (11 or 29 bits).
    pub id: u32,
    pub extended: bool,
    pub rtr: bool,
    pub error_frame: bool,
    pub fd: bool,
    /// The DLC field as on the bus (for CAN FD the code 0..15, not the length).
    pub dlc: u8,
    data_len: u8,
    data: [u8; MAX_FRAME_DATA],
}

/// A frame payload longer than CAN FD allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("CAN frame payload of {len} bytes exceeds the {MAX_FRAME_DATA}-byte maximum")]
pub struct FrameTooLong {
    pub len: usize,
}

/// Flags of a [`FrameRecord`], grouped so that constructors stay readable.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameFlags {
    pub extended: bool,
    pub rtr: bool,
    pub error_frame: bool,
    pub fd: bool,
}

impl FrameRecord {
    /// A frame with `data` as payload; fails when `data` exceeds 64 bytes.
    pub fn new(
        t_monotonic_ns: u64,
        direction: Direction,
        id: u32,
        flags: FrameFlags,
        dlc: u8,
        data: &[u8],
    ) -> Result<Self, FrameTooLong> {
        if data.len() > MAX_FRAME_DATA {
            return Err(FrameTooLong { len: data.len() });
        }
        let mut bytes = [0u8; MAX_FRAME_DATA];
        bytes[..data.len()].copy_from_slice(data);
        Ok(Self {
            t_monotonic_ns,
            direction,
            id,
            extended: flags.extended,
            rtr: flags.rtr,
            error_frame: flags.error_frame,
            fd: flags.fd,
            dlc,
            data_len: data.len() as u8,
            data: bytes,
        })
    }

    /// The payload bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.data_len)]
    }

    pub fn flags(&self) -> FrameFlags {
        FrameFlags {
            extended: self.extended,
            rtr: self.rtr,
            error_frame: self.error_frame,
            fd: self.fd,
        }
    }
}

/// Severity of an event; the numbers are those of Foxglove's `Log` level so that viewers map
/// them naturally.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EventLevel {
    Debug = 1,
    Info = 2,
    Warning = 3,
    Error = 4,
    Fatal = 5,
}

impl EventLevel {
    pub(crate) fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            1 => EventLevel::Debug,
            2 => EventLevel::Info,
            3 => EventLevel::Warning,
            4 => EventLevel::Error,
            5 => EventLevel::Fatal,
            _ => return None,
        })
    }
    pub fn as_str(self) -> &'static str {
        match self {
            EventLevel::Debug => "debug",
            EventLevel::Info => "info",
            EventLevel::Warning => "warning",
            EventLevel::Error => "error",
            EventLevel::Fatal => "fatal",
        }
    }
}

/// What happened; stored as its string form so that new kinds need no schema change.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EventCode {
    RunStart,
    RunStop,
    StateChange,
    Fault,
    LateFrame,
    RejectedFrame,
    LostFrame,
    Overrun,
    MissedFeedback,
    Watchdog,
    SafeState,
    CoreLost,
    Other(String),
}

impl EventCode {
    pub fn as_str(&self) -> &str {
        match self {
            EventCode::RunStart => "run_start",
            EventCode::RunStop => "run_stop",
            EventCode::StateChange => "state_change",
            EventCode::Fault => "fault",
            EventCode::LateFrame => "late_frame",
            EventCode::RejectedFrame => "rejected_frame",
            EventCode::LostFrame => "lost_frame",
            EventCode::Overrun => "overrun",
            EventCode::MissedFeedback => "missed_feedback",
            EventCode::Watchdog => "watchdog",
            EventCode::SafeState => "safe_state",
            EventCode::CoreLost => "core_lost",
            EventCode::Other(s) => s,
        }
    }

    /// The inverse of [`Self::as_str`]; unknown strings become `Other`.
    pub fn parse(s: &str) -> Self {
        match s {
            "run_start" => EventCode::RunStart,
            "run_stop" => EventCode::RunStop,
            "state_change" => EventCode::StateChange,
            "fault" => EventCode::Fault,
            "late_frame" => EventCode::LateFrame,
            "rejected_frame" => EventCode::RejectedFrame,
            "lost_frame" => EventCode::LostFrame,
            "overrun" => EventCode::Overrun,
            "missed_feedback" => EventCode::MissedFeedback,
            "watchdog" => EventCode::Watchdog,
            "safe_state" => EventCode::SafeState,
            "core_lost" => EventCode::CoreLost,
            other => EventCode::Other(other.to_owned()),
        }
    }
}

/// A state change, fault, late or rejected frame, ... (`/events`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EventRecord {
    pub t_monotonic_ns: u64,
    /// The cycle the event belongs to (the latest cycle when it has none of its own).
    pub cycle: u64,
    pub level: EventLevel,
    pub code: EventCode,
    pub text: String,
}
