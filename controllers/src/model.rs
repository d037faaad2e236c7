//! The nominal model the controllers are designed with: the coefficients of Eq. 4-8 of the paper
//! computed once from a `ValveParams`.

use nalgebra::Matrix4;
use valve_model::ValveParams;

/// Coefficients of the third-order model x3' = h(P_L) u + h1(x2) - (B/m) x3 + D (Eq. 7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalModel {
    /// h(P_L) = `h_gain` * sqrt(P_s - sign(u) P_L): h_gain = 4 A k_t beta_e / (m V_t), m/(s^3 V sqrt(Pa)).
    pub h_gain: f64,
    /// h1(x2) = -`h1_coeff` * x2 with h1_coeff = 4 A^2 beta_e / (m V_t) + k / m, 1/s^2 (Eq. 5).
    pub h1_coeff: f64,
    /// B / m, 1/s.
    pub damping_per_mass: f64,
    /// The parameters these were computed from.
    pub params: ValveParams,
}

impl NominalModel {
    pub fn new(params: &ValveParams) -> Self {
        let p = params;
        let stiff = 4.0 * p.bulk_modulus_pa / (p.mass_kg * p.volume_m3);
        Self {
            h_gain: stiff * p.area_m2 * p.flow_gain,
            h1_coeff: stiff * p.area_m2 * p.area_m2 + p.spring_n_m / p.mass_kg,
            damping_per_mass: p.damping_n_s_m / p.mass_kg,
            params: *p,
        }
    }

    /// Expected load pressure P_Ld of Eq. 6 for a reference position, velocity and acceleration, Pa.
    pub fn expected_load_pressure_pa(&self, position_m: f64, vel_m_s: f64, acc_m_s2: f64) -> f64 {
        let p = &self.params;
        (p.mass_kg * acc_m_s2 + p.damping_n_s_m * vel_m_s + p.spring_n_m * position_m) / p.area_m2
    }

    /// h(P_L) of Eq. 5 for a command of sign `command_sign`; the radicand is floored at 1 % of P_s
    /// so that a reference beyond Assumption 1 (|P_L| << P_s) degrades the law instead of dividing
    /// by zero.
    pub fn h(&self, load_pa: f64, command_sign: f64) -> f64 {
        let radicand = self.params.supply_pa - command_sign * load_pa;
        self.h_gain * radicand.max(0.01 * self.params.supply_pa).sqrt()
    }

    /// The linear part of Eq. 9 on the state [x1, x2, x3, x4] with D constant (x4' = 0): the
    /// time update of every observer and the predictor; the input h u enters x3'.
    pub fn state_matrix(&self) -> Matrix4<f64> {
        #[rustfmt::skip]
        let f = Matrix4::new(
            0.0, 1.0, 0.0, 0.0,
            0.0, 0.0, 1.0, 0.0,
            0.0, -self.h1_coeff, -self.damping_per_mass, 1.0,
            0.0, 0.0, 0.0, 0.0,
        );
        f
    }
}
