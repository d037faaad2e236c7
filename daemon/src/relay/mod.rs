//! The relay between the core (iceoryx2) and the device (the bus) as a state machine without
//! I/O: no tokio, no transport, no iceoryx2, no file, no clock read. Every input takes the time
//! as a value (`now_ns`, CLOCK_MONOTONIC, or a virtual clock in tests); every output is polled.
//! It holds the run in progress, its supervision (the trigger ledger and lost-frame gaps, the
//! stuck-sensor check, the safe-state latch), its counters and its verdict. How a device is
//! driven is its [`DeviceProfile`]; the shell around it is `crate::bridge`.
//!
//! # Driving it
//!
//! Inputs: [`Relay::on_cycle_start`], [`Relay::on_frame`], [`Relay::on_command`] (the forward
//! path, `forward.rs`), [`Relay::on_stats`], the run's life ([`Relay::start_run`],
//! [`Relay::core_started`], [`Relay::on_core`], [`Relay::stop`], [`Relay::rearm`],
//! [`Relay::end_run`], `ending.rs`; [`Relay::abandon_closing`] when the shell cannot wait for
//! the device's end-of-run steps), [`Relay::on_timeout`], [`Relay::on_foreign_datagrams`]
//! (`lifecycle.rs`).
//!
//! After each input, drain the outputs in this order until all are empty:
//! 1. [`Relay::poll_feedback`] (the core is waiting: publish it first),
//! 2. [`Relay::poll_transmit`], each frame sent and then reported with
//!    [`Relay::on_transmitted`] (its send time and whether the transport took it) before the
//!    next poll: a run ends when its last safe command has left and its device's end-of-run
//!    steps are done (they are logged in the run), and a cycle is logged once its command has,
//! 3. [`Relay::poll_log`] (records for the run's MCAP and the live views),
//! 4. [`Relay::poll_action`] (start or signal the core, finish the run's log),
//!
//! then set one timer to [`Relay::poll_timeout`] and read [`Relay::poll_status`]. The queues are
//! allocated once; on the per-cycle path nothing allocates, locks or logs (events, whose texts
//! allocate, are rare and capped per run).

pub mod any;
#[cfg(test)]
mod canopen_test_bus;
pub mod cia301;
pub mod cia401;
pub mod cia408;
mod ending;
mod forward;
mod lifecycle;
mod pdo_data;
pub mod profile;
pub mod run;
pub mod spoolbench;
pub mod supervision;

#[cfg(test)]
mod tests;

use std::collections::VecDeque;

use can_protocol::{CanFrame, ValveState};
use ipc_contract::Feedback;
use mcap_log::{CycleRecord, TimingRecord};
use mcap_log::{
    Direction, EventCode, EventLevel, EventRecord, FrameFlags, FrameRecord, HistogramRecord,
    RunSummary,
};

use crate::config::Supervision;
use crate::scenario::RunResult;

pub use lifecycle::CoreEvent;
pub use profile::DeviceProfile;
pub use run::{EndReason, RunRequest};

use run::RunState;
use supervision::SyncLedger;

/// Cycle-indexed tables keep this many cycles (by cycle % SLOTS, the bus's 8-bit cycle field).
const SLOTS: usize = 256;
/// Capacity of the output queues: one input produces far fewer records than this, and the
/// shell drains them after each input, so they never grow.
const QUEUE_CAPACITY: usize = 64;

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("a run is in progress: {0}")]
    Busy(String),
    #[error("run log {0} exists already (pick another name)")]
    Exists(std::path::PathBuf),
    #[error("{0}")]
    Failed(String),
}

/// Why a latched safe state could not be cleared.
#[derive(Debug, thiserror::Error)]
pub enum RearmError {
    #[error("no run in progress")]
    NoRun,
    #[error("run {0}: the safe state is not latched (nothing to re-arm)")]
    NotLatched(String),
    #[error("run {0}: the core still commands its safe state (no valid feedback): re-arm once the valve answers again")]
    StillSafe(String),
}

/// What a frame to send is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxKind {
    /// The trigger of cycle `cycle` (its send time is the cycle's Sync stamp).
    Trigger { cycle: u64 },
    /// The command of cycle `cycle` (its send time is the cycle's last hop).
    Command { cycle: u64 },
    /// A safe command, or the disabled command that starts a run.
    Safe,
    /// The run's last frame: the run ends once it has been sent.
    Final,
    /// The profile's own (bring-up, heartbeat).
    Device,
}

/// A frame to send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transmit {
    pub frame: CanFrame,
    pub kind: TxKind,
}

/// A record for the run's log.
#[derive(Debug, Clone, PartialEq)]
pub enum LogRecord {
    /// One control cycle (`/control`, `/timing`): a per-cycle record, also the live views'.
    Cycle(CycleRecord, TimingRecord),
    /// The same cycle of a further axis (1..) of a multi-axis run (`/control`), right after
    /// axis 0's `Cycle`.
    AxisCycle(CycleRecord),
    /// A frame received or sent (`/can/frames`): a per-cycle record.
    Frame(FrameRecord),
    /// `/events`, with the text for the daemon's own log.
    Event(EventRecord),
    /// `/timing/histogram`.
    Histogram(HistogramRecord),
}

