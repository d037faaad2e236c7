//! [`RunTiming`]: a run's control rate, checked once against the bench's one range of rates, and
//! everything derived from it (period, cycle count, t_k) computed the one way every side uses.
//!
//! Bit-exactness: the offline simulation, the core and the plant emulator must agree on t_k to
//! the last bit, so t_k is always `k as f64 * period_s` with `period_s = 1 / rate_hz` (never an
//! accumulated sum), and the cycle count is `round(duration_s * rate_hz)`. The rate is a whole
//! number of millihertz, so the bench can tell a valve its rate exactly (can-protocol's
//! `CycleConfig.Rate`) and the valve derives the same period from it, bit for bit.

/// Lowest control rate of the bench, Hz.
pub const MIN_RATE_HZ: f64 = 1.0;
/// Highest control rate of the bench, Hz: the range the bench supports and every part of it
/// checks against (the API, the core, the emulator, the simulation, the bus's `CycleConfig`).
/// The core's timer and the emulator's integrator would go further; a real 1 Mbit/s bus
/// carries far less (can-protocol's budget refuses more than 50 % of it).
pub const MAX_RATE_HZ: f64 = 10_000.0;
/// Steps of a rate per hertz: rates are whole millihertz.
pub const MILLIHERTZ_PER_HZ: f64 = 1000.0;
/// [`MIN_RATE_HZ`] in millihertz.
pub const MIN_RATE_MHZ: u32 = (MIN_RATE_HZ * MILLIHERTZ_PER_HZ) as u32;
/// [`MAX_RATE_HZ`] in millihertz.
pub const MAX_RATE_MHZ: u32 = (MAX_RATE_HZ * MILLIHERTZ_PER_HZ) as u32;

/// A rate or duration that does not make a run; names the field and the limit it broke.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TimingError {
    #[error("{field}: {value} Hz is not within [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz")]
    Rate { field: &'static str, value: f64 },
    #[error(
        "{field}: {value} Hz is not a whole number of millihertz (the bus carries the rate in mHz)"
    )]
    Resolution { field: &'static str, value: f64 },
    #[error("{field}: {value} s is not a finite duration > 0")]
    Duration { field: &'static str, value: f64 },
}

/// The validated timing of one run at a fixed control rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunTiming {
    rate_hz: f64,
    period_s: f64,
}

impl RunTiming {
    /// The timing of a run at `rate_hz`; an error names the field `rate_hz`.
    pub fn new(rate_hz: f64) -> Result<Self, TimingError> {
        Self::for_field("rate_hz", rate_hz)
    }

