//! What the emulated CANopen device reports: its own EMCY codes, why it cannot be built, its
//! counters and fault statistics (printed at the emulator's exit) and its events.

use can_protocol::profile::Profile;
use canopen::cia408::ValveState;
use canopen::{NmtState, NodeId, ResetKind};
use serde::Serialize;

/// EMCY codes the emulated device raises itself, beyond `canopen::device::emcy_code`.
pub mod emcy_code {
    /// 0x6300 "data set": a parameter the device cannot run with (0x1006, 0x6042, 0x6043).
    pub const PARAMETER: u16 = 0x6300;
    /// 0x5000 "device hardware": the injected internal fault.
    pub const INTERNAL: u16 = 0x5000;
}

/// Why the device cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum CanopenError {
    #[error("[faults] node {node} is none of the emulated nodes ({nodes})")]
    FaultNode { node: u8, nodes: String },
    #[error("[device] profile {0} is not a CANopen profile")]
    NotCanopen(Profile),
    #[error("[device] node_id {0} is not within 1..=127")]
    Node(u8),
    #[error("[device] eds: {0}")]
    Eds(#[from] canopen::EdsError),
    #[error("[device] eds {file}: {what} is needed by the {profile} profile: {why}")]
    Object {
        file: String,
        what: String,
        profile: Profile,
        why: String,
    },
    #[error(
        "axes = {0}: one emulated CiA 408 valve has one axis; two spools are two valves \
         (nodes node_id and node_id + 1: `canopen_bus::CanopenBus`)"
    )]
    Axes(usize),
    #[error("[device] {0}")]
    Scaling(#[from] can_protocol::profile::ProfileError),
    #[error("plant: {0}")]
    Plant(#[from] valve_model::PlantError),
}

/// What the emulator process counts (printed at exit).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CanopenCounters {
    /// Frames handed to the device.
    pub frames_received: u64,
    /// SYNCs the device took (in Pre-operational and Operational).
    pub syncs: u64,
    /// SYNCs outside a run (not Operational, or the period refused): nothing integrated.
    pub syncs_outside_run: u64,
    /// Runs started (Operational with a usable 0x1006).
    pub runs: u64,
    /// Entries into Operational refused for 0x1006.
    pub period_refusals: u64,
    /// Cycles integrated (SYNC gaps included).
    pub cycles_integrated: u64,
    /// Cycles whose SYNC never came (by the SYNC counter).
    pub syncs_skipped: u64,
    /// SYNCs repeating the previous counter value (taken as the next cycle).
    pub sync_counter_repeats: u64,
    /// SYNCs at which an RPDO was applied.
    pub rpdo_cycles: u64,
    /// SYNCs of a run with no RPDO since the previous one (after the first RPDO of the run).
    pub cycles_without_rpdo: u64,
    /// RPDO event-timer deadlines missed (the command watchdog).
    pub rpdo_timeouts: u64,
    /// RPDOs shorter than their mapping (refused).
    pub rpdo_length_errors: u64,
    /// The master's heartbeat lost.
    pub heartbeat_losses: u64,
    /// No SYNC for 1.5 periods.
    pub sync_timeouts: u64,
    /// CiA 408: ACTIVE refused for 0x6042 / 0x6043.
    pub mode_refusals: u64,
    /// Resets carried out (NMT or injected).
    pub resets: u64,
    /// Positions outside the raw range (sent saturated).
    pub position_saturated: u64,
    /// TPDOs sent.
    pub tpdos_sent: u64,
    /// Heartbeats sent (boot-ups not counted).
    pub heartbeats_sent: u64,
    /// Boot-up messages sent.
    pub boot_ups_sent: u64,
    /// EMCY frames sent.
    pub emcys_sent: u64,
    /// Cycles the plant refused to integrate (non-finite state): the run stops.
    pub plant_errors: u64,
}

/// What the injected CANopen faults did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CanopenFaultStats {
    /// Frames ignored by the node that never boots.
    pub ignored_unbooted: u64,
    /// SDO requests answered with the injected abort.
    pub sdo_aborts: u64,
    /// SDO requests left unanswered by the injected silence.
    pub sdo_silenced: u64,
    /// Injected resets.
    pub device_resets: u64,
    /// Heartbeats not sent.
    pub heartbeats_suppressed: u64,
    /// Injected EMCYs.
    pub emcys_injected: u64,
    /// Injected internal faults (CiA 408 status word to FAULT).
    pub status_faults: u64,
    /// TPDOs not sent.
    pub tpdos_suppressed: u64,
}

/// What happened, for the process's log and the tests.
#[derive(Debug, Clone, PartialEq)]
pub enum ValveEvent {
    /// The NMT state changed.
    Nmt(NmtState),
    /// A reset was carried out.
    Reset(ResetKind),
    /// Operational with this period: a run starts (the plant at its initial state).
    RunStarted { period_us: u32 },
    /// Operational refused: 0x1006 is 0 or outside the bench's range of rates.
    PeriodRefused { period_us: u32 },
    /// CiA 408 state change.
    ValveState { from: ValveState, to: ValveState },
    /// CiA 408: ACTIVE asked with a device or control mode the emulator cannot run.
    ModeRefused { device_mode: i64, control_mode: i64 },
    /// RPDO `n` missed its event-timer deadline: fault reaction.
    RpdoTimeout(u16),
    /// RPDO `n` is back.
    RpdoResumed(u16),
    /// The master's heartbeat stopped: fault reaction.
    HeartbeatLost(NodeId),
    /// It came back.
    HeartbeatResumed(NodeId),
    /// No SYNC for 1.5 periods.
    SyncTimeout,
    /// An injected fault acted (its TOML name and the cycle).
    FaultInjected { fault: &'static str, cycle: u64 },
    /// The plant refused a cycle; the run stopped.
    PlantRefused(String),
}
