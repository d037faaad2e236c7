//! What Eq. 1-3 leave out, as options of the true plant: a pilot stage with its own dynamics,
//! the LVDT's demodulation filter, a dead band on the pilot and Coulomb friction on the spool.
//!
//! Each is off by default; with all off the plant integrates Eq. 1-3 exactly as before (the same
//! floating-point operations: [`Unmodelled::is_off`] selects the original integrator). With any
//! on, the plant integrates the extended state [y, v, P_L, u_p, u_p', f_1, f_2] with the same
//! fixed-step RK4 (`ExtState`, [`Unmodelled::derivative`]). The LVDT's noise is
//! [`crate::SensorNoise`] (one place): it is added to the filter's output, as data sheets state
//! a transducer's output noise after its demodulator.

use serde::{Deserialize, Serialize};

use crate::disturbance::Disturbance;
use crate::params::{sign, ValveParams};

/// The effects the paper's model leaves out; `None` = off (the default for each).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Unmodelled {
    /// `[unmodelled.pilot_stage]`: the pilot valve's own dynamics between command and flow.
    pub pilot_stage: Option<PilotStage>,
    /// `[unmodelled.lvdt_filter]`: the LVDT demodulator's low-pass on the position reading.
    pub lvdt_filter: Option<LvdtFilter>,
    /// `[unmodelled.dead_band]`: the pilot's overlap, a band of commands that pass no flow.
    pub dead_band: Option<DeadBand>,
    /// `[unmodelled.friction]`: Coulomb (dry) friction on the main spool.
    pub friction: Option<CoulombFriction>,
}

/// The pilot stage as a second-order lag from the commanded voltage u to the voltage-equivalent
/// opening u_p that Eq. 3's flow law sees: u_p'' = w_n^2 (u - u_p) - 2 zeta w_n u_p'.
/// Source: Eq. 3 takes the pilot's opening as proportional to u at once; the pilot valves of
/// proportional two-stage valves have -90 degree frequencies of about 50-300 Hz (manufacturers'
/// data sheets, e.g. Bosch Rexroth 4WRPEH, Moog D633/D634: 100-250 Hz at +-5 % signal), and a
/// second-order lag is the usual model of that response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PilotStage {
    /// Natural frequency f_n, Hz (typical 50-300).
    pub natural_freq_hz: f64,
    /// Damping ratio zeta (typical 0.5-1).
    pub damping_ratio: f64,
}

/// The LVDT demodulator's low-pass: the reading is the true position through a first-order
/// (f' = w_c (y - f)) or second-order Butterworth (zeta = 1/sqrt 2) filter of cutoff f_c.
/// Source: an LVDT's carrier (typically 2-10 kHz) is rectified and low-passed to remove the
/// ripple, which leaves a cutoff of a few hundred Hz to ~1 kHz in the position signal (LVDT
/// signal conditioners such as the AD598/AD698 set it with one or two poles).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LvdtFilter {
    /// Cutoff frequency f_c, Hz.
    pub cutoff_hz: f64,
    /// 1 (first-order lag) or 2 (second-order Butterworth).
    pub order: u8,
}

/// A dead band of half-width b on the pilot command: no flow for |u| <= b, u - b sign(u) beyond
/// (a continuous dead zone). Source: the pilot spool's overlap; proportional valves without
/// electronic overlap compensation show a few % of the command range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeadBand {
    /// Half-width b, V (within [0, pilot_limit_v)).
    pub half_width_v: f64,
}

/// Coulomb friction F_c on the main spool (Eq. 1 has only the viscous B v): -F_c sign(v) while
/// it slides; at rest it holds the spool while the other forces stay within +-F_c (stiction
/// equal to F_c; a sliding spool stops where its velocity crosses zero). Source: seal and
/// land friction of a main spool, a few N (it is what the dither of a valve's electronics is
/// there to break).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoulombFriction {
    /// Breakaway and sliding force F_c, N.
    pub force_n: f64,
}

/// An unmodelled effect that cannot describe a valve, naming the key.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("unmodelled effect `{field}` = {value} must be {need}")]
pub struct UnmodelledError {
    pub field: &'static str,
    pub value: f64,
    pub need: &'static str,
}

/// The plant's states beyond Eq. 1-3 (zero where an effect is off).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct ExtState {
    pub pilot_v: f64,
    pub pilot_rate_v_s: f64,
    pub lvdt_m: f64,
    pub lvdt_rate_m_s: f64,
}

impl Unmodelled {
    /// All off: the paper's plant.
    pub const OFF: Unmodelled = Unmodelled {
        pilot_stage: None,
        lvdt_filter: None,
        dead_band: None,
        friction: None,
    };

    pub fn is_off(&self) -> bool {
        *self == Self::OFF
    }

    /// The effects that are on, one short phrase each (for logs and the sim's output).
    pub fn describe(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(p) = self.pilot_stage {
            out.push(format!(
                "pilot stage {} Hz, zeta {}",
                p.natural_freq_hz, p.damping_ratio
            ));
        }
        if let Some(f) = self.lvdt_filter {
            out.push(format!("LVDT filter {} Hz, order {}", f.cutoff_hz, f.order));
        }
        if let Some(d) = self.dead_band {
            out.push(format!("dead band +-{} V", d.half_width_v));
        }
        if let Some(c) = self.friction {
            out.push(format!("Coulomb friction {} N", c.force_n));
        }
        out
    }

