//! The valve's physical parameters: Table 2 of the paper as defaults, loadable from TOML.
//!
//! The same struct serves as the *true* plant (what the emulator integrates) and as the
//! *nominal* model (what a controller is designed with); a mismatch study uses two instances.

use serde::{Deserialize, Serialize};

/// Main-spool model parameters of Eq. 1-3. Defaults: Table 2 of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValveParams {
    /// Main-spool mass m, kg (Table 2: 1.05).
    pub mass_kg: f64,
    /// Pressure-bearing area A of the spool ends, m^2 (Table 2: 4e-4).
    pub area_m2: f64,
    /// Total compressed volume V_t, m^3 (Table 2: 8e-6).
    pub volume_m3: f64,
    /// Supply pressure P_s, Pa (Table 2: 5e6).
    pub supply_pa: f64,
    /// Return pressure P_r, Pa (Table 2: 0; the model takes the tank as zero pressure).
    pub return_pa: f64,
    /// Effective bulk modulus beta_e, Pa (Table 2: 7e8).
    pub bulk_modulus_pa: f64,
    /// Centring spring stiffness k, N/m (Table 2: 15580).
    pub spring_n_m: f64,
    /// Viscous friction coefficient B, N/(m/s) (Table 2: 350).
    pub damping_n_s_m: f64,
    /// Total flow gain k_t = k_v * k_q of Eq. 3, m^3/(s V sqrt(Pa)) (Table 2: 4e-8).
    pub flow_gain: f64,
    /// Pilot voltage limit u_max, V. Not in the paper; +-10 V is the usual proportional-valve
    /// command range.
    pub pilot_limit_v: f64,
    /// Main-spool stroke either side of the centre, m: the range a set-point may take, and the
    /// 100 % of the characterisation's amplitudes. Not in Table 2; the paper's cases span it
    /// (case 3: 6 sin(1.57 t) mm; case 2: 0-6 mm): 6 mm.
    pub stroke_m: f64,
}

impl Default for ValveParams {
    fn default() -> Self {
        Self::TABLE_2
    }
}

impl ValveParams {
    /// Table 2 of the paper.
    pub const TABLE_2: ValveParams = ValveParams {
        mass_kg: 1.05,
        area_m2: 4e-4,
        volume_m3: 8e-6,
        supply_pa: 5e6,
        return_pa: 0.0,
        bulk_modulus_pa: 7e8,
        spring_n_m: 15_580.0,
        damping_n_s_m: 350.0,
        flow_gain: 4e-8,
        pilot_limit_v: 10.0,
        stroke_m: 6e-3,
    };

    /// Hydraulic stiffness coefficient 4 beta_e / V_t of Eq. 2, Pa/m^3.
    pub fn hydraulic_capacitance_inv(&self) -> f64 {
        4.0 * self.bulk_modulus_pa / self.volume_m3
    }

    /// Pressure drop across the pilot's metering edges for a command of sign `sign(pilot_v)`,
    /// Pa: P_s - P_r - sign(u) P_L (Eq. 3 with P_r = 0), clamped at 0 so that the root of
    /// Eq. 3 and Eq. 5 is always defined (a load pressure beyond supply passes no flow).
    pub fn metering_drop_pa(&self, load_pressure_pa: f64, pilot_v: f64) -> f64 {
        (self.supply_pa - self.return_pa - sign(pilot_v) * load_pressure_pa).max(0.0)
    }

    /// Load flow Q_L of Eq. 3, m^3/s.
    pub fn load_flow_m3_s(&self, load_pressure_pa: f64, pilot_v: f64) -> f64 {
        self.flow_gain * self.metering_drop_pa(load_pressure_pa, pilot_v).sqrt() * pilot_v
    }

    /// Input gain h(P) of Eq. 5 (Eq. 7 evaluates it at P_Ld), (m/s^3)/V.
    pub fn input_gain(&self, load_pressure_pa: f64, pilot_v: f64) -> f64 {
        4.0 * self.area_m2 * self.flow_gain * self.bulk_modulus_pa / (self.mass_kg * self.volume_m3)
            * self.metering_drop_pa(load_pressure_pa, pilot_v).sqrt()
    }

    /// The coefficient c of h_1(x2) = -c x2 in Eq. 5: 4 A^2 beta_e / (m V_t) + k / m, 1/s^2.
    pub fn h1_coefficient(&self) -> f64 {
        4.0 * self.area_m2 * self.area_m2 * self.bulk_modulus_pa / (self.mass_kg * self.volume_m3)
            + self.spring_n_m / self.mass_kg
    }

