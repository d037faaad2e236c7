//! The controller interface shared by the offline simulation and the real-time core.
//!
//! A controller never knows the hardware: it gets a measured position and a reference sample
//! per cycle and returns a pilot voltage. It allocates nothing in `step`. A cycle without a
//! fresh measurement is `step_missed`, a grid point the loop skipped is `skip_cycle`: a stale or
//! repeated value is never passed to `step` as if it were fresh.

use reference::RefSample;

/// The observer's view of the valve after a step, for logging (NaN where a controller has none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimates {
    /// Estimated spool velocity (x2 hat).
    pub vel_m_s: f64,
    /// Estimated spool acceleration (x3 hat).
    pub acc_m_s2: f64,
    /// Estimated lumped disturbance D of Eq. 8 (x4 hat), in m/s^3.
    pub dist_m_s3: f64,
}

impl Estimates {
    pub const NONE: Estimates = Estimates {
        vel_m_s: f64::NAN,
        acc_m_s2: f64::NAN,
        dist_m_s3: f64::NAN,
    };
}

/// A discrete-time position controller running at a fixed period.
pub trait Controller {
    /// Short name as printed in tables and logs ("C1", "C2", "C3", or a variant's own name).
    fn name(&self) -> &'static str;
    /// One control cycle: the position sampled at t_k and the reference at t_k; returns the
    /// pilot voltage computed in this cycle as its actuator carries it (saturated and quantised
    /// by [`crate::Actuator::apply`]: the caller sends it as it is).
    fn step(&mut self, position_m: f64, reference: &RefSample) -> f64;
    /// A cycle without a fresh measurement (feedback lost, late or rejected): a controller with
    /// a model runs its observer's time update without the measurement correction (the command
    /// really acting) and its law on the predicted state, and returns that cycle's command.
    /// `None`: it has no model to predict with (C3, or before its first sample); the caller
    /// then holds the last command. The default is `None`.
    fn step_missed(&mut self, reference: &RefSample) -> Option<f64> {
        let _ = reference;
        None
    }
    /// A grid point that passed without a cycle (the loop skipped it after an overrun): no
    /// command was computed, the last one kept acting. A controller with a model advances its
    /// observer over it; the default does nothing.
    fn skip_cycle(&mut self) {}
    /// The observer's estimates after the last `step`.
    fn estimates(&self) -> Estimates;
    /// Back to the initial state, as before the first cycle.
    fn reset(&mut self);
}
