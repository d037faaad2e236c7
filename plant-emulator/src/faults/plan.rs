//! The fault plan: which faults the emulator injects, when (in Sync cycles) and how hard, as a
//! TOML table (`[faults]` of the emulator's file, or a file of its own); unknown fields and
//! out-of-range values are errors naming the field.

use std::path::{Path, PathBuf};

use can_protocol::MessageKind;
use serde::{Deserialize, Serialize};

use super::entries::FaultEntries;
pub use super::sensor::{NoiseFault, StuckLvdtFault, WindowOverlap};

/// Every fault the emulator can inject; all absent by default (a healthy valve).
///
/// Windows are in Sync cycles of the current run: a fault is active for cycles
/// `from_cycle .. from_cycle + cycles` (`cycles` absent: to the end of the run). Frames the
/// emulator sends before the first Sync count as cycle 0.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultPlan {
    /// Seed of the fault generator (ChaCha8: the same seed gives the same faults).
    pub seed: u64,
    /// Random frame loss, single frames and bursts.
    pub loss: Option<LossFault>,
    /// Added transmission delay and jitter.
    pub delay: Option<DelayFault>,
    /// Frames sent with a wrong CRC.
    pub corrupt_crc: Option<RateFault>,
    /// Frames sent with the previous frame's alive counter.
    pub repeat_alive: Option<RateFault>,
    /// Alive counter jumps (as if frames had been lost before the bench).
    pub skip_alive: Option<SkipAliveFault>,
    /// Nothing sent for a window: the valve gone bus-off, as the bench sees it.
    pub silence: Option<SilenceFault>,
    /// Position sensors freeze: a table, or an array of tables (one entry per spool and
    /// window; one spool's windows must not overlap).
    pub stuck_lvdt: FaultEntries<StuckLvdtFault>,
    /// Extra position-sensor noise on top of the plant's own: a table or an array of tables;
    /// entries active on one spool at once add up, each with its own draws.
    pub noise: FaultEntries<NoiseFault>,
    /// The emulator process dies.
    pub crash: Option<CrashFault>,
    /// Another node on the bus: extra frames with an identifier that is not the bench's.
    pub foreign: Option<ForeignFault>,
    /// CANopen profiles: the node never boots (no boot-up, no heartbeat, no SDO answer).
    pub no_boot: Option<NoBootFault>,
    /// CANopen profiles: SDO requests to one object are answered with an abort.
    pub sdo_abort: Option<SdoAbortFault>,
    /// CANopen profiles: SDO requests to one object get no answer (the master's SDO timeout).
    pub sdo_silent: Option<SdoSilentFault>,
    /// CANopen profiles: the device resets itself (reset node, a new boot-up) at a cycle.
    pub device_reset: Option<AtCycleFault>,
    /// CANopen profiles: the heartbeat stops (boot-ups are still sent).
    pub heartbeat_stop: Option<CycleWindowFault>,
    /// CANopen profiles: an EMCY is sent at a cycle.
    pub emcy: Option<EmcyFault>,
    /// CiA 408: the valve's status word goes to FAULT at a cycle (an internal fault: fault
    /// reaction, FAULT_DISABLED, EMCY 0x5000).
    pub status_fault: Option<AtCycleFault>,
    /// CANopen profiles: the TPDOs stop for a window (SYNC, heartbeat and SDO go on).
    pub tpdo_stop: Option<CycleWindowFault>,
    /// CANopen profiles: the node the device faults above act on, where the emulator has
    /// several (a valve per spool); absent: the first (checked by `canopen_bus`).
    pub node: Option<u8>,
}

/// The node stays in Initialising: it never sends its boot-up and ignores every frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoBootFault {}

/// Which SDO transfers an [`SdoAbortFault`] hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SdoAccess {
    /// Uploads (the master reads).
    Read,
    /// Downloads (the master writes).
    Write,
    /// Both.
    #[default]
    Any,
}

/// Every SDO request of `access` to `index`/`sub` is answered with abort `code` (at most
/// `times` times; absent: always) instead of being served.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SdoAbortFault {
    pub index: u16,
    pub sub: u8,
    pub access: SdoAccess,
    /// CiA 301 abort code (default 0x08000000, general error).
    pub code: u32,
    pub times: Option<u32>,
}

