//! The device profiles the bench can speak to a valve (our own `spoolbench` frames, a CiA 408
//! valve, a CiA 401 I/O module) and, per profile, the one definition of its quantisation: the
//! pilot command's step and range, the position's step, raw <-> physical.
//!
//! The offline simulation quantises through [`DeviceProfile`] exactly as the plant emulator (and
//! the master) convert raw values, so a run over the bus can equal an offline run bit for bit.
//! Rounding is always to the nearest raw value, `physical = raw * step + offset`, raw values
//! saturated at the signal's range.
//!
//! Sources: the spoolbench resolutions are `spoolbench.dbc`'s ([`crate::scale`]); CiA 408's
//! INT16 spool values with 16384 = 100 % (0x6311 reference value) are as valve makers' CANopen
//! manuals document them (the bench's EDS `canopen/eds/cia408_valve.eds` says the same); CiA
//! 401's 16-bit analog channels (0x6401 / 0x6411, INTEGER16) are CANopenNode's example module's.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::codec::{PilotCommand, ValveFeedback};
use crate::scale;

/// A device profile: which protocol the valve speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Our own frames (`spoolbench.dbc`): E2E-protected Sync, feedback, command, status.
    #[default]
    Spoolbench,
    /// CANopen, CiA 408 proportional valve: SYNC, RPDO (control word, set-point), TPDO (status
    /// word, actual value).
    Cia408,
    /// CANopen, CiA 401 I/O module: SYNC, RPDO (analog output = the pilot drive), TPDO (analog
    /// input = the LVDT conditioner's voltage).
    Cia401,
}

impl Profile {
    /// Every profile, in the order tables list them.
    pub const ALL: [Profile; 3] = [Profile::Spoolbench, Profile::Cia408, Profile::Cia401];

    /// The name the TOML files and flags use.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Spoolbench => "spoolbench",
            Profile::Cia408 => "cia408",
            Profile::Cia401 => "cia401",
        }
    }

    /// A CANopen profile (CiA 408 or CiA 401).
    pub fn is_canopen(self) -> bool {
        self != Profile::Spoolbench
    }
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A profile name that is not one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown device profile {0:?}: expected spoolbench, cia408 or cia401")]
pub struct UnknownProfile(pub String);

impl FromStr for Profile {
    type Err = UnknownProfile;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        Profile::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(t))
            .ok_or_else(|| UnknownProfile(s.to_owned()))
    }
}

/// CiA 408: the raw value of 100 % of the spool set-point and actual value (0x6311 sub 1,
/// "reference value", as valve makers' manuals give its default).
pub const CIA408_REFERENCE_RAW: i16 = 16384;

/// The CANopen node of the axis in `slot` where each axis is a device of its own (CiA 408: a
/// valve per spool): `first + slot` (`first`: `[device] node_id`, slot 0's), None beyond the
/// highest node id, 127. The bench's master and the emulator's valves both number them so.
pub fn axis_node_id(first: u8, slot: usize) -> Option<u8> {
    u8::try_from(usize::from(first) + slot)
        .ok()
        .filter(|&n| (1..=127).contains(&n))
}

/// The physical meaning of 100 % in a CiA 408 valve's spool objects.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cia408Scaling {
    /// Pilot drive at set-point 100 % (0x6300 sub 1 = 16384), V. The set-point is the pilot
    /// drive because the bench closes the position loop (0x6043 = 1, spool open loop).
    pub set_point_100pct_v: f64,
    /// Spool position at actual value 100 % (0x6301 sub 1 = 16384), m.
    pub actual_value_100pct_m: f64,
}

impl Default for Cia408Scaling {
    /// 100 % = the pilot's 10 V range; 100 % = 6 mm, the stroke of the paper's references.
    fn default() -> Self {
        Self {
            set_point_100pct_v: 10.0,
            actual_value_100pct_m: 0.006,
        }
    }
}

/// A CiA 401 module's two channels and their calibrations: the LVDT conditioner's voltage on an
/// analog input (raw -> volts -> metres), the pilot amplifier's input on an analog output
/// (raw -> volts). Each gain is given as "`counts` raw = `volts` V" to keep the numbers exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cia401Scaling {
    /// Analog input carrying the LVDT: 0x6401 sub `input_channel` (1-based).
    pub input_channel: u8,
    /// Analog output driving the pilot: 0x6411 sub `output_channel` (1-based).
    pub output_channel: u8,
    /// Input: raw counts at `input_volts`.
    pub input_counts: i16,
    /// Input: volts at `input_counts` raw.
    pub input_volts: f64,
    /// Input: volts at raw 0.
    pub input_offset_v: f64,
    /// LVDT conditioner: metres of spool per volt.
    pub lvdt_m_per_v: f64,
    /// LVDT conditioner: spool position at 0 V, m.
    pub lvdt_offset_m: f64,
    /// Output: raw counts at `output_volts`.
    pub output_counts: i16,
    /// Output: volts at `output_counts` raw.
    pub output_volts: f64,
    /// Output: volts at raw 0. Must be 0 for the offline simulation to equal the bench bit for
    /// bit (the controller's actuator grid is whole steps from 0 V).
    pub output_offset_v: f64,
}

