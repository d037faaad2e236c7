//! The two places a step runs: the offline simulation in-process, and the HIL bench through the
//! `spoolbench run` command (its run log read back, so the verdict rests on the MCAP alone).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::str::FromStr;

use analysis::Metrics;
use can_protocol::profile::DeviceProfile;
use controllers::ControllerKind;
use daemon::axes_settings::validate_scenario_axes;
use daemon::scenario::ScenarioAxis;
use ipc_contract::AxisArgs;
use reference::Case;
use sim::axes::{run_axes, AxisSim};
use sim::SimConfig;
use valve_model::ValveParams;

use super::{Plan, Step, StepMetrics, StepRun, StepRunner, METRICS};
use mcap_log::{read_run, RunFile};

fn control_metrics(m: &Metrics) -> StepMetrics {
    let mut out: StepMetrics = METRICS.iter().map(|(name, _)| (*name, None)).collect();
    out.insert("max_err_pct", Some(m.max_err_pct));
    out.insert("rms_err_pct", Some(m.rms_err_pct));
    out.insert("max_abs_err_m", Some(m.max_abs_err_m));
    out.insert("dist_est_err_pct", m.dist_est_err_pct);
    out.insert("stable", Some(f64::from(u8::from(m.stable))));
    out.insert("samples", Some(m.samples as f64));
    out
}

/// `base` with the mismatch factors applied, `ValveParams` field by field (true plant =
/// base x factor): the offline steps' true plant and `spoolbench run --mismatch` both use it.
pub fn apply_mismatch(
    base: ValveParams,
    mismatch: &BTreeMap<String, f64>,
) -> Result<ValveParams, String> {
    let mut json = serde_json::to_value(base).map_err(|e| e.to_string())?;
    let fields = json
        .as_object_mut()
        .ok_or("ValveParams is not a JSON object")?;
    for (name, factor) in mismatch {
        let known: Vec<String> = fields.keys().cloned().collect();
        let value = fields.get_mut(name).ok_or_else(|| {
            format!("mismatch: `{name}` is not a ValveParams field (fields: {known:?})")
        })?;
        if !(factor.is_finite() && *factor > 0.0) {
            return Err(format!(
                "mismatch: factor {factor} for `{name}` must be finite and > 0"
            ));
        }
        let base = value
            .as_f64()
            .ok_or_else(|| format!("mismatch: `{name}` is not a number"))?;
        *value = serde_json::json!(base * factor);
    }
    serde_json::from_value(json).map_err(|e| format!("mismatch: {e}"))
}

/// Parses `field=factor,field=factor` (the `--mismatch` of `spoolbench run`); the fields are
/// checked by [`apply_mismatch`].
pub fn parse_mismatch(text: &str) -> Result<BTreeMap<String, f64>, String> {
    let mut out = BTreeMap::new();
    for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (name, factor) = item
            .split_once('=')
            .ok_or_else(|| format!("mismatch: {item:?} is not `field=factor`"))?;
        let factor: f64 = factor.trim().parse().map_err(|_| {
            format!(
                "mismatch: factor {:?} of `{}` is not a number",
                factor.trim(),
                name.trim()
            )
        })?;
        if out.insert(name.trim().to_owned(), factor).is_some() {
            return Err(format!("mismatch: `{}` given twice", name.trim()));
        }
    }
    Ok(out)
}

