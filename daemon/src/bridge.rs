//! The bridge task: one tokio task owns the CAN transport and the run in progress. It turns the
//! core's CycleStart(k) into Sync(k) and Command(k) into PilotCommand(k), the valve's
//! ValveFeedback(k) into the core's Feedback(k), logs everything to the run's MCAP file, and
//! supervises the core (a core that dies, hangs or exits early gets the valve commanded to its
//! safe state and the run finished).

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::daemon_ports::CoreLiveness;
use analysis::RunSummary as SimRow;
use analysis::{MetricsAccumulator, DEFAULT_TRANSIENT_S};
use can_protocol::codec::{
    DecodeError, Decoder, Encoder, FaultCode, Message, MessageKind, PilotCommand, Sync,
    ValvePressures, ValveState,
};
use can_protocol::transport::realtime_ns;
use can_protocol::{unwrap_cycle, AnyTransport, CanFrame, CanTransport, Received};
use ipc_contract::monotonic_ns;
use ipc_contract::{command_flags, feedback_flags, Command, CoreStats, CycleStart, Feedback};
use tokio::sync::{mpsc, oneshot};

use super::config::BenchConfig;
use super::ipc_side::{FromIpc, IpcSide};
use super::launch;
use super::live::{LiveFeed, LiveHub};
use super::scenario::{RunResult, Status, ValidScenario};
use super::supervision::{FrameGaps, Rejected, StuckDetector, SyncLedger};
use mcap_log::{
    ClockAnchor, CycleRecord, Direction, EventCode, EventLevel, EventRecord, FrameFlags,
    FrameRecord, HistogramRecord, LogHandle, RunInfo, RunLog, RunMetadata, RunSummary,
    TimingRecord, Verdict,
};

/// After the core's FINAL command, how long to wait for its final statistics.
const FINAL_STATS_GRACE: Duration = Duration::from_secs(1);
/// Beyond the scenario's duration, how long a run may take before it is ended as hung.
const RUN_OVERTIME: Duration = Duration::from_secs(30);
/// How long a daemon shutdown waits for the run in progress to end cleanly.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(3);
/// Per-kind cap on events logged for repetitive conditions (late/rejected frames); the rest
/// are counted in the summary only.
const MAX_REPEATED_EVENTS: u64 = 100;

/// Requests to the bridge (from the API, the core's process watcher and the signal handler).
#[derive(Debug)]
pub enum Ctl {
    Start(
        Box<ValidScenario>,
        oneshot::Sender<Result<(String, PathBuf), StartError>>,
    ),
    Stop(oneshot::Sender<Option<String>>),
    /// The explicit command that clears a latched safe state of the run in progress.
    Rearm(oneshot::Sender<Result<String, RearmError>>),
    CoreExited {
        name: String,
        how: String,
        stdout: String,
    },
    Shutdown(oneshot::Sender<()>),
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

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("a run is in progress: {0}")]
    Busy(String),
    #[error("run log {0} exists already (pick another name)")]
    Exists(PathBuf),
    #[error("{0}")]
    Failed(String),
}

struct ActiveRun {
    sc: ValidScenario,
    run_id: u64,
    period_s: f64,
    mcap: PathBuf,
    log: RunLog,
    handle: LogHandle,
    metrics: MetricsAccumulator,
    core_pid: Option<u32>,
    core_exited: bool,
    started: Instant,
    first_cycle_seen: bool,
    final_cmd_at: Option<Instant>,
    final_stats: Option<Box<CoreStats>>,
    stop_requested: bool,
    cycles_logged: u64,
    last_cycle: Option<u64>,
    late_feedback: u64,
    rejected: u64,
    lost: u64,
    foreign: u64,
    /// The transport's `rx_foreign` when the run started, and the datagrams dropped since.
    foreign_datagrams_base: u64,
    foreign_datagrams: u64,
    /// Trips of the stuck-sensor check, and the check itself.
    sensor_stuck: u64,
    stuck: StuckDetector,
    /// Lost-frame accounting of ValveFeedback and ValvePressures (one per Sync each).
    feedback_gaps: FrameGaps,
    pressure_gaps: FrameGaps,
    alive_mismatches: u64,
    safe_commands: u64,
    missed_feedback: u64,
    overruns: u64,
    in_safe: bool,
    /// `latch_safe_state`: the safe state was entered, the valve stays disabled until re-armed.
    safe_latched: bool,
    /// Re-armed: the next feedback forwarded asks the core to reset its controller (it ran
    /// against a disabled valve while latched).
    reset_on_next_feedback: bool,
    stale: bool,
    valve_lost: bool,
    core_lost: bool,
    last_valve_rx: Instant,
    /// Events logged so far of: late frames, rejected frames, alive mismatches.
    /// Per-kind counts of logged repetitive events: late feedback, rejected frames, alive
    /// mismatches, refused commands.
    repeated_events: [u64; 4],
    /// Commands outside the bus's pilot range, refused (the valve got the safe command).
    refused_commands: u64,
    /// Decimated samples and the measured bus load for the live view.
    live: LiveFeed,
}

impl ActiveRun {
    fn event(&self, cycle: u64, level: EventLevel, code: EventCode, text: String) {
        match level {
            EventLevel::Warning | EventLevel::Error | EventLevel::Fatal => {
                tracing::warn!(run = %self.sc.name, cycle, code = code.as_str(), "{text}")
            }
            _ => tracing::info!(run = %self.sc.name, cycle, code = code.as_str(), "{text}"),
        }
        self.handle.log_event(&EventRecord {
            t_monotonic_ns: monotonic_ns(),
            cycle,
            level,
            code,
            text,
        });
    }

    fn cycle_now(&self) -> u64 {
        self.last_cycle.unwrap_or(0)
    }
}

