//! The offline closed loop of a valve with several axes (the dual-spool valve's `hp` and `lp`
//! spools): one [`Simulation`] per axis, all stepped in the same cycle k, as the core steps one
//! controller per axis under one SYNC. The axes are independent, as the paper's model of each
//! spool implies: a coupling through the load or a shared supply is not modelled offline.

use crate::{SimConfig, SimError, SimOutcome, Simulation};

/// One axis of an offline run: its name and its own configuration (controller, reference,
/// true and nominal valve, noise).
#[derive(Debug, Clone, PartialEq)]
pub struct AxisSim {
    pub name: String,
    pub cfg: SimConfig,
}

/// Why a multi-axis run could not be set up: axis `axis`'s own error, or a timing it does not
/// share with axis 0 (one cycle for all).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AxesError {
    #[error("no axis to run")]
    None,
    #[error("axes[{axis}] ({name}): {source}")]
    Axis {
        axis: usize,
        name: String,
        #[source]
        source: SimError,
    },
    #[error("axes[{axis}] ({name}).{field}: {value} differs from axis 0's {first} (all axes run in one cycle)")]
    Timing {
        axis: usize,
        name: String,
        field: &'static str,
        value: f64,
        first: f64,
    },
}

/// Runs every axis to the end in lockstep (cycle k of every axis before cycle k + 1 of any; an
/// axis that diverges stops, the others go on); outcomes in axis order. `trace_every` as in
/// [`Simulation::new`].
pub fn run_axes(axes: &[AxisSim], trace_every: u64) -> Result<Vec<SimOutcome>, AxesError> {
    let first = axes.first().ok_or(AxesError::None)?;
    let mut sims = Vec::with_capacity(axes.len());
    for (i, a) in axes.iter().enumerate() {
        let axis_err = |source| AxesError::Axis {
            axis: i,
            name: a.name.clone(),
            source,
        };
        for (field, value, first) in [
            ("rate_hz", a.cfg.rate_hz, first.cfg.rate_hz),
            (
                "delay_periods",
                a.cfg.delay_periods,
                first.cfg.delay_periods,
            ),
            ("duration_s", a.cfg.duration_s(), first.cfg.duration_s()),
        ] {
            if value.to_bits() != first.to_bits() {
                return Err(AxesError::Timing {
                    axis: i,
                    name: a.name.clone(),
                    field,
                    value,
                    first,
                });
            }
        }
        let controller = a.cfg.build_controller().map_err(axis_err)?;
        sims.push(Simulation::new(&a.cfg, controller, trace_every).map_err(axis_err)?);
    }
    while sims.iter().any(|s| !s.is_done()) {
        for s in &mut sims {
            s.run_cycles(1);
        }
    }
    Ok(sims.into_iter().map(Simulation::finish).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use controllers::ControllerKind;
    use reference::Case;

    fn axis(name: &str, case: Case, controller: ControllerKind) -> AxisSim {
        AxisSim {
            name: name.into(),
            cfg: SimConfig {
                case,
                controller,
                rate_hz: 1000.0,
                delay_periods: 1.0,
                duration_s: Some(2.0),
                ..SimConfig::default()
            },
        }
    }

    #[test]
    fn two_independent_axes_give_each_one_axis_run_bit_for_bit() {
        let hp = axis("hp", Case::Three, ControllerKind::C1Pred);
        let lp = axis("lp", Case::One, ControllerKind::C1);
        let both = run_axes(&[hp.clone(), lp.clone()], 100).unwrap();
        for (out, a) in both.iter().zip([&hp, &lp]) {
            let alone = crate::run(&a.cfg, 100).unwrap();
            assert_eq!(out.controller, alone.controller);
            assert_eq!(out.cycles_run, alone.cycles_run);
            assert_eq!(out.trace, alone.trace);
            assert_eq!(
                out.metrics.max_err_pct.to_bits(),
                alone.metrics.max_err_pct.to_bits()
            );
        }
        // the two axes really are different runs
        assert_ne!(both[0].trace, both[1].trace);
    }

    #[test]
    fn axes_share_one_timing_and_say_which_differs() {
        let hp = axis("hp", Case::Three, ControllerKind::C1Pred);
        let mut lp = axis("lp", Case::One, ControllerKind::C1);
        lp.cfg.rate_hz = 2000.0;
        let e = run_axes(&[hp.clone(), lp.clone()], 0).unwrap_err();
        assert!(e.to_string().contains("axes[1] (lp).rate_hz"), "{e}");
        lp.cfg.rate_hz = 1000.0;
        lp.cfg.delay_periods = 7.0;
        let e = run_axes(&[hp, lp], 0).unwrap_err().to_string();
        assert!(e.contains("delay_periods"), "{e}");
        assert_eq!(run_axes(&[], 0).unwrap_err(), AxesError::None);
    }
}
