//! `spoolbench-plant-emulator`: the valve on the bus. In the spoolbench profile it takes each
//! run's rate from the bench's CycleConfig (or serves the one `--rate` fixes), answers every
//! Sync(k) with ValveFeedback(k) and ValvePressures(k) from the emulated plant, obeys
//! PilotCommands under the state machine and watchdog of `plant_emulator::emulator` and sends
//! ValveStatus heartbeats; in the cia408 / cia401 profiles it is a CANopen device
//! (`plant_emulator::canopen_valve`, its period from 0x1006). It prints its counters as JSON at
//! exit (SIGINT/SIGTERM).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use can_protocol::codec::{DecodeError, Decoder, Encoder, Message};
use can_protocol::profile::Profile;
use can_protocol::transport::CounterSnapshot;
use can_protocol::{unwrap_cycle64_mod8, AnyTransport, CanFrame, CanTransport, Received};
use clap::Parser;
use plant_emulator::canopen_bus::CanopenBus;
use plant_emulator::canopen_valve::{CanopenCounters, CanopenFaultStats, CanopenValve, ValveEvent};
use plant_emulator::emulator::timing::{
    monotonic_ns, RoundTripSummary, RoundTripTimer, DEFAULT_CAPACITY_CYCLES,
};
use plant_emulator::emulator::{
    CommandOutcome, CommandSilence, Emulator, EmulatorConfig, EmulatorCounters, SupplyStats,
    SyncError,
};
use plant_emulator::faults::{
    crash_now, FaultPlan, FaultStats, FaultyTransport, ValveFaultStats, ValveFaults,
};
use serde::Serialize;
use tokio::signal::unix::{signal, SignalKind};
use tokio::time::Instant;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "The spoolbench plant emulator: the valve, answering on the bus"
)]
struct Args {
    /// Transport URL: `udp://127.0.0.1:20001` (the peer is the sender of the first datagram,
    /// then locked), `udp://LOCAL?remote=PEER` (a fixed peer), or `socketcan:vcan0`.
    #[arg(long, default_value = "udp://127.0.0.1:20001")]
    transport: String,
    /// Emulator configuration (TOML: rate, delay, watchdog, plant); defaults without it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Serve only this control rate, Hz (a run at another is refused); without it (nor
    /// `rate_hz` in the config) the emulator takes each run's rate from the bench.
    #[arg(long)]
    rate: Option<f64>,
    /// Override the config's actuation delay, periods.
    #[arg(long)]
    delay: Option<f64>,
    /// Spools of the valve, 1 or 2 (replacing the config's `axes`): 2 answers with
    /// ValveFeedback2 and takes PilotCommand2 (spoolbench profile only).
    #[arg(long)]
    axes: Option<usize>,
    /// ValvePressures on every N-th Sync only (k % N == 0), replacing the config's
    /// `pressures_every` (1: every Sync).
    #[arg(long)]
    pressures_every: Option<u32>,
    /// Device profile, replacing the config's `[device] profile`: spoolbench (our frames),
    /// cia408 (a CANopen CiA 408 valve) or cia401 (a CANopen CiA 401 I/O module).
    #[arg(long)]
    profile: Option<Profile>,
    /// CANopen node id, replacing `[device] node_id`.
    #[arg(long)]
    node_id: Option<u8>,
    /// EDS file, replacing `[device] eds` (default: the profile's shipped EDS).
    #[arg(long)]
    eds: Option<PathBuf>,
    /// Fault plan (TOML, the fields of `[faults]`), replacing the config's `[faults]`.
    #[arg(long)]
    faults: Option<PathBuf>,
    /// Write the exit counters to this file instead of stdout.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// SCHED_FIFO priority 1-99 of the emulator thread (0: SCHED_OTHER); without the
    /// privilege it runs anyway and says so.
    #[arg(long, default_value_t = 0)]
    priority: i32,
    /// Pin the emulator to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Log format on stderr.
    #[arg(long, value_enum, default_value = "human")]
    log_format: LogFormat,
    /// Write every cycle's CLOCK_MONOTONIC stamps (Sync received, ValveFeedback sent,
    /// PilotCommand received) to this CSV at exit (issue 8 round trip); the environment
    /// variable lets a bench that starts the emulator for you ask for it.
    #[arg(long, env = "SPOOLBENCH_EMULATOR_TIMESTAMPS")]
    timestamps: Option<PathBuf>,
    /// Cycles the --timestamps file keeps (later ones are counted, not kept); the buffer is
    /// allocated at start so that the frame path never allocates.
    #[arg(long, default_value_t = DEFAULT_CAPACITY_CYCLES)]
    timing_capacity: usize,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum LogFormat {
    Human,
    Json,
}

#[derive(Serialize)]
struct ExitStats<'a> {
    transport: &'a str,
    /// The rate in force at exit (null: none came).
    rate_hz: Option<f64>,
    delay_periods: f64,
    final_state: &'static str,
    final_fault: &'static str,
    #[serde(flatten)]
    counters: EmulatorCounters,
    transport_sent: u64,
    transport_received: u64,
    transport_sequence_gaps: u64,
    transport_decode_failures: u64,
    transport_foreign: u64,
    faults: FaultStats,
    valve_faults: ValveFaultStats,
    round_trip: RoundTripSummary,
    axes: usize,
    /// ValvePressures on every this many Syncs.
    pressures_every: u32,
    /// The shared supply of a coupled valve (null: not coupled).
    supply_coupling: Option<SupplyStats>,
    /// Each time the bench's commands stopped: the valve's state and whether it tripped.
    command_silences: Vec<CommandSilence>,
}

fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // colour only for a person at a terminal: the bench's log files get plain text
    let builder = tracing_subscriber::fmt()
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match format {
        LogFormat::Human => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}

fn load_config(args: &Args) -> anyhow::Result<EmulatorConfig> {
    let mut cfg = match &args.config {
        // validated below, once the command line's overrides (`--axes`, `--faults`) are in
        Some(path) => EmulatorConfig::read(path)?,
        None => EmulatorConfig::default(),
    };
    let origin = args
        .config
        .clone()
        .unwrap_or_else(|| PathBuf::from("<command line>"));
    if let Some(a) = args.axes {
        cfg.axes = a;
    }
    if let Some(n) = args.pressures_every {
        cfg.pressures_every = n;
    }
    if let Some(r) = args.rate {
        cfg.rate_hz = Some(r);
    }
    if let Some(d) = args.delay {
        cfg.delay_periods = d;
    }
    if let Some(p) = args.profile {
        cfg.device.profile = p;
    }
    if let Some(n) = args.node_id {
        cfg.device.node_id = n;
    }
    if let Some(e) = &args.eds {
        cfg.device.eds = Some(e.clone());
    }
    if let Some(path) = &args.faults {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--faults {}", path.display()))?;
        cfg.faults = FaultPlan::parse(&text, path)?;
    }
    cfg.validate(&origin)?;
    Ok(cfg)
}

/// The process: the emulator plus its transport, encoder and decoder.
struct Valve {
    emu: Emulator,
    transport: FaultyTransport<AnyTransport>,
    valve_faults: ValveFaults,
    encoder: Encoder,
    decoder: Decoder,
    last_valid_command: Instant,
    /// The current silence (no valid command for the watchdog's timeout) was handed to the
    /// emulator; true until the first command, so a valve waiting for its bench has none.
    silence_noted: bool,
    timing: RoundTripTimer,
    /// ValvePressures on Syncs whose full cycle is a multiple of this.
    pressures_every: u64,
}

impl Valve {
    async fn send(&mut self, msg: Message) {
        let frame: CanFrame = match self.encoder.encode(&msg) {
            Ok(f) => f,
            Err(e) => {
                tracing::error!("cannot encode {:?}: {e}", msg.kind());
                return;
            }
        };
        if let Err(e) = self.transport.send(&frame).await {
            // before the bench's first datagram a learnt-peer UDP transport has nobody to
            // send to; that is normal for heartbeats
            tracing::debug!("send {:?}: {e}", msg.kind());
        }
    }

