//! Test plans: a TOML file of steps (scenario, controller, rate, delay, duration, plant
//! mismatch, faults, pass criteria) run on the bench or the offline simulation, each given a
//! verdict (pass, fail, inconclusive, error, as CANoe's test modules do) with the numbers behind it.
//!
//! ```toml
//! [plan]
//! name = "acceptance"
//! bench = "offline"          # default of every step: "offline" (sim) or "bench"
//!
//! [[step]]
//! name = "case3-C1qs-1kHz"    # required, as are controller and rate_hz (and case in a case step)
//! case = 3
//! controller = "C1-qs"
//! rate_hz = 1000.0             # required: a plan says at which rate it judges
//! delay_periods = 1.0          # optional: 0
//! duration_s = 10.0            # optional: the case's own length
//! mismatch = { mass_kg = 1.1 } # optional: true plant = nominal x factor, per ValveParams field
//! criteria = ["max_err_pct < 1", "stable == true", "overruns == 0"]
//!
//! [[step]]
//! name = "silence"
//! bench = "bench"              # faults need the bench: the simulation has no bus
//! case = 3
//! controller = "C1-pred"
//! rate_hz = 1000.0
//! faults = { silence = { from_cycle = 1000, cycles = 400 } } # the emulator's `[faults]` schema,
//! # or `faults = "silence.toml"`: a fault-plan file, relative to the plan's directory
//! criteria = ["safe_state_entries >= 1"]
//!
//!
//! [[step]]
//! name = "C3-bode"
//! kind = "frequency_response"  # or "step_response", "hysteresis", "threshold" (default "case")
//! controller = "C3"
//! rate_hz = 1000.0
//! delay_periods = 1.0
//! amplitudes_pct = [5, 25]     # % of the stroke, one run each [default: the test's]
//! criteria = ["bandwidth_3db_hz > 10", "phase_90_hz > 30"]   # held at every amplitude
//! ```
//!
//! Verdicts: **error** when the step cannot be judged (bad step, the run failed, a criterion that
//! does not parse or names an unknown metric); else **fail** when a criterion does not hold;
//! else **inconclusive** when a criterion's metric was not measured (e.g. `overruns` offline,
//! a NaN) or the step has no criteria; else **pass**.

mod characterise;
mod criterion;
mod judge;
mod junit;
mod runners;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plant_emulator::faults::FaultPlan;
use serde::Deserialize;

use mcap_log::Verdict;
use sim::characterise::{Test, FIGURES};

pub use criterion::{Comparator, Criterion, CriterionError};
pub use judge::{fmt_value, judge};
pub use junit::junit_xml;
pub use runners::{
    apply_mismatch, default_log_dir, metrics_from_run, parse_mismatch, BenchRunner, OfflineRunner,
};

/// Where a step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BenchKind {
    /// The offline closed-loop simulation (`sim`), no processes, no bus.
    Offline,
    /// The HIL bench through `spoolbench run` (core, daemon, emulator, bus).
    Bench,
}

impl BenchKind {
    pub fn as_str(self) -> &'static str {
        match self {
            BenchKind::Offline => "offline",
            BenchKind::Bench => "bench",
        }
    }
}

/// The `[plan]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanHeader {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Default bench of the steps.
    #[serde(default = "default_bench")]
    pub bench: BenchKind,
}

fn default_bench() -> BenchKind {
    BenchKind::Offline
}

/// The keys every `[[step]]` must have (the others have defaults; `case` is required of a
/// `kind = "case"` step, checked after parsing).
pub const REQUIRED_STEP_KEYS: [&str; 3] = ["name", "controller", "rate_hz"];

/// What a step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    /// One of the paper's cases, judged by the run metrics.
    #[default]
    Case,
    StepResponse,
    FrequencyResponse,
    Hysteresis,
    Threshold,
}

impl StepKind {
    /// The data-sheet test of a characterisation step.
    pub fn test(self) -> Option<Test> {
        match self {
            StepKind::Case => None,
            StepKind::StepResponse => Some(Test::StepResponse),
            StepKind::FrequencyResponse => Some(Test::FrequencyResponse),
            StepKind::Hysteresis => Some(Test::Hysteresis),
            StepKind::Threshold => Some(Test::Threshold),
        }
    }
}

