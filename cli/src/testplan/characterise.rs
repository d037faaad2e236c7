//! The characterisation steps of a test plan (`kind = "step_response"`, ...): the same runs and
//! analysis as `spoolbench characterise`, offline or on the bench, the figures of every
//! amplitude handed to the criteria.

use std::path::PathBuf;
use std::str::FromStr;

use controllers::ControllerKind;
use sim::characterise::{offline_loop, plan_jobs, Test, TestResult, TestSpec, FIGURES};
use sim::SimConfig;
use valve_model::ValveParams;

use super::{apply_mismatch, AmplitudeFigures, Plan, Step, StepRun, METRICS};
use crate::characterise::bench::BenchTarget;

/// The test a characterisation step asks for.
fn spec_of(step: &Step, test: Test) -> TestSpec {
    let mut spec = TestSpec::new(test);
    if !step.amplitudes_pct.is_empty() {
        spec.amplitudes_pct = step.amplitudes_pct.clone();
    }
    spec.offset_pct = step.offset_pct;
    if !step.frequencies_hz.is_empty() {
        spec.frequencies_hz = Some(step.frequencies_hz.clone());
    }
    spec
}

/// The offline loop of a step: its controller, rate and delay, the true plant with the step's
/// mismatch, no disturbance.
fn loop_of(step: &Step) -> Result<SimConfig, String> {
    let controller = ControllerKind::from_str(&step.controller).map_err(|e| e.to_string())?;
    let cfg = SimConfig {
        true_params: apply_mismatch(ValveParams::TABLE_2, &step.mismatch)?,
        ..offline_loop(controller, step.rate_hz, step.delay_periods)
    };
    cfg.validate().map_err(|e| e.to_string())?;
    Ok(cfg)
}

fn jobs_of(step: &Step, test: Test) -> Result<Vec<sim::characterise::Job>, String> {
    plan_jobs(&[loop_of(step)?], &[spec_of(step, test)]).map_err(|e| e.to_string())
}

/// The figures of every run, for the criteria, and a line about the runs.
fn step_run(results: &[TestResult], bench: &str) -> StepRun {
    let mut metrics: super::StepMetrics = METRICS.iter().map(|(name, _)| (*name, None)).collect();
    let missing: u64 = results
        .iter()
        .map(|r| r.cycles_planned.saturating_sub(r.cycles_run))
        .sum();
    metrics.insert("cycles_missing", Some(missing as f64));
    let figures = results
        .iter()
        .map(|r| AmplitudeFigures {
            amplitude_pct: r.amplitude_pct,
            values: FIGURES
                .iter()
                .filter_map(|(key, _)| r.figures.figure(key).map(|v| (*key, v)))
                .collect(),
        })
        .collect();
    let amplitudes: Vec<String> = results
        .iter()
        .map(|r| {
            r.amplitude_pct
                .map_or("reversals".to_owned(), |a| format!("{a} %"))
        })
        .collect();
    let cycles: u64 = results.iter().map(|r| r.cycles_run).sum();
    let early: Vec<&str> = results
        .iter()
        .filter_map(|r| r.stopped_early.as_deref())
        .collect();
    let mcaps: Vec<String> = results
        .iter()
        .filter_map(|r| r.mcap.as_ref().map(|p| p.display().to_string()))
        .collect();
    let mut detail = format!(
        "{bench}: {} run(s) at {}, {cycles} cycles",
        results.len(),
        amplitudes.join(", ")
    );
    if !early.is_empty() {
        detail.push_str(&format!("; ended early: {}", early.join("; ")));
    }
    if !mcaps.is_empty() {
        detail.push_str(&format!("; logs: {}", mcaps.join(", ")));
    }
    StepRun {
        metrics,
        axis_metrics: Default::default(),
        figures,
        mcap: results.iter().rev().find_map(|r| r.mcap.clone()),
        detail,
    }
}

/// Runs a characterisation step offline.
pub fn run_offline(step: &Step, test: Test) -> Result<StepRun, String> {
    let jobs = jobs_of(step, test)?;
    let results = crate::characterise::run_offline(&jobs, sim::parallel::default_threads())
        .map_err(|e| format!("{e:#}"))?;
    Ok(step_run(&results, "offline"))
}

/// Runs a characterisation step on the bench (`bench_config`, or a private loopback bench
/// under `log_dir`), with the step's faults and mismatch given to the emulator it starts.
pub fn run_bench(
    plan: &Plan,
    step: &Step,
    test: Test,
    bench_config: Option<PathBuf>,
    log_dir: PathBuf,
    run_prefix: &str,
) -> Result<StepRun, String> {
    let faults = match &step.faults {
        None => None,
        Some(f) => Some(
            f.load(&plan.base_dir)
                .map_err(|e| format!("step {:?}: {e}", step.name))?,
        ),
    };
    // the bench's controllers are designed for Table 2; the mismatch goes to the emulator
    apply_mismatch(ValveParams::TABLE_2, &step.mismatch)
        .map_err(|e| format!("step {:?}: {e}", step.name))?;
    let jobs = jobs_of(step, test)?;
    let target = BenchTarget {
        config: bench_config,
        faults,
        mismatch: step.mismatch.clone(),
        ..BenchTarget::private(log_dir, run_prefix)
    };
    let results =
        crate::characterise::bench::run_jobs(&jobs, &target).map_err(|e| format!("{e:#}"))?;
    Ok(step_run(&results, "bench"))
}