    /// Every key in range, against the valve's pilot range.
    pub fn validate(&self, params: &ValveParams) -> Result<(), UnmodelledError> {
        let bad = |field, value, need| Err(UnmodelledError { field, value, need });
        if let Some(p) = self.pilot_stage {
            if !(p.natural_freq_hz.is_finite() && p.natural_freq_hz > 0.0) {
                return bad(
                    "pilot_stage.natural_freq_hz",
                    p.natural_freq_hz,
                    "finite and > 0",
                );
            }
            if !(p.damping_ratio.is_finite() && p.damping_ratio > 0.0) {
                return bad(
                    "pilot_stage.damping_ratio",
                    p.damping_ratio,
                    "finite and > 0",
                );
            }
        }
        if let Some(f) = self.lvdt_filter {
            if !(f.cutoff_hz.is_finite() && f.cutoff_hz > 0.0) {
                return bad("lvdt_filter.cutoff_hz", f.cutoff_hz, "finite and > 0");
            }
            if !(f.order == 1 || f.order == 2) {
                return bad("lvdt_filter.order", f64::from(f.order), "1 or 2");
            }
        }
        if let Some(d) = self.dead_band {
            if !(d.half_width_v.is_finite()
                && d.half_width_v >= 0.0
                && d.half_width_v < params.pilot_limit_v)
            {
                return bad(
                    "dead_band.half_width_v",
                    d.half_width_v,
                    "finite, >= 0 and < the valve's pilot_limit_v",
                );
            }
        }
        if let Some(c) = self.friction {
            if !(c.force_n.is_finite() && c.force_n >= 0.0) {
                return bad("friction.force_n", c.force_n, "finite and >= 0");
            }
        }
        Ok(())
    }

    /// The command after the dead band, V.
    pub fn dead_band_v(&self, pilot_v: f64) -> f64 {
        match self.dead_band {
            Some(d) if pilot_v.abs() <= d.half_width_v => 0.0,
            Some(d) => pilot_v - d.half_width_v * sign(pilot_v),
            None => pilot_v,
        }
    }

    /// The friction force on the spool, N, given the velocity and every other force on it
    /// (`other_n`): sliding, -F_c sign(v); at rest, whatever holds it up to +-F_c.
    pub fn friction_n(&self, velocity_m_s: f64, other_n: f64) -> f64 {
        match self.friction {
            None => 0.0,
            Some(c) if velocity_m_s != 0.0 => -c.force_n * sign(velocity_m_s),
            Some(c) => -other_n.clamp(-c.force_n, c.force_n),
        }
    }

    /// The extended state's start with the spool at `position_m` at rest (pilot closed, filter
    /// settled on the position).
    pub(crate) fn initial(&self, position_m: f64) -> ExtState {
        ExtState {
            lvdt_m: position_m,
            ..ExtState::default()
        }
    }

    /// The opening Eq. 3 sees, V: the pilot stage's output (within the pilot's range), else
    /// the command (after the dead band).
    pub(crate) fn opening_v(&self, ext: &ExtState, command_v: f64, limit_v: f64) -> f64 {
        match self.pilot_stage {
            Some(_) => ext.pilot_v.clamp(-limit_v, limit_v),
            None => command_v,
        }
    }

    /// d/dt of the full state x = [y, v, P_L, u_p, u_p', f_1, f_2] at time t with the command
    /// `command_v` (already clamped to the pilot range and through the dead band).
    pub(crate) fn derivative(
        &self,
        p: &ValveParams,
        d: &Disturbance,
        t_s: f64,
        x: &[f64; 7],
        command_v: f64,
    ) -> [f64; 7] {
        let [y, v, pl, up, up_rate, f1, f2] = *x;
        let ext = ExtState {
            pilot_v: up,
            pilot_rate_v_s: up_rate,
            lvdt_m: f1,
            lvdt_rate_m_s: f2,
        };
        let u = self.opening_v(&ext, command_v, p.pilot_limit_v);
        let other_n = p.area_m2 * pl - p.spring_n_m * y - p.damping_n_s_m * v + d.force_n(t_s);
        let acc = (other_n + self.friction_n(v, other_n)) / p.mass_kg;
        let dpl = p.hydraulic_capacitance_inv()
            * (p.load_flow_m3_s(pl, u) - p.area_m2 * v + d.flow_m3_s(t_s));
        let (dup, dup_rate) = match self.pilot_stage {
            Some(s) => {
                let wn = std::f64::consts::TAU * s.natural_freq_hz;
                (
                    up_rate,
                    wn * wn * (command_v - up) - 2.0 * s.damping_ratio * wn * up_rate,
                )
            }
            None => (0.0, 0.0),
        };
        let (df1, df2) = match self.lvdt_filter {
            Some(f) if f.order == 1 => (std::f64::consts::TAU * f.cutoff_hz * (y - f1), 0.0),
            Some(f) => {
                let wc = std::f64::consts::TAU * f.cutoff_hz;
                (f2, wc * wc * (y - f1) - std::f64::consts::SQRT_2 * wc * f2)
            }
            None => (0.0, 0.0),
        };
        [v, acc, dpl, dup, dup_rate, df1, df2]
    }
}

#[cfg(test)]
mod tests;