/// One `[[step]]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    pub name: String,
    /// `case` (default) or a data-sheet test (`step_response`, `frequency_response`,
    /// `hysteresis`, `threshold`).
    #[serde(default)]
    pub kind: StepKind,
    /// The paper's case, 1-4 (`kind = "case"` only).
    #[serde(default)]
    pub case: Option<u8>,
    /// Characterisation steps: amplitudes, % of the stroke, one run each (the threshold: its
    /// reversals) [default: the test's].
    #[serde(default)]
    pub amplitudes_pct: Vec<f64>,
    /// Characterisation steps: the centre of the stimulus, % of the stroke.
    #[serde(default)]
    pub offset_pct: f64,
    /// Frequency-response steps: the dwell frequencies, Hz [default: 1 Hz to a tenth of the
    /// rate or 1000 Hz, 5 per decade].
    #[serde(default)]
    pub frequencies_hz: Vec<f64>,
    /// "C1", "C2", "C3" or a variant ("C1-pred", "C1-qs").
    pub controller: String,
    pub rate_hz: f64,
    #[serde(default)]
    pub delay_periods: f64,
    /// Run length, s; default the case's own.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Overrides the plan's bench.
    #[serde(default)]
    pub bench: Option<BenchKind>,
    /// True plant = nominal (Table 2) with these `ValveParams` fields multiplied by the factor.
    #[serde(default)]
    pub mismatch: BTreeMap<String, f64>,
    /// The emulator's fault plan for the run (bench steps only; see [`StepFaults`]).
    #[serde(default)]
    pub faults: Option<StepFaults>,
    /// Pass criteria, `metric comparator number` each (see [`Criterion::parse`]).
    #[serde(default)]
    pub criteria: Vec<String>,
    /// Free text shown with the verdict (e.g. the paper's figure the criterion comes from).
    #[serde(default)]
    pub note: String,
    /// The valve's axes (`kind = "case"` only): `[{ name = "hp" }, { name = "lp", controller =
    /// "C1", case = 1 }]`, each defaulting to the step's controller and case (the API body's
    /// `axes`); criteria name one as `lp.max_err_pct < 1` (without a name: axis 0).
    #[serde(default)]
    pub axes: Vec<daemon::scenario::ScenarioAxis>,
    /// The device profile (`spoolbench`, `cia408`, `cia401`): a bench step's `spoolbench run
    /// --profile` (the private bench's emulator then speaks it), an offline step's quantisation
    /// (`sim --profile`); default: the bench's own (ours offline).
    #[serde(default)]
    pub profile: Option<can_protocol::profile::Profile>,
}

/// The faults of a step: the emulator's `[faults]` table inline (`faults = { silence = {..} }`
/// or `[step.faults]`), or the path of a fault-plan TOML file relative to the plan's directory.
/// Either is read and validated by [`FaultPlan`] itself (one schema, the emulator's).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(try_from = "toml::Value")]
pub enum StepFaults {
    File(PathBuf),
    Table(toml::Table),
}

impl TryFrom<toml::Value> for StepFaults {
    type Error = String;

    fn try_from(v: toml::Value) -> Result<Self, String> {
        match v {
            toml::Value::String(p) => Ok(StepFaults::File(PathBuf::from(p))),
            toml::Value::Table(t) => Ok(StepFaults::Table(t)),
            other => Err(format!(
                "`faults` must be a fault-plan table (the emulator's [faults] schema) or the \
                 path of a fault-plan TOML file, not a {}",
                other.type_str()
            )),
        }
    }
}

impl StepFaults {
    /// The fault plan, read and validated by the emulator's own loader; a file is relative to
    /// `base_dir` (the plan's directory). The error names the file or `faults` and the field.
    pub fn load(&self, base_dir: &Path) -> Result<FaultPlan, String> {
        match self {
            StepFaults::File(p) => {
                let path = base_dir.join(p);
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| format!("cannot read fault plan {}: {e}", path.display()))?;
                FaultPlan::parse(&text, &path)
                    .map_err(|e| format!("fault plan {}: {e}", path.display()))
            }
            StepFaults::Table(t) => {
                let plan: FaultPlan = toml::Value::Table(t.clone())
                    .try_into()
                    .map_err(|e: toml::de::Error| format!("faults: {}", e.message()))?;
                plan.validate().map_err(|e| format!("faults: {e}"))?;
                Ok(plan)
            }
        }
    }
}

