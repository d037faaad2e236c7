//! The log's channels: topic, ros2msg schema text and the CDR layout of each record, in one
//! place so that the writer, the reader and the schemas cannot drift apart.

use super::cdr::{CdrError, CdrReader, CdrWriter};
use super::records::{
    CoreCycle, CycleRecord, Direction, EventCode, EventLevel, EventRecord, FrameFlags, FrameRecord,
    HistogramKind, HistogramRecord, HopStamps, TimingRecord,
};
use super::run_info::ClockAnchor;

/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";

pub const TOPIC_CONTROL: &str = "/control";
pub const TOPIC_TIMING: &str = "/timing";
pub const TOPIC_HISTOGRAM: &str = "/timing/histogram";
pub const TOPIC_FRAMES: &str = "/can/frames";
pub const TOPIC_EVENTS: &str = "/events";

pub const SCHEMA_CONTROL: &str = "spoolbench_msgs/msg/ControlCycle";
pub const SCHEMA_TIMING: &str = "spoolbench_msgs/msg/CoreTiming";
pub const SCHEMA_HISTOGRAM: &str = "spoolbench_msgs/msg/TimingHistogram";
pub const SCHEMA_FRAME: &str = "spoolbench_msgs/msg/CanFrame";
pub const SCHEMA_EVENT: &str = "spoolbench_msgs/msg/Event";

/// The dependency every schema appends, in the concatenated form ROS 2 bag tools write.
const TIME_DEPENDENCY: &str = "
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

const CONTROL_BODY: &str = "\
# One control cycle of the spoolbench core. NaN marks a value that is not available.
# stamp: nominal time of the cycle (cycle 0 anchor + cycle * period), UTC.
builtin_interfaces/Time stamp
uint64 cycle
float64 t_s
float64 ref_position_m
float64 ref_velocity_m_s
float64 position_m
float64 error_m
float64 x2_hat_m_s
float64 x3_hat_m_s2
float64 x4_hat_m_s3
float64 true_disturbance_m_s3
float64 pilot_command_v
bool enabled
bool stale
# The core's view of the cycle (absent in logs written before it was recorded): its command
# flags (ipc_contract::command_flags), grid points skipped since the start, misses in a row.
uint32 core_flags
uint64 skipped_total
uint32 consecutive_missed
# The axis (main spool) of this record, 0-based: one record per axis per cycle, axis 0 first.
uint8 axis
";

const TIMING_BODY: &str = "\
# Core timing for a batch of cycles (cycles_in_batch = 1: one cycle).
builtin_interfaces/Time stamp
uint64 monotonic_ns
uint64 cycle
uint32 cycles_in_batch
uint64 wake_latency_ns
uint64 wake_latency_max_ns
uint64 exec_ns
uint64 exec_max_ns
uint64 overruns_total
uint64 missed_feedback_total
# This cycle's CLOCK_MONOTONIC stamps along the round trip, in path order; 0 = not available
# (no feedback in the cycle, a batch). Core: scheduled start, wake-up; daemon: Sync sent,
# ValveFeedback received, Feedback published; core: Feedback taken, Command published;
# daemon: Command taken, PilotCommand sent.
uint64 t_sched_ns
uint64 t_wake_ns
uint64 t_sync_tx_ns
uint64 t_can_rx_ns
uint64 t_ipc_tx_ns
uint64 t_feedback_rx_ns
uint64 t_cmd_tx_ns
uint64 t_cmd_rx_ns
uint64 t_pilot_tx_ns
";

const HISTOGRAM_BODY: &str = "\
# Cumulative histogram since the start of the run, sparse: bin i counts counts[i]
# samples in [bin_lower_ns[i], bin_upper_ns[i]); empty bins may be left out.
uint8 KIND_WAKE_LATENCY=0
uint8 KIND_EXEC=1
uint8 KIND_FEEDBACK_RTT=2
builtin_interfaces/Time stamp
uint64 monotonic_ns
uint64 cycle
uint8 kind
uint64 total_count
uint64 sum_ns
uint64 min_ns
uint64 max_ns
uint64[] bin_lower_ns
uint64[] bin_upper_ns
uint64[] counts
";

