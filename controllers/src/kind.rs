//! [`ControllerKind`]: which of the paper's controllers (or our variants) to build, by the name
//! tables, logs and command lines print; and why a controller configuration cannot be built.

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
    /// Not in the paper: C1 with a delay-compensating predictor (see [`crate::Predictor`]), for the
    /// 1-2 kHz loops with a full period of actuation delay that a real CAN bus imposes.
    C1Pred,
    /// Not in the paper: the cascaded LESO with the predictor and the quasi-static law
    /// (`law::quasi_static`), for loops sampled below the valve's hydraulic mode.
    C1Qs,
}

impl ControllerKind {
    pub const PAPER: [ControllerKind; 3] =
        [ControllerKind::C1, ControllerKind::C2, ControllerKind::C3];
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::C1,
        ControllerKind::C2,
        ControllerKind::C3,
        ControllerKind::C1Pred,
        ControllerKind::C1Qs,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::C1 => "C1",
            ControllerKind::C2 => "C2",
            ControllerKind::C3 => "C3",
            ControllerKind::C1Pred => "C1-pred",
            ControllerKind::C1Qs => "C1-qs",
        }
    }

    /// Every name, comma-separated: what error messages list as accepted.
    pub fn names() -> String {
        Self::ALL.map(Self::name).join(", ")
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
    #[error("unknown controller {0:?} (expected one of {names})", names = ControllerKind::names())]
    UnknownKind(String),
    #[error("actuation delay {0} periods is outside [0, 1]")]
    BadDelay(f64),
}
