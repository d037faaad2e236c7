//! Signal resolutions shared by the DBC, the codec and the offline simulation.
//!
//! The offline simulation quantises exactly as the frames do, so that a bench run over CAN can
//! reproduce an offline run bit for bit. Both sides must therefore go through these functions.

/// LVDT position resolution on the bus: 0.1 um per bit (`ValveFeedback.Position`).
pub const POSITION_LSB_M: f64 = 1e-7;
/// Pilot voltage resolution on the bus: 10 uV per bit (`PilotCommand.PilotVoltage`, 24 bits).
///
/// Why finer than the 1 mV one might expect: with Table 2's flow gain the backstepping law of
/// Eq. 35 turns a static position error z1 into only k1 k2 k3 z1 / h ~ 1.4 V/m, so a 1 mV step
/// is a dead band of about +-0.35 mm (6 % of the paper's 6 mm stroke), measured in the offline
/// simulation as a 5 % tracking-error floor for C1 and C2. At 10 uV the dead band is 3.5 um.
pub const PILOT_LSB_V: f64 = 1e-5;
/// Largest raw pilot value of the 24-bit signed signal.
pub const PILOT_RAW_MAX: i32 = (1 << 23) - 1;

/// Pressure resolution on the bus: 1 kPa per bit (`ValvePressures.SupplyPressure`, `.LoadPressure`).
pub const PRESSURE_LSB_PA: f64 = 1e3;
/// Oil temperature resolution on the bus: 1 degC per bit (`ValvePressures.OilTemperature`).
pub const TEMPERATURE_LSB_C: f64 = 1.0;
/// Oil temperature of raw 0 (the J1939 convention for 8-bit temperatures).
pub const TEMPERATURE_OFFSET_C: f64 = -40.0;

/// Raw bus value of a position; `None` when it does not fit a signed 32-bit signal.
pub fn position_to_raw(position_m: f64) -> Option<i32> {
    let raw = (position_m / POSITION_LSB_M).round();
    (raw.is_finite() && raw >= i32::MIN as f64 && raw <= i32::MAX as f64).then_some(raw as i32)
}

/// Physical position of a raw bus value.
pub fn raw_to_position(raw: i32) -> f64 {
    raw as f64 * POSITION_LSB_M
}

/// Raw bus value of a pilot voltage; `None` when it does not fit the signed 24-bit signal.
pub fn pilot_to_raw(pilot_v: f64) -> Option<i32> {
    let raw = (pilot_v / PILOT_LSB_V).round();
    (raw.is_finite() && raw.abs() <= PILOT_RAW_MAX as f64).then_some(raw as i32)
}

/// Physical pilot voltage of a raw bus value.
pub fn raw_to_pilot(raw: i32) -> f64 {
    raw as f64 * PILOT_LSB_V
}

/// What the valve reports for a true position: the value after a bus round trip.
pub fn quantise_position(position_m: f64) -> f64 {
    position_to_raw(position_m).map_or(position_m, raw_to_position)
}

/// What the valve applies for a computed command: the value after a bus round trip.
pub fn quantise_pilot(pilot_v: f64) -> f64 {
    pilot_to_raw(pilot_v).map_or(pilot_v, raw_to_pilot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_is_idempotent_and_within_half_lsb() {
        for i in -1000..1000 {
            let y = i as f64 * 3.3e-6 + 1.234e-8;
            let q = quantise_position(y);
            assert!((q - y).abs() <= POSITION_LSB_M / 2.0 + 1e-15);
            assert_eq!(quantise_position(q), q);
            let u = i as f64 * 0.0123 + 1e-5;
            let qu = quantise_pilot(u);
            assert!((qu - u).abs() <= PILOT_LSB_V / 2.0 + 1e-12);
            assert_eq!(quantise_pilot(qu), qu);
        }
    }

    #[test]
    fn out_of_range_values_have_no_raw_form() {
        assert_eq!(pilot_to_raw(84.0), None);
        assert_eq!(position_to_raw(f64::NAN), None);
        assert_eq!(pilot_to_raw(-10.0), Some(-1_000_000));
    }
}