const FRAME_BODY: &str = "\
# One raw CAN frame as it crossed the daemon's transport.
uint8 DIRECTION_RX=0
uint8 DIRECTION_TX=1
builtin_interfaces/Time stamp
uint64 monotonic_ns
uint8 direction
uint32 id
bool extended
bool rtr
bool error_frame
bool fd
uint8 dlc
uint8[] data
";

const EVENT_BODY: &str = "\
# State change, fault, late or rejected frame, ... Levels as Foxglove's Log.
uint8 DEBUG=1
uint8 INFO=2
uint8 WARNING=3
uint8 ERROR=4
uint8 FATAL=5
builtin_interfaces/Time stamp
uint64 monotonic_ns
uint64 cycle
uint8 level
string code
string text
";

/// One channel of the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    Control,
    Timing,
    Histogram,
    Frames,
    Events,
}

impl Topic {
    pub const ALL: [Topic; 5] = [
        Topic::Control,
        Topic::Timing,
        Topic::Histogram,
        Topic::Frames,
        Topic::Events,
    ];

    pub fn topic(self) -> &'static str {
        match self {
            Topic::Control => TOPIC_CONTROL,
            Topic::Timing => TOPIC_TIMING,
            Topic::Histogram => TOPIC_HISTOGRAM,
            Topic::Frames => TOPIC_FRAMES,
            Topic::Events => TOPIC_EVENTS,
        }
    }

    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::Control => SCHEMA_CONTROL,
            Topic::Timing => SCHEMA_TIMING,
            Topic::Histogram => SCHEMA_HISTOGRAM,
            Topic::Frames => SCHEMA_FRAME,
            Topic::Events => SCHEMA_EVENT,
        }
    }

    /// The ros2msg text recorded in the file: the message body, then its dependency.
    pub fn schema_text(self) -> String {
        let body = match self {
            Topic::Control => CONTROL_BODY,
            Topic::Timing => TIMING_BODY,
            Topic::Histogram => HISTOGRAM_BODY,
            Topic::Frames => FRAME_BODY,
            Topic::Events => EVENT_BODY,
        };
        format!("{body}{TIME_DEPENDENCY}")
    }

    pub fn from_schema_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.schema_name() == name)
    }
}

fn stamp(w: &mut CdrWriter, t_unix_ns: u64) {
    // builtin_interfaces/Time has an int32 second count: it saturates in 2038, like ROS 2.
    let sec = i32::try_from(t_unix_ns / 1_000_000_000).unwrap_or(i32::MAX);
    w.i32(sec).u32((t_unix_ns % 1_000_000_000) as u32);
}

fn read_stamp(r: &mut CdrReader<'_>) -> Result<u64, CdrError> {
    let sec = r.i32("stamp.sec")?;
    let nsec = r.u32("stamp.nanosec")?;
    Ok((sec.max(0) as u64) * 1_000_000_000 + u64::from(nsec))
}

/// Log time of a cycle: its nominal time on the run's wall-clock axis.
pub fn cycle_time_unix_ns(anchor: &ClockAnchor, period_ns: u64, cycle: u64) -> u64 {
    anchor
        .cycle0_unix_ns
        .saturating_add(cycle.saturating_mul(period_ns))
}

pub(crate) fn encode_cycle(w: &mut CdrWriter, t_unix_ns: u64, r: &CycleRecord) {
    w.begin();
    stamp(w, t_unix_ns);
    w.u64(r.cycle)
        .f64(r.t_s)
        .f64(r.ref_position_m)
        .f64(r.ref_velocity_m_s)
        .f64(r.position_m)
        .f64(r.error_m)
        .f64(r.x2_hat_m_s)
        .f64(r.x3_hat_m_s2)
        .f64(r.x4_hat_m_s3)
        .f64(r.true_disturbance_m_s3)
        .f64(r.pilot_command_v)
        .bool(r.enabled)
        .bool(r.stale);
    // every message carries every field of the schema (external decoders read them all); a
    // record made outside a command sample (the live views' fixtures) has no core view: zeros
    let c = r.core.unwrap_or_default();
    w.u32(c.flags)
        .u64(c.skipped_total)
        .u32(c.consecutive_missed)
        .u8(r.axis);
}

