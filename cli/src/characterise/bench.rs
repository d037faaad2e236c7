//! A characterisation on the HIL bench: each run's stimulus goes to the core in the run's
//! scenario, the bench (a private loopback one, or a `--bench` configuration, started as
//! `spoolbench run` starts one) runs it, and the figures come from the run log alone, through
//! the same analysis as offline.
//!
//! What the log gives the analysis: the cycles from 0 on while they are contiguous and the
//! command was enabled. A missing cycle or the safe state (the core's hold limit exceeded, a
//! latched fault) ends the samples there, and the run counts as ended early: its figures are of
//! what was measured, marked incomplete. A cycle whose feedback was late keeps the position
//! the controller reused (a held sample, as the controller saw it).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use analysis::Samples;
use anyhow::{bail, Context};
use daemon::orchestrate::{check_bus_load, loopback_bench, BenchProcesses};
use daemon::{BenchConfig, Scenario};
use mcap_log::{read_run, RunFile};
use plant_emulator::emulator::EmulatorConfig;
use plant_emulator::faults::FaultPlan;
use sim::characterise::{analyse, CharacteriseError, Job, TestResult, Trace};
use valve_model::Disturbance;

/// Where and how the bench runs.
#[derive(Debug, Clone)]
pub struct BenchTarget {
    /// A bench configuration; `None`: a private UDP-on-loopback bench with an emulator.
    pub config: Option<PathBuf>,
    /// Where a private bench writes its logs.
    pub log_dir: PathBuf,
    /// Run even if the planned bus load exceeds 50 % of a real bus.
    pub force: bool,
    /// Keep the emulator's disturbance (default: none, as offline).
    pub with_disturbance: bool,
    /// Prefix of the run names.
    pub run_prefix: String,
    /// A fault plan for the emulator the runs start (the emulator's `[faults]`).
    pub faults: Option<FaultPlan>,
    /// True plant = the emulator's parameters x factor, per `ValveParams` field.
    pub mismatch: BTreeMap<String, f64>,
}

impl BenchTarget {
    /// A private loopback bench logging into `log_dir`, the plant without disturbance, no
    /// faults, no mismatch.
    pub fn private(log_dir: PathBuf, run_prefix: &str) -> Self {
        Self {
            config: None,
            log_dir,
            force: false,
            with_disturbance: false,
            run_prefix: run_prefix.to_owned(),
            faults: None,
            mismatch: BTreeMap::new(),
        }
    }

    fn own_emulator(&self) -> bool {
        !self.with_disturbance || self.faults.is_some() || !self.mismatch.is_empty()
    }
}

/// The trace of a run log: the contiguous, enabled cycles from 0, at most `planned`.
pub fn trace_of(file: &RunFile, planned: u64) -> Result<Trace, CharacteriseError> {
    let mut taken = Vec::new();
    for (k, c) in file.cycles.iter().enumerate() {
        if c.cycle != k as u64 || !c.enabled || taken.len() as u64 == planned {
            break;
        }
        taken.push(c);
    }
    let t: Vec<f64> = taken.iter().map(|c| c.t_s).collect();
    let reference_m: Vec<f64> = taken.iter().map(|c| c.ref_position_m).collect();
    let position_m: Vec<f64> = taken.iter().map(|c| c.position_m).collect();
    let s = Samples::from_times(&t, &reference_m, &position_m)
        .map_err(|e| CharacteriseError::Samples(format!("{}: {e}", file.path.display())))?;
    let (t0_s, period_s) = (s.t0_s(), s.period_s());
    Ok(Trace {
        t0_s,
        period_s,
        reference_m,
        position_m,
        ended_early: (taken.len() as u64) < planned,
    })
}

