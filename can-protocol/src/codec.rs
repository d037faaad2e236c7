//! Typed messages of `spoolbench.dbc` and their allocation-free encoder (with per-message alive
//! counters) and decoder (with per-message E2E checkers), plus the cycle-number unwrapping.
//! The signal ranges are the spec's (`spec.rs`); the associated constants here name them.

use crate::e2e::{self, AliveCounter, CounterError, E2eChecker};
use crate::frame::{CanFrame, CanId, FrameKind};
use crate::scale;
use crate::spec::{self, MessageSpec};
use thiserror::Error;

/// Most signals in one message.
const MAX_SIGNALS: usize = 8;

/// The valve's state machine, in the spirit of the CiA 408 status word.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum ValveState {
    /// Powering up; no command is followed.
    #[default]
    Init = 0,
    /// Ready, output stage off (Enable = 0 or no command yet).
    Disabled = 1,
    /// Enabled, holding the last valid command (e.g. one command frame was lost).
    Hold = 2,
    /// Following PilotCommand.
    Active = 3,
    /// Faulted; see the fault code in ValveStatus. Pilot held at zero.
    Fault = 4,
}

impl ValveState {
    /// Every state, by raw value.
    pub const ALL: [ValveState; 5] = [
        ValveState::Init,
        ValveState::Disabled,
        ValveState::Hold,
        ValveState::Active,
        ValveState::Fault,
    ];

    /// The DBC value description.
    pub fn name(self) -> &'static str {
        match self {
            ValveState::Init => "Init",
            ValveState::Disabled => "Disabled",
            ValveState::Hold => "Hold",
            ValveState::Active => "Active",
            ValveState::Fault => "Fault",
        }
    }

    fn from_raw(raw: i64) -> Option<Self> {
        Self::ALL.get(usize::try_from(raw).ok()?).copied()
    }
}

/// Why the valve is in `Fault` (or `None`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum FaultCode {
    /// No fault.
    #[default]
    None = 0,
    /// No valid PilotCommand within the watchdog time.
    CommandWatchdog = 1,
    /// PilotCommand frames failed their E2E check.
    BadFrame = 2,
    /// LVDT or pressure sensor out of range or broken.
    Sensor = 3,
    /// Supply pressure too low.
    Supply = 4,
    /// Oil temperature out of range.
    OilTemperature = 5,
    /// No Sync within the watchdog time.
    SyncLost = 6,
    /// Internal error of the valve electronics.
    Internal = 7,
}

impl FaultCode {
    /// Every fault code, by raw value.
    pub const ALL: [FaultCode; 8] = [
        FaultCode::None,
        FaultCode::CommandWatchdog,
        FaultCode::BadFrame,
        FaultCode::Sensor,
        FaultCode::Supply,
        FaultCode::OilTemperature,
        FaultCode::SyncLost,
        FaultCode::Internal,
    ];

    /// The DBC value description.
    pub fn name(self) -> &'static str {
        match self {
            FaultCode::None => "None",
            FaultCode::CommandWatchdog => "CommandWatchdog",
            FaultCode::BadFrame => "BadFrame",
            FaultCode::Sensor => "Sensor",
            FaultCode::Supply => "Supply",
            FaultCode::OilTemperature => "OilTemperature",
            FaultCode::SyncLost => "SyncLost",
            FaultCode::Internal => "Internal",
        }
    }

    fn from_raw(raw: i64) -> Option<Self> {
        Self::ALL.get(usize::try_from(raw).ok()?).copied()
    }
}

/// `Sync` (0x080, bench -> valve): start of control cycle `cycle`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sync {
    /// Control cycle number k.
    pub cycle: u32,
}

/// `ValveFeedback` (0x181, valve -> bench): main-spool state sampled at Sync(k).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ValveFeedback {
    /// Low 8 bits of the cycle k answered; see [`unwrap_cycle`].
    pub cycle_low: u8,
    /// Valve state.
    pub state: ValveState,
    /// Main-spool position in units of [`scale::POSITION_LSB_M`] (range +-250000 = +-25 mm).
    pub position_raw: i32,
}

impl ValveFeedback {
    /// Largest |position_raw| the DBC allows: [`spec::POSITION_RAW_MAX`].
    pub const POSITION_RAW_MAX: i32 = spec::POSITION_RAW_MAX;

    /// Like [`Self::new`], but a position beyond +-25 mm is clamped to the range (a saturated
    /// sensor) instead of refused; the flag says whether it was. NaN reads as 0, clamped.
    pub fn new_saturating(cycle: u32, state: ValveState, position_m: f64) -> (Self, bool) {
        let limit = f64::from(Self::POSITION_RAW_MAX);
        let raw = (position_m / scale::POSITION_LSB_M).round();
        let clamped = if raw.is_nan() {
            0.0
        } else {
            raw.clamp(-limit, limit)
        };
        let fb = Self {
            cycle_low: cycle as u8,
            state,
            position_raw: clamped as i32,
        };
        (fb, clamped != raw)
    }

    /// Feedback for cycle `cycle` at `position_m`, quantised by [`scale::position_to_raw`].
    pub fn new(cycle: u32, state: ValveState, position_m: f64) -> Result<Self, EncodeError> {
        let position_raw =
            scale::position_to_raw(position_m).ok_or(EncodeError::NotRepresentable {
                message: spec::VALVE_FEEDBACK.name,
                signal: "Position",
                value: position_m,
            })?;
        let fb = Self {
            cycle_low: cycle as u8,
            state,
            position_raw,
        };
        check_ranges(&spec::VALVE_FEEDBACK, &fb.raw()).map_err(EncodeError::from)?;
        Ok(fb)
    }

    /// Main-spool position, m.
    pub fn position_m(&self) -> f64 {
        scale::raw_to_position(self.position_raw)
    }

    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            self.state as i64,
            i64::from(self.cycle_low),
            i64::from(self.position_raw),
        ])
    }
}