impl Default for SdoAbortFault {
    fn default() -> Self {
        Self {
            index: 0x1006,
            sub: 0,
            access: SdoAccess::Any,
            code: 0x0800_0000,
            times: None,
        }
    }
}

/// Every SDO request of `access` to `index`/`sub` goes unanswered (at most `times` times;
/// absent: always), as from a device whose SDO server hangs on that object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SdoSilentFault {
    pub index: u16,
    pub sub: u8,
    pub access: SdoAccess,
    pub times: Option<u32>,
}

impl Default for SdoSilentFault {
    fn default() -> Self {
        Self {
            index: 0x1006,
            sub: 0,
            access: SdoAccess::Any,
            times: None,
        }
    }
}

/// A fault that happens once, at the first SYNC of cycle >= `at_cycle` in Operational.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AtCycleFault {
    pub at_cycle: u64,
}

/// A fault active for cycles `from_cycle .. from_cycle + cycles` (absent: to the end).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CycleWindowFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
}

/// An EMCY (`code`, error register `register`) sent once at `at_cycle`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmcyFault {
    pub at_cycle: u64,
    /// Error code (default 0x1000, generic error).
    pub code: u16,
    /// Error register 0x1001 (default 0x01, generic).
    pub register: u8,
}

impl Default for EmcyFault {
    fn default() -> Self {
        Self {
            at_cycle: 0,
            code: 0x1000,
            register: 0x01,
        }
    }
}

/// Which of the emulator's frames a transport fault hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// Every frame.
    #[default]
    All,
    /// `ValveFeedback` only (the frame the control loop needs).
    Feedback,
    /// `ValvePressures` only.
    Pressures,
    /// `ValveStatus` only.
    Status,
}

impl Target {
    /// Whether a frame of `kind` (`None`: not one of ours) is hit.
    pub fn hits(self, kind: Option<MessageKind>) -> bool {
        match self {
            Target::All => true,
            Target::Feedback => kind == Some(MessageKind::ValveFeedback),
            Target::Pressures => kind == Some(MessageKind::ValvePressures),
            Target::Status => kind == Some(MessageKind::ValveStatus),
        }
    }
}

/// A window of Sync cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub from_cycle: u64,
    /// Length; `None`: to the end of the run.
    pub cycles: Option<u64>,
}

impl Window {
    /// Whether `cycle` is inside.
    pub fn contains(self, cycle: u64) -> bool {
        cycle >= self.from_cycle && self.cycles.is_none_or(|n| cycle - self.from_cycle < n)
    }

    /// Whether a cycle is in both.
    pub fn overlaps(self, other: Window) -> bool {
        let end = |w: Window| {
            w.cycles
                .map_or(u64::MAX, |n| w.from_cycle.saturating_add(n))
        };
        self.from_cycle < end(other) && other.from_cycle < end(self)
    }
}

impl std::fmt::Display for Window {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.cycles {
            Some(n) => write!(
                f,
                "cycles {}..{}",
                self.from_cycle,
                self.from_cycle.saturating_add(n)
            ),
            None => write!(f, "cycles {}.. (to the end)", self.from_cycle),
        }
    }
}

/// Random loss: each frame is lost with probability `rate`; with probability `burst_rate` a
/// burst of `burst_frames` consecutive frames starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    pub target: Target,
    /// Probability that one frame is lost, [0, 1].
    pub rate: f64,
    /// Probability per frame that a burst starts, [0, 1].
    pub burst_rate: f64,
    /// Frames lost in a burst (the one that starts it included), >= 1.
    pub burst_frames: u32,
}

impl Default for LossFault {
    fn default() -> Self {
        Self {
            from_cycle: 0,
            cycles: None,
            target: Target::All,
            rate: 0.0,
            burst_rate: 0.0,
            burst_frames: 1,
        }
    }
}

/// Every hit frame leaves `delay_us` plus a uniform `[0, jitter_us)` later than it was sent
/// (frames keep their order, as on a CAN bus).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DelayFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    pub target: Target,
    /// Fixed added delay, us.
    pub delay_us: u64,
    /// Upper bound of the added uniform jitter, us.
    pub jitter_us: u64,
}

/// A fault hitting each frame with probability `rate`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RateFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    pub target: Target,
    /// Probability per frame, [0, 1] (default 1: every frame in the window).
    pub rate: f64,
}

impl Default for RateFault {
    fn default() -> Self {
        Self {
            from_cycle: 0,
            cycles: None,
            target: Target::All,
            rate: 1.0,
        }
    }
}

