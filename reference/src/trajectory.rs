//! [`Trajectory`]: the one reference type the simulation and the core sample, either one of the
//! paper's cases or a characterisation stimulus.

use crate::cases::{BadCornerWidth, Case, Reference};
use crate::sample::RefSample;
use crate::stimulus::{Limits, Stimulus, StimulusError, StimulusSpec};

/// What a run's controller is given as its reference.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    Case(Reference),
    /// Boxed: a stimulus holds its pieces (hundreds of bytes), a case two numbers.
    Stimulus(Box<Stimulus>),
}

/// Why a trajectory could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error(transparent)]
    Case(#[from] BadCornerWidth),
    #[error(transparent)]
    Stimulus(#[from] StimulusError),
}

impl Trajectory {
    /// The stimulus when there is one, else the case with its corners rounded over
    /// `corner_width_s`.
    pub fn new(
        case: Case,
        corner_width_s: f64,
        stimulus: Option<&StimulusSpec>,
        limits: &Limits,
    ) -> Result<Self, TrajectoryError> {
        Ok(match stimulus {
            Some(spec) => Trajectory::Stimulus(Box::new(spec.build(limits)?)),
            None => Trajectory::Case(Reference::with_corner_width(case, corner_width_s)?),
        })
    }

    /// The reference and its first three derivatives at t. Allocates nothing.
    #[inline]
    pub fn sample(&self, t_s: f64) -> RefSample {
        match self {
            Trajectory::Case(r) => r.sample(t_s),
            Trajectory::Stimulus(s) => s.sample(t_s),
        }
    }

    /// How long a run of it lasts by default, s.
    pub fn default_duration_s(&self) -> f64 {
        match self {
            Trajectory::Case(r) => r.case().default_duration_s(),
            Trajectory::Stimulus(s) => s.duration_s(),
        }
    }

    pub fn stimulus(&self) -> Option<&Stimulus> {
        match self {
            Trajectory::Stimulus(s) => Some(s),
            Trajectory::Case(_) => None,
        }
    }
}