impl Default for Cia401Scaling {
    /// +-10 V on +-32767 counts both ways; the LVDT conditioner at 1 mm/V (+-10 mm).
    fn default() -> Self {
        Self {
            input_channel: 1,
            output_channel: 1,
            input_counts: 32767,
            input_volts: 10.0,
            input_offset_v: 0.0,
            lvdt_m_per_v: 1e-3,
            lvdt_offset_m: 0.0,
            output_counts: 32767,
            output_volts: 10.0,
            output_offset_v: 0.0,
        }
    }
}

/// A profile with its scaling: what a device section of a TOML file says (`profile`,
/// `[device.cia408]`, `[device.cia401]`; the unused profile's table is ignored).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceProfile {
    /// The profile.
    pub profile: Profile,
    /// CiA 408 scaling.
    pub cia408: Cia408Scaling,
    /// CiA 401 channels and calibration.
    pub cia401: Cia401Scaling,
}

/// A scaling that cannot be used; names the TOML field.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("`{field}` = {value} must be {need}")]
pub struct ProfileError {
    /// Dotted path, e.g. `device.cia408.set_point_100pct_v`.
    pub field: &'static str,
    /// The value given.
    pub value: f64,
    /// What it must be.
    pub need: &'static str,
}

/// `physical = raw * step + offset` for raw in `raw_min..=raw_max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linear {
    /// Physical units per raw count.
    pub step: f64,
    /// Physical value at raw 0.
    pub offset: f64,
    /// Smallest raw value.
    pub raw_min: i32,
    /// Largest raw value.
    pub raw_max: i32,
}

impl Linear {
    /// The raw value nearest to `physical`, saturated at the range (NaN -> the raw value of
    /// the offset).
    pub fn to_raw(&self, physical: f64) -> i32 {
        let r = ((physical - self.offset) / self.step).round();
        if r.is_nan() {
            return 0;
        }
        r.clamp(f64::from(self.raw_min), f64::from(self.raw_max)) as i32
    }

    /// The physical value of `raw`.
    pub fn to_physical(&self, raw: i32) -> f64 {
        f64::from(raw) * self.step + self.offset
    }

    /// `physical` after a round trip through the raw value.
    pub fn quantise(&self, physical: f64) -> f64 {
        self.to_physical(self.to_raw(physical))
    }
}

const INT16: (i32, i32) = (i16::MIN as i32, i16::MAX as i32);

fn positive(field: &'static str, v: f64) -> Result<(), ProfileError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ProfileError {
            field,
            value: v,
            need: "finite and > 0",
        })
    }
}

fn nonzero(field: &'static str, v: f64) -> Result<(), ProfileError> {
    if v.is_finite() && v != 0.0 {
        Ok(())
    } else {
        Err(ProfileError {
            field,
            value: v,
            need: "finite and not 0",
        })
    }
}

fn finite(field: &'static str, v: f64) -> Result<(), ProfileError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ProfileError {
            field,
            value: v,
            need: "finite",
        })
    }
}

impl DeviceProfile {
    /// The spoolbench profile (the default).
    pub fn spoolbench() -> Self {
        Self::default()
    }

    /// `profile` with the default scaling.
    pub fn of(profile: Profile) -> Self {
        Self {
            profile,
            ..Self::default()
        }
    }

