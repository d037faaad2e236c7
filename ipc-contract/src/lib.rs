//! The contract between the core and the daemon, compiled into both: the `#[repr(C)]` payloads,
//! flags, event ids, services, loop statistics, the core's arguments and summary, the clock.
//!
//! The services are opened through one opener ([`Services::open`]) so that both sides' settings
//! always match; the bench clock is `timing`'s, re-exported ([`monotonic_ns`]).
//!
//! Per bench `<id>` there are four publish-subscribe services and two event services:
//!
//! | service                      | payload      | publisher | subscriber | event id       |
//! |------------------------------|--------------|-----------|------------|----------------|
//! | `spoolbench/<id>/cycle`      | [`CycleStart`] | core    | daemon     | `CYCLE_START`  |
//! | `spoolbench/<id>/feedback`   | [`Feedback`]   | daemon  | core       | `FEEDBACK`     |
//! | `spoolbench/<id>/command`    | [`Command`]    | core    | daemon     | `COMMAND`      |
//! | `spoolbench/<id>/stats`      | [`CoreStats`]  | core    | daemon     | `STATS`        |
//! | `spoolbench/<id>/to_daemon`  | event        | core notifies, daemon listens              |
//! | `spoolbench/<id>/to_core`    | event        | daemon notifies, core listens              |
//!
//! Feedback and Command carry 1..=[`MAX_AXES`] axes (the valve's main spools), all sampled and
//! commanded in the same cycle under one CycleStart / Sync.
//!
//! Every sample carries the cycle counter k (grid index, t_k = t_0 + k T) and the run id, so a
//! receiver sees gaps and a restarted core. All timestamps are CLOCK_MONOTONIC nanoseconds
//! ([`monotonic_ns`], one clock for every process on the host), so a benchmark can break the
//! round trip down by hop: `CycleStart.t_tx_ns -> Feedback.t_sync_tx_ns` (daemon wake + Sync
//! on the bus), `-> Feedback.t_can_rx_ns` (bus + valve), `-> Feedback.t_ipc_tx_ns` (daemon),
//! `-> Command.t_feedback_rx_ns` (iceoryx2 to the core), `-> Command.t_cmd_tx_ns` (controller),
//! and the daemon's own receive and CAN transmit times of the command.
//!
//! Liveness: the event services emit `NOTIFIER_CREATED`, `NOTIFIER_DROPPED` (clean exit) and
//! `NOTIFIER_DEAD` (a crashed peer whose resources were cleaned up) to the listeners. Both sides
//! clean up dead nodes when they open their ports ([`create_node`]), so a killed process never
//! blocks the next start.
//!
//! The two halves of the ports live with their process: `CorePorts` in `rt-core`, `DaemonPorts`
//! in `daemon`; both open the services through [`Services::open`], so their settings match.

pub mod axes;
pub mod axis_args;
pub mod payload;
pub mod process;
pub mod services;
pub mod stats;

pub use axes::{check_axis_count, Axes, MAX_AXES};
pub use axis_args::AxisArgs;
pub use payload::{
    command_flags, feedback_flags, AxisCommand, Command, CoreStats, CycleStart, Feedback,
};
pub use process::{
    default_run_id, stimulus_limits, ControllerDesign, CoreArgs, CoreRun, CoreSummary, StopReason,
};
pub use services::{
    core_node_name, create_node, daemon_node_name, event, service_name, validate_bench_id,
    wait_listener, HotPathError, Ipc, IpcError, Services, DAEMON_BUFFER, FEEDBACK_BUFFER,
    STATS_BUFFER,
};
pub use stats::{DurationHistogram, LatencySummary, LoopStats};
pub use timing::monotonic_ns;