/// The alive counter of a hit frame jumps `skip` values ahead (and stays consistent after).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SkipAliveFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    pub target: Target,
    /// Probability per frame, [0, 1] (default 1).
    pub rate: f64,
    /// Counter values skipped, 1..=14 (15 would look like a repeat modulo 16).
    pub skip: u8,
}

impl Default for SkipAliveFault {
    fn default() -> Self {
        Self {
            from_cycle: 0,
            cycles: None,
            target: Target::All,
            rate: 1.0,
            skip: 1,
        }
    }
}

/// Nothing leaves the emulator for `cycles` cycles from `from_cycle`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SilenceFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    pub target: Target,
}

/// After each hit frame, with probability `rate`, a frame of identifier `id` (standard, not
/// one of the DBC's) follows it: traffic of another node the bench must count and ignore.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForeignFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    pub target: Target,
    /// Probability per frame, [0, 1] (default 1).
    pub rate: f64,
    /// 11-bit identifier, not one of spoolbench.dbc's.
    pub id: u16,
}

impl Default for ForeignFault {
    fn default() -> Self {
        Self {
            from_cycle: 0,
            cycles: None,
            target: Target::All,
            rate: 1.0,
            id: 0x123,
        }
    }
}

/// The emulator dies on receiving the first Sync of cycle >= `at_cycle`, before answering it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CrashFault {
    pub at_cycle: u64,
    pub mode: CrashMode,
}

impl Default for CrashFault {
    fn default() -> Self {
        Self {
            at_cycle: 1000,
            mode: CrashMode::Kill,
        }
    }
}

/// How the emulator dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CrashMode {
    /// SIGKILL to itself: no destructor, no exit counters (a power loss).
    #[default]
    Kill,
    /// `abort()`: SIGABRT, as a failed assertion in C would.
    Abort,
    /// `exit(70)` (EX_SOFTWARE) without writing the exit counters.
    Exit,
}

/// A fault plan that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultPlanError {
    #[error("fault plan {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("`{field}` = {value} must be {need}")]
    Invalid {
        /// Dotted path of the field, e.g. `faults.loss.rate`, `faults.noise[1].std_m`.
        field: String,
        value: f64,
        need: &'static str,
    },
    #[error(transparent)]
    Overlap(Box<WindowOverlap>),
}

pub(super) fn probability(field: &str, p: f64) -> Result<(), FaultPlanError> {
    if p.is_finite() && (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(FaultPlanError::Invalid {
            field: field.to_owned(),
            value: p,
            need: "a probability within [0, 1]",
        })
    }
}

pub(super) fn nonempty(field: &str, cycles: Option<u64>) -> Result<(), FaultPlanError> {
    if cycles == Some(0) {
        Err(FaultPlanError::Invalid {
            field: field.to_owned(),
            value: 0.0,
            need: ">= 1 (or absent: to the end of the run)",
        })
    } else {
        Ok(())
    }
}

/// Largest added delay accepted: a second is already far beyond any watchdog.
const MAX_DELAY_US: u64 = 1_000_000;

impl FaultPlan {
    /// True when no fault is configured.
    pub fn is_empty(&self) -> bool {
        *self
            == FaultPlan {
                seed: self.seed,
                ..FaultPlan::default()
            }
    }