/// `ValvePressures` (0x281, valve -> bench): pressures and oil temperature sampled at Sync(k).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ValvePressures {
    /// Low 8 bits of the cycle k answered.
    pub cycle_low: u8,
    /// Supply pressure in units of [`scale::PRESSURE_LSB_PA`] (0..=40000 = 0..40 MPa).
    pub supply_raw: u16,
    /// Load pressure in units of [`scale::PRESSURE_LSB_PA`] (+-32000 = +-32 MPa).
    pub load_raw: i16,
    /// Oil temperature, raw: degC = raw + [`scale::TEMPERATURE_OFFSET_C`] (0..=190).
    pub oil_temperature_raw: u8,
}

impl ValvePressures {
    /// Largest supply_raw the DBC allows: [`spec::SUPPLY_RAW_MAX`].
    pub const SUPPLY_RAW_MAX: u16 = spec::SUPPLY_RAW_MAX;
    /// Largest |load_raw| the DBC allows: [`spec::LOAD_RAW_MAX`].
    pub const LOAD_RAW_MAX: i16 = spec::LOAD_RAW_MAX;
    /// Largest oil_temperature_raw the DBC allows: [`spec::OIL_TEMPERATURE_RAW_MAX`].
    pub const OIL_TEMPERATURE_RAW_MAX: u8 = spec::OIL_TEMPERATURE_RAW_MAX;

    /// Like [`Self::new`], but each value is clamped to its DBC range (NaN reads as the range's
    /// lower end); the flag says whether any was clamped.
    pub fn new_saturating(
        cycle: u32,
        supply_pa: f64,
        load_pa: f64,
        oil_temperature_c: f64,
    ) -> (Self, bool) {
        let clamp = |value: f64, lsb: f64, offset: f64, lo: f64, hi: f64| {
            let raw = ((value - offset) / lsb).round();
            let c = if raw.is_nan() { lo } else { raw.clamp(lo, hi) };
            (c, c != raw)
        };
        let (s, s_sat) = clamp(
            supply_pa,
            scale::PRESSURE_LSB_PA,
            0.0,
            0.0,
            f64::from(Self::SUPPLY_RAW_MAX),
        );
        let load_max = f64::from(Self::LOAD_RAW_MAX);
        let (l, l_sat) = clamp(load_pa, scale::PRESSURE_LSB_PA, 0.0, -load_max, load_max);
        let (t, t_sat) = clamp(
            oil_temperature_c,
            scale::TEMPERATURE_LSB_C,
            scale::TEMPERATURE_OFFSET_C,
            0.0,
            f64::from(Self::OIL_TEMPERATURE_RAW_MAX),
        );
        let p = Self {
            cycle_low: cycle as u8,
            supply_raw: s as u16,
            load_raw: l as i16,
            oil_temperature_raw: t as u8,
        };
        (p, s_sat || l_sat || t_sat)
    }

    /// Pressures for cycle `cycle`, rounded to the bus resolution.
    pub fn new(
        cycle: u32,
        supply_pa: f64,
        load_pa: f64,
        oil_temperature_c: f64,
    ) -> Result<Self, EncodeError> {
        let m = &spec::VALVE_PRESSURES;
        let supply = physical_to_raw(m, "SupplyPressure", supply_pa)?;
        let load = physical_to_raw(m, "LoadPressure", load_pa)?;
        let temp = physical_to_raw(m, "OilTemperature", oil_temperature_c)?;
        Ok(Self {
            cycle_low: cycle as u8,
            supply_raw: supply as u16,
            load_raw: load as i16,
            oil_temperature_raw: temp as u8,
        })
    }

    /// Supply pressure, Pa.
    pub fn supply_pa(&self) -> f64 {
        f64::from(self.supply_raw) * scale::PRESSURE_LSB_PA
    }

    /// Load pressure, Pa.
    pub fn load_pa(&self) -> f64 {
        f64::from(self.load_raw) * scale::PRESSURE_LSB_PA
    }

    /// Oil temperature, degC.
    pub fn oil_temperature_c(&self) -> f64 {
        f64::from(self.oil_temperature_raw) * scale::TEMPERATURE_LSB_C + scale::TEMPERATURE_OFFSET_C
    }

    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            i64::from(self.cycle_low),
            i64::from(self.supply_raw),
            i64::from(self.load_raw),
            i64::from(self.oil_temperature_raw),
        ])
    }
}

/// `PilotCommand` (0x201, bench -> valve): pilot voltage computed from ValveFeedback(k).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PilotCommand {
    /// Low 8 bits of the cycle k whose feedback produced this command.
    pub cycle_low: u8,
    /// The valve may follow the command.
    pub enable: bool,
    /// Pilot voltage in units of [`scale::PILOT_LSB_V`] (+-1_000_000 = +-10 V).
    pub pilot_raw: i32,
}

impl PilotCommand {
    /// Largest |pilot_raw| the DBC allows: [`spec::PILOT_RAW_MAX`].
    pub const PILOT_RAW_MAX: i32 = spec::PILOT_RAW_MAX;
    /// Largest |pilot voltage| the DBC allows, V.
    pub const PILOT_MAX_V: f64 = Self::PILOT_RAW_MAX as f64 * scale::PILOT_LSB_V;

    /// Command for cycle `cycle`, quantised by [`scale::pilot_to_raw`].
    pub fn new(cycle: u32, enable: bool, pilot_v: f64) -> Result<Self, EncodeError> {
        let pilot_raw = scale::pilot_to_raw(pilot_v).ok_or(EncodeError::NotRepresentable {
            message: spec::PILOT_COMMAND.name,
            signal: "PilotVoltage",
            value: pilot_v,
        })?;
        let cmd = Self {
            cycle_low: cycle as u8,
            enable,
            pilot_raw,
        };
        check_ranges(&spec::PILOT_COMMAND, &cmd.raw()).map_err(EncodeError::from)?;
        Ok(cmd)
    }