    /// `t_rx_ns`: CLOCK_MONOTONIC when the transport's receive returned the frame.
    async fn on_frame(&mut self, frame: &CanFrame, t_rx_ns: u64) {
        let msg = match self.decoder.decode(frame) {
            Ok(m) => m,
            Err(DecodeError::SkippedCounter { lost, value, .. }) => {
                self.emu.counters_mut().lost_frames += u64::from(lost);
                value
            }
            Err(DecodeError::UnknownId { .. }) => {
                self.emu.counters_mut().foreign_frames += 1;
                return;
            }
            Err(e) => {
                self.emu.counters_mut().rejected_frames += 1;
                tracing::debug!("rejected frame: {e}");
                return;
            }
        };
        match msg {
            Message::Sync(s) => match self.emu.on_sync(s.cycle) {
                Ok(reply) => {
                    if let Some(k) = self.emu.last_sync() {
                        self.timing.on_sync(k, t_rx_ns);
                    }
                    if let Some(c) = self.valve_faults.crash_due(u64::from(s.cycle)) {
                        tracing::error!("fault plan: crash ({:?}) at Sync({})", c.mode, s.cycle);
                        crash_now(c.mode);
                    }
                    // the valve-side faults act on the spool their plan entry names
                    let msg = self
                        .valve_faults
                        .feedback_message(u64::from(s.cycle), &reply);
                    // stamped before the send: a receiver of higher priority on the same CPU
                    // (the daemon on loopback) runs before the send call returns
                    self.timing.on_feedback_sent(monotonic_ns());
                    self.send(msg).await;
                    // the full cycle (the bus carries its low 32 bits): the grid stays put
                    // across the wrap, as the bench counts it
                    let k = self.emu.last_sync().unwrap_or(u64::from(s.cycle));
                    if k.is_multiple_of(self.pressures_every) {
                        self.send(Message::ValvePressures(reply.pressures)).await;
                    }
                }
                Err(SyncError::NoRate) => {
                    if self.emu.counters().syncs_without_rate == 1 {
                        tracing::warn!("Sync({}) unanswered: {}", s.cycle, SyncError::NoRate);
                    }
                }
                Err(e) => tracing::error!("plant refused cycle {}: {e}", s.cycle),
            },
            Message::CycleConfig(c) => {
                let ack = self.emu.on_cycle_config(&c);
                let rate = |mhz: u32| {
                    timing::RunTiming::from_rate_mhz("Rate", mhz)
                        .map_or_else(|_| format!("{mhz} mHz"), |t| format!("{} Hz", t.rate_hz()))
                };
                tracing::info!(
                    "bench asks {} for the next run: {} (in force: {})",
                    rate(c.rate_mhz),
                    ack.result.name(),
                    rate(ack.rate_mhz)
                );
                self.send(Message::CycleConfigAck(ack)).await;
            }
            Message::PilotCommand(_) | Message::PilotCommand2(_) => {
                let before = (self.emu.state(), self.emu.fault());
                let outcome = match msg {
                    Message::PilotCommand2(c) => {
                        // the round-trip timer pairs commands by 8-bit cycle: the last Sync's
                        let cycle_low = self
                            .emu
                            .last_sync()
                            .map_or(0, |k| unwrap_cycle64_mod8(k, c.cycle_mod8) as u8);
                        self.timing.on_command(cycle_low, t_rx_ns);
                        self.emu.on_command2(&c)
                    }
                    Message::PilotCommand(c) => {
                        self.timing.on_command(c.cycle_low, t_rx_ns);
                        self.emu.on_command(&c)
                    }
                    _ => return,
                };
                if outcome == CommandOutcome::WrongAxes
                    && self.emu.counters().commands_wrong_axes == 1
                {
                    tracing::warn!(
                        "{} for a valve of {} spool(s): refused (the bench and the emulator \
                         disagree on the axes; see --axes)",
                        msg.kind().spec().name,
                        self.emu.axes()
                    );
                }
                if matches!(outcome, CommandOutcome::OnTime | CommandOutcome::Disabled) {
                    self.last_valid_command = Instant::now();
                    self.silence_noted = false;
                }
                if (self.emu.state(), self.emu.fault()) != before {
                    tracing::info!(
                        "valve {} -> {} ({:?})",
                        before.0.name(),
                        self.emu.state().name(),
                        outcome
                    );
                    self.send(Message::ValveStatus(self.emu.status())).await;
                }
            }
            // a frame of ours, from another node: not for us
            Message::ValveFeedback(_)
            | Message::ValveFeedback2(_)
            | Message::ValvePressures(_)
            | Message::ValveStatus(_)
            | Message::CycleConfigAck(_) => {
                self.emu.counters_mut().foreign_frames += 1;
            }
        }
    }
}

