//! C1 and C2 (and the variants C1-pred, C1-qs): the backstepping law of Eq. 27-35 on a
//! discretised extended state observer, its command put through the actuator once.

use crate::actuator::Actuator;
use crate::build::LoopTiming;
use crate::controller::{Controller, Estimates};
use crate::gains::BacksteppingGains;
use crate::law::{self, backstepping};
use crate::{ContinuousObserver, DiscreteObserver, NominalModel, Predictor};
use reference::RefSample;

/// Backstepping law on a discretised observer: C1 with N = 3, C2 with N = 4.
#[derive(Debug, Clone)]
pub struct ObserverBackstepping<const N: usize> {
    name: &'static str,
    model: NominalModel,
    gains: BacksteppingGains,
    observer: DiscreteObserver<N>,
    actuator: Actuator,
    predictor: Option<Predictor>,
    quasi_static: Option<QuasiStatic>,
    estimates: Estimates,
}

/// State of the quasi-static law (variant C1-qs): the low-passed disturbance estimate.
#[derive(Debug, Clone, Copy)]
struct QuasiStatic {
    pole: f64,
    dist_m_s3: f64,
}

impl<const N: usize> ObserverBackstepping<N> {
    pub fn new(
        name: &'static str,
        model: NominalModel,
        gains: BacksteppingGains,
        observer: &ContinuousObserver,
        actuator: Actuator,
        timing: LoopTiming,
    ) -> Self {
        Self {
            name,
            model,
            gains,
            observer: DiscreteObserver::new(observer, timing.period_s, timing.delay_s),
            actuator,
            predictor: None,
            quasi_static: None,
            estimates: Estimates::NONE,
        }
    }

    /// Evaluates the law on the state predicted `horizon_s` ahead instead of the present one,
    /// and starts the observer at rest at the first sample (no start-up peaking).
    pub fn with_predictor(mut self, horizon_s: f64) -> Self {
        self.predictor = Some(Predictor::new(&self.model, horizon_s));
        self.observer = self.observer.with_start_at_rest();
        self
    }

    /// Replaces the backstepping law by [`law::quasi_static`], with the disturbance estimate
    /// low-passed at `dist_bandwidth_rad_s` (requires a predictor for the delay).
    pub fn with_quasi_static_law(mut self, dist_bandwidth_rad_s: f64, period_s: f64) -> Self {
        self.quasi_static = Some(QuasiStatic {
            pole: (-dist_bandwidth_rad_s * period_s).exp(),
            dist_m_s3: 0.0,
        });
        self
    }

    pub fn observer(&self) -> &DiscreteObserver<N> {
        &self.observer
    }

    /// The law on the position `position_m` (measured, or predicted on a miss) and the
    /// observer's outputs `x_hat` at t_k; commits the command to the observer and returns it.
    fn control(&mut self, position_m: f64, x_hat: [f64; 3], reference: &RefSample) -> f64 {
        let law = match &self.predictor {
            None => backstepping(&self.model, &self.gains, position_m, x_hat, reference),
            Some(p) => {
                let (y_pred, x_pred, r_pred) =
                    p.predict(position_m, x_hat, self.observer.last_input(), reference);
                match &mut self.quasi_static {
                    Some(qs) => {
                        // Only the slow part of D is the valve's to compensate: its fast part
                        // is the hydraulic mode the quasi-static law leaves alone.
                        qs.dist_m_s3 = qs.pole * qs.dist_m_s3 + (1.0 - qs.pole) * x_pred[2];
                        let x_slow = [x_pred[0], x_pred[1], qs.dist_m_s3];
                        law::quasi_static(&self.model, self.gains.k1, y_pred, x_slow, &r_pred)
                    }
                    None => backstepping(&self.model, &self.gains, y_pred, x_pred, &r_pred),
                }
            }
        };
        let pilot_v = self.actuator.apply(law.pilot_v);
        // The observer must see the command that really acts, saturated and quantised.
        self.observer.commit_input(law.h * pilot_v);
        self.estimates = Estimates {
            vel_m_s: x_hat[0],
            acc_m_s2: x_hat[1],
            dist_m_s3: x_hat[2],
        };
        pilot_v
    }
}

impl<const N: usize> Controller for ObserverBackstepping<N> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn step(&mut self, position_m: f64, reference: &RefSample) -> f64 {
        let x = self.observer.update(position_m);
        self.control(position_m, [x[0], x[1], x[2]], reference)
    }

    fn step_missed(&mut self, reference: &RefSample) -> Option<f64> {
        let (y_pred, x) = self.observer.predict()?;
        Some(self.control(y_pred, [x[0], x[1], x[2]], reference))
    }

    fn skip_cycle(&mut self) {
        if let Some((_, x)) = self.observer.predict() {
            // nothing was sent for this grid point: the last command goes on acting
            self.observer.commit_input(self.observer.last_input());
            self.estimates = Estimates {
                vel_m_s: x[0],
                acc_m_s2: x[1],
                dist_m_s3: x[2],
            };
        }
    }

    fn estimates(&self) -> Estimates {
        self.estimates
    }

    fn reset(&mut self) {
        self.observer.reset();
        if let Some(qs) = &mut self.quasi_static {
            qs.dist_m_s3 = 0.0;
        }
        self.estimates = Estimates::NONE;
    }
}