    /// Like [`RunTiming::new`], with the error naming `field` as the caller calls it (a flag
    /// such as `--rate`, a TOML key).
    pub fn for_field(field: &'static str, rate_hz: f64) -> Result<Self, TimingError> {
        if !(rate_hz.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz)) {
            return Err(TimingError::Rate {
                field,
                value: rate_hz,
            });
        }
        // whole millihertz: the rate read back from the bus is then this very f64 (a decimal
        // with at most three fraction digits divided by 1000, correctly rounded)
        if Self::hz_of_mhz(Self::mhz_of_hz(rate_hz)).to_bits() != rate_hz.to_bits() {
            return Err(TimingError::Resolution {
                field,
                value: rate_hz,
            });
        }
        Ok(Self {
            rate_hz,
            period_s: 1.0 / rate_hz,
        })
    }

    /// The timing of a rate given in millihertz, as the bus carries it; an error names `field`.
    pub fn from_rate_mhz(field: &'static str, rate_mhz: u32) -> Result<Self, TimingError> {
        Self::for_field(field, Self::hz_of_mhz(rate_mhz))
    }

    fn mhz_of_hz(rate_hz: f64) -> u32 {
        // in range: at most MAX_RATE_MHZ, far below u32::MAX
        (rate_hz * MILLIHERTZ_PER_HZ).round() as u32
    }

    fn hz_of_mhz(rate_mhz: u32) -> f64 {
        f64::from(rate_mhz) / MILLIHERTZ_PER_HZ
    }

    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The rate in millihertz (exact: see [`RunTiming::for_field`]).
    pub fn rate_mhz(&self) -> u32 {
        Self::mhz_of_hz(self.rate_hz)
    }

    /// T = 1 / rate, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// T in whole nanoseconds (rounded), the core's timer grid.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }

    /// A delay given in periods (actuation delay delta), s, never more than one period: what
    /// the simulation and the emulator apply.
    pub fn delay_s(&self, delay_periods: f64) -> f64 {
        (delay_periods * self.period_s).min(self.period_s)
    }

    /// t_k = k T, s, from the integer k (never accumulated, so every side gets the same bits).
    #[inline]
    pub fn t_s(&self, k: u64) -> f64 {
        k as f64 * self.period_s
    }

    /// Number of control cycles in `duration_s`: round(duration_s * rate), what the simulation
    /// runs and the core counts down.
    pub fn cycles(&self, duration_s: f64) -> Result<u64, TimingError> {
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(TimingError::Duration {
                field: "duration_s",
                value: duration_s,
            });
        }
        Ok(self.cycles_unchecked(duration_s))
    }

    /// [`RunTiming::cycles`] for a duration already checked by the caller.
    pub fn cycles_unchecked(&self, duration_s: f64) -> u64 {
        (duration_s * self.rate_hz).round() as u64
    }

    /// The smallest whole number of cycles that lasts at least `duration_s` (a supervision
    /// window given in time).
    pub fn cycles_covering(&self, duration_s: f64) -> u64 {
        (duration_s * self.rate_hz).ceil() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_values_are_the_ones_every_side_computed_by_hand() {
        for rate in [1.0, 2.5, 999.0, 1000.0, 2000.0, 3333.0, 1234.567, 10_000.0] {
            let t = RunTiming::new(rate).unwrap();
            assert_eq!(t.period_s().to_bits(), (1.0 / rate).to_bits());
            assert_eq!(t.period_ns(), (1e9 / rate).round() as u64);
            for k in [0u64, 1, 7, 12_345, 299_999] {
                assert_eq!(t.t_s(k).to_bits(), (k as f64 * (1.0 / rate)).to_bits());
            }
            assert_eq!(t.cycles(2.5).unwrap(), (2.5 * rate).round() as u64);
            assert_eq!(t.delay_s(0.5).to_bits(), (0.5 * (1.0 / rate)).to_bits());
            assert_eq!(t.delay_s(1.0), t.period_s());
        }
    }

    #[test]
    fn a_rate_survives_the_bus_in_millihertz_bit_for_bit() {
        for rate in [
            1.0, 1.001, 2.5, 999.999, 1000.0, 2000.0, 3333.0, 1234.567, 10_000.0,
        ] {
            let t = RunTiming::new(rate).unwrap();
            let back = RunTiming::from_rate_mhz("Rate", t.rate_mhz()).unwrap();
            assert_eq!(back.rate_hz().to_bits(), rate.to_bits(), "{rate}");
            assert_eq!(back.period_s().to_bits(), t.period_s().to_bits(), "{rate}");
        }
        assert_eq!(RunTiming::new(2000.0).unwrap().rate_mhz(), 2_000_000);
        assert_eq!(MIN_RATE_MHZ, 1_000);
        assert_eq!(MAX_RATE_MHZ, 10_000_000);
        let e = RunTiming::new(1000.0001).unwrap_err();
        assert!(e.to_string().contains("millihertz"), "{e}");
        let e = RunTiming::from_rate_mhz("Rate", MAX_RATE_MHZ + 1).unwrap_err();
        assert!(e.to_string().starts_with("Rate: 10000.001 Hz"), "{e}");
    }

    #[test]
    fn out_of_range_rates_name_the_field_and_the_limits() {
        for bad in [0.0, 0.5, -1.0, 10_000.5, 100_000.0, f64::NAN, f64::INFINITY] {
            let e = RunTiming::for_field("--rate", bad).unwrap_err();
            let text = e.to_string();
            assert!(text.starts_with("--rate:"), "{text}");
            assert!(text.contains("[1, 10000] Hz"), "{text}");
        }
        let e = RunTiming::new(1000.0).unwrap().cycles(-1.0).unwrap_err();
        assert!(e.to_string().contains("duration_s"), "{e}");
    }

    #[test]
    fn a_window_in_time_is_covered_by_whole_cycles() {
        let t = RunTiming::new(1000.0).unwrap();
        assert_eq!(t.cycles_covering(0.05), 50);
        assert_eq!(t.cycles_covering(0.0505), 51);
        assert_eq!(t.cycles_covering(0.0), 0);
    }
}