/// The bridge: transport, codec state, the run in progress and the shared status.
pub struct Bridge {
    cfg: BenchConfig,
    config_text: String,
    transport: AnyTransport,
    encoder: Encoder,
    decoder: Decoder,
    ipc: IpcSide,
    ipc_batch: Vec<FromIpc>,
    status: Arc<Mutex<Status>>,
    ctl_tx: mpsc::UnboundedSender<Ctl>,
    run: Option<ActiveRun>,
    last_sync: Option<u64>,
    sync_tx_ns: Box<[u64; 256]>,
    /// The Syncs sent, numbered: valve frames' cycle fields map to them (lost-frame counts).
    syncs: SyncLedger,
    forwarded: Box<[u64; 256]>,
    pressures: Option<ValvePressures>,
    valve: Option<(ValveState, FaultCode)>,
    foreign_total: u64,
    runs_completed: u64,
    live: LiveHub,
    /// The transport's counters, read on the 20 ms tick (datagrams from strangers).
    transport_counters: Arc<can_protocol::transport::TransportCounters>,
}

fn frame_record(t_ns: u64, dir: Direction, frame: &CanFrame) -> Option<FrameRecord> {
    let flags = FrameFlags {
        extended: frame.id().is_extended(),
        rtr: frame.is_remote(),
        error_frame: frame.is_error(),
        fd: frame.is_fd(),
    };
    let dlc = frame.len() as u8;
    FrameRecord::new(t_ns, dir, frame.id().raw(), flags, dlc, frame.data()).ok()
}

/// CLOCK_REALTIME receive stamp of a transport mapped onto CLOCK_MONOTONIC.
fn rx_monotonic_ns(rx_realtime_ns: u64) -> u64 {
    let mono = monotonic_ns();
    let age = realtime_ns().saturating_sub(rx_realtime_ns);
    mono.saturating_sub(age)
}

/// Whether the core commands its safe state: SAFE_STATE without STALE. A STALE command
/// carrying SAFE_STATE is the core's initial command (the safe one) held through a miss at
/// the start of a run, not the safe state of a lost loop.
fn entered_safe_state(cmd: &Command) -> bool {
    cmd.flags & command_flags::SAFE_STATE != 0 && cmd.flags & command_flags::STALE == 0
}

/// The full cycle number of an 8-bit `Cycle` field, near the last Sync.
fn full_cycle(last_sync: u64, low: u8) -> u64 {
    let c32 = unwrap_cycle(last_sync as u32, low);
    last_sync.wrapping_add_signed(i64::from(c32.wrapping_sub(last_sync as u32) as i32))
}

impl Bridge {
    pub fn new(
        cfg: BenchConfig,
        config_text: String,
        transport: AnyTransport,
        ipc: IpcSide,
        status: Arc<Mutex<Status>>,
        ctl_tx: mpsc::UnboundedSender<Ctl>,
    ) -> Self {
        let live = LiveHub::new(cfg.live.max_rate_hz);
        let transport_counters = transport.counters();
        Self {
            live,
            transport_counters,
            cfg,
            config_text,
            transport,
            encoder: Encoder::new(),
            decoder: Decoder::new(),
            ipc,
            ipc_batch: Vec::with_capacity(64),
            status,
            ctl_tx,
            run: None,
            last_sync: None,
            sync_tx_ns: Box::new([0; 256]),
            syncs: SyncLedger::default(),
            forwarded: Box::new([u64::MAX; 256]),
            pressures: None,
            valve: None,
            foreign_total: 0,
            runs_completed: 0,
        }
    }

    /// Publishes the runs' live samples on `hub` (by default a hub of the bridge's own that
    /// nobody subscribes to).
    pub fn with_live_hub(mut self, hub: LiveHub) -> Self {
        self.live = hub;
        self
    }