    /// Pilot voltage, V.
    pub fn pilot_v(&self) -> f64 {
        scale::raw_to_pilot(self.pilot_raw)
    }

    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            i64::from(self.enable),
            i64::from(self.cycle_low),
            i64::from(self.pilot_raw),
        ])
    }
}

/// `ValveStatus` (0x701, valve -> bench): heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ValveStatus {
    /// Valve state.
    pub state: ValveState,
    /// Fault code (`None` unless `state` is `Fault`, by convention).
    pub fault: FaultCode,
    /// Low 8 bits of the last cycle the valve saw a Sync for.
    pub cycle_low: u8,
}

impl ValveStatus {
    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            self.state as i64,
            self.fault as i64,
            i64::from(self.cycle_low),
        ])
    }
}

/// `CycleConfig` (0x601, bench -> valve): the control rate of the run about to start, in mHz.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CycleConfig {
    /// Request number (the answer echoes it).
    pub sequence: u8,
    /// The run's control rate, mHz (`timing::RunTiming::rate_mhz`).
    pub rate_mhz: u32,
}

impl CycleConfig {
    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([i64::from(self.sequence), i64::from(self.rate_mhz)])
    }
}

/// What the valve made of a `CycleConfig` (DBC value table of `CycleConfigAck.Result`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum ConfigResult {
    /// The valve integrates at the requested rate from the next Sync on.
    #[default]
    Accepted = 0,
    /// The valve serves one fixed rate (the answer's `rate_mhz`), not the requested one.
    FixedRate = 1,
    /// The requested rate is outside what the valve supports.
    Unsupported = 2,
}

impl ConfigResult {
    /// Every result, by raw value.
    pub const ALL: [ConfigResult; 3] = [
        ConfigResult::Accepted,
        ConfigResult::FixedRate,
        ConfigResult::Unsupported,
    ];

    /// The DBC value description.
    pub fn name(self) -> &'static str {
        match self {
            ConfigResult::Accepted => "Accepted",
            ConfigResult::FixedRate => "FixedRate",
            ConfigResult::Unsupported => "Unsupported",
        }
    }

    fn from_raw(raw: i64) -> Option<Self> {
        Self::ALL.get(usize::try_from(raw).ok()?).copied()
    }
}

/// `CycleConfigAck` (0x581, valve -> bench): the answer to `CycleConfig`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CycleConfigAck {
    /// The request answered.
    pub sequence: u8,
    pub result: ConfigResult,
    /// The rate the valve integrates at from now on, mHz (0: none).
    pub rate_mhz: u32,
}

impl CycleConfigAck {
    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            self.result as i64,
            i64::from(self.sequence),
            i64::from(self.rate_mhz),
        ])
    }
}

/// Raw values in signal order with the two E2E slots (CRC, alive) zero.
fn signals<const N: usize>(app: [i64; N]) -> [i64; MAX_SIGNALS] {
    let mut raw = [0i64; MAX_SIGNALS];
    raw[2..2 + N].copy_from_slice(&app);
    raw
}

/// One message type with its DBC definition as compile-time constants. The codec's encode and
/// decode are generic over it, so each message gets its own code with the spec's bit layout,
/// ranges and CRC start folded in (the DBC tables stay the one source; no per-signal loop over
/// a runtime table, no slice copies).
trait Wire: Copy + Into<Message> {
    /// The DBC definition.
    const SPEC: &'static MessageSpec;
    /// The kind.
    const KIND: MessageKind;
    /// CRC register after the data ID (see [`e2e::data_id_register`]).
    const CRC_START: u8 = e2e::data_id_register(Self::SPEC.data_id);
    /// Raw values in signal order (CRC and alive slots zero).
    fn raw(&self) -> [i64; MAX_SIGNALS];
    /// The message from range-checked raw values.
    fn from_raw(raw: &[i64; MAX_SIGNALS]) -> Self;
}

impl Sync {
    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([i64::from(self.cycle)])
    }
}

macro_rules! wire {
    ($ty:ident, $spec:expr, |$raw:ident| $build:expr) => {
        impl Wire for $ty {
            const SPEC: &'static MessageSpec = &$spec;
            const KIND: MessageKind = MessageKind::$ty;
            #[inline(always)]
            fn raw(&self) -> [i64; MAX_SIGNALS] {
                $ty::raw(self)
            }
            #[inline(always)]
            fn from_raw($raw: &[i64; MAX_SIGNALS]) -> Self {
                $build
            }
        }
        impl From<$ty> for Message {
            fn from(m: $ty) -> Self {
                Message::$ty(m)
            }
        }
    };
}

// The range check has run before `from_raw`: every value fits its field and every enum value
// exists (the DBC ranges of the enum signals are exactly their value tables).
wire!(Sync, spec::SYNC, |raw| Sync {
    cycle: raw[2] as u32
});
wire!(ValveFeedback, spec::VALVE_FEEDBACK, |raw| ValveFeedback {
    state: ValveState::from_raw(raw[2]).unwrap_or_default(),
    cycle_low: raw[3] as u8,
    position_raw: raw[4] as i32,
});
wire!(ValvePressures, spec::VALVE_PRESSURES, |raw| {
    ValvePressures {
        cycle_low: raw[2] as u8,
        supply_raw: raw[3] as u16,
        load_raw: raw[4] as i16,
        oil_temperature_raw: raw[5] as u8,
    }
});
wire!(PilotCommand, spec::PILOT_COMMAND, |raw| PilotCommand {
    enable: raw[2] != 0,
    cycle_low: raw[3] as u8,
    pilot_raw: raw[4] as i32,
});
wire!(ValveStatus, spec::VALVE_STATUS, |raw| ValveStatus {
    state: ValveState::from_raw(raw[2]).unwrap_or_default(),
    fault: FaultCode::from_raw(raw[3]).unwrap_or_default(),
    cycle_low: raw[4] as u8,
});
wire!(CycleConfig, spec::CYCLE_CONFIG, |raw| CycleConfig {
    sequence: raw[2] as u8,
    rate_mhz: raw[3] as u32,
});
wire!(CycleConfigAck, spec::CYCLE_CONFIG_ACK, |raw| {
    CycleConfigAck {
        result: ConfigResult::from_raw(raw[2]).unwrap_or_default(),
        sequence: raw[3] as u8,
        rate_mhz: raw[4] as u32,
    }
});