/// A whole plan file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub plan: PlanHeader,
    #[serde(rename = "step", default)]
    pub steps: Vec<Step>,
    /// The plan file's directory: fault-plan files of the steps are relative to it.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// A plan that cannot be read; names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("cannot read test plan {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("test plan {path} is not valid: {message}")]
    Parse { path: PathBuf, message: String },
}

impl Step {
    /// The fields a step of its kind needs, and none it cannot use.
    fn check_kind(&self) -> Result<(), String> {
        if !self.axes.is_empty() && self.kind != StepKind::Case {
            return Err("`axes` is for kind = \"case\" steps".into());
        }
        match (self.kind, self.case) {
            (StepKind::Case, None) => return Err("`case` is missing (the paper's case, 1-4)".into()),
            (StepKind::Case, Some(_)) => {
                let extra = [
                    ("amplitudes_pct", !self.amplitudes_pct.is_empty()),
                    ("offset_pct", self.offset_pct != 0.0),
                    ("frequencies_hz", !self.frequencies_hz.is_empty()),
                ];
                if let Some((field, _)) = extra.iter().find(|(_, set)| *set) {
                    return Err(format!(
                        "`{field}` is for characterisation steps (kind = \"step_response\", ...), not a case"
                    ));
                }
            }
            (_, Some(_)) => {
                return Err(
                    "`case` is for kind = \"case\": a characterisation step's reference is its stimulus"
                        .into(),
                )
            }
            (kind, None) => {
                if kind != StepKind::FrequencyResponse && !self.frequencies_hz.is_empty() {
                    return Err("`frequencies_hz` is for kind = \"frequency_response\"".into());
                }
            }
        }
        Ok(())
    }
}

impl Plan {
    pub fn load(path: &Path) -> Result<Self, PlanError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlanError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses plan text; `origin` names it in errors. Step names must be unique (they name the
    /// JUnit test cases and the run logs).
    pub fn parse(text: &str, origin: &Path) -> Result<Self, PlanError> {
        let err = |message: String| PlanError::Parse {
            path: origin.to_owned(),
            message,
        };
        let mut plan: Plan = toml::from_str(text).map_err(|e| {
            let mut m = e.to_string();
            if e.message().starts_with("missing field") {
                m.push_str(&format!(
                    "(required in every [[step]]: {}; tests/plans/README.md)",
                    REQUIRED_STEP_KEYS.join(", ")
                ));
            }
            err(m)
        })?;
        plan.base_dir = origin.parent().map(Path::to_owned).unwrap_or_default();
        if plan.steps.is_empty() {
            return Err(err("it has no [[step]]".to_owned()));
        }
        let mut seen = std::collections::BTreeSet::new();
        for s in &plan.steps {
            if !seen.insert(s.name.as_str()) {
                return Err(err(format!("two steps are named {:?}", s.name)));
            }
            s.check_kind()
                .map_err(|m| err(format!("step {:?}: {m}", s.name)))?;
        }
        Ok(plan)
    }

    /// The bench a step runs on.
    pub fn bench_of(&self, step: &Step) -> BenchKind {
        step.bench.unwrap_or(self.plan.bench)
    }
}

/// Every metric a criterion may name, with what it is. A runner reports `None` for one it
/// does not measure (the offline simulation has no bus and no real-time loop).
pub const METRICS: [(&str, &str); 24] = [
    (
        "max_err_pct",
        "largest |y - x1d| after the transient, % of max |x1d|",
    ),
    (
        "rms_err_pct",
        "RMS of y - x1d after the transient, % of max |x1d|",
    ),
    ("max_abs_err_m", "largest |y - x1d| after the transient, m"),
    (
        "dist_est_err_pct",
        "largest |x4_hat - D|, % of max |D| (observer controllers, D known)",
    ),
    (
        "stable",
        "1 when the loop stayed bounded and finite, else 0",
    ),
    ("samples", "cycles that entered the metrics"),
    ("overruns", "core cycles that missed their deadline"),
    ("missed_feedback", "core cycles without fresh feedback"),
    (
        "lost_frames",
        "valve frames that never came (gaps in the cycles they answer)",
    ),
    ("late_frames", "frames that arrived after their deadline"),
    ("rejected_frames", "frames failing the E2E/format checks"),
    (
        "foreign_frames",
        "frames on the bus that are not the bench's",
    ),
    ("sensor_stuck", "trips of the stuck-sensor check"),
    (
        "alive_mismatches",
        "valve frames whose alive counter disagrees with their cycle",
    ),
    (
        "refused_commands",
        "core commands outside the bus's pilot range, refused",
    ),
    ("cycles_missing", "cycles expected but not logged"),
    (
        "log_records_dropped",
        "run-log records dropped by a full writer queue",
    ),
    ("wake_latency_max_us", "largest core wake-up latency, us"),
    ("exec_max_us", "largest core execution time per cycle, us"),
    (
        "complete",
        "1 when the run log is complete (footer, summary), else 0",
    ),
    (
        "safe_state_entries",
        "times the core entered its safe state (hold limit exceeded), from the run's events",
    ),
    (
        "safe_latched",
        "1 when the run ended with the safe state latched (not re-armed), else 0",
    ),
    (
        "device_lost",
        "times the device's supervision found a CANopen device gone (heartbeat lost, unexpected \
         boot-up), from the run's events",
    ),
    (
        "fault_events",
        "fault events in the run's log (a CANopen device's EMCY or FAULT status word, the \
         valve's fault state)",
    ),
];

/// What a runner measured: a value per known metric, `None` when not measured.
pub type StepMetrics = BTreeMap<&'static str, Option<f64>>;

/// A characterisation run's figures at one amplitude (none: the threshold's sweep): a value,
/// or why it is missing, per figure its test has.
#[derive(Debug, Clone, PartialEq)]
pub struct AmplitudeFigures {
    pub amplitude_pct: Option<f64>,
    pub values: BTreeMap<&'static str, Result<f64, String>>,
}

/// What a run of one step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRun {
    /// The run's metrics (a multi-axis step: axis 0's).
    pub metrics: StepMetrics,
    /// A multi-axis step's metrics per axis name (empty for one axis).
    pub axis_metrics: BTreeMap<String, StepMetrics>,
    /// A characterisation step's figures, per amplitude (empty for a case).
    pub figures: Vec<AmplitudeFigures>,
    /// The run log, when the runner wrote one.
    pub mcap: Option<PathBuf>,
    /// One line about the run (end reason, cycles).
    pub detail: String,
}

