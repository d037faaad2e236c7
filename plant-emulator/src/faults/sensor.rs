//! The spools' sensor faults (a stuck LVDT, extra noise): each entry names its spool, and a
//! plan may hold several of each ([`FaultEntries`](super::entries::FaultEntries)).

use serde::{Deserialize, Serialize};

use super::entries::PlanEntry;
use super::plan::{nonempty, FaultPlan, FaultPlanError, Window};

/// The LVDT of spool `axis` reports the position of `from_cycle` from then on.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StuckLvdtFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    /// The spool whose sensor freezes: its slot in the frames (0, the default: the one spool
    /// of a 1-spool valve, the HP core of the paper's; 1: the LP core). Each spool has its own
    /// LVDT, so a sensor fault is one spool's; the other reads on.
    pub axis: usize,
}

/// Extra white Gaussian noise on the position of spool `axis`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseFault {
    pub from_cycle: u64,
    pub cycles: Option<u64>,
    /// The spool whose sensor is noisy (as [`StuckLvdtFault::axis`]; default 0).
    pub axis: usize,
    /// Standard deviation, m, >= 0.
    pub std_m: f64,
}

impl PlanEntry for StuckLvdtFault {
    const FIELD: &'static str = "faults.stuck_lvdt";
}

impl PlanEntry for NoiseFault {
    const FIELD: &'static str = "faults.noise";
}

/// Two entries that must not share a cycle do (boxed: most errors are small).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "`{field}` ({window}) overlaps `{other}` ({other_window}) on spool {axis}: one LVDT is \
     stuck in one window at a time (merge them, or make the windows disjoint)"
)]
pub struct WindowOverlap {
    /// The later entry, e.g. `faults.stuck_lvdt[1]`.
    pub field: String,
    pub window: Window,
    /// The earlier entry it overlaps.
    pub other: String,
    pub other_window: Window,
    pub axis: usize,
}

impl FaultPlan {
    /// Each entry's window and values; one spool's stuck windows disjoint: a sensor frozen
    /// twice at once has no single value to report.
    pub(super) fn validate_sensors(&self) -> Result<(), FaultPlanError> {
        let list = &self.stuck_lvdt;
        for (i, s) in list.iter().enumerate() {
            nonempty(&list.field(i, "cycles"), s.cycles)?;
            let earlier = list[..i]
                .iter()
                .enumerate()
                .find(|(_, e)| e.axis == s.axis && e.window().overlaps(s.window()));
            if let Some((j, e)) = earlier {
                return Err(FaultPlanError::Overlap(Box::new(WindowOverlap {
                    field: list.field(i, ""),
                    window: s.window(),
                    other: list.field(j, ""),
                    other_window: e.window(),
                    axis: s.axis,
                })));
            }
        }
        for (i, n) in self.noise.iter().enumerate() {
            nonempty(&self.noise.field(i, "cycles"), n.cycles)?;
            if !(n.std_m.is_finite() && n.std_m >= 0.0 && n.std_m <= 0.025) {
                return Err(FaultPlanError::Invalid {
                    field: self.noise.field(i, "std_m"),
                    value: n.std_m,
                    need: "finite, >= 0 and <= 0.025 (the position range)",
                });
            }
        }
        Ok(())
    }

    /// The valve-side faults' spools exist on a valve of `axes` spools.
    pub fn validate_axes(&self, axes: usize) -> Result<(), FaultPlanError> {
        let stuck = self.stuck_lvdt.iter().enumerate().map(|(i, f)| (i, f.axis));
        let stuck = stuck.map(|(i, a)| (self.stuck_lvdt.field(i, "axis"), a));
        let noise = self.noise.iter().enumerate().map(|(i, f)| (i, f.axis));
        let noise = noise.map(|(i, a)| (self.noise.field(i, "axis"), a));
        match stuck.chain(noise).find(|&(_, a)| a >= axes) {
            Some((field, a)) => Err(FaultPlanError::Invalid {
                field,
                value: a as f64,
                need: "a spool of this valve: 0..axes (`axes`, `--axes`)",
            }),
            None => Ok(()),
        }
    }
}
