//! The bridge: the daemon's `select!` shell around the relay (`crate::relay`, where the run's
//! logic is). It owns what the relay may not touch: the CAN transport, the iceoryx2 ports, the
//! clock, the run's MCAP file, the core's process and the shared status. Each branch hands one
//! input to the relay with its time, then carries out the relay's outputs: Feedback published,
//! frames sent, records logged (and fed to the live views), the core started or signalled, the
//! run's log finished, the status published.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use can_protocol::{AnyTransport, CanTransport, Received};
use ipc_contract::{monotonic_ns, CoreArgs};
use mcap_log::{EventLevel, LogHandle, RunLog};
use tokio::sync::{mpsc, oneshot};

use super::config::BenchConfig;
use super::daemon_ports::CoreLiveness;
use super::ipc_side::{FromIpc, IpcSide};
use super::launch;
use super::live::{LiveFeed, LiveHub};
use super::relay::any::AnyProfile;
use super::relay::{
    Action, CoreEvent, CoreSignal, DeviceProfile, EndReason, LogRecord, Relay, RunEnd, RunRequest,
};
use super::run_metadata::run_metadata;
use super::scenario::{Status, ValidScenario};

pub use super::relay::{RearmError, StartError};

/// How a daemon shutdown waits for the run in progress to end cleanly.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(3);
/// The housekeeping tick: status, the transport's counters, the core's silence.
const TICK: Duration = Duration::from_millis(20);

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

/// The I/O of the run in progress: its log, live feed, core process and the API's reply.
struct RunIo {
    name: String,
    mcap: PathBuf,
    log: RunLog,
    handle: LogHandle,
    live: LiveFeed,
    core_args: CoreArgs,
    core_pid: Option<u32>,
    /// The start request's answer, due when the core has been started (or the start failed).
    reply: Option<oneshot::Sender<Result<(String, PathBuf), StartError>>>,
}

/// The bridge: transport, iceoryx2 side, the relay and the run's I/O.
pub struct Bridge {
    cfg: BenchConfig,
    config_text: String,
    transport: AnyTransport,
    ipc: IpcSide,
    ipc_batch: Vec<FromIpc>,
    relay: Relay<AnyProfile>,
    run: Option<RunIo>,
    status: Arc<Mutex<Status>>,
    ctl_tx: mpsc::UnboundedSender<Ctl>,
    live: LiveHub,
    /// The transport's counters (datagrams from strangers).
    transport_counters: Arc<can_protocol::transport::TransportCounters>,
}

/// A relay deadline (CLOCK_MONOTONIC ns) as a tokio instant.
fn instant_of(deadline_ns: u64) -> tokio::time::Instant {
    tokio::time::Instant::now() + Duration::from_nanos(deadline_ns.saturating_sub(monotonic_ns()))
}

