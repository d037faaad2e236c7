//! Building a controller: the loop timing it is discretised for, [`AnyController`] (every kind,
//! statically dispatched), and [`build`] with the paper's gains (Table 3) or explicit ones.

use crate::actuator::Actuator;
use crate::backstepping::ObserverBackstepping;
use crate::controller::{Controller, Estimates};
use crate::kind::{ControllerError, ControllerKind};
use crate::{observers, ControllerGains, NominalModel, Pid};
use reference::RefSample;
use timing::RunTiming;
use valve_model::ValveParams;

/// Loop timing a controller is discretised for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopTiming {
    pub period_s: f64,
    /// Actuation delay: the command computed at t_k acts from t_k + delay_s.
    pub delay_s: f64,
}

impl LoopTiming {
    pub fn new(run: &RunTiming, delay_periods: f64) -> Result<Self, ControllerError> {
        if !(0.0..=1.0).contains(&delay_periods) {
            return Err(ControllerError::BadDelay(delay_periods));
        }
        let period_s = run.period_s();
        Ok(Self {
            period_s,
            delay_s: delay_periods * period_s,
        })
    }
}

/// Any of the controllers, statically dispatched (no allocation, no vtable on the RT path).
#[derive(Debug, Clone)]
pub enum AnyController {
    Cascaded(ObserverBackstepping<3>),
    Standard(ObserverBackstepping<4>),
    Pid(Pid),
}

impl Controller for AnyController {
    fn name(&self) -> &'static str {
        match self {
            AnyController::Cascaded(c) => c.name(),
            AnyController::Standard(c) => c.name(),
            AnyController::Pid(c) => c.name(),
        }
    }
    fn step(&mut self, position_m: f64, reference: &RefSample) -> f64 {
        match self {
            AnyController::Cascaded(c) => c.step(position_m, reference),
            AnyController::Standard(c) => c.step(position_m, reference),
            AnyController::Pid(c) => c.step(position_m, reference),
        }
    }
    fn step_missed(&mut self, reference: &RefSample) -> Option<f64> {
        match self {
            AnyController::Cascaded(c) => c.step_missed(reference),
            AnyController::Standard(c) => c.step_missed(reference),
            AnyController::Pid(c) => c.step_missed(reference),
        }
    }
    fn skip_cycle(&mut self) {
        match self {
            AnyController::Cascaded(c) => c.skip_cycle(),
            AnyController::Standard(c) => c.skip_cycle(),
            AnyController::Pid(c) => c.skip_cycle(),
        }
    }
    fn estimates(&self) -> Estimates {
        match self {
            AnyController::Cascaded(c) => c.estimates(),
            AnyController::Standard(c) => c.estimates(),
            AnyController::Pid(c) => c.estimates(),
        }
    }
    fn reset(&mut self) {
        match self {
            AnyController::Cascaded(c) => c.reset(),
            AnyController::Standard(c) => c.reset(),
            AnyController::Pid(c) => c.reset(),
        }
    }
}

/// Builds a controller with the paper's gains (Table 3) for a nominal plant, the actuator it
/// drives, a rate and a delay.
pub fn build(
    kind: ControllerKind,
    nominal: &ValveParams,
    actuator: &Actuator,
    run: &RunTiming,
    delay_periods: f64,
) -> Result<AnyController, ControllerError> {
    build_with_gains(
        kind,
        nominal,
        &ControllerGains::default(),
        actuator,
        run,
        delay_periods,
    )
}

/// Builds a controller with explicit gains.
pub fn build_with_gains(
    kind: ControllerKind,
    nominal: &ValveParams,
    gains: &ControllerGains,
    actuator: &Actuator,
    run: &RunTiming,
    delay_periods: f64,
) -> Result<AnyController, ControllerError> {
    let timing = LoopTiming::new(run, delay_periods)?;
    let actuator = *actuator;
    let model = NominalModel::new(nominal);
    Ok(match kind {
        ControllerKind::C1 => AnyController::Cascaded(ObserverBackstepping::new(
            "C1",
            model,
            gains.backstepping,
            &observers::cascaded(&model, &gains.cascaded),
            actuator,
            timing,
        )),
        ControllerKind::C2 => AnyController::Standard(ObserverBackstepping::new(
            "C2",
            model,
            gains.backstepping,
            &observers::standard(&model, &gains.standard),
            actuator,
            timing,
        )),
        ControllerKind::C1Pred => AnyController::Cascaded(
            ObserverBackstepping::new(
                "C1-pred",
                model,
                gains.backstepping,
                &observers::cascaded(&model, &gains.cascaded),
                actuator,
                timing,
            )
            .with_predictor(timing.delay_s + 0.5 * timing.period_s),
        ),
        ControllerKind::C1Qs => AnyController::Cascaded(
            ObserverBackstepping::new(
                "C1-qs",
                model,
                gains.backstepping,
                &observers::cascaded(&model, &gains.cascaded),
                actuator,
                timing,
            )
            .with_predictor(timing.delay_s + 0.5 * timing.period_s)
            .with_quasi_static_law(gains.quasi_static_dist_bandwidth_rad_s, timing.period_s),
        ),
        ControllerKind::C3 => AnyController::Pid(Pid::new(gains.pid, timing.period_s, actuator)),
    })
}