/// The mismatch as `spoolbench run --mismatch` takes it.
fn mismatch_arg(mismatch: &BTreeMap<String, f64>) -> String {
    mismatch
        .iter()
        .map(|(k, v)| format!("{k}={v:?}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// Runs steps on `sim` (the same simulation as `spoolbench sim`).
#[derive(Debug, Default)]
pub struct OfflineRunner;

impl OfflineRunner {
    /// The simulation configuration of a step (Table 2 nominal, the paper's disturbance).
    pub fn config(step: &Step) -> Result<SimConfig, String> {
        let case = step
            .case
            .ok_or_else(|| format!("step {:?} has no case", step.name))
            .and_then(|c| Case::try_from(c).map_err(|e| e.to_string()))?;
        let controller = ControllerKind::from_str(&step.controller).map_err(|e| e.to_string())?;
        let cfg = SimConfig {
            case,
            controller,
            rate_hz: step.rate_hz,
            delay_periods: step.delay_periods,
            duration_s: step.duration_s,
            true_params: apply_mismatch(ValveParams::TABLE_2, &step.mismatch)?,
            device: step
                .profile
                .map_or_else(|| SimConfig::paper(case).device, DeviceProfile::of),
            ..SimConfig::paper(case)
        };
        cfg.validate().map_err(|e| e.to_string())?;
        Ok(cfg)
    }
}

impl OfflineRunner {
    /// A multi-axis step offline: every axis in one cycle (`sim::axes`), each with the step's
    /// configuration and its own controller, case and nominal valve; the run's metrics are
    /// axis 0's.
    fn run_axes(step: &Step) -> Result<StepRun, String> {
        let cfg = Self::config(step)?;
        let base = AxisArgs {
            controller: cfg.controller,
            case: cfg.case,
            stimulus: None,
            params: None,
        };
        let axes = validate_scenario_axes(&step.axes, &base, step.rate_hz)
            .map_err(|e| format!("step {:?}: {e}", step.name))?;
        let sims: Vec<AxisSim> = axes
            .iter()
            .map(|a| AxisSim {
                name: a.name.clone(),
                cfg: SimConfig {
                    case: a.args.case,
                    controller: a.args.controller,
                    stimulus: a.args.stimulus.clone(),
                    nominal_params: a.args.nominal_params(),
                    ..cfg.clone()
                },
            })
            .collect();
        let outcomes = run_axes(&sims, 0).map_err(|e| e.to_string())?;
        let mut axis_metrics = BTreeMap::new();
        let mut detail = vec![];
        for (s, o) in sims.iter().zip(&outcomes) {
            let mut m = control_metrics(&o.metrics);
            m.insert("cycles_missing", Some(0.0));
            axis_metrics.insert(s.name.clone(), m);
            detail.push(format!(
                "{} ({} case {}): {} of {} cycles{}",
                s.name,
                s.cfg.controller,
                s.cfg.case,
                o.cycles_run,
                s.cfg.cycles(),
                o.diverged
                    .as_ref()
                    .map(|d| format!(", stopped: {d}"))
                    .unwrap_or_default()
            ));
        }
        Ok(StepRun {
            metrics: axis_metrics[&sims[0].name].clone(),
            axis_metrics,
            figures: Vec::new(),
            mcap: None,
            detail: format!(
                "offline simulation, {} axes: {}",
                sims.len(),
                detail.join("; ")
            ),
        })
    }
}

impl StepRunner for OfflineRunner {
    fn run(&mut self, _plan: &Plan, step: &Step) -> Result<StepRun, String> {
        if let Some(test) = step.kind.test() {
            return super::characterise::run_offline(step, test);
        }
        if !step.axes.is_empty() {
            return Self::run_axes(step);
        }
        let cfg = Self::config(step)?;
        let outcome = sim::run(&cfg, 0).map_err(|e| e.to_string())?;
        let mut metrics = control_metrics(&outcome.metrics);
        // The simulation has every cycle by construction.
        metrics.insert("cycles_missing", Some(0.0));
        Ok(StepRun {
            metrics,
            axis_metrics: BTreeMap::new(),
            figures: Vec::new(),
            mcap: None,
            detail: format!(
                "offline simulation: {} of {} cycles{}",
                outcome.cycles_run,
                cfg.cycles(),
                outcome
                    .diverged
                    .map(|d| format!(", stopped: {d}"))
                    .unwrap_or_default()
            ),
        })
    }
}

/// Every metric a run log supports, from the file alone (as `spoolbench report` computes them).
pub fn metrics_from_run(file: &RunFile) -> StepMetrics {
    let mut out = control_metrics(&file.recompute_metrics());
    let s = file.summary.as_ref();
    let timing_last = file.timing.last();
    let count = |v: Option<u64>| v.map(|n| n as f64);
    out.insert(
        "overruns",
        count(
            s.map(|s| s.overruns)
                .or(timing_last.map(|t| t.overruns_total)),
        ),
    );
    out.insert(
        "missed_feedback",
        count(
            s.map(|s| s.missed_feedback)
                .or(timing_last.map(|t| t.missed_feedback_total)),
        ),
    );
    out.insert("lost_frames", count(s.map(|s| s.lost_frames)));
    out.insert("late_frames", count(s.map(|s| s.late_frames)));
    out.insert("rejected_frames", count(s.map(|s| s.rejected_frames)));
    out.insert("foreign_frames", count(s.map(|s| s.foreign_frames)));
    out.insert("sensor_stuck", count(s.map(|s| s.sensor_stuck)));
    out.insert("alive_mismatches", count(s.map(|s| s.alive_mismatches)));
    out.insert("refused_commands", count(s.map(|s| s.refused_commands)));
    out.insert(
        "cycles_missing",
        count(s.map(|s| s.cycles_expected.saturating_sub(file.cycles.len() as u64))),
    );
    out.insert("log_records_dropped", count(file.writer_records_dropped));
    let us = |ns: Option<u64>| ns.map(|n| n as f64 * 1e-3);
    out.insert(
        "wake_latency_max_us",
        us(file.timing.iter().map(|t| t.wake_latency_max_ns).max()),
    );
    out.insert(
        "exec_max_us",
        us(file.timing.iter().map(|t| t.exec_max_ns).max()),
    );
    out.insert("complete", Some(f64::from(u8::from(file.is_complete()))));
    let (entries, latched) = safe_state_of(file);
    out.insert("safe_state_entries", Some(entries as f64));
    out.insert("safe_latched", Some(f64::from(u8::from(latched))));
    let events = |code: &str| {
        file.events
            .iter()
            .filter(|e| e.code.as_str() == code)
            .count()
    };
    out.insert("device_lost", Some(events("device_lost") as f64));
    out.insert("fault_events", Some(events("fault") as f64));
    out
}

/// From the run's events (the daemon's texts in `daemon::bridge`): how often the core entered
/// its safe state (its hold limit exceeded; not the daemon's safe command, which every run
/// ends with, nor the "latched" note, nor "left the safe state"), and whether the run ended
/// with the safe state latched (a latch, or a stuck or saturated sensor's trip, not followed by a
/// `rearm`).
fn safe_state_of(file: &RunFile) -> (u64, bool) {
    let (mut entries, mut latched) = (0, false);
    for e in &file.events {
        match e.code.as_str() {
            "safe_state" if e.text.starts_with("safe state latched") => latched = true,
            "safe_state" if e.text.starts_with("the core commands the safe state") => entries += 1,
            "sensor_stuck" | "sensor_saturated" => latched = true,
            "rearm" => latched = false,
            _ => {}
        }
    }
    (entries, latched)
}

/// Runs steps on the HIL bench by calling `spoolbench run` (a private loopback bench under
/// `log_dir`, or the `--bench` configuration), then judges the run log it wrote.
#[derive(Debug, Clone)]
pub struct BenchRunner {
    /// The `spoolbench` executable (normally this one).
    pub exe: PathBuf,
    /// `--bench FILE` for `spoolbench run`, if any.
    pub bench_config: Option<PathBuf>,
    /// Where a private bench writes its run logs.
    pub log_dir: PathBuf,
    /// Prefix of the run names (keeps the logs of one plan run together).
    pub run_prefix: String,
}

impl BenchRunner {
    fn run_name(&self, step: &Step) -> String {
        let clean: String = step
            .name
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let mut name = format!("{}{clean}", self.run_prefix);
        name.truncate(64);
        name
    }

    /// The run name of a step, with `-2`, `-3`, ... appended when a log of that name is in
    /// `log_dir` already (the plan ran before there): a rerun keeps the old logs and does not
    /// fail on the daemon's refusal to overwrite one. The name is claimed by creating
    /// `<name>.claim` (atomically; removed after the run), so that two plans running at once
    /// into one directory never pick the same name.
    fn claim_run_name(&self, step: &Step) -> Result<(String, PathBuf), String> {
        std::fs::create_dir_all(&self.log_dir)
            .map_err(|e| format!("cannot create {}: {e}", self.log_dir.display()))?;
        let base = self.run_name(step);
        for i in 1u32..u32::MAX {
            let name = if i == 1 {
                base.clone()
            } else {
                let suffix = format!("-{i}");
                let mut stem = base.clone();
                stem.truncate(64 - suffix.len());
                stem + &suffix
            };
            if self.log_dir.join(format!("{name}.mcap")).exists() {
                continue;
            }
            let claim = self.log_dir.join(format!("{name}.claim"));
            match std::fs::File::create_new(&claim) {
                Ok(_) => return Ok((name, claim)),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(format!("cannot create {}: {e}", claim.display())),
            }
        }
        Err(format!(
            "no free run name for {base} in {}",
            self.log_dir.display()
        ))
    }

    /// The run log `spoolbench run` names on stderr (`... log: PATH`), else `log_dir/NAME.mcap`.
    fn mcap_path(&self, stderr: &str, name: &str) -> PathBuf {
        stderr
            .lines()
            .filter_map(|l| l.rsplit_once("log: ").map(|(_, p)| p.trim()))
            .find(|p| p.ends_with(".mcap"))
            .map_or_else(|| self.log_dir.join(format!("{name}.mcap")), PathBuf::from)
    }
}

impl StepRunner for BenchRunner {
    fn run(&mut self, plan: &Plan, step: &Step) -> Result<StepRun, String> {
        if let Some(test) = step.kind.test() {
            let prefix = format!("{}-", self.run_name(step));
            return super::characterise::run_bench(
                plan,
                step,
                test,
                self.bench_config.clone(),
                self.log_dir.clone(),
                &prefix,
            );
        }
        let (name, claim) = self.claim_run_name(step)?;
        let result = self.run_named(plan, step, &name);
        let _ = std::fs::remove_file(claim);
        result
    }
}

impl BenchRunner {
    fn run_named(&self, plan: &Plan, step: &Step, name: &str) -> Result<StepRun, String> {
        let name = name.to_owned();
        // the fault plan is checked here, before anything starts, and handed to the run as a
        // file of its own (the emulator's `--faults` schema)
        let faults_file = match &step.faults {
            None => None,
            Some(f) => {
                let fault_plan = f
                    .load(&plan.base_dir)
                    .map_err(|e| format!("step {:?}: {e}", step.name))?;
                std::fs::create_dir_all(&self.log_dir)
                    .map_err(|e| format!("cannot create {}: {e}", self.log_dir.display()))?;
                let path = self.log_dir.join(format!("{name}-faults.toml"));
                let text = toml::to_string(&fault_plan).map_err(|e| e.to_string())?;
                std::fs::write(&path, text)
                    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
                Some(path)
            }
        };
        if !step.mismatch.is_empty() {
            // checked here too so that a bad field is the step's error, not the run's
            apply_mismatch(ValveParams::TABLE_2, &step.mismatch)
                .map_err(|e| format!("step {:?}: {e}", step.name))?;
        }
        let mut cmd = Command::new(&self.exe);
        cmd.arg("run")
            .args(["--case", &step.case.unwrap_or_default().to_string()])
            .args(["--controller", &step.controller])
            .args(["--rate", &step.rate_hz.to_string()])
            .args(["--delay", &step.delay_periods.to_string()])
            .args(["--name", &name])
            .arg("--log-dir")
            .arg(&self.log_dir);
        if let Some(d) = step.duration_s {
            cmd.args(["--duration", &d.to_string()]);
        }
        if let Some(b) = &self.bench_config {
            cmd.arg("--bench").arg(b);
        }
        if let Some(f) = &faults_file {
            cmd.arg("--faults").arg(f);
        }
        if !step.mismatch.is_empty() {
            cmd.args(["--mismatch", &mismatch_arg(&step.mismatch)]);
        }
        for a in &step.axes {
            cmd.args(["--axis", &axis_arg(step, a)?]);
        }
        if let Some(p) = step.profile {
            cmd.args(["--profile", p.name()]);
        }
        let out = cmd
            .output()
            .map_err(|e| format!("cannot start {}: {e}", self.exe.display()))?;
        let stderr = String::from_utf8_lossy(&out.stderr);
        let mcap = self.mcap_path(&stderr, &name);
        // Exit 1 is a run the daemon judged failed: its log still carries the evidence.
        if !matches!(out.status.code(), Some(0 | 1)) || !mcap.exists() {
            let tail: Vec<&str> = stderr.lines().rev().take(5).collect();
            return Err(format!(
                "spoolbench run exited with {} and left no run log at {}: {}",
                out.status,
                mcap.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
            ));
        }
        let file = read_run(&mcap).map_err(|e| format!("{e:#}"))?;
        let detail = match &file.summary {
            Some(s) => format!(
                "bench run {}: {} (daemon verdict {}), {} of {} cycles logged",
                name,
                s.end_reason,
                s.verdict.as_str(),
                file.cycles.len(),
                s.cycles_expected
            ),
            None => format!(
                "bench run {name}: INCOMPLETE log, {} cycles",
                file.cycles.len()
            ),
        };
        let axis_metrics = if step.axes.is_empty() {
            BTreeMap::new()
        } else {
            axis_metrics_from_run(&file)
        };
        Ok(StepRun {
            metrics: metrics_from_run(&file),
            axis_metrics,
            figures: Vec::new(),
            mcap: Some(mcap),
            detail,
        })
    }
}

/// A step's axis as `spoolbench run --axis` takes it; an axis with a stimulus or parameters
/// cannot go through the flag (said by name).
fn axis_arg(step: &Step, a: &ScenarioAxis) -> Result<String, String> {
    if a.stimulus.is_some() || a.params.is_some() {
        return Err(format!(
            "step {:?}: an axis's stimulus or params run offline only (`spoolbench run --axis` \
             takes a name, controller and case)",
            step.name
        ));
    }
    let mut s = a.name.clone().unwrap_or_default();
    let mut keys = vec![];
    if let Some(c) = &a.controller {
        keys.push(format!("controller={c}"));
    }
    if let Some(c) = a.case {
        keys.push(format!("case={c}"));
    }
    if !keys.is_empty() {
        s.push(':');
        s.push_str(&keys.join(","));
    }
    Ok(s)
}

/// Each axis's control metrics from its own `/control` records, by the run's axis names.
pub fn axis_metrics_from_run(file: &RunFile) -> BTreeMap<String, StepMetrics> {
    crate::report_axes::axis_names(file)
        .into_iter()
        .enumerate()
        .map(|(i, name)| (name, control_metrics(&file.axis_metrics(i as u8))))
        .collect()
}

/// Where the default private bench puts its logs.
pub fn default_log_dir(plan_path: &Path) -> PathBuf {
    let stem = plan_path
        .file_stem()
        .map_or("plan".into(), |s| s.to_string_lossy().into_owned());
    PathBuf::from("runs").join(format!("test-{stem}"))
}