pub(crate) fn decode_cycle(data: &[u8]) -> Result<CycleRecord, CdrError> {
    let mut r = CdrReader::new(data)?;
    read_stamp(&mut r)?;
    Ok(CycleRecord {
        cycle: r.u64("cycle")?,
        t_s: r.f64("t_s")?,
        ref_position_m: r.f64("ref_position_m")?,
        ref_velocity_m_s: r.f64("ref_velocity_m_s")?,
        position_m: r.f64("position_m")?,
        error_m: r.f64("error_m")?,
        x2_hat_m_s: r.f64("x2_hat_m_s")?,
        x3_hat_m_s2: r.f64("x3_hat_m_s2")?,
        x4_hat_m_s3: r.f64("x4_hat_m_s3")?,
        true_disturbance_m_s3: r.f64("true_disturbance_m_s3")?,
        pilot_command_v: r.f64("pilot_command_v")?,
        enabled: r.bool("enabled")?,
        stale: r.bool("stale")?,
        core: decode_core_cycle(&mut r)?,
        // a log written before axes has none: its one axis
        axis: match r.u8("axis") {
            Ok(a) => a,
            Err(CdrError::Short { .. }) => 0,
            Err(e) => return Err(e),
        },
    })
}

/// The core's view of a `/control` message; a message that ends before it (a log written
/// before it was recorded) has none.
fn decode_core_cycle(r: &mut CdrReader<'_>) -> Result<Option<CoreCycle>, CdrError> {
    let flags = match r.u32("core_flags") {
        Ok(v) => v,
        Err(CdrError::Short { .. }) => return Ok(None),
        Err(e) => return Err(e),
    };
    Ok(Some(CoreCycle {
        flags,
        skipped_total: r.u64("skipped_total")?,
        consecutive_missed: r.u32("consecutive_missed")?,
    }))
}

pub(crate) fn encode_timing(w: &mut CdrWriter, t_unix_ns: u64, r: &TimingRecord) {
    w.begin();
    stamp(w, t_unix_ns);
    w.u64(r.t_monotonic_ns)
        .u64(r.cycle)
        .u32(r.cycles_in_batch)
        .u64(r.wake_latency_ns)
        .u64(r.wake_latency_max_ns)
        .u64(r.exec_ns)
        .u64(r.exec_max_ns)
        .u64(r.overruns_total)
        .u64(r.missed_feedback_total);
    for t in r.hops.path() {
        w.u64(t);
    }
}

pub(crate) fn decode_timing(data: &[u8]) -> Result<TimingRecord, CdrError> {
    let mut r = CdrReader::new(data)?;
    read_stamp(&mut r)?;
    Ok(TimingRecord {
        t_monotonic_ns: r.u64("monotonic_ns")?,
        cycle: r.u64("cycle")?,
        cycles_in_batch: r.u32("cycles_in_batch")?,
        wake_latency_ns: r.u64("wake_latency_ns")?,
        wake_latency_max_ns: r.u64("wake_latency_max_ns")?,
        exec_ns: r.u64("exec_ns")?,
        exec_max_ns: r.u64("exec_max_ns")?,
        overruns_total: r.u64("overruns_total")?,
        missed_feedback_total: r.u64("missed_feedback_total")?,
        hops: decode_hops(&mut r)?,
    })
}

/// The round-trip stamps of a `/timing` message; a message that ends before them (a log
/// written before they were added) has none.
fn decode_hops(r: &mut CdrReader<'_>) -> Result<HopStamps, CdrError> {
    let mut p = [0u64; 9];
    for (i, (slot, name)) in p.iter_mut().zip(HopStamps::NAMES).enumerate() {
        match r.u64(name) {
            Ok(v) => *slot = v,
            Err(CdrError::Short { .. }) if i == 0 => return Ok(HopStamps::default()),
            Err(e) => return Err(e),
        }
    }
    let [t_sched_ns, t_wake_ns, t_sync_tx_ns, t_can_rx_ns, t_ipc_tx_ns, t_feedback_rx_ns, t_cmd_tx_ns, t_cmd_rx_ns, t_pilot_tx_ns] =
        p;
    Ok(HopStamps {
        t_sched_ns,
        t_wake_ns,
        t_sync_tx_ns,
        t_can_rx_ns,
        t_ipc_tx_ns,
        t_feedback_rx_ns,
        t_cmd_tx_ns,
        t_cmd_rx_ns,
        t_pilot_tx_ns,
    })
}

