//! The 2-axis forms of the cycle's feedback and command (`ValveFeedback2`, `PilotCommand2`):
//! both spools of the dual-spool valve in one 8-byte frame each, same scaling as the 1-axis
//! frames (`scale.rs`), same E2E protection.

use super::messages::{signals, MAX_SIGNALS};
use super::{check_ranges, EncodeError, ValveState};
use crate::scale;
use crate::spec;

/// Axes the 2-axis frames carry.
pub const AXES2: usize = 2;

/// `ValveFeedback2` (0x182, valve -> bench): both spools' positions and the valve state sampled
/// at Sync(k). Its cycle is k mod 8 (3 bits; see [`super::unwrap_cycle64_mod8`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ValveFeedback2 {
    /// The cycle k of the Sync it answers, mod 8.
    pub cycle_mod8: u8,
    /// Valve state (one state machine for the whole valve).
    pub state: ValveState,
    /// Each spool's position (axis 0, axis 1) in units of [`scale::POSITION_LSB_M`]
    /// (+-250000 = +-25 mm).
    pub position_raw: [i32; AXES2],
}

impl ValveFeedback2 {
    /// Like [`Self::new`], but a position beyond +-25 mm is clamped to the range (a saturated
    /// sensor) instead of refused; the flags say which axis was. NaN reads as 0, clamped.
    pub fn new_saturating(
        cycle: u64,
        state: ValveState,
        positions_m: [f64; AXES2],
    ) -> (Self, [bool; AXES2]) {
        let mut saturated = [false; AXES2];
        let mut position_raw = [0; AXES2];
        for (axis, &y) in positions_m.iter().enumerate() {
            // the 1-axis frame's rule, axis by axis (one definition of the clamp)
            let (fb, sat) = super::ValveFeedback::new_saturating(0, state, y);
            position_raw[axis] = fb.position_raw;
            saturated[axis] = sat;
        }
        (
            Self {
                cycle_mod8: (cycle % 8) as u8,
                state,
                position_raw,
            },
            saturated,
        )
    }

    /// Feedback of cycle `cycle` at `positions_m` (axis 0, axis 1), quantised by
    /// [`scale::position_to_raw`].
    pub fn new(
        cycle: u64,
        state: ValveState,
        positions_m: [f64; AXES2],
    ) -> Result<Self, EncodeError> {
        let mut position_raw = [0; AXES2];
        for (axis, &y) in positions_m.iter().enumerate() {
            position_raw[axis] =
                scale::position_to_raw(y).ok_or(EncodeError::NotRepresentable {
                    message: spec::VALVE_FEEDBACK2.name,
                    signal: spec::VALVE_FEEDBACK2.signals[4 + axis].name,
                    value: y,
                })?;
        }
        let fb = Self {
            cycle_mod8: (cycle % 8) as u8,
            state,
            position_raw,
        };
        check_ranges(&spec::VALVE_FEEDBACK2, &fb.raw()).map_err(EncodeError::from)?;
        Ok(fb)
    }

    /// Each spool's position, m.
    pub fn positions_m(&self) -> [f64; AXES2] {
        self.position_raw.map(scale::raw_to_position)
    }

    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            self.state as i64,
            i64::from(self.cycle_mod8),
            i64::from(self.position_raw[0]),
            i64::from(self.position_raw[1]),
        ])
    }
}

/// `PilotCommand2` (0x202, bench -> valve): both pilot voltages computed from the feedback of
/// cycle k. Its cycle is k mod 8 (3 bits; see [`super::unwrap_cycle64_mod8`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PilotCommand2 {
    /// The cycle k whose feedback produced this command, mod 8.
    pub cycle_mod8: u8,
    /// The valve may follow the command (both spools: one Enable for the valve).
    pub enable: bool,
    /// Each pilot voltage (axis 0, axis 1) in units of [`scale::PILOT_LSB_V`]
    /// (+-1_000_000 = +-10 V).
    pub pilot_raw: [i32; AXES2],
}

impl PilotCommand2 {
    /// Command for cycle `cycle`, each voltage quantised by [`scale::pilot_to_raw`].
    pub fn new(cycle: u64, enable: bool, pilot_v: [f64; AXES2]) -> Result<Self, EncodeError> {
        let mut pilot_raw = [0; AXES2];
        for (axis, &u) in pilot_v.iter().enumerate() {
            pilot_raw[axis] = scale::pilot_to_raw(u).ok_or(EncodeError::NotRepresentable {
                message: spec::PILOT_COMMAND2.name,
                signal: spec::PILOT_COMMAND2.signals[4 + axis].name,
                value: u,
            })?;
        }
        let cmd = Self {
            cycle_mod8: (cycle % 8) as u8,
            enable,
            pilot_raw,
        };
        check_ranges(&spec::PILOT_COMMAND2, &cmd.raw()).map_err(EncodeError::from)?;
        Ok(cmd)
    }

    /// The safe command of cycle `cycle`: disabled, both pilots 0.
    pub fn disabled(cycle: u64) -> Self {
        Self {
            cycle_mod8: (cycle % 8) as u8,
            enable: false,
            pilot_raw: [0; AXES2],
        }
    }

    /// Each pilot voltage, V.
    pub fn pilot_v(&self) -> [f64; AXES2] {
        self.pilot_raw.map(scale::raw_to_pilot)
    }

    pub(super) fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([
            i64::from(self.enable),
            i64::from(self.cycle_mod8),
            i64::from(self.pilot_raw[0]),
            i64::from(self.pilot_raw[1]),
        ])
    }
}