    /// Runs until `Ctl::Shutdown`.
    pub async fn serve(mut self, mut ctl: mpsc::UnboundedReceiver<Ctl>) {
        let mut shutdown: Option<(Instant, oneshot::Sender<()>)> = None;
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                biased;
                r = self.ipc.notified() => {
                    if let Err(e) = r {
                        tracing::error!("iceoryx2 listener: {e}; the bench cannot work without it");
                        self.end_run("daemon error: iceoryx2 listener failed".into()).await;
                        return;
                    }
                    let mut batch = std::mem::take(&mut self.ipc_batch);
                    self.ipc.drain(&mut batch);
                    for m in batch.drain(..) {
                        self.on_ipc(m).await;
                    }
                    self.ipc_batch = batch;
                },
                r = self.transport.recv() => self.on_rx(r).await,
                c = ctl.recv() => match c {
                    Some(Ctl::Shutdown(done)) => {
                        if let Some(pid) = self.run.as_ref().and_then(|r| r.core_pid) {
                            // the core ends cleanly on SIGTERM; its final statistics end the run
                            launch::signal_pid(pid, libc::SIGTERM);
                        }
                        shutdown = Some((Instant::now() + SHUTDOWN_GRACE, done));
                    }
                    None => return,
                    Some(c) => self.on_ctl(c).await,
                },
                _ = tick.tick() => {
                    self.on_tick().await;
                    if let Some((deadline, _)) = &shutdown {
                        if self.run.is_none() || Instant::now() > *deadline {
                            self.end_run("stopped: daemon shutdown".into()).await;
                            if let Some((_, done)) = shutdown.take() {
                                let _ = done.send(());
                            }
                            return;
                        }
                    }
                }
            }
        }
    }

    async fn send(&mut self, msg: Message) -> Option<u64> {
        let frame = match self.encoder.encode(&msg) {
            Ok(f) => f,
            Err(e) => {
                tracing::error!("cannot encode {:?}: {e}", msg.kind());
                return None;
            }
        };
        // a frame's tx time is when it is handed to the transport: a stamp after the call can
        // come after the answer to the frame (the peer may run while this thread is preempted),
        // and the emulator stamps its sends the same way
        let t = monotonic_ns();
        let result = self.transport.send(&frame).await;
        if let Some(run) = &mut self.run {
            // a frame the transport refused never reached the bus
            if result.is_ok() {
                run.live.bus.count(t, &frame);
            }
            let per_cycle = self.cfg.log.per_cycle;
            if let Some(rec) = frame_record(t, Direction::Tx, &frame).filter(|_| per_cycle) {
                run.handle.log_frame(&rec);
            }
        }
        match result {
            Ok(()) => Some(t),
            Err(e) => {
                tracing::warn!("send {:?}: {e}", msg.kind());
                None
            }
        }
    }

    async fn send_safe_command(&mut self, why: &str) {
        let cycle = self.last_sync.unwrap_or(0);
        let cmd = PilotCommand::new(cycle as u32, false, 0.0).expect("0 V is representable");
        self.send(Message::PilotCommand(cmd)).await;
        if let Some(run) = &mut self.run {
            run.safe_commands += 1;
            run.event(
                cycle,
                EventLevel::Warning,
                EventCode::SafeState,
                format!("valve commanded to its safe state (disabled, 0 V): {why}"),
            );
        }
    }

    async fn on_ipc(&mut self, m: FromIpc) {
        match m {
            FromIpc::CycleStart(cs, _t_rx) => self.on_cycle_start(cs).await,
            FromIpc::Command(cmd, t_rx) => self.on_command(&cmd, t_rx).await,
            FromIpc::Stats(st) => self.on_stats(st).await,
            FromIpc::CoreConnected => tracing::info!("a core connected"),
            FromIpc::CoreDisconnected => tracing::info!("a core disconnected"),
            FromIpc::CoreDied => {
                self.core_lost("the core died (iceoryx2 cleaned up its remains)", false)
                    .await
            }
            FromIpc::CoreSilent {
                silent_for,
                liveness,
            } => {
                let hung = liveness == CoreLiveness::Alive;
                let text = format!(
                    "core silent for {} ms ({})",
                    silent_for.as_millis(),
                    if hung { "alive but hung" } else { "gone" }
                );
                self.core_lost(&text, hung).await;
            }
            FromIpc::Error(e) => tracing::error!("iceoryx2: {e}"),
        }
    }

    /// The core was lost: relevant only while a run is live and the core has not finished.
    /// `hung`: the core process is alive but silent; it is killed, as it would come back at
    /// any moment with stale commands.
    async fn core_lost(&mut self, why: &str, hung: bool) {
        let Some(run) = &mut self.run else {
            tracing::info!("{why} (no run in progress)");
            return;
        };
        // before its first cycle a silent core is starting (the start timeout covers it);
        // after its FINAL command it is finishing
        if !run.first_cycle_seen || run.final_cmd_at.is_some() {
            return;
        }
        if hung {
            if let Some(pid) = run.core_pid {
                launch::signal_pid(pid, libc::SIGKILL);
            }
        }
        run.core_lost = true;
        let cycle = run.cycle_now();
        run.event(
            cycle,
            EventLevel::Error,
            EventCode::CoreLost,
            why.to_owned(),
        );
        self.end_run(format!("core lost: {why}")).await;
    }

    async fn on_cycle_start(&mut self, cs: CycleStart) {
        let k = cs.cycle;
        let t = self.send(Message::Sync(Sync { cycle: k as u32 })).await;
        self.last_sync = Some(k);
        self.sync_tx_ns[(k % 256) as usize] = t.unwrap_or_else(monotonic_ns);
        if t.is_some() {
            self.syncs.sent(k);
        }
        if let Some(run) = &mut self.run {
            if cs.run_id == run.run_id && !run.first_cycle_seen {
                run.first_cycle_seen = true;
                run.last_valve_rx = Instant::now();
                run.event(
                    k,
                    EventLevel::Info,
                    EventCode::RunStart,
                    format!("first cycle {k} of run {:#x}", cs.run_id),
                );
            }
        }
    }

    /// `t_rx`: when the daemon took the command sample (CLOCK_MONOTONIC).
    async fn on_command(&mut self, cmd: &Command, t_rx: u64) {
        if cmd.flags & command_flags::FINAL != 0 {
            self.send_safe_command("the core ended its run").await;
            if let Some(run) = &mut self.run {
                run.final_cmd_at.get_or_insert_with(Instant::now);
                run.missed_feedback = run.missed_feedback.max(cmd.missed_feedback_total);
                run.overruns = run.overruns.max(cmd.overruns_total);
            }
            return;
        }
        let finite = cmd.pilot_v.is_finite();
        let pilot_v = if finite { cmd.pilot_v } else { 0.0 };
        let latch = self.cfg.supervision.latch_safe_state;
        let latched = match &mut self.run {
            Some(run) if cmd.run_id == run.run_id => {
                // the demand the valve is given: none while disabled or latched (a disabled
                // spool resting at a stop is no stuck sensor)
                let driving = cmd.enable && finite && !run.safe_latched;
                let demand_v = if driving { pilot_v } else { 0.0 };
                if let Some(trip) = run.stuck.observe(cmd.position_m, demand_v) {
                    // latched whatever latch_safe_state says: the core cannot see this fault
                    // and would never go safe by itself
                    run.sensor_stuck += 1;
                    run.safe_latched = true;
                    run.event(
                        cmd.cycle,
                        EventLevel::Error,
                        EventCode::Other("sensor_stuck".into()),
                        format!(
                            "position frozen at {:.7} m for {} cycles, {} of them with |pilot| >= \
                             {} V: stuck sensor, or the spool held at its stop (a loop gone \
                             unstable); safe state latched until re-armed",
                            trip.position_m,
                            trip.frozen_cycles,
                            trip.demand_cycles,
                            self.cfg.supervision.stuck_min_pilot_v
                        ),
                    );
                }
                if latch && entered_safe_state(cmd) && !run.safe_latched {
                    run.safe_latched = true;
                    run.event(
                        cmd.cycle,
                        EventLevel::Error,
                        EventCode::SafeState,
                        "safe state latched: the valve stays disabled until re-armed \
                         (POST /runs/rearm, spoolbench ctl rearm) or the next run"
                            .into(),
                    );
                }
                run.safe_latched
            }
            _ => false,
        };
        let enable = cmd.enable && finite && !latched;
        let pilot_v = if latched { 0.0 } else { pilot_v };
        // The core's controller drives the bus's command path as its actuator (the core's
        // arguments carry the PilotVoltage signal's range and step), so every command fits the
        // frame. One that does not is refused, never clamped: the valve gets the safe command
        // for the cycle, and the refusal is counted and logged.
        let (frame, refused) = match PilotCommand::new(cmd.cycle as u32, enable, pilot_v) {
            Ok(frame) => (frame, None),
            Err(e) => (
                PilotCommand::new(cmd.cycle as u32, false, 0.0)
                    .expect("the disabled 0 V command is representable"),
                Some(e),
            ),
        };
        let enable = frame.enable;
        let t_pilot_tx = self.send(Message::PilotCommand(frame)).await;
        let Some(run) = &mut self.run else { return };
        if cmd.run_id != run.run_id {
            return;
        }
        if let Some(e) = refused {
            run.refused_commands += 1;
            if run.repeated_events[3] < MAX_REPEATED_EVENTS {
                run.repeated_events[3] += 1;
                run.event(
                    cmd.cycle,
                    EventLevel::Error,
                    EventCode::Other("command_refused".into()),
                    format!("the core's command does not fit the bus ({e}): safe command sent"),
                );
            }
        }
        let mut rec = CycleRecord::from_command(cmd, run.period_s);
        // what went to the valve: a latched safe state disables the core's command
        rec.enabled = enable;
        // the core's safe command after too many misses has no measurement either (NaN
        // position, no feedback time) but is not flagged STALE: mark it so that it stays out
        // of the metrics like the other cycles without feedback
        rec.stale |= cmd.t_feedback_rx_ns == 0 && cmd.position_m.is_nan();
        rec.push_metrics(&mut run.metrics);
        let per_cycle = self.cfg.log.per_cycle;
        if per_cycle {
            run.handle.log_cycle(&rec);
        }
        let timing = TimingRecord {
            hops: self.ipc.hop_stamps(cmd, t_rx, t_pilot_tx.unwrap_or(0)),
            ..TimingRecord::from_command(cmd)
        };
        if per_cycle {
            run.handle.log_timing(&timing);
        }
        run.live.push(&rec, &timing);
        run.cycles_logged += 1;
        run.last_cycle = Some(cmd.cycle);
        run.missed_feedback = cmd.missed_feedback_total;
        run.overruns = cmd.overruns_total;
        let safe = entered_safe_state(cmd);
        if safe {
            run.safe_commands += 1;
        }
        if safe != run.in_safe {
            run.in_safe = safe;
            let (level, text) = if safe {
                (
                    EventLevel::Error,
                    format!(
                        "the core commands the safe state ({} feedback misses in a row)",
                        cmd.consecutive_missed
                    ),
                )
            } else {
                (EventLevel::Info, "the core left the safe state".to_owned())
            };
            run.event(cmd.cycle, level, EventCode::SafeState, text);
        }
        let stale = cmd.flags & command_flags::STALE != 0;
        if stale && !run.stale {
            run.event(
                cmd.cycle,
                EventLevel::Warning,
                EventCode::MissedFeedback,
                format!(
                    "no feedback for cycle {} in time: previous command held",
                    cmd.cycle
                ),
            );
        }
        run.stale = stale;
    }

    async fn on_stats(&mut self, st: Box<CoreStats>) {
        let Some(run) = &mut self.run else { return };
        if st.run_id != run.run_id {
            return;
        }
        for rec in HistogramRecord::from_core_stats(monotonic_ns(), &st) {
            run.handle.log_histogram(&rec);
        }
        run.overruns = st.stats.overruns;
        run.missed_feedback = st.stats.missed_feedback;
        if st.final_sample {
            run.final_stats = Some(st);
            let reason = if run.stop_requested {
                "stopped".to_owned()
            } else {
                "completed".to_owned()
            };
            self.end_run(reason).await;
        }
    }

    async fn on_rx(&mut self, r: Result<Received, can_protocol::TransportError>) {
        let (frame, rx_time) = match r {
            Ok(Received::Frame { frame, rx_time_ns }) => (frame, rx_time_ns),
            Ok(Received::Event {
                event,
                error_frame,
                rx_time_ns,
            }) => {
                if let Some(run) = &self.run {
                    if let Some(rec) =
                        frame_record(rx_monotonic_ns(rx_time_ns), Direction::Rx, &error_frame)
                    {
                        run.handle.log_frame(&rec);
                    }
                    run.event(
                        run.cycle_now(),
                        EventLevel::Warning,
                        EventCode::Other("bus_event".into()),
                        format!("bus event {event:?}"),
                    );
                }
                return;
            }
            Err(e) => {
                tracing::warn!("CAN receive: {e}");
                // a persistent error must not spin this task
                tokio::time::sleep(Duration::from_millis(5)).await;
                return;
            }
        };
        let t_rx = rx_monotonic_ns(rx_time);
        if let Some(run) = &mut self.run {
            run.live.bus.count(t_rx, &frame);
            let per_cycle = self.cfg.log.per_cycle;
            if let Some(rec) = frame_record(t_rx, Direction::Rx, &frame).filter(|_| per_cycle) {
                run.handle.log_frame(&rec);
            }
        }
        // lost frames of ValveFeedback and ValvePressures are counted from the cycle they
        // answer (count_gap); their alive counter's gap is the E2E cross-check
        let (msg, alive_lost) = match self.decoder.decode(&frame) {
            Ok(m) => (m, 0),
            Err(DecodeError::SkippedCounter { lost, value, .. }) => (value, lost),
            Err(DecodeError::UnknownId { .. }) => {
                self.foreign_total += 1;
                if let Some(run) = &mut self.run {
                    run.foreign += 1;
                }
                return;
            }
            Err(e) => {
                if let Some(run) = &mut self.run {
                    run.rejected += 1;
                    // whether the alive checker saw the counter (it checks before ranges)
                    let how = match e {
                        DecodeError::RepeatedCounter { .. } | DecodeError::OutOfRange(_) => {
                            Rejected::CounterSeen
                        }
                        _ => Rejected::CounterUnseen,
                    };
                    match MessageKind::from_id(frame.id()) {
                        Some(MessageKind::ValveFeedback) => run.feedback_gaps.rejected(how),
                        Some(MessageKind::ValvePressures) => run.pressure_gaps.rejected(how),
                        _ => {}
                    }
                    if run.repeated_events[1] < MAX_REPEATED_EVENTS {
                        run.repeated_events[1] += 1;
                        run.event(
                            run.cycle_now(),
                            EventLevel::Warning,
                            EventCode::RejectedFrame,
                            e.to_string(),
                        );
                    }
                }
                return;
            }
        };
        match msg {
            Message::ValveFeedback(fb) => {
                // the core is waiting: forward first, bookkeeping (and logging) after
                self.forward_feedback(&fb, t_rx);
                self.count_gap(MessageKind::ValveFeedback, fb.cycle_low, alive_lost);
                self.note_valve(fb.state, None);
            }
            Message::ValvePressures(p) => {
                self.pressures = Some(p);
                self.count_gap(MessageKind::ValvePressures, p.cycle_low, alive_lost);
                if let Some(run) = &mut self.run {
                    run.last_valve_rx = Instant::now();
                }
            }
            Message::ValveStatus(s) => {
                // not periodic per Sync: its losses come from the alive counter alone
                if let Some(run) = &mut self.run {
                    run.lost += u64::from(alive_lost);
                }
                self.note_valve(s.state, Some(s.fault))
            }
            // the bench's own messages from another node: not ours to act on
            Message::Sync(_)
            | Message::PilotCommand(_)
            | Message::CycleConfig(_)
            | Message::CycleConfigAck(_) => {
                self.foreign_total += 1;
                if let Some(run) = &mut self.run {
                    run.foreign += 1;
                }
            }
        }
    }

    /// Lost frames of a per-Sync valve message, exactly, from the Sync its cycle field
    /// answers (any burst length); `alive_lost` (the alive counter's gap) must agree, or the
    /// frame is an E2E inconsistency (`alive_mismatch`).
    fn count_gap(&mut self, kind: MessageKind, cycle_low: u8, alive_lost: u8) {
        let (Some(last), Some(run)) = (self.last_sync, self.run.as_mut()) else {
            return;
        };
        let cycle = full_cycle(last, cycle_low);
        let Some(seq) = self.syncs.seq_of(cycle) else {
            return;
        };
        let gaps = if kind == MessageKind::ValvePressures {
            &mut run.pressure_gaps
        } else {
            &mut run.feedback_gaps
        };
        let gap = gaps.accepted(seq, alive_lost);
        run.lost += gap.lost;
        if gap.alive_mismatch {
            run.alive_mismatches += 1;
            if run.repeated_events[2] < MAX_REPEATED_EVENTS {
                run.repeated_events[2] += 1;
                run.event(
                    cycle,
                    EventLevel::Warning,
                    EventCode::Other("alive_mismatch".into()),
                    format!(
                        "{:?}({cycle}): alive counter shows {alive_lost} lost, the cycle {} \
                         (frame used)",
                        kind, gap.lost
                    ),
                );
            }
        }
    }

    fn forward_feedback(&mut self, fb: &can_protocol::ValveFeedback, t_rx: u64) {
        let Some(last) = self.last_sync else { return };
        let cycle = full_cycle(last, fb.cycle_low);
        let slot = (cycle % 256) as usize;
        if cycle == last && self.forwarded[slot] != cycle {
            self.forwarded[slot] = cycle;
            let reset_flag = match &mut self.run {
                Some(run) if run.reset_on_next_feedback => {
                    run.reset_on_next_feedback = false;
                    feedback_flags::RESET_CONTROLLER
                }
                _ => 0,
            };
            let p = self.pressures;
            let sent = self.ipc.send_feedback(Feedback {
                cycle,
                position_m: fb.position_m(),
                load_pa: p.map_or(f64::NAN, |p| p.load_pa()),
                supply_pa: p.map_or(f64::NAN, |p| p.supply_pa()),
                oil_temp_c: p.map_or(f64::NAN, |p| p.oil_temperature_c()),
                valve_state: fb.state as u32,
                flags: reset_flag,
                t_sync_tx_ns: self.sync_tx_ns[slot],
                t_can_rx_ns: t_rx,
                t_ipc_tx_ns: 0,
            });
            if let Err(e) = sent {
                tracing::warn!("feedback to the core: {e}");
            }
        } else if cycle < last {
            if let Some(run) = &mut self.run {
                run.late_feedback += 1;
                if run.repeated_events[0] < MAX_REPEATED_EVENTS {
                    run.repeated_events[0] += 1;
                    run.event(
                        last,
                        EventLevel::Warning,
                        EventCode::LateFrame,
                        format!("ValveFeedback({cycle}) arrived after Sync({last})"),
                    );
                }
            }
        }
    }

    fn note_valve(&mut self, state: ValveState, fault: Option<FaultCode>) {
        let fault = fault.unwrap_or(self.valve.map_or(FaultCode::None, |v| v.1));
        let fault = if state == ValveState::Fault {
            fault
        } else {
            FaultCode::None
        };
        let before = self.valve.replace((state, fault));
        if let Some(run) = &mut self.run {
            run.last_valve_rx = Instant::now();
            if run.valve_lost {
                run.valve_lost = false;
                run.event(
                    run.cycle_now(),
                    EventLevel::Info,
                    EventCode::Other("valve_back".into()),
                    "the valve answers again".into(),
                );
            }
            if before != Some((state, fault)) {
                let (level, code) = if state == ValveState::Fault {
                    (EventLevel::Error, EventCode::Fault)
                } else {
                    (EventLevel::Info, EventCode::StateChange)
                };
                run.event(
                    run.cycle_now(),
                    level,
                    code,
                    if state == ValveState::Fault && fault == FaultCode::None {
                        "valve Fault (code follows in ValveStatus)".to_owned()
                    } else {
                        format!("valve {} (fault {})", state.name(), fault.name())
                    },
                );
            }
        }
    }

    async fn on_tick(&mut self) {
        self.publish_status();
        self.note_foreign_datagrams();
        if self.run.is_some() {
            if let Some(m) = self.ipc.check_silence() {
                self.on_ipc(m).await;
            }
        }
        let valve_silence = Duration::from_millis(self.cfg.supervision.valve_silence_ms);
        let start_timeout = Duration::from_millis(self.cfg.supervision.start_timeout_ms);
        let Some(run) = &mut self.run else { return };
        if !run.first_cycle_seen && run.started.elapsed() > start_timeout {
            if let Some(pid) = run.core_pid {
                launch::signal_pid(pid, libc::SIGKILL);
            }
            run.core_lost = true;
            run.event(
                0,
                EventLevel::Error,
                EventCode::CoreLost,
                format!(
                    "the core sent no cycle within {} ms",
                    start_timeout.as_millis()
                ),
            );
            self.end_run("error: the core did not start".into()).await;
            return;
        }
        if run.first_cycle_seen
            && run.final_cmd_at.is_none()
            && !run.valve_lost
            && run.last_valve_rx.elapsed() > valve_silence
        {
            run.valve_lost = true;
            run.event(
                run.cycle_now(),
                EventLevel::Error,
                EventCode::Other("valve_lost".into()),
                format!(
                    "no frame from the valve for {} ms",
                    run.last_valve_rx.elapsed().as_millis()
                ),
            );
        }
        if run
            .final_cmd_at
            .is_some_and(|t| t.elapsed() > FINAL_STATS_GRACE)
        {
            self.end_run("completed (no final statistics from the core)".into())
                .await;
            return;
        }
        let limit = Duration::from_secs_f64(run.sc.duration_s) + start_timeout + RUN_OVERTIME;
        if run.started.elapsed() > limit {
            if let Some(pid) = run.core_pid {
                launch::signal_pid(pid, libc::SIGKILL);
            }
            run.core_lost = true;
            self.end_run("error: the run overran its duration".into())
                .await;
        }
    }

    /// Datagrams the UDP transport dropped as not from its peer since the run started: counted
    /// for the run's result, one warning event when the first ones appear.
    fn note_foreign_datagrams(&mut self) {
        let Some(run) = &mut self.run else { return };
        let now = self.transport_counters.snapshot().rx_foreign;
        let n = now.saturating_sub(run.foreign_datagrams_base);
        if n > 0 && run.foreign_datagrams == 0 {
            run.event(
                run.cycle_now(),
                EventLevel::Warning,
                EventCode::Other("foreign_datagrams".into()),
                format!(
                    "{n} UDP datagram(s) from an address other than the bench's peer, dropped: \
                     another process is sending to the bench's port (count in the run's result)"
                ),
            );
        }
        run.foreign_datagrams = n;
    }

    fn publish_status(&self) {
        let mut st = self.status.lock().unwrap_or_else(|p| p.into_inner());
        st.state = if self.run.is_some() {
            "running".into()
        } else {
            "idle".into()
        };
        st.current = self.run.as_ref().map(|r| r.sc.name.clone());
        st.cycle = self.run.as_ref().and_then(|r| r.last_cycle);
        st.core_pid = self.run.as_ref().and_then(|r| r.core_pid);
        st.valve_state = self.valve.map(|v| v.0.name().to_owned());
        st.valve_fault = self.valve.map(|v| v.1.name().to_owned());
        st.runs_completed = self.runs_completed;
        st.foreign_frames_total = self.foreign_total;
    }

    async fn on_ctl(&mut self, c: Ctl) {
        match c {
            Ctl::Start(sc, reply) => {
                let r = self.start_run(*sc);
                if r.is_ok() {
                    self.acknowledge_valve_fault().await;
                }
                self.publish_status();
                let _ = reply.send(r);
            }
            Ctl::Stop(reply) => {
                let name = self.run.as_mut().map(|run| {
                    run.stop_requested = true;
                    if let Some(pid) = run.core_pid {
                        // the core ends cleanly on SIGTERM: FINAL command, final statistics
                        launch::signal_pid(pid, libc::SIGTERM);
                    }
                    run.sc.name.clone()
                });
                let _ = reply.send(name);
            }
            Ctl::Rearm(reply) => {
                let _ = reply.send(self.rearm());
            }
            Ctl::CoreExited { name, how, stdout } => {
                let current = self.run.as_ref().is_some_and(|r| r.sc.name == name);
                if current {
                    if let Some(run) = &mut self.run {
                        run.core_exited = true;
                        run.core_pid = None;
                    }
                    let finished = self.run.as_ref().is_some_and(|r| r.final_cmd_at.is_some());
                    if finished {
                        self.end_run("completed".into()).await;
                    } else {
                        let why = format!("the core exited before the end of its run ({how})");
                        if self.run.as_ref().is_some_and(|r| r.first_cycle_seen) {
                            self.core_lost(&why, false).await;
                        } else {
                            if let Some(run) = &mut self.run {
                                run.core_lost = true;
                                run.event(0, EventLevel::Error, EventCode::CoreLost, why.clone());
                            }
                            self.end_run(format!("error: {why}")).await;
                        }
                    }
                }
                if !stdout.trim().is_empty() {
                    tracing::info!(run = %name, "core summary: {}", stdout.trim());
                }
            }
            Ctl::Shutdown(_) => {}
        }
    }

    /// A new run is an explicit command to enable: before the core's first command, one
    /// disabled 0 V PilotCommand, which a valve always obeys and which acknowledges a fault it
    /// latched (it leaves `Fault` only through `Disabled`), e.g. its watchdog after a daemon
    /// that died. Without it the core would command a valve that refuses every command.
    async fn acknowledge_valve_fault(&mut self) {
        let cycle = self.last_sync.unwrap_or(0);
        let cmd = PilotCommand::new(cycle as u32, false, 0.0).expect("0 V is representable");
        self.send(Message::PilotCommand(cmd)).await;
        if let Some(run) = &self.run {
            let valve = self
                .valve
                .map_or("unknown".to_owned(), |v| v.0.name().to_owned());
            run.event(
                0,
                EventLevel::Info,
                EventCode::StateChange,
                format!("run start: disabled 0 V command first (valve {valve}; acknowledges a valve fault)"),
            );
        }
    }

    /// The explicit re-enable: clears the latched safe state of the run in progress. Refused
    /// while the core itself still commands the safe state (the cause is not gone).
    fn rearm(&mut self) -> Result<String, RearmError> {
        let run = self.run.as_mut().ok_or(RearmError::NoRun)?;
        if !run.safe_latched {
            return Err(RearmError::NotLatched(run.sc.name.clone()));
        }
        if run.in_safe {
            return Err(RearmError::StillSafe(run.sc.name.clone()));
        }
        run.safe_latched = false;
        run.reset_on_next_feedback = true;
        // a sensor still frozen trips the check again after its window
        run.stuck.reset();
        run.event(
            run.cycle_now(),
            EventLevel::Warning,
            EventCode::Other("rearm".into()),
            "safe state re-armed by an explicit command: the valve follows the core again \
             (controller reset on the next feedback)"
                .into(),
        );
        Ok(run.sc.name.clone())
    }

    fn start_run(&mut self, sc: ValidScenario) -> Result<(String, PathBuf), StartError> {
        if let Some(run) = &self.run {
            return Err(StartError::Busy(run.sc.name.clone()));
        }
        let mcap = self.cfg.log_dir.join(format!("{}.mcap", sc.name));
        if mcap.exists() {
            return Err(StartError::Exists(mcap));
        }
        let run_id = ipc_contract::default_run_id();
        let mut meta = RunMetadata::new(RunInfo {
            run_id: sc.name.clone(),
            case: sc.case.number(),
            controller: sc.controller.name().to_owned(),
            rate_hz: sc.rate_hz,
            delay_periods: sc.delay_periods,
            duration_s: sc.duration_s,
            transient_s: DEFAULT_TRANSIENT_S,
        });
        // cycle 0 comes start_lead_ms after the core opens its ports; the anchor is refined
        // from nothing better here, so it is read now plus the lead
        let lead_ns = self.cfg.core.start_lead_ms * 1_000_000;
        let now = ClockAnchor::now();
        meta.clock = ClockAnchor {
            cycle0_monotonic_ns: now.cycle0_monotonic_ns + lead_ns,
            cycle0_unix_ns: now.cycle0_unix_ns + lead_ns,
        };
        meta.config_toml = self.config_text.clone();
        // what the core builds its controller from: logged from the same arguments it gets
        let core_args = launch::core_args(&self.cfg, &sc, run_id);
        let design = core_args
            .controller_design()
            .map_err(|e| StartError::Failed(format!("core arguments: {e}")))?;
        meta.controller_params = serde_json::to_value(design).unwrap_or_default();
        meta.plant_params = self.emulator_params_json();
        meta.extra
            .insert("bench_id".into(), self.cfg.bench_id.clone());
        meta.extra
            .insert("transport".into(), self.cfg.transport.clone());
        meta.extra
            .insert("core_run_id".into(), format!("{run_id:#x}"));
        meta.extra
            .insert("core_priority".into(), self.cfg.core.priority.to_string());
        meta.extra.insert(
            "core_feedback_deadline".into(),
            self.cfg.core.feedback_deadline.to_string(),
        );
        let log = RunLog::create(&mcap, &meta).map_err(|e| {
            if mcap.exists() {
                StartError::Exists(mcap.clone())
            } else {
                StartError::Failed(format!("{e:#}"))
            }
        })?;
        let handle = log.handle();
        let child = launch::spawn_core(&self.cfg, &core_args)
            .map_err(|e| StartError::Failed(format!("cannot start the core: {e:#}")));
        let child = match child {
            Ok(c) => c,
            Err(e) => {
                // the log stays, with the reason, so the attempt is on record
                handle.log_event(&EventRecord {
                    t_monotonic_ns: monotonic_ns(),
                    cycle: 0,
                    level: EventLevel::Error,
                    code: EventCode::CoreLost,
                    text: e.to_string(),
                });
                let summary = RunSummary {
                    metrics: MetricsAccumulator::new(DEFAULT_TRANSIENT_S).finish(),
                    verdict: Verdict::Error,
                    end_reason: e.to_string(),
                    lost_frames: 0,
                    late_frames: 0,
                    rejected_frames: 0,
                    overruns: 0,
                    missed_feedback: 0,
                    cycles_expected: sc.cycles(),
                    cycles_logged: 0,
                    foreign_frames: 0,
                    sensor_stuck: 0,
                    alive_mismatches: 0,
                    refused_commands: 0,
                };
                std::thread::spawn(move || log.finish(&summary));
                return Err(e);
            }
        };
        let core_pid = child.id();
        let name = sc.name.clone();
        let ctl_tx = self.ctl_tx.clone();
        tokio::spawn(async move {
            let (how, stdout) = match child.wait_with_output().await {
                Ok(out) => (
                    launch::describe_exit(&out.status),
                    String::from_utf8_lossy(&out.stdout).into_owned(),
                ),
                Err(e) => (format!("wait failed: {e}"), String::new()),
            };
            let _ = ctl_tx.send(Ctl::CoreExited { name, how, stdout });
        });
        tracing::info!(
            run = %sc.name,
            "run started: case {} {} at {} Hz, delay {} periods, {} s -> {}",
            sc.case.number(),
            sc.controller.name(),
            sc.rate_hz,
            sc.delay_periods,
            sc.duration_s,
            mcap.display()
        );
        let result = (sc.name.clone(), mcap.clone());
        self.decoder.reset_all();
        let live =
            self.live
                .run_started(&sc.name, sc.controller.name(), sc.case.number(), sc.rate_hz);
        let stuck_params = self.cfg.supervision.stuck_params(sc.rate_hz);
        self.run = Some(ActiveRun {
            period_s: 1.0 / sc.rate_hz,
            sc,
            run_id,
            mcap,
            log,
            handle,
            metrics: MetricsAccumulator::new(DEFAULT_TRANSIENT_S),
            core_pid,
            core_exited: false,
            started: Instant::now(),
            first_cycle_seen: false,
            final_cmd_at: None,
            final_stats: None,
            stop_requested: false,
            cycles_logged: 0,
            last_cycle: None,
            late_feedback: 0,
            rejected: 0,
            lost: 0,
            foreign: 0,
            foreign_datagrams_base: self.transport_counters.snapshot().rx_foreign,
            foreign_datagrams: 0,
            sensor_stuck: 0,
            stuck: StuckDetector::new(stuck_params),
            feedback_gaps: FrameGaps::default(),
            pressure_gaps: FrameGaps::default(),
            alive_mismatches: 0,
            safe_commands: 0,
            missed_feedback: 0,
            overruns: 0,
            in_safe: false,
            safe_latched: false,
            reset_on_next_feedback: false,
            stale: false,
            valve_lost: false,
            core_lost: false,
            last_valve_rx: Instant::now(),
            repeated_events: [0; 4],
            refused_commands: 0,
            live,
        });
        Ok(result)
    }

    fn emulator_params_json(&self) -> serde_json::Value {
        let Some(emu) = &self.cfg.emulator else {
            return serde_json::json!({ "emulated": false });
        };
        let cfg = match &emu.config {
            Some(p) => plant_emulator::emulator::EmulatorConfig::load(p)
                .map(|c| serde_json::to_value(c).unwrap_or_default())
                .unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() })),
            None => serde_json::to_value(plant_emulator::emulator::EmulatorConfig::default())
                .unwrap_or_default(),
        };
        serde_json::json!({ "emulated": true, "emulator": cfg, "transport": emu.transport })
    }

    /// Ends the run in progress (if any): safe command, summary, MCAP finished.
    async fn end_run(&mut self, reason: String) {
        if self.run.is_none() {
            return;
        }
        self.note_foreign_datagrams();
        self.send_safe_command(&reason).await;
        let Some(run) = self.run.take() else { return };
        if !run.core_exited && (run.core_lost || reason.starts_with("error")) {
            if let Some(pid) = run.core_pid {
                launch::signal_pid(pid, libc::SIGKILL);
            }
        }
        let metrics = run.metrics.finish();
        let cycles_expected = run.sc.cycles();
        let verdict = if run.core_lost || reason.starts_with("error") {
            Verdict::Error
        } else if !metrics.stable {
            Verdict::Fail
        } else if run.missed_feedback > 0 || run.cycles_logged < cycles_expected {
            Verdict::Inconclusive
        } else {
            Verdict::Pass
        };
        run.event(
            run.cycle_now(),
            EventLevel::Info,
            EventCode::RunStop,
            format!("run ended: {reason}"),
        );
        let summary = RunSummary {
            metrics,
            verdict,
            end_reason: reason.clone(),
            lost_frames: run.lost,
            late_frames: run.late_feedback,
            rejected_frames: run.rejected,
            overruns: run.overruns,
            missed_feedback: run.missed_feedback,
            cycles_expected,
            cycles_logged: run.cycles_logged,
            foreign_frames: run.foreign,
            sensor_stuck: run.sensor_stuck,
            alive_mismatches: run.alive_mismatches,
            refused_commands: run.refused_commands,
        };
        let dropped = run.handle.dropped();
        let log = run.log;
        let finished = tokio::task::spawn_blocking(move || log.finish(&summary)).await;
        match finished {
            Ok(Ok(stats)) => tracing::info!(
                run = %run.sc.name,
                "run log {} finished: {} bytes, {} dropped",
                stats.path.display(),
                stats.bytes,
                stats.dropped
            ),
            Ok(Err(e)) => tracing::error!(run = %run.sc.name, "run log: {e:#}"),
            Err(e) => tracing::error!(run = %run.sc.name, "run log writer task: {e}"),
        }
        let row = SimRow::new(
            run.sc.case.number(),
            run.sc.controller.name(),
            run.sc.rate_hz,
            run.sc.delay_periods,
            &metrics,
        );
        let result = RunResult {
            name: run.sc.name.clone(),
            mcap: run.mcap.clone(),
            summary: row,
            end_reason: reason,
            verdict: verdict.as_str().to_owned(),
            cycles_expected,
            cycles_logged: run.cycles_logged,
            late_feedback: run.late_feedback,
            missed_feedback: run.missed_feedback,
            rejected_frames: run.rejected,
            lost_frames: run.lost,
            foreign_frames: run.foreign,
            foreign_datagrams: run.foreign_datagrams,
            overruns: run.overruns,
            safe_commands: run.safe_commands,
            valve_lost: run.valve_lost,
            core_lost: run.core_lost,
            log_records_dropped: dropped,
        };
        tracing::info!(
            run = %result.name,
            "run ended ({}): verdict {}, max_err {:.3} %, {} cycles logged of {}, {} late, {} missed",
            result.end_reason,
            result.verdict,
            result.summary.max_err_pct,
            result.cycles_logged,
            result.cycles_expected,
            result.late_feedback,
            result.missed_feedback
        );
        run.live.end(&result.end_reason);
        self.runs_completed += 1;
        {
            let mut st = self.status.lock().unwrap_or_else(|p| p.into_inner());
            st.last_result = Some(result);
        }
        self.publish_status();
    }
}
