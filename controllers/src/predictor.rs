//! Delay compensation for the backstepping law: predict the state at the time the command will
//! act, from the observer's present estimate and the command already on its way.
//!
//! Not in the paper. With the command of cycle k acting from t_k + delay and held for a period,
//! the law of Eq. 35, designed in continuous time, effectively sees a dead time of
//! delay + T/2; at 1 kHz with a full period of delay that is 1.5 ms against closed-loop poles at
//! 125-500 rad/s and 3-9 krad/s observer stages, and C1 loses stability (see the rate study).
//! The predictor integrates the nominal model x1' = x2, x2' = x3, x3' = h u - a x2 - (B/m) x3 + x4,
//! x4' = 0 exactly over the horizon with the last command held, and advances the reference by its
//! Taylor series (exact for the polynomial pieces, error O(horizon^4 * x1d'''') otherwise).
//! The variant also starts its observer at rest at the first sample: at 1 kHz the peaking of a
//! zero-initialised 9 krad/s stage after a start 1 mm off saturates the pilot long enough to
//! throw the spool out of the loop's region of attraction.

use crate::model::NominalModel;
use nalgebra::{Matrix4, Vector4};
use reference::RefSample;

/// Exact prediction of the nominal model over a fixed horizon. Allocation-free after `new`.
#[derive(Debug, Clone)]
pub struct Predictor {
    horizon_s: f64,
    phi: Matrix4<f64>,
    gamma: Vector4<f64>,
}

impl Predictor {
    pub fn new(model: &NominalModel, horizon_s: f64) -> Self {
        let f = model.state_matrix();
        // [[F, G], [0, 0]] in a 5x5 exponential gives e^{F tau} and ∫ e^{F s} ds G together.
        let mut m = nalgebra::DMatrix::<f64>::zeros(5, 5);
        m.view_mut((0, 0), (4, 4)).copy_from(&(f * horizon_s));
        m[(2, 4)] = horizon_s;
        let e = m.exp();
        Self {
            horizon_s,
            phi: Matrix4::from_iterator(e.view((0, 0), (4, 4)).iter().copied()),
            gamma: Vector4::from_iterator(e.view((0, 4), (4, 1)).iter().copied()),
        }
    }

    pub fn horizon_s(&self) -> f64 {
        self.horizon_s
    }

    /// Predicted (position, [x2, x3, x4] hats, reference) one horizon ahead, with `hu` (the
    /// command in flight times its h) acting throughout.
    pub fn predict(
        &self,
        position_m: f64,
        x_hat: [f64; 3],
        hu: f64,
        r: &RefSample,
    ) -> (f64, [f64; 3], RefSample) {
        let x = self.phi * Vector4::new(position_m, x_hat[0], x_hat[1], x_hat[2]) + self.gamma * hu;
        let tau = self.horizon_s;
        let r_pred = RefSample {
            t_s: r.t_s + tau,
            position_m: r.position_m
                + tau * (r.vel_m_s + tau / 2.0 * (r.acc_m_s2 + tau / 3.0 * r.jerk_m_s3)),
            vel_m_s: r.vel_m_s + tau * (r.acc_m_s2 + tau / 2.0 * r.jerk_m_s3),
            acc_m_s2: r.acc_m_s2 + tau * r.jerk_m_s3,
            jerk_m_s3: r.jerk_m_s3,
        };
        (x[0], [x[1], x[2], x[3]], r_pred)
    }
}
