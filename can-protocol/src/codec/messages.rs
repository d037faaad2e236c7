//! The messages of `spoolbench.dbc` as typed values: each with its signals in physical units
//! (range-checked constructors) and its raw values in signal order for the codec.

use super::{check_ranges, physical_to_raw, EncodeError};
use crate::scale;
use crate::spec;
/// Most signals in one message.
pub(super) const MAX_SIGNALS: usize = 8;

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

    pub(super) fn from_raw(raw: i64) -> Option<Self> {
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

    pub(super) fn from_raw(raw: i64) -> Option<Self> {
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

    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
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

    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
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

    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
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
    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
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
    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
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

    pub(super) fn from_raw(raw: i64) -> Option<Self> {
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
    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            self.result as i64,
            i64::from(self.sequence),
            i64::from(self.rate_mhz),
        ])
    }
}

/// Raw values in signal order with the two E2E slots (CRC, alive) zero.
pub(super) fn signals<const N: usize>(app: [i64; N]) -> [i64; MAX_SIGNALS] {
    let mut raw = [0i64; MAX_SIGNALS];
    raw[2..2 + N].copy_from_slice(&app);
    raw
}
