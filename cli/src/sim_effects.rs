//! `spoolbench sim`'s options for what the model leaves out (the true plant's
//! `valve_model::Unmodelled` effects, LVDT noise, parameter mismatch) and `--robustness`, the
//! study of every controller under each of them (the table of docs/reproduction.md).

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;
use controllers::ControllerKind;
use reference::Case;
use sim::SimConfig;
use valve_model::{CoulombFriction, DeadBand, LvdtFilter, PilotStage, SensorNoise, Unmodelled};

use crate::sim::{parse_all, run_grid, Job, JobResult};
use crate::testplan::{apply_mismatch, parse_mismatch};

/// The unmodelled-effect flags of `spoolbench sim` (each off unless given).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct EffectArgs {
    /// Pilot stage with its own dynamics: a second-order lag of this natural frequency, Hz
    /// (valves' pilots: 50-300 Hz).
    #[arg(long)]
    pub pilot_stage_hz: Option<f64>,
    /// Damping ratio of the pilot stage.
    #[arg(long, default_value_t = 0.7, requires = "pilot_stage_hz")]
    pub pilot_stage_damping: f64,
    /// LVDT demodulation filter: a low-pass of this cutoff on the position reading, Hz.
    #[arg(long)]
    pub lvdt_filter_hz: Option<f64>,
    /// Order of the LVDT filter: 1 (first-order lag) or 2 (Butterworth).
    #[arg(long, default_value_t = 2, requires = "lvdt_filter_hz")]
    pub lvdt_filter_order: u8,
    /// LVDT noise after its filter, standard deviation, m (the config's `sensor_noise.std_m`).
    #[arg(long)]
    pub lvdt_noise: Option<f64>,
    /// Dead band on the pilot command, half-width, V.
    #[arg(long)]
    pub dead_band: Option<f64>,
    /// Coulomb friction on the main spool, N.
    #[arg(long)]
    pub friction: Option<f64>,
    /// Parameter mismatch: the true plant's ValveParams fields scaled, `field=factor,...`
    /// (e.g. flow_gain=0.7); the controllers keep the nominal (the config's `nominal_params`).
    #[arg(long)]
    pub mismatch: Option<String>,
    /// The robustness study: every controller (or --controller) at --rate [1000,2000] with
    /// --delay [1] on --case [3], under each unmodelled effect and +-30 % mismatch
    /// (`CONDITIONS`), as a Markdown table; the flags above are then refused.
    #[arg(long)]
    pub robustness: bool,
}

impl EffectArgs {
    fn any_effect(&self) -> bool {
        self.pilot_stage_hz.is_some()
            || self.lvdt_filter_hz.is_some()
            || self.lvdt_noise.is_some()
            || self.dead_band.is_some()
            || self.friction.is_some()
            || self.mismatch.is_some()
    }

    /// `base` with the flags' effects in its true plant; errors name the flag.
    pub fn apply(&self, mut base: SimConfig) -> anyhow::Result<SimConfig> {
        let um = &mut base.unmodelled;
        if let Some(hz) = self.pilot_stage_hz {
            um.pilot_stage = Some(PilotStage {
                natural_freq_hz: hz,
                damping_ratio: self.pilot_stage_damping,
            });
        }
        if let Some(hz) = self.lvdt_filter_hz {
            um.lvdt_filter = Some(LvdtFilter {
                cutoff_hz: hz,
                order: self.lvdt_filter_order,
            });
        }
        if let Some(b) = self.dead_band {
            um.dead_band = Some(DeadBand { half_width_v: b });
        }
        if let Some(f) = self.friction {
            um.friction = Some(CoulombFriction { force_n: f });
        }
        if let Some(std_m) = self.lvdt_noise {
            base.sensor_noise.std_m = std_m;
        }
        if let Some(text) = &self.mismatch {
            let factors = parse_mismatch(text).map_err(|e| anyhow::anyhow!("--{e}"))?;
            base.true_params =
                apply_mismatch(base.true_params, &factors).map_err(|e| anyhow::anyhow!("--{e}"))?;
        }
        base.unmodelled
            .validate(&base.true_params)
            .context("--pilot-stage-hz/--lvdt-filter-hz/--dead-band/--friction")?;
        let std_m = base.sensor_noise.std_m;
        if !(std_m.is_finite() && std_m >= 0.0) {
            anyhow::bail!("--lvdt-noise {std_m}: must be finite and >= 0 (m)");
        }
        Ok(base)
    }
}

/// What a run's true plant has beyond the paper's, for the sim's stderr ("" for nothing).
pub fn describe(cfg: &SimConfig) -> String {
    let mut on = cfg.unmodelled.describe();
    if cfg.sensor_noise.std_m > 0.0 {
        on.push(format!("LVDT noise {} m rms", cfg.sensor_noise.std_m));
    }
    if cfg.true_params != cfg.nominal_params {
        on.push("true plant != the controllers' nominal parameters".to_owned());
    }
    on.join(", ")
}