/// A signal for the run's core process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CoreSignal {
    /// End cleanly (it sends its FINAL command and final statistics).
    Terminate,
    /// Now (it hangs, or the run is over for it).
    Kill,
}

/// What the shell must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// The device is ready: start the run's core, then report [`Relay::core_started`] or
    /// [`Relay::core_spawn_failed`].
    StartCore,
    SignalCore(CoreSignal),
    /// The run is over: finish its log with the summary, publish the result. The relay is idle.
    RunEnded(Box<RunEnd>),
}

/// The end of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    pub reason: EndReason,
    /// The run's core was started: a run without one failed to start.
    pub started: bool,
    pub summary: RunSummary,
    /// The API's result (its `mcap` and `log_records_dropped` are the shell's to fill in).
    pub result: RunResult,
}

/// What `GET /status` shows of the relay.
#[derive(Debug, Clone, PartialEq)]
pub struct RelayStatus {
    /// The run in progress (bringing up, running or ending).
    pub current: Option<String>,
    /// The last cycle logged of it.
    pub cycle: Option<u64>,
    /// The device's state and fault, from its last frame saying so.
    pub valve: Option<(ValveState, &'static str)>,
    pub runs_completed: u64,
    /// Frames of other nodes since the relay started.
    pub foreign_frames_total: u64,
}

/// The daemon's stamps of the Feedback published for one cycle (the hops of its timing).
#[derive(Debug, Clone, Copy, Default)]
struct FeedbackSent {
    cycle: u64,
    t_sync_tx_ns: u64,
    t_can_rx_ns: u64,
    t_ipc_tx_ns: u64,
}

/// The relay: the device profile, the run in progress, the bus's cycle bookkeeping (which
/// outlives runs: a core's cycles need not start at 0), and the output queues.
pub struct Relay<P: DeviceProfile> {
    profile: P,
    supervision: Supervision,
    run: Option<RunState>,
    /// The last cycle triggered.
    last_trigger: Option<u64>,
    /// The triggers sent, numbered: a device frame's cycle maps to "the n-th trigger".
    ledger: SyncLedger,
    trigger_tx_ns: Box<[u64; SLOTS]>,
    /// The cycle whose feedback was forwarded, per slot (forwarded once).
    forwarded: Box<[u64; SLOTS]>,
    fed: Box<[FeedbackSent; SLOTS]>,
    /// The cycle whose command the core sent without its feedback, per slot.
    commanded_without: Box<[u64; SLOTS]>,
    /// The device's stream that carries the feedback (learnt from its first frame).
    feedback_stream: Option<profile::Stream>,
    valve: Option<(ValveState, &'static str)>,
    foreign_total: u64,
    /// The transport's count of strangers' datagrams, as last reported.
    foreign_datagrams_total: u64,
    runs_completed: u64,
    transmits: VecDeque<Transmit>,
    in_flight: Option<Transmit>,
    feedback: Option<Feedback>,
    log: VecDeque<LogRecord>,
    actions: VecDeque<Action>,
    status_changed: bool,
}

/// The device state's name and fault, for events and status.
pub const NO_FAULT: &str = "None";

fn slot(cycle: u64) -> usize {
    (cycle % SLOTS as u64) as usize
}

fn frame_record(t_ns: u64, dir: Direction, frame: &CanFrame) -> Option<FrameRecord> {
    let flags = FrameFlags {
        extended: frame.id().is_extended(),
        rtr: frame.is_remote(),
        error_frame: frame.is_error(),
        fd: frame.is_fd(),
    };
    FrameRecord::new(
        t_ns,
        dir,
        frame.id().raw(),
        flags,
        frame.len() as u8,
        frame.data(),
    )
    .ok()
}

impl<P: DeviceProfile> Relay<P> {
    /// An idle relay driving devices through `profile`, supervising runs as `supervision` says.
    pub fn new(profile: P, supervision: Supervision) -> Self {
        let strides = std::array::from_fn(|i| profile.stream_every(profile::Stream(i as u8)));
        Self {
            ledger: SyncLedger::with_strides(strides),
            profile,
            supervision,
            run: None,
            last_trigger: None,
            trigger_tx_ns: Box::new([0; SLOTS]),
            forwarded: Box::new([u64::MAX; SLOTS]),
            fed: Box::new([FeedbackSent::default(); SLOTS]),
            commanded_without: Box::new([u64::MAX; SLOTS]),
            feedback_stream: None,
            valve: None,
            foreign_total: 0,
            foreign_datagrams_total: 0,
            runs_completed: 0,
            transmits: VecDeque::with_capacity(QUEUE_CAPACITY),
            in_flight: None,
            feedback: None,
            log: VecDeque::with_capacity(QUEUE_CAPACITY),
            actions: VecDeque::with_capacity(8),
            status_changed: true,
        }
    }

    pub fn profile(&self) -> &P {
        &self.profile
    }

    /// Whether a run is in progress (from its start to its `RunEnded`).
    pub fn is_busy(&self) -> bool {
        self.run.is_some()
    }