/// The payload word of `raw` (application signals only), range-checked in signal order.
#[inline(always)]
fn pack(spec: &'static MessageSpec, raw: &[i64; MAX_SIGNALS]) -> Result<u64, RangeError> {
    // Index loops over the constant spec: LLVM unrolls them and folds each signal's shift,
    // mask and range into immediates (an iterator chain with `skip` was not inlined).
    let mut word = 0u64;
    let mut i = 2;
    while i < spec.signals.len() && i < MAX_SIGNALS {
        let (signal, value) = (&spec.signals[i], raw[i]);
        if value < signal.raw_min || value > signal.raw_max {
            return Err(range_error(spec, signal, value));
        }
        word |= ((value as u64) & signal.mask()) << signal.start_bit;
        i += 1;
    }
    Ok(word)
}

/// Every signal's raw value from the payload word (CRC and alive included).
#[inline(always)]
fn unpack(spec: &'static MessageSpec, word: u64) -> [i64; MAX_SIGNALS] {
    let mut raw = [0i64; MAX_SIGNALS];
    let mut i = 0;
    while i < spec.signals.len() && i < MAX_SIGNALS {
        raw[i] = spec.signals[i].extract_word(word);
        i += 1;
    }
    raw
}

#[cold]
#[inline(never)]
fn range_error(spec: &MessageSpec, signal: &spec::SignalSpec, value: i64) -> RangeError {
    RangeError {
        message: spec.name,
        signal: signal.name,
        raw: value,
        min: signal.raw_min,
        max: signal.raw_max,
    }
}

/// Encodes one message: pack, alive counter, CRC, one 8-byte store.
#[inline(always)]
fn encode_typed<T: Wire>(msg: &T, alive: u8) -> Result<CanFrame, EncodeError> {
    let spec = T::SPEC;
    let mut word = pack(spec, &msg.raw())?;
    word |= u64::from(alive & 0x0F) << e2e::ALIVE_SHIFT;
    word |= u64::from(e2e::crc8_word(T::CRC_START, word, spec.dlc));
    Ok(CanFrame::from_classic_word(
        CanId::Standard(spec.id),
        spec.dlc,
        word,
    ))
}

/// Frame kind, DLC and CRC checks of a frame already known to carry message `T`'s identifier;
/// returns the payload word.
#[inline(always)]
fn check_typed<T: Wire>(frame: &CanFrame) -> Result<u64, DecodeError> {
    let spec = T::SPEC;
    if frame.kind() != FrameKind::Data {
        return Err(DecodeError::NotClassicData {
            message: spec.name,
            kind: frame.kind(),
        });
    }
    if frame.len() != usize::from(spec.dlc) {
        return Err(DecodeError::WrongDlc {
            message: spec.name,
            expected: spec.dlc,
            got: frame.len() as u8,
        });
    }
    let word = frame.classic_word();
    let computed = e2e::crc8_word(T::CRC_START, word, spec.dlc);
    if computed != word as u8 {
        return Err(DecodeError::BadCrc {
            message: spec.name,
            computed,
            got: word as u8,
        });
    }
    Ok(word)
}

/// The signals of a checked payload word, range-checked, as the typed message.
#[inline(always)]
fn value_typed<T: Wire>(word: u64) -> Result<T, RangeError> {
    let raw = unpack(T::SPEC, word);
    check_ranges(T::SPEC, &raw)?;
    Ok(T::from_raw(&raw))
}

/// The alive counter of a payload word.
#[inline(always)]
fn alive_of_word(word: u64) -> u8 {
    (word >> e2e::ALIVE_SHIFT) as u8 & 0x0F
}

/// The message kind of a received frame's identifier (error frames have none).
#[inline]
fn kind_of(frame: &CanFrame) -> Result<MessageKind, DecodeError> {
    let id = frame.id();
    match frame.kind() {
        FrameKind::Error => None,
        _ => MessageKind::from_id(id),
    }
    .ok_or(DecodeError::UnknownId {
        id: id.raw(),
        extended: id.is_extended(),
    })
}

/// Any message of the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Message {
    /// See [`Sync`].
    Sync(Sync),
    /// See [`ValveFeedback`].
    ValveFeedback(ValveFeedback),
    /// See [`ValvePressures`].
    ValvePressures(ValvePressures),
    /// See [`PilotCommand`].
    PilotCommand(PilotCommand),
    /// See [`ValveStatus`].
    ValveStatus(ValveStatus),
    /// See [`CycleConfig`].
    CycleConfig(CycleConfig),
    /// See [`CycleConfigAck`].
    CycleConfigAck(CycleConfigAck),
}

/// Which message, as a small index (for per-message tables).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `Sync`.
    Sync = 0,
    /// `ValveFeedback`.
    ValveFeedback = 1,
    /// `ValvePressures`.
    ValvePressures = 2,
    /// `PilotCommand`.
    PilotCommand = 3,
    /// `ValveStatus`.
    ValveStatus = 4,
    /// `CycleConfig`.
    CycleConfig = 5,
    /// `CycleConfigAck`.
    CycleConfigAck = 6,
}

impl MessageKind {
    /// Number of kinds.
    pub const COUNT: usize = 7;
    /// Every kind.
    pub const ALL: [MessageKind; 7] = [
        MessageKind::Sync,
        MessageKind::ValveFeedback,
        MessageKind::ValvePressures,
        MessageKind::PilotCommand,
        MessageKind::ValveStatus,
        MessageKind::CycleConfig,
        MessageKind::CycleConfigAck,
    ];