/// Runs steps somewhere; `Err` is the reason the step could not be run (an `error` verdict).
pub trait StepRunner {
    fn run(&mut self, plan: &Plan, step: &Step) -> Result<StepRun, String>;
}

/// One criterion and what became of it.
#[derive(Debug, Clone, PartialEq)]
pub struct CriterionResult {
    pub text: String,
    pub verdict: Verdict,
    /// The measured value, or why there is none.
    pub evidence: String,
}

/// The verdict of a step with everything behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    pub name: String,
    pub bench: BenchKind,
    pub verdict: Verdict,
    /// Why, in one line (the first failing criterion, the error, ...).
    pub reason: String,
    pub criteria: Vec<CriterionResult>,
    pub run: Option<StepRun>,
    pub elapsed_s: f64,
    pub note: String,
}

/// Runs every step of `plan` with the runner for its bench, in order.
pub fn run_plan(
    plan: &Plan,
    offline: &mut dyn StepRunner,
    bench: &mut dyn StepRunner,
    mut on_step: impl FnMut(&StepReport),
) -> Vec<StepReport> {
    let mut out = Vec::new();
    for step in &plan.steps {
        let kind = plan.bench_of(step);
        let started = std::time::Instant::now();
        let result = match kind {
            BenchKind::Offline if step.faults.is_some() => Err(format!(
                "step {:?}: faults need the bench (bench = \"bench\"): the offline simulation \
                 has no bus and no fault model",
                step.name
            )),
            BenchKind::Offline => offline.run(plan, step),
            BenchKind::Bench => bench.run(plan, step),
        };
        let report = match result {
            Err(e) => StepReport {
                name: step.name.clone(),
                bench: kind,
                verdict: Verdict::Error,
                reason: e,
                criteria: Vec::new(),
                run: None,
                elapsed_s: started.elapsed().as_secs_f64(),
                note: step.note.clone(),
            },
            Ok(run) => {
                let (verdict, reason, criteria) = judge(step, &run);
                StepReport {
                    name: step.name.clone(),
                    bench: kind,
                    verdict,
                    reason,
                    criteria,
                    run: Some(run),
                    elapsed_s: started.elapsed().as_secs_f64(),
                    note: step.note.clone(),
                }
            }
        };
        on_step(&report);
        out.push(report);
    }
    out
}

#[cfg(test)]
mod tests;