impl Bridge {
    pub fn new(
        cfg: BenchConfig,
        config_text: String,
        transport: AnyTransport,
        ipc: IpcSide,
        profile: AnyProfile,
        status: Arc<Mutex<Status>>,
        ctl_tx: mpsc::UnboundedSender<Ctl>,
    ) -> Self {
        let live = LiveHub::new(cfg.live.max_rate_hz);
        let transport_counters = transport.counters();
        let relay = Relay::new(profile, cfg.supervision.clone());
        Self {
            live,
            transport_counters,
            relay,
            cfg,
            config_text,
            transport,
            ipc,
            ipc_batch: Vec::with_capacity(64),
            run: None,
            status,
            ctl_tx,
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
        let mut shutdown: Option<(tokio::time::Instant, oneshot::Sender<()>)> = None;
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        // one timer, kept across iterations and moved to the relay's deadline when it changes:
        // a sleep made anew each iteration would be dropped whenever a busier branch wins, and
        // at the core's rate one always does (the relay's timeouts would never fire)
        let timer = tokio::time::sleep(Duration::ZERO);
        tokio::pin!(timer);
        let mut armed: Option<u64> = None;
        loop {
            let deadline = self.relay.poll_timeout();
            if deadline != armed {
                if let Some(at) = deadline {
                    timer.as_mut().reset(instant_of(at));
                }
                armed = deadline;
            }
            tokio::select! {
                biased;
                r = self.ipc.notified() => {
                    if let Err(e) = r {
                        tracing::error!("iceoryx2 listener: {e}; the bench cannot work without it");
                        let why = "iceoryx2 listener failed".to_owned();
                        self.end_run_now(EndReason::DaemonError(why), "the daemon is stopping")
                            .await;
                        return;
                    }
                    self.on_ipc().await;
                },
                r = self.transport.recv() => self.on_rx(r).await,
                c = ctl.recv() => match c {
                    Some(Ctl::Shutdown(done)) => {
                        // the core ends cleanly on SIGTERM; its final statistics end the run
                        self.signal_core(CoreSignal::Terminate);
                        shutdown = Some((tokio::time::Instant::now() + SHUTDOWN_GRACE, done));
                    }
                    None => return,
                    Some(c) => self.on_ctl(c).await,
                },
                () = &mut timer, if armed.is_some() => {
                    armed = None;
                    self.relay.on_timeout(monotonic_ns());
                    self.flush().await;
                }
                _ = tick.tick() => {
                    self.on_tick().await;
                    if let Some((deadline, _)) = &shutdown {
                        // a run's end includes its device's end-of-run steps: the loop
                        // serves them until they are done or the grace is over
                        if !self.relay.is_busy() || tokio::time::Instant::now() > *deadline {
                            self.end_run_now(EndReason::Shutdown, "the daemon is shutting down")
                                .await;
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

    /// Carries out everything the relay has to say, until it has nothing more; after a
    /// Feedback went to the core, polls for its Command (`[hot_path] daemon_spin_us`).
    /// Ends the run in progress (if any) before the daemon stops: its last frame sent, and the
    /// device's end-of-run steps, where not done yet, given up for `why` (the log says so).
    async fn end_run_now(&mut self, reason: EndReason, why: &str) {
        self.relay.end_run(monotonic_ns(), reason);
        self.flush().await;
        self.relay.abandon_closing(monotonic_ns(), why);
        self.flush().await;
    }

    async fn flush(&mut self) {
        let spin = self.cfg.hot_path.daemon_spin();
        while self.flush_outputs().await && !spin.is_zero() {
            let Some((cmd, t_rx)) = self.ipc.spin_for_command(spin) else {
                break;
            };
            self.relay.on_command_taken(&cmd, true);
            self.relay.on_command(t_rx, &cmd);
        }
        if self.relay.poll_status().is_some() {
            self.publish_status();
        }
    }

    /// One pass of [`Self::flush`] without the poll: true if a Feedback was published.
    async fn flush_outputs(&mut self) -> bool {
        let mut fed = false;
        loop {
            let mut busy = false;
            // the core is waiting for its feedback: first
            if let Some(fb) = self.relay.poll_feedback(monotonic_ns()) {
                busy = true;
                match self.ipc.send_feedback(fb) {
                    Ok(()) => fed = true,
                    Err(e) => tracing::warn!("feedback to the core: {e}"),
                }
            }
            while let Some(tx) = self.relay.poll_transmit() {
                busy = true;
                // a frame's tx time is when it is handed to the transport: a stamp after the
                // call can come after the answer to the frame (the peer may run while this
                // thread is preempted), and the emulator stamps its sends the same way
                let t = monotonic_ns();
                let sent = self.transport.send(&tx.frame).await;
                match &sent {
                    Ok(()) => {
                        if let Some(run) = &mut self.run {
                            run.live.bus.count(t, &tx.frame);
                        }
                    }
                    Err(e) => tracing::warn!("send {:?}: {e}", tx.kind),
                }
                self.relay.on_transmitted(t, sent.is_ok());
            }
            while let Some(rec) = self.relay.poll_log() {
                busy = true;
                self.write_log(rec);
            }
            while let Some(action) = self.relay.poll_action() {
                busy = true;
                self.act(action).await;
            }
            if !busy {
                break;
            }
        }
        fed
    }

    fn write_log(&mut self, rec: LogRecord) {
        let per_cycle = self.cfg.log.per_cycle;
        let run = self.run.as_mut();
        match rec {
            LogRecord::Cycle(cycle, timing) => {
                if let Some(run) = run {
                    if per_cycle {
                        run.handle.log_cycle(&cycle);
                        run.handle.log_timing(&timing);
                    }
                    run.live.push(&cycle, &timing);
                }
            }
            LogRecord::AxisCycle(cycle) => {
                if let Some(run) = run {
                    if per_cycle {
                        run.handle.log_cycle(&cycle);
                    }
                    run.live.push_axis(&cycle);
                }
            }
            LogRecord::Frame(frame) => {
                if let Some(run) = run.filter(|_| per_cycle) {
                    run.handle.log_frame(&frame);
                }
            }
            LogRecord::Event(e) => {
                let name = run.as_ref().map_or("", |r| r.name.as_str());
                let code = e.code.as_str();
                match e.level {
                    EventLevel::Warning | EventLevel::Error | EventLevel::Fatal => {
                        tracing::warn!(run = %name, cycle = e.cycle, code, "{}", e.text)
                    }
                    _ => tracing::info!(run = %name, cycle = e.cycle, code, "{}", e.text),
                }
                if let Some(run) = run {
                    run.handle.log_event(&e);
                }
            }
            LogRecord::Histogram(h) => {
                if let Some(run) = run {
                    run.handle.log_histogram(&h);
                }
            }
        }
    }

    async fn act(&mut self, action: Action) {
        match action {
            Action::StartCore => self.start_core(),
            Action::SignalCore(sig) => self.signal_core(sig),
            Action::RunEnded(end) => self.run_ended(*end).await,
        }
    }

    fn signal_core(&self, sig: CoreSignal) {
        if let Some(pid) = self.run.as_ref().and_then(|r| r.core_pid) {
            let sig = match sig {
                CoreSignal::Terminate => libc::SIGTERM,
                CoreSignal::Kill => libc::SIGKILL,
            };
            launch::signal_pid(pid, sig);
        }
    }

    fn start_core(&mut self) {
        let Some(run) = &mut self.run else { return };
        let child = match launch::spawn_core(&self.cfg, &run.core_args) {
            Ok(c) => c,
            Err(e) => {
                let why = format!("cannot start the core: {e:#}");
                self.relay.core_spawn_failed(monotonic_ns(), &why);
                return;
            }
        };
        run.core_pid = child.id();
        let name = run.name.clone();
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
        self.relay.core_started(monotonic_ns());
        let a = &run.core_args;
        tracing::info!(
            run = %run.name,
            "run started: case {} {} at {} Hz, delay {} periods, {:?} s -> {}",
            a.case.number(),
            a.controller.name(),
            a.rate_hz,
            a.delay_periods,
            a.duration_s,
            run.mcap.display()
        );
        if let Some(reply) = run.reply.take() {
            let _ = reply.send(Ok((run.name.clone(), run.mcap.clone())));
        }
        self.publish_status();
    }

    async fn run_ended(&mut self, end: RunEnd) {
        let Some(mut run) = self.run.take() else {
            return;
        };
        let mut result = end.result;
        result.mcap = run.mcap.clone();
        result.log_records_dropped = run.handle.dropped();
        let summary = end.summary;
        let log = run.log;
        match tokio::task::spawn_blocking(move || log.finish(&summary)).await {
            Ok(Ok(stats)) => tracing::info!(
                run = %run.name,
                "run log {} finished: {} bytes, {} dropped",
                stats.path.display(),
                stats.bytes,
                stats.dropped
            ),
            Ok(Err(e)) => tracing::error!(run = %run.name, "run log: {e:#}"),
            Err(e) => tracing::error!(run = %run.name, "run log writer task: {e}"),
        }
        run.live.end(&result.end_reason);
        if let Some(reply) = run.reply.take() {
            // the start failed (the device was not ready, the core did not start): the
            // attempt's log stays, with the reason
            let _ = reply.send(Err(StartError::Failed(end.reason.to_string())));
        } else {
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
            let mut st = self.status.lock().unwrap_or_else(|p| p.into_inner());
            st.last_result = Some(result);
        }
        self.publish_status();
    }

    async fn on_ipc(&mut self) {
        let mut batch = std::mem::take(&mut self.ipc_batch);
        self.ipc.drain(&mut batch);
        self.note_foreign_datagrams();
        for m in batch.drain(..) {
            match m {
                FromIpc::CycleStart(cs, t_rx) => self.relay.on_cycle_start(t_rx, &cs),
                FromIpc::Command(cmd, t_rx) => {
                    self.relay.on_command_taken(&cmd, false);
                    self.relay.on_command(t_rx, &cmd)
                }
                FromIpc::Stats(st) => self.relay.on_stats(monotonic_ns(), &st),
                FromIpc::CoreConnected => tracing::info!("a core connected"),
                FromIpc::CoreDisconnected => tracing::info!("a core disconnected"),
                FromIpc::CoreDied => self.on_core_event(CoreEvent::Died),
                FromIpc::CoreSilent {
                    silent_for,
                    liveness,
                } => self.on_core_event(CoreEvent::Silent {
                    silent_for_ms: silent_for.as_millis() as u64,
                    alive: liveness == CoreLiveness::Alive,
                }),
                FromIpc::Error(e) => tracing::error!("iceoryx2: {e}"),
            }
            // each sample's outputs leave before the next sample is looked at
            self.flush().await;
        }
        self.ipc_batch = batch;
    }

    fn on_core_event(&mut self, ev: CoreEvent<'_>) {
        if !self.relay.is_busy() {
            tracing::info!("{ev:?} (no run in progress)");
        }
        self.relay.on_core(monotonic_ns(), ev);
    }

    async fn on_rx(&mut self, r: Result<Received, can_protocol::TransportError>) {
        match r {
            Ok(received) => {
                let t_rx = received.rx_monotonic_ns();
                match received {
                    Received::Frame { frame, .. } => {
                        if let Some(run) = &mut self.run {
                            run.live.bus.count(t_rx, &frame);
                        }
                        self.relay.on_frame(t_rx, &frame);
                    }
                    Received::Event {
                        event, error_frame, ..
                    } => self.relay.on_bus_event(t_rx, event, &error_frame),
                }
                self.flush().await;
            }
            Err(e) => {
                tracing::warn!("CAN receive: {e}");
                // a persistent error must not spin this task
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        }
    }

    async fn on_ctl(&mut self, c: Ctl) {
        let now = monotonic_ns();
        match c {
            Ctl::Start(sc, reply) => {
                if let Err(e) = self.start_run(*sc, reply) {
                    tracing::warn!("run not started: {e}");
                }
            }
            Ctl::Stop(reply) => {
                let _ = reply.send(self.relay.stop(now));
            }
            Ctl::Rearm(reply) => {
                let _ = reply.send(self.relay.rearm(now));
            }
            Ctl::CoreExited { name, how, stdout } => {
                if let Some(run) = self.run.as_mut().filter(|r| r.name == name) {
                    run.core_pid = None;
                }
                self.relay.on_core(
                    now,
                    CoreEvent::Exited {
                        run: &name,
                        how: &how,
                    },
                );
                if !stdout.trim().is_empty() {
                    tracing::info!(run = %name, "core summary: {}", stdout.trim());
                }
            }
            Ctl::Shutdown(_) => {}
        }
        self.flush().await;
        self.publish_status();
    }

    /// Opens the run's log and hands the run to the relay (which brings the device up); the
    /// start request is answered once the core runs, or the start failed.
    fn start_run(
        &mut self,
        sc: ValidScenario,
        reply: oneshot::Sender<Result<(String, PathBuf), StartError>>,
    ) -> Result<(), String> {
        let refuse = |reply: oneshot::Sender<_>, e: StartError| {
            let text = e.to_string();
            let _ = reply.send(Err(e));
            text
        };
        if let Some(name) = self.relay.current_run() {
            return Err(refuse(reply, StartError::Busy(name.to_owned())));
        }
        let mut sc = sc;
        if let Err(why) = crate::axes_settings::order_for_device(&mut sc, &self.cfg.axes) {
            return Err(refuse(reply, StartError::Failed(why)));
        }
        if let Err(e) = self.relay.check_axes(&sc.name, sc.axes()) {
            return Err(refuse(reply, e));
        }
        let mcap = self.cfg.log_dir.join(format!("{}.mcap", sc.name));
        if mcap.exists() {
            return Err(refuse(reply, StartError::Exists(mcap)));
        }
        if self.relay.profile().canopen_eds().is_some() && sc.delay_periods != 1.0 {
            let why = format!(
                "the {} profile applies each command at the next SYNC (delta = T): the \
                 scenario's delay_periods must be 1, not {}",
                self.relay.profile().name(),
                sc.delay_periods
            );
            return Err(refuse(reply, StartError::Failed(why)));
        }
        let run_id = ipc_contract::default_run_id();
        let axes = self.relay.profile().axes();
        let core_args = launch::core_args(&self.cfg, &sc, run_id, &axes.first().actuator);
        let profile = self.relay.profile();
        let meta = match run_metadata(
            &self.cfg,
            &self.config_text,
            &sc,
            &core_args,
            run_id,
            profile,
        ) {
            Ok(mut m) => {
                if let Some((file, sha)) = profile.canopen_eds() {
                    m.extra.insert("device_eds".into(), file.to_owned());
                    m.extra.insert("device_eds_sha256".into(), sha.to_owned());
                }
                m
            }
            Err(e) => return Err(refuse(reply, StartError::Failed(e))),
        };
        let log = match RunLog::create(&mcap, &meta) {
            Ok(log) => log,
            Err(_) if mcap.exists() => return Err(refuse(reply, StartError::Exists(mcap))),
            Err(e) => return Err(refuse(reply, StartError::Failed(format!("{e:#}")))),
        };
        let (case, controller) = (sc.case.number(), sc.controller.name());
        self.ipc
            .expect_period(Duration::from_nanos(sc.timing.period_ns()));
        let axis_names: Vec<String> = sc.named_axes.iter().map(|a| a.name.clone()).collect();
        let live = self.live.run_started_axes(
            &sc.name,
            controller,
            case,
            sc.timing.rate_hz(),
            &axis_names,
        );
        let req = RunRequest {
            name: sc.name.clone(),
            run_id,
            timing: sc.timing,
            cycles: sc.cycles,
            duration_s: sc.duration_s,
            case,
            controller,
            delay_periods: sc.delay_periods,
            axes: sc.axes(),
        };
        if let Err(e) = self.relay.start_run(monotonic_ns(), req) {
            return Err(refuse(reply, e));
        }
        tracing::info!(
            run = %sc.name,
            "bringing the device up ({} profile) for {} Hz",
            self.relay.profile().name(),
            sc.timing.rate_hz()
        );
        self.run = Some(RunIo {
            name: sc.name,
            mcap,
            handle: log.handle(),
            log,
            live,
            core_args,
            core_pid: None,
            reply: Some(reply),
        });
        Ok(())
    }

    async fn on_tick(&mut self) {
        self.publish_status();
        self.note_foreign_datagrams();
        if self.relay.is_busy() {
            if let Some(m) = self.ipc.check_silence() {
                match m {
                    FromIpc::CoreSilent {
                        silent_for,
                        liveness,
                    } => self.on_core_event(CoreEvent::Silent {
                        silent_for_ms: silent_for.as_millis() as u64,
                        alive: liveness == CoreLiveness::Alive,
                    }),
                    FromIpc::Error(e) => tracing::error!("iceoryx2: {e}"),
                    _ => {}
                }
            }
        }
        self.flush().await;
    }

    /// The UDP transport's count of datagrams from strangers, for the relay.
    fn note_foreign_datagrams(&mut self) {
        let total = self.transport_counters.snapshot().rx_foreign;
        self.relay.on_foreign_datagrams(monotonic_ns(), total);
    }

    fn publish_status(&self) {
        let r = self.relay.status();
        let mut st = self.status.lock().unwrap_or_else(|p| p.into_inner());
        st.state = if r.current.is_some() {
            "running".into()
        } else {
            "idle".into()
        };
        st.current = r.current;
        st.cycle = r.cycle;
        st.core_pid = self.run.as_ref().and_then(|r| r.core_pid);
        st.valve_state = r.valve.map(|v| v.0.name().to_owned());
        st.valve_fault = r.valve.map(|v| v.1.to_owned());
        st.runs_completed = r.runs_completed;
        st.foreign_frames_total = r.foreign_frames_total;
    }
}