    /// The DBC definition.
    pub fn spec(self) -> &'static MessageSpec {
        match self {
            MessageKind::Sync => &spec::SYNC,
            MessageKind::ValveFeedback => &spec::VALVE_FEEDBACK,
            MessageKind::ValvePressures => &spec::VALVE_PRESSURES,
            MessageKind::PilotCommand => &spec::PILOT_COMMAND,
            MessageKind::ValveStatus => &spec::VALVE_STATUS,
            MessageKind::CycleConfig => &spec::CYCLE_CONFIG,
            MessageKind::CycleConfigAck => &spec::CYCLE_CONFIG_ACK,
        }
    }

    /// The kind whose identifier is `id`.
    pub fn from_id(id: CanId) -> Option<Self> {
        let CanId::Standard(raw) = id else {
            return None;
        };
        // A match compiles to a few compares; `tests::from_id_agrees_with_the_spec_table`
        // checks it against the spec's identifiers.
        match raw {
            spec::SYNC_ID => Some(MessageKind::Sync),
            spec::VALVE_FEEDBACK_ID => Some(MessageKind::ValveFeedback),
            spec::VALVE_PRESSURES_ID => Some(MessageKind::ValvePressures),
            spec::PILOT_COMMAND_ID => Some(MessageKind::PilotCommand),
            spec::VALVE_STATUS_ID => Some(MessageKind::ValveStatus),
            spec::CYCLE_CONFIG_ID => Some(MessageKind::CycleConfig),
            spec::CYCLE_CONFIG_ACK_ID => Some(MessageKind::CycleConfigAck),
            _ => None,
        }
    }
}

impl Message {
    /// The message's kind.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Sync(_) => MessageKind::Sync,
            Message::ValveFeedback(_) => MessageKind::ValveFeedback,
            Message::ValvePressures(_) => MessageKind::ValvePressures,
            Message::PilotCommand(_) => MessageKind::PilotCommand,
            Message::ValveStatus(_) => MessageKind::ValveStatus,
            Message::CycleConfig(_) => MessageKind::CycleConfig,
            Message::CycleConfigAck(_) => MessageKind::CycleConfigAck,
        }
    }

    /// The low 8 bits of the cycle the message belongs to (all 32 bits for Sync, truncated; 0
    /// for the run's configuration, which belongs to no cycle).
    pub fn cycle_low(&self) -> u8 {
        match self {
            Message::Sync(m) => m.cycle as u8,
            Message::ValveFeedback(m) => m.cycle_low,
            Message::ValvePressures(m) => m.cycle_low,
            Message::PilotCommand(m) => m.cycle_low,
            Message::ValveStatus(m) => m.cycle_low,
            Message::CycleConfig(_) | Message::CycleConfigAck(_) => 0,
        }
    }

    /// Encodes with an explicit alive counter (for fault injection and tests; normal senders
    /// use [`Encoder`]).
    pub fn encode_with_alive(&self, alive: u8) -> Result<CanFrame, EncodeError> {
        match self {
            Message::Sync(m) => encode_typed(m, alive),
            Message::ValveFeedback(m) => encode_typed(m, alive),
            Message::ValvePressures(m) => encode_typed(m, alive),
            Message::PilotCommand(m) => encode_typed(m, alive),
            Message::ValveStatus(m) => encode_typed(m, alive),
            Message::CycleConfig(m) => encode_typed(m, alive),
            Message::CycleConfigAck(m) => encode_typed(m, alive),
        }
    }
}

fn physical_to_raw(spec: &MessageSpec, name: &'static str, value: f64) -> Result<i64, EncodeError> {
    let signal = spec.signal(name).ok_or(EncodeError::Frame)?;
    let raw = ((value - signal.offset) / signal.factor).round();
    if !raw.is_finite() {
        return Err(EncodeError::NotRepresentable {
            message: spec.name,
            signal: name,
            value,
        });
    }
    let clamped = raw.clamp(i64::MIN as f64, i64::MAX as f64) as i64;
    if clamped < signal.raw_min || clamped > signal.raw_max {
        return Err(EncodeError::OutOfRange(RangeError {
            message: spec.name,
            signal: name,
            raw: clamped,
            min: signal.raw_min,
            max: signal.raw_max,
        }));
    }
    Ok(clamped)
}

#[inline(always)]
fn check_ranges(spec: &'static MessageSpec, raw: &[i64; MAX_SIGNALS]) -> Result<(), RangeError> {
    let mut i = 2;
    while i < spec.signals.len() && i < MAX_SIGNALS {
        let (signal, value) = (&spec.signals[i], raw[i]);
        if value < signal.raw_min || value > signal.raw_max {
            return Err(range_error(spec, signal, value));
        }
        i += 1;
    }
    Ok(())
}