async fn serve(
    args: &Args,
    cfg: EmulatorConfig,
) -> anyhow::Result<(
    Emulator,
    CounterSnapshot,
    FaultStats,
    ValveFaultStats,
    RoundTripTimer,
)> {
    let transport = AnyTransport::open(&args.transport)
        .await
        .with_context(|| format!("--transport {}", args.transport))?;
    let counters = transport.counters();
    if !cfg.faults.is_empty() {
        tracing::warn!("fault plan active: {:?}", cfg.faults);
    }
    if !cfg.plant.unmodelled.is_off() {
        tracing::warn!(
            "unmodelled effects in the plant: {}",
            cfg.plant.unmodelled.describe().join(", ")
        );
    }
    if cfg.axes > 1 {
        tracing::info!(
            "{} spools, each its own plant (ValveFeedback2 / PilotCommand2)",
            cfg.axes
        );
    }
    if cfg.pressures_every > 1 {
        tracing::info!(
            "ValvePressures on every {}th Sync only (k % {} == 0)",
            cfg.pressures_every,
            cfg.pressures_every
        );
    }
    for (axis, p) in cfg.spool_params().iter().enumerate() {
        if *p != cfg.plant.params {
            tracing::info!("spool {axis}: its own parameters ([spools.{axis}.params]): {p:?}");
        }
    }
    if cfg.supply_coupling.is_on() {
        tracing::warn!(
            "shared supply: P_s = {} Pa - {} Pa s/m^3 x the spools' total flow (the bench's \
             assumption, not the paper's model; off by default)",
            cfg.plant.params.supply_pa,
            cfg.supply_coupling.resistance_pa_s_m3
        );
    }
    let mut valve = Valve {
        emu: Emulator::new(cfg.clone())?,
        transport: FaultyTransport::new(transport, cfg.faults),
        valve_faults: ValveFaults::new(cfg.faults),
        encoder: Encoder::new(),
        decoder: Decoder::new(),
        last_valid_command: Instant::now(),
        silence_noted: true,
        timing: RoundTripTimer::new(args.timing_capacity, args.timestamps.is_some()),
        pressures_every: u64::from(cfg.pressures_every),
    };
    tracing::info!(
        "plant emulator on {} at {}, delay {} periods, watchdog {} cycles / {} ms",
        args.transport,
        cfg.rate_hz
            .map_or("each run's rate".to_owned(), |r| format!("{r} Hz only")),
        cfg.delay_periods,
        cfg.watchdog_cycles,
        cfg.watchdog_timeout_ms
    );
    let status_every = Duration::from_millis(cfg.status_interval_ms);
    let watchdog_timeout = Duration::from_millis(cfg.watchdog_timeout_ms);
    let check_every = status_every
        .min(watchdog_timeout / 4)
        .max(Duration::from_millis(1));
    let mut tick = tokio::time::interval(check_every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut next_status = Instant::now();
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sigterm = signal(SignalKind::terminate())?;
    loop {
        tokio::select! {
            biased;
            _ = sigint.recv() => break,
            _ = sigterm.recv() => break,
            r = valve.transport.recv() => match r {
                Ok(Received::Frame { frame, .. }) => valve.on_frame(&frame, monotonic_ns()).await,
                Ok(Received::Event { event, .. }) => tracing::warn!("bus event {event:?}"),
                Err(e) => {
                    valve.emu.counters_mut().transport_errors += 1;
                    tracing::warn!("receive: {e}");
                    // an error that repeats at once must not become a busy loop
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            },
            now = tick.tick() => {
                if !valve.silence_noted
                    && now.duration_since(valve.last_valid_command) >= watchdog_timeout
                {
                    valve.silence_noted = true;
                    if valve.emu.on_command_timeout() {
                        tracing::warn!("command watchdog: no valid command for {watchdog_timeout:?}, pilot 0, Fault");
                        valve.send(Message::ValveStatus(valve.emu.status())).await;
                    } else {
                        tracing::info!("no valid command for {watchdog_timeout:?}; the valve is {}: nothing to trip", valve.emu.state().name());
                    }
                }
                if now >= next_status {
                    next_status = now + status_every;
                    valve.send(Message::ValveStatus(valve.emu.status())).await;
                }
            }
        }
    }
    let faults = valve.transport.stats();
    Ok((
        valve.emu,
        counters.snapshot(),
        faults,
        valve.valve_faults.stats(),
        valve.timing,
    ))
}

/// One node's end state and counters.
#[derive(Serialize)]
struct NodeExit {
    node_id: u8,
    final_nmt_state: &'static str,
    final_valve_state: &'static str,
    #[serde(flatten)]
    counters: CanopenCounters,
    canopen_faults: CanopenFaultStats,
}

impl NodeExit {
    fn of(n: &CanopenValve) -> Self {
        Self {
            node_id: n.node().get(),
            final_nmt_state: nmt_name(n.nmt_state()),
            final_valve_state: n.valve_state().name(),
            counters: *n.counters(),
            canopen_faults: *n.fault_stats(),
        }
    }
}

#[derive(Serialize)]
struct CanopenExitStats<'a> {
    transport: &'a str,
    profile: Profile,
    /// Spools behind the devices (CiA 401: one channel pair each; CiA 408: one valve each).
    axes: usize,
    /// The first node's (the one device of a one-node bus).
    #[serde(flatten)]
    first: NodeExit,
    /// Every node, slot 0 first (CiA 408 with two spools: two valves).
    nodes: Vec<NodeExit>,
    frames_not_canopen: u64,
    transport_errors: u64,
    transport_sent: u64,
    transport_received: u64,
    transport_sequence_gaps: u64,
    transport_decode_failures: u64,
    transport_foreign: u64,
    faults: FaultStats,
}

fn nmt_name(s: canopen::NmtState) -> &'static str {
    match s {
        canopen::NmtState::Initialising => "initialising",
        canopen::NmtState::PreOperational => "pre-operational",
        canopen::NmtState::Operational => "operational",
        canopen::NmtState::Stopped => "stopped",
    }
}