    /// The run in progress's name.
    pub fn current_run(&self) -> Option<&str> {
        self.run.as_ref().map(|r| r.req.name.as_str())
    }

    /// The Feedback to publish to the core now, stamped `now_ns` as its send time.
    #[must_use]
    pub fn poll_feedback(&mut self, now_ns: u64) -> Option<Feedback> {
        let mut fb = self.feedback.take()?;
        fb.t_ipc_tx_ns = now_ns;
        self.fed[slot(fb.cycle)] = FeedbackSent {
            cycle: fb.cycle,
            t_sync_tx_ns: fb.t_sync_tx_ns,
            t_can_rx_ns: fb.t_can_rx_ns,
            t_ipc_tx_ns: now_ns,
        };
        Some(fb)
    }

    /// The next frame to send; report it with [`Relay::on_transmitted`] before polling again.
    #[must_use]
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        debug_assert!(self.in_flight.is_none(), "on_transmitted not called");
        let tx = self.transmits.pop_front()?;
        self.in_flight = Some(tx);
        Some(tx)
    }

    /// The frame last polled was handed to the transport at `t_tx_ns` (stamped before the
    /// send: the answer may come before the send returns); `sent`: the transport took it.
    pub fn on_transmitted(&mut self, t_tx_ns: u64, sent: bool) {
        let Some(tx) = self.in_flight.take() else {
            return;
        };
        if self.run.is_some() {
            if let Some(rec) = frame_record(t_tx_ns, Direction::Tx, &tx.frame) {
                self.log.push_back(LogRecord::Frame(rec));
            }
        }
        match tx.kind {
            TxKind::Trigger { cycle } => {
                self.trigger_tx_ns[slot(cycle)] = t_tx_ns;
                // a trigger the transport refused never reached the bus: no answer is due
                if sent {
                    self.ledger.sent(cycle);
                }
                if let Some(run) = &mut self.run {
                    if sent {
                        run.counts.missed.triggers_sent += 1;
                        let seq = self.ledger.sent_total();
                        run.valve.first_trigger_seq.get_or_insert(seq);
                        run.counts.missed.last_trigger_seq = seq;
                    } else {
                        run.counts.missed.triggers_unsent += 1;
                    }
                }
            }
            TxKind::Command { cycle } => self.cycle_sent(cycle, if sent { t_tx_ns } else { 0 }),
            TxKind::Final => {
                self.finish_run(t_tx_ns);
                // what the profile sends when a run ends (e.g. a CANopen valve disabled by SDO)
                self.settle(t_tx_ns);
            }
            TxKind::Safe | TxKind::Device => {}
        }
    }

    /// The next record for the run's log.
    #[must_use]
    pub fn poll_log(&mut self) -> Option<LogRecord> {
        self.log.pop_front()
    }

    /// The next thing the shell must do.
    #[must_use]
    pub fn poll_action(&mut self) -> Option<Action> {
        self.actions.pop_front()
    }

    /// The status, when it changed (a run started or ended, the device's state changed) since
    /// the last poll; [`Relay::status`] reads it at any time (e.g. for the cycle number).
    #[must_use]
    pub fn poll_status(&mut self) -> Option<RelayStatus> {
        std::mem::take(&mut self.status_changed).then(|| self.status())
    }

    pub fn status(&self) -> RelayStatus {
        RelayStatus {
            current: self.run.as_ref().map(|r| r.req.name.clone()),
            cycle: self.run.as_ref().and_then(|r| r.last_cycle),
            valve: self.valve,
            runs_completed: self.runs_completed,
            foreign_frames_total: self.foreign_total,
        }
    }

    /// Queues `frames` to send, the last one as `last` and any before it as the profile's.
    fn queue(&mut self, frames: &profile::Frames, last: TxKind) {
        let n = frames.as_slice().len();
        for (i, &frame) in frames.as_slice().iter().enumerate() {
            let kind = if i + 1 == n { last } else { TxKind::Device };
            self.transmits.push_back(Transmit { frame, kind });
        }
    }

    /// An event of the run in progress (none without a run).
    fn event(&mut self, now_ns: u64, cycle: u64, level: EventLevel, code: EventCode, text: String) {
        if self.run.is_none() {
            return;
        }
        self.log.push_back(LogRecord::Event(EventRecord {
            t_monotonic_ns: now_ns,
            cycle,
            level,
            code,
            text,
        }));
    }

    /// The run's current cycle (0 without a run).
    fn cycle_now(&self) -> u64 {
        self.run.as_ref().map_or(0, RunState::cycle_now)
    }

    /// Takes in what the profile produced on its own after an input.
    fn settle(&mut self, now_ns: u64) {
        while let Some(frame) = self.profile.poll_transmit() {
            self.transmits.push_back(Transmit {
                frame,
                kind: TxKind::Device,
            });
        }
        while let Some(ev) = self.profile.poll_event() {
            self.on_device_event(now_ns, ev);
        }
        if let Some(result) = self.profile.poll_bring_up() {
            self.on_bring_up(now_ns, result);
        }
        self.complete_if_closed();
    }
}