/// A signal value outside its DBC range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("{message}.{signal} raw value {raw} outside [{min}, {max}]")]
pub struct RangeError {
    /// Message name.
    pub message: &'static str,
    /// Signal name.
    pub signal: &'static str,
    /// The raw value.
    pub raw: i64,
    /// Smallest valid raw value.
    pub min: i64,
    /// Largest valid raw value.
    pub max: i64,
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum EncodeError {
    /// A value outside its DBC range.
    #[error(transparent)]
    OutOfRange(#[from] RangeError),
    /// A physical value with no raw form (NaN, infinite, or beyond the raw type).
    #[error("{message}.{signal}: {value} has no raw bus value")]
    NotRepresentable {
        /// Message name.
        message: &'static str,
        /// Signal name.
        signal: &'static str,
        /// The physical value.
        value: f64,
    },
    /// Internal inconsistency of the spec tables (cannot happen; covered by tests).
    #[error("internal error: the message table is inconsistent")]
    Frame,
}

/// Why a received frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// No message of the bus has this identifier.
    #[error("unknown CAN id 0x{id:X}{}", if *extended { " (29-bit)" } else { "" })]
    UnknownId {
        /// The identifier.
        id: u32,
        /// Whether it was a 29-bit identifier.
        extended: bool,
    },
    /// A remote, error or FD frame on a message identifier.
    #[error("{message}: expected a classic data frame, got {kind:?}")]
    NotClassicData {
        /// Message name.
        message: &'static str,
        /// What came.
        kind: FrameKind,
    },
    /// The DLC differs from the DBC.
    #[error("{message}: wrong DLC {got}, expected {expected}")]
    WrongDlc {
        /// Message name.
        message: &'static str,
        /// DLC of the DBC.
        expected: u8,
        /// DLC received.
        got: u8,
    },
    /// The CRC byte does not match the payload.
    #[error("{message}: bad CRC 0x{got:02X}, computed 0x{computed:02X}")]
    BadCrc {
        /// Message name.
        message: &'static str,
        /// CRC computed over the received payload.
        computed: u8,
        /// CRC received.
        got: u8,
    },
    /// Same alive counter as the last accepted frame.
    #[error("{message}: repeated alive counter {counter}")]
    RepeatedCounter {
        /// Message name.
        message: &'static str,
        /// The counter.
        counter: u8,
    },
    /// Frames were lost. The frame itself passed every other check; `value` is its content,
    /// for a receiver whose policy is to use it anyway.
    #[error("{message}: alive counter skipped, expected {expected}, got {got} ({lost} lost)")]
    SkippedCounter {
        /// Message name.
        message: &'static str,
        /// Counter that should have come.
        expected: u8,
        /// Counter that came.
        got: u8,
        /// Number of frames lost.
        lost: u8,
        /// The (otherwise valid) content of the frame.
        value: Message,
    },
    /// A signal outside its DBC range (includes undefined enum values).
    #[error(transparent)]
    OutOfRange(#[from] RangeError),
}

/// Decodes a frame without the alive-counter check: identifier, frame kind, DLC, CRC and
/// ranges. Returns the message and its alive counter. Stateless; for tools and logs.
pub fn decode_unchecked(frame: &CanFrame) -> Result<(Message, u8), DecodeError> {
    fn typed<T: Wire>(frame: &CanFrame) -> Result<(Message, u8), DecodeError> {
        let word = check_typed::<T>(frame)?;
        Ok((value_typed::<T>(word)?.into(), alive_of_word(word)))
    }
    match kind_of(frame)? {
        MessageKind::Sync => typed::<Sync>(frame),
        MessageKind::ValveFeedback => typed::<ValveFeedback>(frame),
        MessageKind::ValvePressures => typed::<ValvePressures>(frame),
        MessageKind::PilotCommand => typed::<PilotCommand>(frame),
        MessageKind::ValveStatus => typed::<ValveStatus>(frame),
        MessageKind::CycleConfig => typed::<CycleConfig>(frame),
        MessageKind::CycleConfigAck => typed::<CycleConfigAck>(frame),
    }
}

/// Sender side: one alive-counter generator per message.
#[derive(Debug, Clone, Default)]
pub struct Encoder {
    alive: [AliveCounter; MessageKind::COUNT],
}

impl Encoder {
    /// All counters start at 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Encodes `msg` with the next alive counter of its kind. The counter advances only when
    /// encoding succeeds, so a refused value does not look like a lost frame to the receiver.
    #[inline]
    pub fn encode(&mut self, msg: &Message) -> Result<CanFrame, EncodeError> {
        let slot = &mut self.alive[msg.kind() as usize];
        let mut probe = *slot;
        // Returned as is (not re-wrapped by `?`) so the frame is built in the caller's slot.
        let result = msg.encode_with_alive(probe.next_value());
        if result.is_ok() {
            *slot = probe;
        }
        result
    }
}

/// Receiver side: one E2E checker per message.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    checkers: [E2eChecker; MessageKind::COUNT],
}

impl Decoder {
    /// No frame seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Decodes and checks a frame; see [`DecodeError`] for the checks and their order
    /// (identifier, frame kind, DLC, CRC, alive counter, ranges).
    pub fn decode(&mut self, frame: &CanFrame) -> Result<Message, DecodeError> {
        match kind_of(frame)? {
            MessageKind::Sync => self.decode_typed::<Sync>(frame),
            MessageKind::ValveFeedback => self.decode_typed::<ValveFeedback>(frame),
            MessageKind::ValvePressures => self.decode_typed::<ValvePressures>(frame),
            MessageKind::PilotCommand => self.decode_typed::<PilotCommand>(frame),
            MessageKind::ValveStatus => self.decode_typed::<ValveStatus>(frame),
            MessageKind::CycleConfig => self.decode_typed::<CycleConfig>(frame),
            MessageKind::CycleConfigAck => self.decode_typed::<CycleConfigAck>(frame),
        }
    }

    #[inline(always)]
    fn decode_typed<T: Wire>(&mut self, frame: &CanFrame) -> Result<Message, DecodeError> {
        let spec = T::SPEC;
        let word = check_typed::<T>(frame)?;
        // The counter state advances before the range check, as a frame with a good CRC was
        // sent by the peer whatever its content.
        let counter = self.checkers[T::KIND as usize].check(alive_of_word(word));
        let value: Message = value_typed::<T>(word)?.into();
        match counter {
            Ok(()) => Ok(value),
            Err(CounterError::Repeated { counter }) => Err(DecodeError::RepeatedCounter {
                message: spec.name,
                counter,
            }),
            Err(CounterError::Skipped {
                expected,
                got,
                lost,
            }) => Err(DecodeError::SkippedCounter {
                message: spec.name,
                expected,
                got,
                lost,
                value,
            }),
        }
    }

    /// Forgets the counter state of one message (peer restarted, bus-off recovered).
    pub fn reset(&mut self, kind: MessageKind) {
        self.checkers[kind as usize].reset();
    }