fn log_event(node: canopen::NodeId, e: &ValveEvent) {
    let _node = tracing::info_span!("node", id = node.get()).entered();
    match e {
        ValveEvent::PeriodRefused { period_us } => tracing::error!(
            "NMT start refused: communication cycle period 0x1006 = {period_us} us is 0 or \
             outside the bench's range of rates (10 us .. 1 s); EMCY 0x6300 sent, back to \
             pre-operational: the master must write 0x1006 before starting the node"
        ),
        ValveEvent::ModeRefused {
            device_mode,
            control_mode,
        } => tracing::error!(
            "ACTIVE refused: 0x6042 device mode = {device_mode}, 0x6043 control mode = \
             {control_mode}; this valve runs set-point via bus (1) in spool open loop (1) only \
             (the bench closes the loop): fault, EMCY 0x6300"
        ),
        ValveEvent::RunStarted { period_us } => tracing::info!(
            "operational: a run starts, period {period_us} us from 0x1006 ({} Hz), delta = T",
            1e6 / f64::from(*period_us)
        ),
        ValveEvent::RpdoTimeout(n) => {
            tracing::warn!(
                "RPDO{} event timer ran out: fault reaction, pilot 0 (EMCY 0x8250)",
                n + 1
            )
        }
        ValveEvent::HeartbeatLost(node) => {
            tracing::warn!("heartbeat of node {node} lost: fault reaction, pilot 0 (EMCY 0x8130)")
        }
        ValveEvent::FaultInjected { fault, cycle } => {
            tracing::warn!("fault plan: {fault} at cycle {cycle}")
        }
        ValveEvent::PlantRefused(why) => tracing::error!("plant refused a cycle: {why}"),
        ValveEvent::Nmt(s) => tracing::info!("NMT state {}", nmt_name(*s)),
        ValveEvent::ValveState { from, to } => tracing::info!("valve {from} -> {to}"),
        other => tracing::info!("{other:?}"),
    }
}