/// One row of the robustness study: what the true plant has.
#[derive(Debug, Clone, Copy)]
pub struct Condition {
    pub name: &'static str,
    pub unmodelled: Unmodelled,
    pub lvdt_noise_m: f64,
    /// (ValveParams field, factor of the true plant over the nominal).
    pub mismatch: Option<(&'static str, f64)>,
}

const OFF: Condition = Condition {
    name: "none (Eq. 1-3)",
    unmodelled: Unmodelled::OFF,
    lvdt_noise_m: 0.0,
    mismatch: None,
};

/// The study's conditions, one effect each, at sizes a real valve has (sources: the doc
/// comments of `valve_model::unmodelled`): a pilot at the two ends of 50-300 Hz; the LVDT
/// through a 500 Hz Butterworth demodulator with 1 um rms noise (0.017 % of the 6 mm stroke);
/// a 2 % dead band; 10 N of friction (0.5 % of A P_s); and +-30 % on the two parameters a
/// data sheet knows least: the flow gain k_t (what the laws' input gain, and C1-qs's
/// inversion, rest on) and the bulk modulus beta_e (entrained air; it also moves the
/// hydraulic mode).
pub const CONDITIONS: [Condition; 10] = [
    OFF,
    Condition {
        name: "pilot stage 50 Hz, zeta 0.7",
        unmodelled: Unmodelled {
            pilot_stage: Some(PilotStage {
                natural_freq_hz: 50.0,
                damping_ratio: 0.7,
            }),
            ..Unmodelled::OFF
        },
        ..OFF
    },
    Condition {
        name: "pilot stage 200 Hz, zeta 0.7",
        unmodelled: Unmodelled {
            pilot_stage: Some(PilotStage {
                natural_freq_hz: 200.0,
                damping_ratio: 0.7,
            }),
            ..Unmodelled::OFF
        },
        ..OFF
    },
    Condition {
        name: "LVDT 500 Hz filter + 1 um noise",
        unmodelled: Unmodelled {
            lvdt_filter: Some(LvdtFilter {
                cutoff_hz: 500.0,
                order: 2,
            }),
            ..Unmodelled::OFF
        },
        lvdt_noise_m: 1e-6,
        ..OFF
    },
    Condition {
        name: "dead band +-0.2 V",
        unmodelled: Unmodelled {
            dead_band: Some(DeadBand { half_width_v: 0.2 }),
            ..Unmodelled::OFF
        },
        ..OFF
    },
    Condition {
        name: "Coulomb friction 10 N",
        unmodelled: Unmodelled {
            friction: Some(CoulombFriction { force_n: 10.0 }),
            ..Unmodelled::OFF
        },
        ..OFF
    },
    Condition {
        name: "k_t -30 %",
        mismatch: Some(("flow_gain", 0.7)),
        ..OFF
    },
    Condition {
        name: "k_t +30 %",
        mismatch: Some(("flow_gain", 1.3)),
        ..OFF
    },
    Condition {
        name: "beta_e -30 %",
        mismatch: Some(("bulk_modulus_pa", 0.7)),
        ..OFF
    },
    Condition {
        name: "beta_e +30 %",
        mismatch: Some(("bulk_modulus_pa", 1.3)),
        ..OFF
    },
];

impl Condition {
    /// `base` with this condition's true plant.
    pub fn apply(&self, base: &SimConfig) -> anyhow::Result<SimConfig> {
        let mut cfg = base.clone();
        cfg.unmodelled = self.unmodelled;
        cfg.sensor_noise = SensorNoise {
            std_m: self.lvdt_noise_m,
            ..base.sensor_noise
        };
        if let Some((field, factor)) = self.mismatch {
            let factors = [(field.to_owned(), factor)].into_iter().collect();
            cfg.true_params = apply_mismatch(base.nominal_params, &factors)
                .map_err(|e| anyhow::anyhow!("{}: {e}", self.name))?;
        } else {
            cfg.true_params = base.nominal_params;
        }
        Ok(cfg)
    }
}

/// The study's grid: rate x condition x controller on one case with one delay.
pub fn robustness_jobs(
    base: &SimConfig,
    case: Case,
    controllers: &[ControllerKind],
    rates: &[f64],
    delay_periods: f64,
    duration_s: Option<f64>,
) -> anyhow::Result<Vec<Job>> {
    let mut jobs = Vec::new();
    for &rate_hz in rates {
        for cond in &CONDITIONS {
            for &controller in controllers {
                let cfg = cond.apply(&SimConfig {
                    case,
                    controller,
                    rate_hz,
                    delay_periods,
                    duration_s: duration_s.or(base.duration_s),
                    ..base.clone()
                })?;
                cfg.validate()
                    .with_context(|| format!("{} {controller} at {rate_hz} Hz", cond.name))?;
                jobs.push(Job { cfg, loss: None });
            }
        }
    }
    Ok(jobs)
}

/// Runs `spoolbench sim --robustness` and prints its Markdown table.
pub fn run_robustness(args: &crate::sim::Args, base: &SimConfig) -> anyhow::Result<ExitCode> {
    if args.effects.any_effect() || !args.loss.is_empty() || !args.burst.is_empty() {
        anyhow::bail!(
            "--robustness sets the true plant of each row itself: give no effect, --mismatch or \
             loss flag with it"
        );
    }
    let cases = if args.case.is_empty() {
        vec![Case::Three]
    } else {
        parse_all(&args.case, "--case", &Case::ALL)?
    };
    let [case] = cases[..] else {
        anyhow::bail!("--robustness runs one --case (the table has one column per controller)");
    };
    let controllers = if args.controller.is_empty() {
        ControllerKind::ALL.to_vec()
    } else {
        parse_all(&args.controller, "--controller", &ControllerKind::ALL)?
    };
    let rates = if args.rate.is_empty() {
        vec![1000.0, 2000.0]
    } else {
        args.rate.clone()
    };
    let delay = match args.delay[..] {
        [] => 1.0,
        [d] => d,
        _ => anyhow::bail!("--robustness runs one --delay"),
    };
    let jobs = robustness_jobs(base, case, &controllers, &rates, delay, args.duration)?;
    let threads = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get)
    });
    let results = run_grid(&jobs, threads, false)?;
    let stdout = std::io::stdout();
    print_robustness(&mut stdout.lock(), &results, &controllers, case, delay)?;
    Ok(ExitCode::SUCCESS)
}