    /// Parses a standalone fault plan (the fields of `[faults]` at top level); `origin` names
    /// it in errors, with toml's line and column.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, FaultPlanError> {
        let plan: Self = toml::from_str(text).map_err(|e| FaultPlanError::Parse {
            path: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        plan.validate()?;
        Ok(plan)
    }

    /// Checks what serde cannot: probabilities, windows, sizes.
    pub fn validate(&self) -> Result<(), FaultPlanError> {
        let bad = |field: &str, value, need| {
            Err(FaultPlanError::Invalid {
                field: field.to_owned(),
                value,
                need,
            })
        };
        if let Some(l) = &self.loss {
            nonempty("faults.loss.cycles", l.cycles)?;
            probability("faults.loss.rate", l.rate)?;
            probability("faults.loss.burst_rate", l.burst_rate)?;
            if l.burst_frames == 0 {
                return bad("faults.loss.burst_frames", 0.0, ">= 1");
            }
        }
        if let Some(d) = &self.delay {
            nonempty("faults.delay.cycles", d.cycles)?;
            if d.delay_us > MAX_DELAY_US {
                return bad("faults.delay.delay_us", d.delay_us as f64, "<= 1000000");
            }
            if d.jitter_us > MAX_DELAY_US {
                return bad("faults.delay.jitter_us", d.jitter_us as f64, "<= 1000000");
            }
        }
        if let Some(c) = &self.corrupt_crc {
            nonempty("faults.corrupt_crc.cycles", c.cycles)?;
            probability("faults.corrupt_crc.rate", c.rate)?;
        }
        if let Some(r) = &self.repeat_alive {
            nonempty("faults.repeat_alive.cycles", r.cycles)?;
            probability("faults.repeat_alive.rate", r.rate)?;
        }
        if let Some(s) = &self.skip_alive {
            nonempty("faults.skip_alive.cycles", s.cycles)?;
            probability("faults.skip_alive.rate", s.rate)?;
            if !(1..=14).contains(&s.skip) {
                return bad("faults.skip_alive.skip", f64::from(s.skip), "within 1..=14");
            }
        }
        if let Some(s) = &self.silence {
            nonempty("faults.silence.cycles", s.cycles)?;
        }
        if let Some(f) = &self.foreign {
            nonempty("faults.foreign.cycles", f.cycles)?;
            probability("faults.foreign.rate", f.rate)?;
            let ours = can_protocol::CanId::standard(f.id)
                .map(|id| MessageKind::from_id(id).is_some())
                .unwrap_or(true);
            if ours {
                return bad(
                    "faults.foreign.id",
                    f64::from(f.id),
                    "an 11-bit identifier (<= 0x7FF) that is not one of spoolbench.dbc's",
                );
            }
        }
        if let Some(h) = &self.heartbeat_stop {
            nonempty("faults.heartbeat_stop.cycles", h.cycles)?;
        }
        if let Some(t) = &self.tpdo_stop {
            nonempty("faults.tpdo_stop.cycles", t.cycles)?;
        }
        if let Some(a) = &self.sdo_abort {
            if a.code == 0 {
                return bad(
                    "faults.sdo_abort.code",
                    0.0,
                    "a non-zero CiA 301 abort code",
                );
            }
            nonempty("faults.sdo_abort.times", a.times.map(u64::from))?;
        }
        if let Some(a) = &self.sdo_silent {
            nonempty("faults.sdo_silent.times", a.times.map(u64::from))?;
        }
        self.validate_sensors()
    }
}

macro_rules! windowed {
    ($($t:ty),*) => {$(
        impl $t {
            /// The cycles it is active in.
            pub fn window(&self) -> Window {
                Window { from_cycle: self.from_cycle, cycles: self.cycles }
            }
        }
    )*};
}
windowed!(
    LossFault,
    DelayFault,
    RateFault,
    SkipAliveFault,
    SilenceFault,
    StuckLvdtFault,
    NoiseFault,
    ForeignFault,
    CycleWindowFault
);

impl FaultPlan {
    /// The faults that exist only for the CANopen profiles, by their TOML names.
    pub fn canopen_only(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let mut add = |present: bool, name| {
            if present {
                v.push(name);
            }
        };
        add(self.no_boot.is_some(), "faults.no_boot");
        add(self.sdo_abort.is_some(), "faults.sdo_abort");
        add(self.sdo_silent.is_some(), "faults.sdo_silent");
        add(self.device_reset.is_some(), "faults.device_reset");
        add(self.heartbeat_stop.is_some(), "faults.heartbeat_stop");
        add(self.emcy.is_some(), "faults.emcy");
        add(self.status_fault.is_some(), "faults.status_fault");
        add(self.tpdo_stop.is_some(), "faults.tpdo_stop");
        add(self.node.is_some(), "faults.node");
        v
    }

    /// The faults of our own frames that a CANopen device cannot have (E2E counters, the
    /// feedback frame's position), by their TOML names.
    pub fn spoolbench_only(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let mut add = |present: bool, name| {
            if present {
                v.push(name);
            }
        };
        add(self.repeat_alive.is_some(), "faults.repeat_alive");
        add(self.skip_alive.is_some(), "faults.skip_alive");
        add(!self.stuck_lvdt.is_empty(), "faults.stuck_lvdt");
        add(!self.noise.is_empty(), "faults.noise");
        v
    }
}