    /// Forgets all counter states.
    pub fn reset_all(&mut self) {
        self.checkers = Default::default();
    }
}

/// The full cycle number whose low 8 bits are `low`, nearest to `reference` (the last Sync's
/// cycle): within -128..=+127 cycles of it, wrapping at 2^32.
pub fn unwrap_cycle(reference: u32, low: u8) -> u32 {
    let delta = low.wrapping_sub(reference as u8) as i8;
    reference.wrapping_add_signed(i32::from(delta))
}

/// [`unwrap_cycle`] on the bench's 64-bit cycle numbers: the full cycle whose low 8 bits are
/// `low`, within -128..=+127 cycles of `reference` (the last Sync's cycle).
pub fn unwrap_cycle64(reference: u64, low: u8) -> u64 {
    let delta = low.wrapping_sub(reference as u8) as i8;
    reference.wrapping_add_signed(i64::from(delta))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_messages() -> Vec<Message> {
        vec![
            Message::Sync(Sync { cycle: 0xDEAD_BEEF }),
            Message::ValveFeedback(
                ValveFeedback::new(300, ValveState::Active, -0.0012345).unwrap(),
            ),
            Message::ValvePressures(ValvePressures::new(301, 5e6, -1.2e6, 45.0).unwrap()),
            Message::PilotCommand(PilotCommand::new(302, true, -3.21).unwrap()),
            Message::ValveStatus(ValveStatus {
                state: ValveState::Fault,
                fault: FaultCode::SyncLost,
                cycle_low: 7,
            }),
            Message::CycleConfig(CycleConfig {
                sequence: 3,
                rate_mhz: 2_000_000,
            }),
            Message::CycleConfigAck(CycleConfigAck {
                sequence: 3,
                result: ConfigResult::FixedRate,
                rate_mhz: 1_000_000,
            }),
        ]
    }

    #[test]
    fn encode_decode_round_trip_with_counters() {
        let mut enc = Encoder::new();
        let mut dec = Decoder::new();
        for _ in 0..20 {
            for msg in sample_messages() {
                let frame = enc.encode(&msg).unwrap();
                assert_eq!(frame.len(), usize::from(msg.kind().spec().dlc));
                assert_eq!(dec.decode(&frame).unwrap(), msg);
            }
        }
    }

    #[test]
    fn physical_helpers_invert() {
        let fb = ValveFeedback::new(1, ValveState::Hold, 0.006).unwrap();
        assert_eq!(fb.position_raw, 60_000);
        assert_eq!(fb.position_m(), scale::quantise_position(0.006));
        let p = ValvePressures::new(1, 5e6, -2e5, -40.0).unwrap();
        assert_eq!(
            (p.supply_raw, p.load_raw, p.oil_temperature_raw),
            (5000, -200, 0)
        );
        assert_eq!(
            (p.supply_pa(), p.load_pa(), p.oil_temperature_c()),
            (5e6, -2e5, -40.0)
        );
        let c = PilotCommand::new(1, true, 9.999_94).unwrap();
        assert_eq!(c.pilot_raw, 999_994);
        assert_eq!(c.pilot_v(), scale::quantise_pilot(9.999_94));
    }

    #[test]
    fn saturating_constructors_clamp_to_the_dbc_range() {
        let (fb, sat) = ValveFeedback::new_saturating(3, ValveState::Active, 0.1);
        assert!(sat);
        assert_eq!(fb.position_raw, ValveFeedback::POSITION_RAW_MAX);
        let (fb, sat) = ValveFeedback::new_saturating(3, ValveState::Active, -0.001);
        assert!(!sat);
        assert_eq!(
            fb,
            ValveFeedback::new(3, ValveState::Active, -0.001).unwrap()
        );
        assert!(ValveFeedback::new_saturating(0, ValveState::Init, f64::NAN).1);
        let (p, sat) = ValvePressures::new_saturating(1, 5e7, -4e7, 200.0);
        assert!(sat);
        assert_eq!(
            (p.supply_pa(), p.load_pa(), p.oil_temperature_c()),
            (40e6, -32e6, 150.0)
        );
        let (p, sat) = ValvePressures::new_saturating(1, 5e6, 1e5, 40.0);
        assert!(!sat);
        assert_eq!(p, ValvePressures::new(1, 5e6, 1e5, 40.0).unwrap());
        for m in [Message::ValveFeedback(fb), Message::ValvePressures(p)] {
            assert!(m.encode_with_alive(0).is_ok());
        }
        assert_eq!(PilotCommand::PILOT_MAX_V, 10.0);
    }

    #[test]
    fn encode_refuses_out_of_range_values() {
        assert_eq!(
            PilotCommand::new(0, true, 10.5).unwrap_err(),
            EncodeError::OutOfRange(RangeError {
                message: "PilotCommand",
                signal: "PilotVoltage",
                raw: 1_050_000,
                min: -1_000_000,
                max: 1_000_000
            })
        );
        assert!(matches!(
            ValveFeedback::new(0, ValveState::Active, f64::NAN),
            Err(EncodeError::NotRepresentable {
                signal: "Position",
                ..
            })
        ));
        assert!(ValveFeedback::new(0, ValveState::Active, 0.03).is_err());
        assert!(ValvePressures::new(0, -1e3, 0.0, 20.0).is_err());
        let mut enc = Encoder::new();
        let bad = Message::ValveFeedback(ValveFeedback {
            cycle_low: 0,
            state: ValveState::Init,
            position_raw: 250_001,
        });
        assert!(enc.encode(&bad).is_err());
        // The refused frame did not consume a counter value.
        let good = enc.encode(&sample_messages()[1]).unwrap();
        assert_eq!(e2e::alive_of(good.data()), 0);
    }

    #[test]
    fn decoder_names_each_failure() {
        let msg = sample_messages()[3];
        let frame = msg.encode_with_alive(4).unwrap();
        let mut dec = Decoder::new();
        assert_eq!(dec.decode(&frame).unwrap(), msg);
        assert_eq!(
            dec.decode(&frame),
            Err(DecodeError::RepeatedCounter {
                message: "PilotCommand",
                counter: 4
            })
        );
        let skipped = msg.encode_with_alive(7).unwrap();
        assert_eq!(
            dec.decode(&skipped),
            Err(DecodeError::SkippedCounter {
                message: "PilotCommand",
                expected: 5,
                got: 7,
                lost: 2,
                value: msg
            })
        );

        let mut corrupt = frame.data().to_vec();
        corrupt[3] ^= 0x01;
        let corrupt = CanFrame::new_data(frame.id(), &corrupt).unwrap();
        let computed = e2e::crc8(spec::PILOT_COMMAND.data_id, corrupt.data());
        assert_eq!(
            dec.decode(&corrupt),
            Err(DecodeError::BadCrc {
                message: "PilotCommand",
                computed,
                got: frame.data()[0]
            })
        );

        let short = CanFrame::new_data(frame.id(), &frame.data()[..4]).unwrap();
        assert_eq!(
            dec.decode(&short),
            Err(DecodeError::WrongDlc {
                message: "PilotCommand",
                expected: 6,
                got: 4
            })
        );
        let unknown = CanFrame::new_data(CanId::Standard(0x123), frame.data()).unwrap();
        assert_eq!(
            dec.decode(&unknown),
            Err(DecodeError::UnknownId {
                id: 0x123,
                extended: false
            })
        );
        let ext = CanFrame::new_data(CanId::Extended(0x201), frame.data()).unwrap();
        assert!(matches!(
            dec.decode(&ext),
            Err(DecodeError::UnknownId { extended: true, .. })
        ));
        let rtr = CanFrame::new_remote(frame.id(), 5).unwrap();
        assert!(matches!(
            dec.decode(&rtr),
            Err(DecodeError::NotClassicData {
                kind: FrameKind::Remote,
                ..
            })
        ));

        // A frame with a valid CRC but an undefined enum value.
        let mut payload = [0u8; 4];
        spec::VALVE_STATUS
            .signal("ValveState")
            .unwrap()
            .insert(&mut payload, 9);
        e2e::protect(spec::VALVE_STATUS.data_id, 0, &mut payload);
        let frame = CanFrame::new_data(CanId::Standard(spec::VALVE_STATUS_ID), &payload).unwrap();
        assert_eq!(
            dec.decode(&frame),
            Err(DecodeError::OutOfRange(RangeError {
                message: "ValveStatus",
                signal: "ValveState",
                raw: 9,
                min: 0,
                max: 4
            }))
        );
    }

    #[test]
    fn a_frame_on_the_wrong_id_fails_its_crc() {
        // ValveFeedback and Sync share DLC 6: the data ID is what tells them apart.
        let fb = sample_messages()[1].encode_with_alive(0).unwrap();
        let moved = CanFrame::new_data(CanId::Standard(spec::SYNC_ID), fb.data()).unwrap();
        assert!(matches!(
            decode_unchecked(&moved),
            Err(DecodeError::BadCrc { .. })
        ));
    }

    #[test]
    fn from_id_agrees_with_the_spec_table() {
        for kind in MessageKind::ALL {
            let id = CanId::Standard(kind.spec().id);
            assert_eq!(MessageKind::from_id(id), Some(kind));
            assert_eq!(
                MessageKind::from_id(CanId::Extended(kind.spec().id.into())),
                None
            );
        }
        for raw in 0..=0x7FFu16 {
            let by_table = MessageKind::ALL.into_iter().find(|k| k.spec().id == raw);
            assert_eq!(MessageKind::from_id(CanId::Standard(raw)), by_table);
        }
    }

    #[test]
    fn fast_encoder_equals_the_slice_codec() {
        // The word-at-a-time encoder against the signal-by-signal definition (`insert` on a
        // byte slice, then `e2e::protect`), for every alive counter.
        for msg in sample_messages() {
            let spec = msg.kind().spec();
            for alive in 0..e2e::ALIVE_MODULUS {
                let frame = msg.encode_with_alive(alive).unwrap();
                let mut payload = [0u8; 8];
                let payload = &mut payload[..usize::from(spec.dlc)];
                let raw = match msg {
                    Message::Sync(m) => Wire::raw(&m),
                    Message::ValveFeedback(m) => Wire::raw(&m),
                    Message::ValvePressures(m) => Wire::raw(&m),
                    Message::PilotCommand(m) => Wire::raw(&m),
                    Message::ValveStatus(m) => Wire::raw(&m),
                    Message::CycleConfig(m) => Wire::raw(&m),
                    Message::CycleConfigAck(m) => Wire::raw(&m),
                };
                for (signal, value) in spec.signals.iter().zip(raw).skip(2) {
                    signal.insert(payload, value);
                }
                e2e::protect(spec.data_id, alive, payload);
                assert_eq!(frame.data(), &payload[..], "{} alive {alive}", spec.name);
                assert_eq!(frame, CanFrame::new_data(frame.id(), payload).unwrap());
            }
        }
    }

    #[test]
    fn cycle_unwrapping() {
        assert_eq!(unwrap_cycle(1000, 1000u32 as u8), 1000);
        assert_eq!(unwrap_cycle(1000, 999u32 as u8), 999);
        assert_eq!(unwrap_cycle(1000, (1000u32 - 128) as u8), 1000 - 128);
        assert_eq!(unwrap_cycle(1000, (1000u32 + 127) as u8), 1000 + 127);
        assert_eq!(unwrap_cycle(3, 0xFE), u32::MAX - 1); // wraps below zero
        assert_eq!(unwrap_cycle(u32::MAX, 1), 1);
        for reference in [0u32, 5, 255, 256, 70_000, u32::MAX - 3] {
            for d in -128i32..=127 {
                let c = reference.wrapping_add_signed(d);
                assert_eq!(unwrap_cycle(reference, c as u8), c);
            }
        }
        for reference in [200u64, 255, 256, 70_000, 1 << 40, (1 << 32) + 3] {
            for d in -128i64..=127 {
                let c = reference.wrapping_add_signed(d);
                assert_eq!(unwrap_cycle64(reference, c as u8), c);
                // what the bridge computed by hand from the 32-bit rule
                let c32 = unwrap_cycle(reference as u32, c as u8);
                let by_hand = reference
                    .wrapping_add_signed(i64::from(c32.wrapping_sub(reference as u32) as i32));
                assert_eq!(by_hand, c);
            }
        }
    }
}
