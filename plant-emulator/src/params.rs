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
    };

    /// Hydraulic stiffness coefficient 4 beta_e / V_t of Eq. 2, Pa/m^3.
    pub fn hydraulic_capacitance_inv(&self) -> f64 {
        4.0 * self.bulk_modulus_pa / self.volume_m3
    }
}