/// Rows (rate, condition) x one column per controller, cells the max tracking error % or
/// **UNSTABLE**, and a last column naming the stable controller with the smallest error.
pub fn print_robustness(
    out: &mut impl Write,
    results: &[JobResult],
    controllers: &[ControllerKind],
    case: Case,
    delay_periods: f64,
) -> std::io::Result<()> {
    write!(out, "| rate (Hz) | true plant |")?;
    for c in controllers {
        write!(out, " {c} |")?;
    }
    writeln!(out, " smallest |")?;
    write!(out, "|---:|---|")?;
    for _ in controllers {
        write!(out, "---:|")?;
    }
    writeln!(out, "---|")?;
    // `robustness_jobs` order: rate x condition x controller
    for (i, row) in results.chunks(controllers.len()).enumerate() {
        let name = CONDITIONS[i % CONDITIONS.len()].name;
        write!(out, "| {} | {name} |", row[0].job.cfg.rate_hz)?;
        for r in row {
            let s = &r.summary;
            if s.stable {
                write!(out, " {:.2} |", s.max_err_pct)?;
            } else {
                write!(out, " **UNSTABLE** |")?;
            }
        }
        let best = row
            .iter()
            .filter(|r| r.summary.stable && r.summary.max_err_pct.is_finite())
            .min_by(|a, b| a.summary.max_err_pct.total_cmp(&b.summary.max_err_pct));
        writeln!(
            out,
            " {} |",
            best.map_or("-", |r| r.summary.controller.as_str())
        )?;
    }
    writeln!(
        out,
        "\nCase {case}, delay {delay_periods} period(s); cells: max tracking error %, \
         **UNSTABLE**: diverged or max|e| >= max|x1d|; the controllers are designed for Table 2 \
         (nominal), the true plant has the row's effect."
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use valve_model::ValveParams;

    #[test]
    fn every_condition_builds_a_valid_plant_and_only_the_first_is_the_paper() {
        let base = SimConfig::paper(Case::Three);
        for (i, cond) in CONDITIONS.iter().enumerate() {
            let cfg = cond.apply(&base).unwrap();
            cfg.validate().unwrap();
            let paper = cfg.unmodelled.is_off()
                && cfg.sensor_noise.std_m == 0.0
                && cfg.true_params == ValveParams::TABLE_2;
            assert_eq!(paper, i == 0, "{}", cond.name);
            assert_eq!(describe(&cfg).is_empty(), i == 0, "{}", cond.name);
        }
    }

    #[test]
    fn flags_set_the_true_plant_and_bad_values_are_named() {
        let args = EffectArgs {
            pilot_stage_hz: Some(100.0),
            pilot_stage_damping: 0.7,
            friction: Some(5.0),
            mismatch: Some("flow_gain=1.3".into()),
            ..EffectArgs::default()
        };
        let cfg = args.apply(SimConfig::default()).unwrap();
        assert_eq!(cfg.unmodelled.pilot_stage.unwrap().natural_freq_hz, 100.0);
        assert_eq!(cfg.unmodelled.friction.unwrap().force_n, 5.0);
        assert_eq!(
            cfg.true_params.flow_gain,
            1.3 * ValveParams::TABLE_2.flow_gain
        );
        assert_eq!(cfg.nominal_params, ValveParams::TABLE_2);
        let bad = EffectArgs {
            dead_band: Some(-0.1),
            ..EffectArgs::default()
        };
        let err = format!("{:#}", bad.apply(SimConfig::default()).unwrap_err());
        assert!(err.contains("dead_band.half_width_v"), "{err}");
        let bad = EffectArgs {
            mismatch: Some("flow_gian=1.3".into()),
            ..EffectArgs::default()
        };
        let err = format!("{:#}", bad.apply(SimConfig::default()).unwrap_err());
        assert!(err.contains("flow_gian"), "{err}");
        assert!(EffectArgs::default()
            .apply(SimConfig::default())
            .unwrap()
            .unmodelled
            .is_off());
    }
}