pub(crate) fn encode_histogram(w: &mut CdrWriter, t_unix_ns: u64, r: &HistogramRecord) {
    w.begin();
    stamp(w, t_unix_ns);
    w.u64(r.t_monotonic_ns)
        .u64(r.cycle)
        .u8(r.kind.code())
        .u64(r.total_count)
        .u64(r.sum_ns)
        .u64(r.min_ns)
        .u64(r.max_ns)
        .u64_seq(&r.bin_lower_ns)
        .u64_seq(&r.bin_upper_ns)
        .u64_seq(&r.counts);
}

pub(crate) fn decode_histogram(data: &[u8]) -> Result<HistogramRecord, CdrError> {
    let mut r = CdrReader::new(data)?;
    read_stamp(&mut r)?;
    let t_monotonic_ns = r.u64("monotonic_ns")?;
    let cycle = r.u64("cycle")?;
    let kind_code = r.u8("kind")?;
    let kind = HistogramKind::from_code(kind_code).ok_or(CdrError::BadValue {
        field: "kind",
        value: u64::from(kind_code),
    })?;
    Ok(HistogramRecord {
        t_monotonic_ns,
        cycle,
        kind,
        total_count: r.u64("total_count")?,
        sum_ns: r.u64("sum_ns")?,
        min_ns: r.u64("min_ns")?,
        max_ns: r.u64("max_ns")?,
        bin_lower_ns: r.u64_seq("bin_lower_ns")?,
        bin_upper_ns: r.u64_seq("bin_upper_ns")?,
        counts: r.u64_seq("counts")?,
    })
}

pub(crate) fn encode_frame(w: &mut CdrWriter, t_unix_ns: u64, r: &FrameRecord) {
    w.begin();
    stamp(w, t_unix_ns);
    w.u64(r.t_monotonic_ns)
        .u8(r.direction.code())
        .u32(r.id)
        .bool(r.extended)
        .bool(r.rtr)
        .bool(r.error_frame)
        .bool(r.fd)
        .u8(r.dlc)
        .bytes_seq(r.data());
}

pub(crate) fn decode_frame(data: &[u8]) -> Result<FrameRecord, CdrError> {
    let mut r = CdrReader::new(data)?;
    read_stamp(&mut r)?;
    let t_monotonic_ns = r.u64("monotonic_ns")?;
    let dir_code = r.u8("direction")?;
    let direction = Direction::from_code(dir_code).ok_or(CdrError::BadValue {
        field: "direction",
        value: u64::from(dir_code),
    })?;
    let id = r.u32("id")?;
    let flags = FrameFlags {
        extended: r.bool("extended")?,
        rtr: r.bool("rtr")?,
        error_frame: r.bool("error_frame")?,
        fd: r.bool("fd")?,
    };
    let dlc = r.u8("dlc")?;
    let payload = r.bytes_seq("data")?;
    FrameRecord::new(t_monotonic_ns, direction, id, flags, dlc, payload).map_err(|e| {
        CdrError::BadValue {
            field: "data",
            value: e.len as u64,
        }
    })
}

pub(crate) fn encode_event(w: &mut CdrWriter, t_unix_ns: u64, r: &EventRecord) {
    w.begin();
    stamp(w, t_unix_ns);
    w.u64(r.t_monotonic_ns)
        .u64(r.cycle)
        .u8(r.level as u8)
        .string(r.code.as_str())
        .string(&r.text);
}

pub(crate) fn decode_event(data: &[u8]) -> Result<EventRecord, CdrError> {
    let mut r = CdrReader::new(data)?;
    read_stamp(&mut r)?;
    let t_monotonic_ns = r.u64("monotonic_ns")?;
    let cycle = r.u64("cycle")?;
    let level_code = r.u8("level")?;
    let level = EventLevel::from_code(level_code).ok_or(CdrError::BadValue {
        field: "level",
        value: u64::from(level_code),
    })?;
    Ok(EventRecord {
        t_monotonic_ns,
        cycle,
        level,
        code: EventCode::parse(&r.string("code")?),
        text: r.string("text")?,
    })
}
