//! The paper's three controllers behind the `Controller` trait: C1 (backstepping on the cascaded
//! LESO of Eq. 10), C2 (the same law on a standard LESO) and C3 (PID), built for a given loop rate
//! and actuation delay.

mod discretise;
pub mod gains;
mod law;
pub mod model;
pub mod observers;
mod pid;

pub use discretise::{ContinuousObserver, DiscreteObserver};
pub use gains::ControllerGains;
pub use law::{backstepping, LawOutput};
pub use model::NominalModel;
pub use pid::Pid;

use crate::controller::{Controller, Estimates, RefSample};
use gains::BacksteppingGains;
use spoolbench_plant::ValveParams;
use std::fmt;
use std::str::FromStr;

/// Which controller to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ControllerKind {
    /// Backstepping on the cascaded LESO (the paper's proposal).
    C1,
    /// Backstepping on the standard LESO.
    C2,
    /// High-gain PID.
    C3,
}

impl ControllerKind {
    pub const PAPER: [ControllerKind; 3] =
        [ControllerKind::C1, ControllerKind::C2, ControllerKind::C3];
    pub const ALL: [ControllerKind; 3] = Self::PAPER;

    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::C1 => "C1",
            ControllerKind::C2 => "C2",
            ControllerKind::C3 => "C3",
        }
    }

    /// Whether the controller has a disturbance observer (and so a disturbance-estimation error).
    pub fn has_observer(self) -> bool {
        !matches!(self, ControllerKind::C3)
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ControllerKind {
    type Err = ControllerError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| ControllerError::UnknownKind(s.to_string()))
    }
}

/// A controller configuration that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error("unknown controller {0:?} (expected one of C1, C2, C3)")]
    UnknownKind(String),
    #[error("control rate {0} Hz is not a positive finite number")]
    BadRate(f64),
    #[error("actuation delay {0} periods is outside [0, 1]")]
    BadDelay(f64),
}

/// Loop timing a controller is discretised for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopTiming {
    pub period_s: f64,
    /// Actuation delay: the command computed at t_k acts from t_k + delay_s.
    pub delay_s: f64,
}

impl LoopTiming {
    pub fn new(rate_hz: f64, delay_periods: f64) -> Result<Self, ControllerError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(ControllerError::BadRate(rate_hz));
        }
        if !(0.0..=1.0).contains(&delay_periods) {
            return Err(ControllerError::BadDelay(delay_periods));
        }
        let period_s = 1.0 / rate_hz;
        Ok(Self {
            period_s,
            delay_s: delay_periods * period_s,
        })
    }
}

/// Backstepping law on a discretised observer: C1 with N = 3, C2 with N = 4.
#[derive(Debug, Clone)]
pub struct ObserverBackstepping<const N: usize> {
    name: &'static str,
    model: NominalModel,
    gains: BacksteppingGains,
    observer: DiscreteObserver<N>,
    estimates: Estimates,
}

impl<const N: usize> ObserverBackstepping<N> {
    pub fn new(
        name: &'static str,
        model: NominalModel,
        gains: BacksteppingGains,
        observer: &ContinuousObserver,
        timing: LoopTiming,
    ) -> Self {
        Self {
            name,
            model,
            gains,
            observer: DiscreteObserver::new(observer, timing.period_s, timing.delay_s),
            estimates: Estimates::NONE,
        }
    }

    pub fn observer(&self) -> &DiscreteObserver<N> {
        &self.observer
    }
}

impl<const N: usize> Controller for ObserverBackstepping<N> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn step(&mut self, position_m: f64, reference: &RefSample) -> f64 {
        let x = self.observer.update(position_m);
        let x_hat = [x[0], x[1], x[2]];
        let law = backstepping(&self.model, &self.gains, position_m, x_hat, reference);
        let limit_v = self.model.params.pilot_limit_v;
        let pilot_v = spoolbench_can::scale::quantise_pilot(law.pilot_v.clamp(-limit_v, limit_v));
        // The observer must see the command that really acts, saturated and quantised.
        self.observer.commit_input(law.h * pilot_v);
        self.estimates = Estimates {
            vel_m_s: x_hat[0],
            acc_m_s2: x_hat[1],
            dist_m_s3: x_hat[2],
        };
        pilot_v
    }

    fn estimates(&self) -> Estimates {
        self.estimates
    }

    fn reset(&mut self) {
        self.observer.reset();
        self.estimates = Estimates::NONE;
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

/// Builds a controller with the paper's gains (Table 3) for a nominal plant, rate and delay.
pub fn build(
    kind: ControllerKind,
    nominal: &ValveParams,
    rate_hz: f64,
    delay_periods: f64,
) -> Result<AnyController, ControllerError> {
    build_with_gains(
        kind,
        nominal,
        &ControllerGains::default(),
        rate_hz,
        delay_periods,
    )
}

/// Builds a controller with explicit gains.
pub fn build_with_gains(
    kind: ControllerKind,
    nominal: &ValveParams,
    gains: &ControllerGains,
    rate_hz: f64,
    delay_periods: f64,
) -> Result<AnyController, ControllerError> {
    let timing = LoopTiming::new(rate_hz, delay_periods)?;
    let model = NominalModel::new(nominal);
    Ok(match kind {
        ControllerKind::C1 => AnyController::Cascaded(ObserverBackstepping::new(
            "C1",
            model,
            gains.backstepping,
            &observers::cascaded(&model, &gains.cascaded),
            timing,
        )),
        ControllerKind::C2 => AnyController::Standard(ObserverBackstepping::new(
            "C2",
            model,
            gains.backstepping,
            &observers::standard(&model, &gains.standard),
            timing,
        )),
        ControllerKind::C3 => {
            AnyController::Pid(Pid::new(gains.pid, timing.period_s, nominal.pilot_limit_v))
        }
    })
}