    /// Checks the scaling of the chosen profile (the other profile's table is not looked at).
    pub fn validate(&self) -> Result<(), ProfileError> {
        match self.profile {
            Profile::Spoolbench => Ok(()),
            Profile::Cia408 => {
                let s = &self.cia408;
                positive("device.cia408.set_point_100pct_v", s.set_point_100pct_v)?;
                positive(
                    "device.cia408.actual_value_100pct_m",
                    s.actual_value_100pct_m,
                )
            }
            Profile::Cia401 => {
                let s = &self.cia401;
                for (field, ch) in [
                    ("device.cia401.input_channel", s.input_channel),
                    ("device.cia401.output_channel", s.output_channel),
                ] {
                    if !(1..=254).contains(&ch) {
                        return Err(ProfileError {
                            field,
                            value: f64::from(ch),
                            need: "a channel (sub-index) within 1..=254",
                        });
                    }
                }
                nonzero("device.cia401.input_counts", f64::from(s.input_counts))?;
                nonzero("device.cia401.input_volts", s.input_volts)?;
                finite("device.cia401.input_offset_v", s.input_offset_v)?;
                nonzero("device.cia401.lvdt_m_per_v", s.lvdt_m_per_v)?;
                finite("device.cia401.lvdt_offset_m", s.lvdt_offset_m)?;
                nonzero("device.cia401.output_counts", f64::from(s.output_counts))?;
                nonzero("device.cia401.output_volts", s.output_volts)?;
                if s.output_offset_v != 0.0 {
                    return Err(ProfileError {
                        field: "device.cia401.output_offset_v",
                        value: s.output_offset_v,
                        need: "0 (the command grid is whole steps from 0 V)",
                    });
                }
                if self.pilot_limit_v() < 10.0 * self.pilot().step.abs() {
                    return Err(ProfileError {
                        field: "device.cia401.output_volts",
                        value: s.output_volts,
                        need: "a calibration giving the pilot at least 10 steps of range",
                    });
                }
                Ok(())
            }
        }
    }

    /// The pilot command's raw <-> volts conversion: the PilotCommand signal (10 uV, 24 bit),
    /// the CiA 408 set-point (100 % / 16384 per count, INT16), the CiA 401 analog output.
    pub fn pilot(&self) -> Linear {
        match self.profile {
            Profile::Spoolbench => Linear {
                step: scale::PILOT_LSB_V,
                offset: 0.0,
                raw_min: -PilotCommand::PILOT_RAW_MAX,
                raw_max: PilotCommand::PILOT_RAW_MAX,
            },
            Profile::Cia408 => Linear {
                step: self.cia408.set_point_100pct_v / f64::from(CIA408_REFERENCE_RAW),
                offset: 0.0,
                raw_min: INT16.0,
                raw_max: INT16.1,
            },
            Profile::Cia401 => {
                let s = &self.cia401;
                Linear {
                    step: s.output_volts / f64::from(s.output_counts),
                    offset: s.output_offset_v,
                    raw_min: INT16.0,
                    raw_max: INT16.1,
                }
            }
        }
    }

    /// The largest |pilot voltage| the command path carries, V: the PilotCommand range
    /// (10 V); CiA 408 100 % (the valve's rated range; the INT16 set-point would carry 200 %);
    /// the CiA 401 output's range (the smaller of its two ends).
    pub fn pilot_limit_v(&self) -> f64 {
        match self.profile {
            Profile::Spoolbench => PilotCommand::PILOT_MAX_V,
            Profile::Cia408 => self.cia408.set_point_100pct_v,
            Profile::Cia401 => {
                let p = self.pilot();
                p.to_physical(p.raw_max)
                    .abs()
                    .min(p.to_physical(p.raw_min).abs())
            }
        }
    }

    /// The smallest pilot step, V (the actuator's resolution).
    pub fn pilot_step_v(&self) -> f64 {
        self.pilot().step.abs()
    }

    /// The position's raw <-> metres conversion: `ValveFeedback.Position` (0.1 um, saturated at
    /// +-25 mm as the emulator sends it), the CiA 408 actual value (100 % / 16384 per count),
    /// the CiA 401 analog input through its two calibrations.
    pub fn position(&self) -> Linear {
        match self.profile {
            Profile::Spoolbench => Linear {
                step: scale::POSITION_LSB_M,
                offset: 0.0,
                raw_min: -ValveFeedback::POSITION_RAW_MAX,
                raw_max: ValveFeedback::POSITION_RAW_MAX,
            },
            Profile::Cia408 => Linear {
                step: self.cia408.actual_value_100pct_m / f64::from(CIA408_REFERENCE_RAW),
                offset: 0.0,
                raw_min: INT16.0,
                raw_max: INT16.1,
            },
            Profile::Cia401 => {
                let s = &self.cia401;
                // counts -> V, then V -> m, as one gain and offset
                let v_per_count = s.input_volts / f64::from(s.input_counts);
                Linear {
                    step: v_per_count * s.lvdt_m_per_v,
                    offset: s.input_offset_v * s.lvdt_m_per_v + s.lvdt_offset_m,
                    raw_min: INT16.0,
                    raw_max: INT16.1,
                }
            }
        }
    }

    /// The smallest position step, m.
    pub fn position_step_m(&self) -> f64 {
        self.position().step.abs()
    }

