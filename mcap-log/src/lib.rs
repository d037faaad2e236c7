//! The MCAP run log: one file per run with the control cycles, core timing, every raw CAN frame
//! and the events, as ros2msg schemas with CDR messages, plus metadata and a summary.
//!
//! # File layout
//!
//! - Metadata records at the start: `spoolbench.run` (scenario, clock anchor), `spoolbench.config`
//!   (the whole TOML), `spoolbench.controller` and `spoolbench.plant` (parameters as JSON and as
//!   flattened keys), `spoolbench.software` (version, git revision), `spoolbench.host` (host name,
//!   kernel, clock source), `spoolbench.extra`.
//! - Channels (all `ros2msg` schemas, `cdr` messages, schema names `spoolbench_msgs/msg/*`):
//!   `/control` (one message per cycle), `/timing` (per cycle or per batch), `/timing/histogram`
//!   (cumulative snapshots), `/can/frames` (every frame, rx and tx), `/events`.
//! - A `spoolbench.summary` metadata record after the last message, then the MCAP summary and
//!   footer. A file without both is incomplete (the run did not end cleanly).
//!
//! # Times
//!
//! `log_time` = `publish_time` = the `stamp` field = ns since the Unix epoch on one axis:
//! CLOCK_MONOTONIC offset by the [`ClockAnchor`] read at cycle 0, i.e.
//! `cycle0_unix_ns + (t_monotonic - cycle0_monotonic_ns)`, so that NTP steps during a run do not
//! bend it. `/control` messages are stamped with their cycle's nominal time
//! `cycle0_unix_ns + cycle * period_ns`; every other record with its own CLOCK_MONOTONIC time
//! (also stored verbatim in its `monotonic_ns` field).
//!
//! # Durability
//!
//! The writer runs on its own thread fed by a bounded queue: logging never waits (a full queue
//! drops the record and counts it; the count goes into the summary). Chunks are closed, written
//! and (by default) fsynced at least every [`LogOptions::flush_interval`], and a chunk reaches the
//! file only when it is complete, so after a SIGKILL every chunk on disk is whole and
//! [`read_run`] reads them all and reports the file incomplete.

//!
//! # Writing one (as the daemon does)
//!
//! ```no_run
//! # use mcap_log::*;
//! # fn demo(cmd: &ipc_contract::Command, summary: RunSummary) -> Result<(), LogError> {
//! let timing = timing::RunTiming::new(5000.0).unwrap();
//! let mut meta = RunMetadata::new(RunInfo::new("run", 3, "C1", &timing, 1.0, 10.0));
//! meta.clock = ClockAnchor::now(); // better: both clocks read at the core's cycle 0
//! let log = RunLog::create("run.mcap".as_ref(), &meta)?;
//! let handle = log.handle(); // Clone into each tokio task; log_* never blocks
//! handle.log_cycle(&CycleRecord::from_command(cmd, &timing));
//! handle.log_timing(&TimingRecord::from_command(cmd));
//! // ... frames, events, histograms; then, at the end (blocking: use spawn_blocking):
//! let stats = log.finish(&summary)?;
//! # Ok(()) }
//! ```

mod cdr;
mod metadata;
mod reader;
mod records;
mod run_info;
mod schema;
mod writer;

use std::path::PathBuf;

pub use cdr::CdrError;
pub use metadata::{
    META_CONFIG, META_CONTROLLER, META_EXTRA, META_HOST, META_PLANT, META_RUN, META_SOFTWARE,
    META_SUMMARY,
};
pub use reader::{
    can_id_text, read_run, Completeness, CycleStats, FrameIdStats, FrameStats, RunFile,
    SummaryComparison,
};
pub use records::{
    CoreCycle, CycleRecord, Direction, EventCode, EventLevel, EventRecord, FrameFlags, FrameRecord,
    FrameTooLong, HistogramKind, HistogramRecord, HopStamps, TimingRecord, MAX_FRAME_DATA,
};
pub use run_info::{
    monotonic_now_ns, ClockAnchor, HostInfo, HotPathWaits, RunInfo, RunMetadata, RunSummary,
    SoftwareInfo, Verdict,
};
pub use schema::{
    cycle_time_unix_ns, Topic, MESSAGE_ENCODING, SCHEMA_CONTROL, SCHEMA_ENCODING, SCHEMA_EVENT,
    SCHEMA_FRAME, SCHEMA_HISTOGRAM, SCHEMA_TIMING, TOPIC_CONTROL, TOPIC_EVENTS, TOPIC_FRAMES,
    TOPIC_HISTOGRAM, TOPIC_TIMING,
};
pub use writer::{LogCompression, LogHandle, LogOptions, LogStats, RunLog};

/// The git revision of this build ("unknown" outside a git checkout), recorded in every log's
/// `spoolbench.software` metadata (`build.rs`).
pub const GIT_REVISION: &str = env!("SPOOLBENCH_GIT_REVISION");

/// Everything that can go wrong writing or reading a run log; each names the file. The
/// underlying cause is the error's `source()` (print with `{:#}` in anyhow, or walk the chain).
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("cannot create run log {path}")]
    Create {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write run log {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    #[error("cannot start the writer thread of run log {path}")]
    Spawn {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the writer thread of run log {path} panicked")]
    WriterPanicked { path: PathBuf },
    #[error("cannot read run log {path}")]
    Open {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP file: {problem}")]
    NotMcap { path: PathBuf, problem: String },
    #[error("{path}: metadata record `{record}`, key `{key}`: {problem}")]
    BadMetadata {
        path: PathBuf,
        record: String,
        key: String,
        problem: String,
    },
    #[error("{path}: message {index} on {topic} cannot be decoded")]
    BadMessage {
        path: PathBuf,
        /// Topic and schema name, "/control (spoolbench_msgs/msg/ControlCycle)".
        topic: String,
        index: u64,
        #[source]
        source: Box<CdrError>,
    },
}