/// The bench configuration the runs use, its emulator (when it starts one) given the plant
/// without disturbance unless asked to keep it, and the target's faults and mismatch.
fn bench_config(target: &BenchTarget, tag: &str) -> anyhow::Result<BenchConfig> {
    let mut cfg = match &target.config {
        Some(p) => BenchConfig::load(p)?.0,
        None => loopback_bench(&format!("char-{}", std::process::id()), &target.log_dir)?,
    };
    if !target.own_emulator() {
        return Ok(cfg);
    }
    let log_dir = cfg.log_dir.clone();
    let Some(emu) = cfg.emulator.as_mut() else {
        if target.faults.is_some() || !target.mismatch.is_empty() {
            bail!(
                "faults and a mismatch need a bench that starts the plant emulator (an \
                 [emulator] section, or the private bench)"
            );
        }
        return Ok(cfg);
    };
    {
        let mut ec = match &emu.config {
            Some(p) => EmulatorConfig::load(p)?,
            None => EmulatorConfig::default(),
        };
        if !target.with_disturbance {
            ec.plant.disturbance = Disturbance::NONE;
        }
        if let Some(f) = &target.faults {
            ec.faults = *f;
        }
        if !target.mismatch.is_empty() {
            ec.plant.params = crate::testplan::apply_mismatch(ec.plant.params, &target.mismatch)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        let path = log_dir.join(format!("{tag}-emulator.toml"));
        ec.validate(&path)?;
        std::fs::create_dir_all(&log_dir)
            .with_context(|| format!("cannot create {}", log_dir.display()))?;
        std::fs::write(&path, toml::to_string_pretty(&ec)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        emu.config = Some(std::path::absolute(&path)?);
    }
    Ok(cfg)
}

/// A run name of `[A-Za-z0-9_.-]`, at most 64 characters, unique with the time.
fn run_name(prefix: &str, job: &Job, i: usize, now_s: u64) -> String {
    let amplitude = job
        .run
        .amplitude_pct
        .map_or("sweep".to_owned(), |a| format!("a{a}"));
    let raw = format!(
        "{prefix}{}-{}-{}hz-d{}-{amplitude}",
        job.test.flag_name(),
        job.base.controller.name(),
        job.base.rate_hz,
        job.base.delay_periods
    );
    let mut name: String = raw
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    // the time and the job's index survive the length limit: a rerun into the same log
    // directory does not meet the daemon's refusal to overwrite a log
    let unique = format!("-{now_s}-{i}");
    name.truncate(64 - unique.len());
    name + &unique
}

/// Runs every job on the bench, the jobs of one rate and delay on one start of the processes
/// (the emulator is started for a rate and a delay); results in job order.
pub fn run_jobs(jobs: &[Job], target: &BenchTarget) -> anyhow::Result<Vec<TestResult>> {
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let mut results: Vec<Option<TestResult>> = jobs.iter().map(|_| None).collect();
    let mut groups: Vec<(u64, u64)> = Vec::new();
    for j in jobs {
        let key = (j.base.rate_hz.to_bits(), j.base.delay_periods.to_bits());
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    for (g, (rate_bits, delay_bits)) in groups.into_iter().enumerate() {
        let (rate_hz, delay) = (f64::from_bits(rate_bits), f64::from_bits(delay_bits));
        let tag = format!("char-{now_s}-{}-{g}", std::process::id());
        let cfg = bench_config(target, &tag)?;
        check_bus_load(
            &cfg.transport,
            &cfg.device,
            cfg.axis_count(),
            rate_hz,
            target.force,
        )?;
        let existing = daemon::client::ApiClient::new(cfg.api);
        let bench = if existing.status().is_ok() {
            if target.faults.is_some() || !target.mismatch.is_empty() {
                bail!(
                    "a daemon already runs at http://{}: faults and a mismatch need a bench \
                     these runs start (its emulator gets them)",
                    cfg.api
                );
            }
            eprintln!(
                "using the daemon already running at http://{} (its emulator keeps its own plant)",
                cfg.api
            );
            None
        } else {
            Some(BenchProcesses::start(&cfg, &tag, rate_hz, delay)?)
        };
        let api = bench.as_ref().map_or(&existing, |b| &b.api);
        let mut outcome = Ok(());
        for (i, job) in jobs.iter().enumerate() {
            if (job.base.rate_hz.to_bits(), job.base.delay_periods.to_bits())
                != (rate_bits, delay_bits)
            {
                continue;
            }
            match run_one(
                api,
                job,
                &run_name(&target.run_prefix, job, i, now_s),
                now_s,
            ) {
                Ok(r) => results[i] = Some(r),
                Err(e) => {
                    outcome = Err(e);
                    break;
                }
            }
        }
        if let Some(b) = bench {
            b.stop();
        }
        outcome?;
    }
    Ok(results
        .into_iter()
        .map(|r| r.expect("every group ran its jobs"))
        .collect())
}

/// Seconds the bench may take beyond a run's duration (start-up, log close).
const RUN_MARGIN: Duration = Duration::from_secs(60);

fn run_one(
    api: &daemon::client::ApiClient,
    job: &Job,
    name: &str,
    now_s: u64,
) -> anyhow::Result<TestResult> {
    let duration_s = job.run.built.duration_s();
    let scenario = Scenario {
        // the case only labels the run's summary row and log metadata: the stimulus is the
        // reference
        case: 3,
        controller: job.base.controller.name().to_owned(),
        rate_hz: job.base.rate_hz,
        delay_periods: job.base.delay_periods,
        duration_s: Some(duration_s),
        name: Some(name.to_owned()),
        stimulus: Some(job.run.stimulus.clone()),
        axes: vec![],
    };
    let valid = scenario.validate(now_s)?;
    let result = api
        .run(&scenario, RUN_MARGIN)
        .with_context(|| format!("bench run {name}"))?;
    let file = read_run(&result.mcap)
        .with_context(|| format!("reading the run log {}", result.mcap.display()))?;
    let planned = valid.cycles;
    let trace = trace_of(&file, planned)?;
    let stroke_m = job.base.nominal_params.stroke_m;
    let figures = analyse(job.test, &job.run.built, &trace, stroke_m)?;
    let cycles_run = trace.reference_m.len() as u64;
    let stopped_early = trace.ended_early.then(|| {
        format!(
            "{} of {planned} cycles usable (the run ended: {}; {} missed feedback, {} safe commands)",
            cycles_run, result.end_reason, result.missed_feedback, result.safe_commands
        )
    });
    Ok(TestResult {
        test: job.test,
        controller: job.base.controller.name().to_owned(),
        rate_hz: job.base.rate_hz,
        delay_periods: job.base.delay_periods,
        bench: "bench",
        amplitude_pct: job.run.amplitude_pct,
        offset_pct: 100.0 * job.run.built.offset_m() / stroke_m,
        stimulus: job.run.stimulus.clone(),
        cycles_planned: planned,
        cycles_run,
        stopped_early,
        mcap: Some(result.mcap),
        figures,
        trace,
    })
}