    /// What the controller sees of a true position: the value after the device's raw
    /// conversion. For the spoolbench profile this is [`scale::quantise_position`] exactly
    /// (the offline simulation's quantisation since before the profiles).
    pub fn quantise_position(&self, position_m: f64) -> f64 {
        match self.profile {
            Profile::Spoolbench => scale::quantise_position(position_m),
            _ => self.position().quantise(position_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_toml_uses_them() {
        for p in Profile::ALL {
            assert_eq!(p.name().parse::<Profile>().unwrap(), p);
            assert_eq!(p.name().to_uppercase().parse::<Profile>().unwrap(), p);
        }
        assert!("canopen".parse::<Profile>().is_err());
        #[derive(Deserialize)]
        struct T {
            device: DeviceProfile,
        }
        let t: T = toml::from_str(
            "[device]\nprofile = \"cia408\"\n[device.cia408]\nset_point_100pct_v = 7.5\n",
        )
        .unwrap();
        assert_eq!(t.device.profile, Profile::Cia408);
        assert_eq!(t.device.cia408.set_point_100pct_v, 7.5);
        assert_eq!(t.device.cia408.actual_value_100pct_m, 0.006);
        assert!(toml::from_str::<T>("[device]\nprofile = \"cia408\"\nbogus = 1\n").is_err());
    }

    #[test]
    fn cia408_steps_are_100_percent_over_16384() {
        let d = DeviceProfile::of(Profile::Cia408);
        d.validate().unwrap();
        // 10 V / 16384 = 0.61 mV; 6 mm / 16384 = 0.37 um
        assert_eq!(d.pilot_step_v(), 10.0 / 16384.0);
        assert_eq!(d.position_step_m(), 0.006 / 16384.0);
        assert_eq!(d.pilot().to_raw(10.0), 16384);
        assert_eq!(d.pilot().to_raw(-25.0), -32768);
        assert_eq!(d.pilot_limit_v(), 10.0);
        assert_eq!(d.position().to_raw(0.003), 8192);
        // a quantised value is a fixed point
        for i in -500..500 {
            let y = f64::from(i) * 1.234e-5;
            let q = d.quantise_position(y);
            assert!(
                (q - y).abs() <= d.position_step_m() / 2.0 + 1e-18,
                "{y} -> {q}"
            );
            assert_eq!(d.quantise_position(q).to_bits(), q.to_bits());
        }
    }

    #[test]
    fn cia401_chains_counts_volts_metres() {
        let mut d = DeviceProfile::of(Profile::Cia401);
        d.cia401.input_offset_v = 0.5;
        d.cia401.lvdt_offset_m = -1e-4;
        d.validate().unwrap();
        let p = d.position();
        let raw = 12345;
        let volts = f64::from(raw) * (10.0 / 32767.0) + 0.5;
        let metres = volts * 1e-3 - 1e-4;
        assert!((p.to_physical(raw) - metres).abs() < 1e-15);
        assert_eq!(p.to_raw(p.to_physical(raw)), raw);
        assert_eq!(p.to_raw(1.0), 32767);
        // the actuator grid: whole steps from 0 V, the limit the smaller end of the range
        let limit = d.pilot_limit_v();
        assert!((limit - 10.0).abs() < 1e-12, "{limit}");
        assert_eq!(d.pilot().to_raw(limit), 32767);
    }

    #[test]
    fn spoolbench_is_the_dbc_and_unchanged() {
        let d = DeviceProfile::spoolbench();
        assert_eq!(d.pilot_step_v(), scale::PILOT_LSB_V);
        assert_eq!(d.pilot_limit_v(), PilotCommand::PILOT_MAX_V);
        assert_eq!(d.position_step_m(), scale::POSITION_LSB_M);
        for y in [0.0, 1.23456789e-3, -5.5e-3, 0.1] {
            assert_eq!(
                d.quantise_position(y).to_bits(),
                scale::quantise_position(y).to_bits()
            );
        }
    }

    #[test]
    fn bad_scalings_name_the_field() {
        let mut d = DeviceProfile::of(Profile::Cia408);
        d.cia408.actual_value_100pct_m = 0.0;
        let e = d.validate().unwrap_err().to_string();
        assert!(e.contains("device.cia408.actual_value_100pct_m"), "{e}");
        let mut d = DeviceProfile::of(Profile::Cia401);
        d.cia401.input_channel = 0;
        assert!(d
            .validate()
            .unwrap_err()
            .to_string()
            .contains("input_channel"));
        let mut d = DeviceProfile::of(Profile::Cia401);
        d.cia401.output_offset_v = 0.1;
        assert!(d
            .validate()
            .unwrap_err()
            .to_string()
            .contains("output_offset_v"));
        let mut d = DeviceProfile::of(Profile::Cia401);
        d.cia401.lvdt_m_per_v = f64::NAN;
        assert!(d
            .validate()
            .unwrap_err()
            .to_string()
            .contains("lvdt_m_per_v"));
    }
}