fn to_can(f: &canopen::Frame) -> Option<CanFrame> {
    let id = can_protocol::CanId::standard(f.cob_id()).ok()?;
    CanFrame::new_data(id, f.data()).ok()
}

fn from_can(f: &CanFrame) -> Option<canopen::Frame> {
    match (f.kind(), f.id()) {
        (can_protocol::FrameKind::Data, can_protocol::CanId::Standard(id)) => {
            canopen::Frame::new(id, f.data()).ok()
        }
        _ => None,
    }
}

/// The CANopen device on a transport: frames in, the device's timers, frames out.
async fn canopen_main(args: &Args, cfg: EmulatorConfig) -> anyhow::Result<()> {
    let mut valve = CanopenBus::new(&cfg).context("building the CANopen device")?;
    let transport = AnyTransport::open(&args.transport)
        .await
        .with_context(|| format!("--transport {}", args.transport))?;
    let counters = transport.counters();
    let mut transport = FaultyTransport::new(transport, cfg.faults);
    if !cfg.faults.is_empty() {
        tracing::warn!("fault plan active: {:?}", cfg.faults);
    }
    if !cfg.plant.unmodelled.is_off() {
        tracing::warn!(
            "unmodelled effects in the plant: {}",
            cfg.plant.unmodelled.describe().join(", ")
        );
    }
    let nodes: Vec<String> = valve.nodes().iter().map(|n| n.node().to_string()).collect();
    tracing::info!(
        "plant emulator on {}: CANopen {} node(s) {} ({}), {} spool(s), {}",
        args.transport,
        cfg.device.profile,
        nodes.join(", "),
        valve.first().store().od().source,
        valve.axes(),
        if cfg.faults.no_boot.is_some() {
            "never booting (fault plan)"
        } else {
            "boot-up now"
        }
    );
    let start = Instant::now();
    let now_ns = move || start.elapsed().as_nanos() as u64;
    let (mut not_canopen, mut transport_errors) = (0u64, 0u64);
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sigterm = signal(SignalKind::terminate())?;
    valve.power_on(now_ns());
    loop {
        while let Some((node, e)) = valve.poll_event() {
            log_event(node, &e);
        }
        transport.set_cycle(valve.first().cycle().unwrap_or(0));
        while let Some(f) = valve.poll_transmit() {
            let Some(frame) = to_can(&f) else { continue };
            if let Err(e) = transport.send(&frame).await {
                // before the master's first datagram a learnt-peer UDP transport has nobody
                // to send to (the boot-up); that is normal
                tracing::debug!("send {f:?}: {e}");
            }
        }
        let deadline = valve
            .poll_timeout()
            .map(|t| start + Duration::from_nanos(t));
        tokio::select! {
            biased;
            _ = sigint.recv() => break,
            _ = sigterm.recv() => break,
            r = transport.recv() => match r {
                Ok(Received::Frame { frame, .. }) => match from_can(&frame) {
                    Some(f) => valve.handle_frame(now_ns(), &f),
                    None => not_canopen += 1,
                },
                Ok(Received::Event { event, .. }) => tracing::warn!("bus event {event:?}"),
                Err(e) => {
                    transport_errors += 1;
                    tracing::warn!("receive: {e}");
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            },
            _ = async {
                match deadline {
                    Some(d) => tokio::time::sleep_until(d).await,
                    None => std::future::pending().await,
                }
            } => valve.handle_timeout(now_ns()),
        }
    }
    let t = counters.snapshot();
    let stats = CanopenExitStats {
        transport: &args.transport,
        profile: cfg.device.profile,
        axes: valve.axes(),
        first: NodeExit::of(valve.first()),
        nodes: valve.nodes().iter().map(NodeExit::of).collect(),
        frames_not_canopen: not_canopen,
        transport_errors,
        transport_sent: t.sent,
        transport_received: t.received,
        transport_sequence_gaps: t.rx_sequence_gaps,
        transport_decode_failures: t.decode_failures,
        transport_foreign: t.rx_foreign,
        faults: transport.stats(),
    };
    let json = serde_json::to_string_pretty(&stats)?;
    match &args.stats {
        Some(path) => std::fs::write(path, json + "\n")
            .with_context(|| format!("--stats {}", path.display()))?,
        None => println!("{json}"),
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    init_logging(args.log_format);
    let result = (|| -> anyhow::Result<()> {
        let cfg = load_config(&args)?;
        if !(0..=99).contains(&args.priority) {
            anyhow::bail!("--priority {} is not within 0..=99", args.priority);
        }
        let rt = rt_setup::apply(&rt_setup::RtConfig::scheduling(args.priority, args.cpu));
        for (step, why) in rt.failures() {
            tracing::warn!("the emulator runs without {step}: {why}");
        }
        // one thread: the valve is a strictly sequential state machine, and a single-threaded
        // runtime answers a Sync without a cross-thread hand-off
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("tokio runtime")?;
        if cfg.device.profile.is_canopen() {
            return rt.block_on(canopen_main(&args, cfg));
        }
        let (emu, t, faults, valve_faults, mut timing) = rt.block_on(serve(&args, cfg.clone()))?;
        if t.rx_foreign > 0 {
            tracing::warn!(
                "{} UDP datagrams from an address other than the bench's were dropped (another \
                 process sent to the emulator's port)",
                t.rx_foreign
            );
        }
        if let Some(path) = &args.timestamps {
            let file = std::fs::File::create(path)
                .with_context(|| format!("--timestamps {}", path.display()))?;
            let mut out = std::io::BufWriter::new(file);
            let (written, dropped) = timing
                .write_csv(&mut out)
                .and_then(|n| std::io::Write::flush(&mut out).map(|()| n))
                .with_context(|| format!("--timestamps {}", path.display()))?;
            if dropped > 0 {
                tracing::warn!(
                    "--timestamps: {dropped} cycles past --timing-capacity were not kept ({written} written)"
                );
            }
        }
        let stats = ExitStats {
            transport: &args.transport,
            rate_hz: emu.timing().map(|t| t.rate_hz()),
            delay_periods: cfg.delay_periods,
            final_state: emu.state().name(),
            final_fault: emu.fault().name(),
            counters: *emu.counters(),
            transport_sent: t.sent,
            transport_received: t.received,
            transport_sequence_gaps: t.rx_sequence_gaps,
            transport_decode_failures: t.decode_failures,
            transport_foreign: t.rx_foreign,
            faults,
            valve_faults,
            round_trip: timing.summary(),
            axes: emu.axes(),
            pressures_every: cfg.pressures_every,
            supply_coupling: emu.supply_stats(),
            command_silences: emu.command_silences().to_vec(),
        };
        let json = serde_json::to_string_pretty(&stats)?;
        match &args.stats {
            Some(path) => std::fs::write(path, json + "\n")
                .with_context(|| format!("--stats {}", path.display()))?,
            None => println!("{json}"),
        }
        Ok(())
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("spoolbench-plant-emulator: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
