//! The controller's reference input ([`RefSample`]: position with the analytic derivatives the
//! backstepping law needs): the paper's four test cases ([`Case`]) and the characterisation
//! stimuli ([`StimulusSpec`]), sampled alike through [`Trajectory`].

pub mod blend;
pub mod cases;
pub mod sample;
pub mod stimulus;
pub mod trajectory;

pub use cases::{
    BadCornerWidth, Case, Reference, UnknownCase, CORNER_DEVIATION_PER_WIDTH,
    DEFAULT_CORNER_WIDTH_S,
};
pub use sample::RefSample;
pub use stimulus::{Limits, Stimulus, StimulusError, StimulusSpec};
pub use trajectory::{Trajectory, TrajectoryError};