    /// h_1(x2) of Eq. 5, m/s^3.
    pub fn h1(&self, velocity_m_s: f64) -> f64 {
        -self.h1_coefficient() * velocity_m_s
    }

    /// Undamped natural frequency of the spool on its oil columns and spring, sqrt of
    /// `h1_coefficient`, rad/s (Table 2: ~7304).
    pub fn hydraulic_natural_freq_rad_s(&self) -> f64 {
        self.h1_coefficient().sqrt()
    }

    /// Expected load pressure P_Ld of Eq. 6 for a reference position, velocity and
    /// acceleration, Pa.
    pub fn expected_load_pressure_pa(&self, position_m: f64, vel_m_s: f64, acc_m_s2: f64) -> f64 {
        (self.mass_kg * acc_m_s2 + self.damping_n_s_m * vel_m_s + self.spring_n_m * position_m)
            / self.area_m2
    }

    /// Steady spool velocity per volt at zero load, k_t sqrt(P_s - P_r) / A, (m/s)/V
    /// (Table 2: ~0.224).
    pub fn velocity_gain_m_s_v(&self) -> f64 {
        self.flow_gain * (self.supply_pa - self.return_pa).sqrt() / self.area_m2
    }

    /// Every field finite and the ones that divide or bound strictly positive.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let positive = [
            ("mass_kg", self.mass_kg),
            ("area_m2", self.area_m2),
            ("volume_m3", self.volume_m3),
            ("supply_pa", self.supply_pa),
            ("bulk_modulus_pa", self.bulk_modulus_pa),
            ("pilot_limit_v", self.pilot_limit_v),
            ("stroke_m", self.stroke_m),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ParamsError {
                    field,
                    value,
                    need: "finite and > 0",
                });
            }
        }
        let non_negative = [
            ("return_pa", self.return_pa),
            ("spring_n_m", self.spring_n_m),
            ("damping_n_s_m", self.damping_n_s_m),
            ("flow_gain", self.flow_gain),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ParamsError {
                    field,
                    value,
                    need: "finite and >= 0",
                });
            }
        }
        Ok(())
    }
}

/// A parameter set that cannot describe a valve.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("valve parameter `{field}` = {value} must be {need}")]
pub struct ParamsError {
    pub field: &'static str,
    pub value: f64,
    pub need: &'static str,
}

/// sign() of Eq. 3 with sign(0) = 0 (`f64::signum` gives 1 for +0).
pub(crate) fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_2_hydraulic_mode_and_velocity_gain() {
        let p = ValveParams::TABLE_2;
        let w = (4.0 * 4e-4 * 4e-4 * 7e8 / (1.05 * 8e-6) + 15_580.0 / 1.05_f64).sqrt();
        assert!((p.hydraulic_natural_freq_rad_s() - w).abs() < 1e-9);
        assert!((p.hydraulic_natural_freq_rad_s() - 7304.0).abs() < 1.0);
        assert!((p.velocity_gain_m_s_v() - 4e-8 * 5e6_f64.sqrt() / 4e-4).abs() < 1e-12);
    }

    #[test]
    fn flow_law_guards_the_root_and_follows_the_sign() {
        let p = ValveParams::TABLE_2;
        assert_eq!(p.load_flow_m3_s(6e6, 1.0), 0.0);
        assert!(p.load_flow_m3_s(6e6, -1.0) < 0.0);
        assert_eq!(p.load_flow_m3_s(1e5, 0.0), 0.0);
        let q = p.load_flow_m3_s(1e6, 2.0);
        assert!((q - 4e-8 * 4e6_f64.sqrt() * 2.0).abs() < 1e-15);
        // h(P) u is A/m * 4 beta_e / V_t * Q_L: the same law seen from Eq. 4.
        let hu = p.input_gain(1e6, 2.0) * 2.0;
        let via_q = p.area_m2 / p.mass_kg * p.hydraulic_capacitance_inv() * q;
        assert!((hu - via_q).abs() < 1e-9 * hu.abs());
    }

    #[test]
    fn validation_names_the_bad_field() {
        let mut p = ValveParams::TABLE_2;
        assert!(p.validate().is_ok());
        p.volume_m3 = 0.0;
        let err = p.validate().unwrap_err();
        assert_eq!(err.field, "volume_m3");
        assert!(err.to_string().contains("volume_m3"));
    }
}
