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
mod junit;
mod runners;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plant_emulator::faults::FaultPlan;
use serde::Deserialize;

use mcap_log::Verdict;
use sim::characterise::{Test, FIGURES};

pub use criterion::{Comparator, Criterion, CriterionError};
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
pub const METRICS: [(&str, &str); 22] = [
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
    pub metrics: StepMetrics,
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

fn is_known_metric(name: &str) -> bool {
    METRICS
        .iter()
        .chain(FIGURES.iter())
        .any(|(m, _)| *m == name)
}

fn is_figure(name: &str) -> bool {
    FIGURES.iter().any(|(m, _)| *m == name)
}

/// A criterion on a characterisation figure, held at every amplitude of the step: fail if it
/// fails at one, else inconclusive ("not measured", with the analysis's reason) if a figure is
/// missing at one, else pass.
fn judge_figure(c: &Criterion, text: &str, run: &StepRun) -> CriterionResult {
    let result = |verdict, evidence| CriterionResult {
        text: text.to_owned(),
        verdict,
        evidence,
    };
    if run.figures.is_empty() {
        return result(
            Verdict::Inconclusive,
            format!(
                "not measured: `{}` is a characterisation figure, and this step is not one \
                 that measures it",
                c.metric
            ),
        );
    }
    let (mut values, mut failed, mut missing) = (Vec::new(), false, None);
    for a in &run.figures {
        let at = a
            .amplitude_pct
            .map_or("the reversals".to_owned(), |p| format!("{p} %"));
        match a.values.get(c.metric.as_str()) {
            None => {
                missing.get_or_insert(format!(
                    "not measured: this step's test has no `{}`",
                    c.metric
                ));
            }
            Some(Err(why)) => {
                missing.get_or_insert(format!("not measured at {at}: {why}"));
            }
            Some(Ok(v)) => {
                failed |= !c.holds(*v);
                values.push(format!("{} at {at}", fmt_value(*v)));
            }
        }
    }
    let evidence = format!("{} = {}", c.metric, values.join(", "));
    match (failed, missing) {
        (true, Some(m)) => result(Verdict::Fail, format!("{evidence}; {m}")),
        (true, None) => result(Verdict::Fail, evidence),
        (false, Some(m)) if values.is_empty() => result(Verdict::Inconclusive, m),
        (false, Some(m)) => result(Verdict::Inconclusive, format!("{m} ({evidence})")),
        (false, None) => result(Verdict::Pass, evidence),
    }
}

/// Judges `run` against the step's criteria (the verdict rules in the module docs).
pub fn judge(step: &Step, run: &StepRun) -> (Verdict, String, Vec<CriterionResult>) {
    let mut results = Vec::new();
    for text in &step.criteria {
        let r = match Criterion::parse(text) {
            Err(e) => CriterionResult {
                text: text.clone(),
                verdict: Verdict::Error,
                evidence: e.problem,
            },
            Ok(c) if !is_known_metric(&c.metric) => CriterionResult {
                text: text.clone(),
                verdict: Verdict::Error,
                evidence: format!(
                    "unknown metric `{}` (known: {})",
                    c.metric,
                    METRICS
                        .iter()
                        .chain(FIGURES.iter())
                        .map(|m| m.0)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            },
            Ok(c) if is_figure(&c.metric) => judge_figure(&c, text, run),
            Ok(c) => match run.metrics.get(c.metric.as_str()).copied().flatten() {
                None => CriterionResult {
                    text: text.clone(),
                    verdict: Verdict::Inconclusive,
                    evidence: format!("`{}` is not measured on this bench", c.metric),
                },
                Some(v) if v.is_nan() => CriterionResult {
                    text: text.clone(),
                    verdict: Verdict::Inconclusive,
                    evidence: format!("`{}` is NaN", c.metric),
                },
                Some(v) => CriterionResult {
                    text: text.clone(),
                    verdict: if c.holds(v) {
                        Verdict::Pass
                    } else {
                        Verdict::Fail
                    },
                    evidence: format!("{} = {}", c.metric, fmt_value(v)),
                },
            },
        };
        results.push(r);
    }
    let first = |v: Verdict| results.iter().find(|r| r.verdict == v);
    let (verdict, reason) = if let Some(r) = first(Verdict::Error) {
        (Verdict::Error, format!("{}: {}", r.text, r.evidence))
    } else if let Some(r) = first(Verdict::Fail) {
        (
            Verdict::Fail,
            format!("{} does not hold: {}", r.text, r.evidence),
        )
    } else if let Some(r) = first(Verdict::Inconclusive) {
        (Verdict::Inconclusive, format!("{}: {}", r.text, r.evidence))
    } else if results.is_empty() {
        (Verdict::Inconclusive, "the step has no criteria".to_owned())
    } else {
        (
            Verdict::Pass,
            format!("all {} criteria hold", results.len()),
        )
    };
    (verdict, reason, results)
}

/// A metric value as printed: integers without decimals, others with 6 significant digits.
pub fn fmt_value(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.0}")
    } else {
        format!("{v:.6}")
    }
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
mod tests {
    use super::*;

    fn step(criteria: &[&str]) -> Step {
        Step {
            name: "s".to_owned(),
            kind: StepKind::Case,
            case: Some(1),
            amplitudes_pct: Vec::new(),
            offset_pct: 0.0,
            frequencies_hz: Vec::new(),
            controller: "C1".to_owned(),
            rate_hz: 1000.0,
            delay_periods: 0.0,
            duration_s: None,
            bench: None,
            mismatch: BTreeMap::new(),
            faults: None,
            criteria: criteria.iter().map(|s| s.to_string()).collect(),
            note: String::new(),
        }
    }

    fn run(pairs: &[(&'static str, Option<f64>)]) -> StepRun {
        StepRun {
            metrics: pairs.iter().copied().collect(),
            figures: Vec::new(),
            mcap: None,
            detail: String::new(),
        }
    }

    #[test]
    fn verdicts_follow_the_rules() {
        let r = run(&[
            ("max_err_pct", Some(4.0)),
            ("overruns", None),
            ("stable", Some(1.0)),
        ]);
        let v = |c: &[&str]| judge(&step(c), &r);
        assert_eq!(v(&["max_err_pct < 6", "stable == true"]).0, Verdict::Pass);
        let (verdict, reason, _) = v(&["max_err_pct < 3", "stable == true"]);
        assert_eq!(verdict, Verdict::Fail);
        assert!(reason.contains("max_err_pct = 4"), "{reason}");
        assert_eq!(
            v(&["max_err_pct < 6", "overruns == 0"]).0,
            Verdict::Inconclusive
        );
        // A failure outweighs an unmeasured metric; an error outweighs both.
        assert_eq!(v(&["max_err_pct < 3", "overruns == 0"]).0, Verdict::Fail);
        let (verdict, reason, _) = v(&["max_err_pct < 3", "max_error_pct < 6"]);
        assert_eq!(verdict, Verdict::Error);
        assert!(
            reason.contains("unknown metric `max_error_pct`"),
            "{reason}"
        );
        assert_eq!(v(&["max_err_pct <"]).0, Verdict::Error);
        assert_eq!(v(&[]).0, Verdict::Inconclusive);
    }

    #[test]
    fn step_faults_are_the_emulators_fault_plan_inline_or_from_a_file() {
        let head = "[plan]\nname = \"p\"\nbench = \"bench\"\n[[step]]\nname = \"a\"\ncase = 3\ncontroller = \"C1\"\nrate_hz = 1000.0\n";
        let inline = format!("{head}faults = {{ silence = {{ from_cycle = 7, cycles = 3 }} }}\n");
        let sub = format!(
            "{head}[step.faults]\nseed = 2\n[step.faults.silence]\nfrom_cycle = 7\ncycles = 3\n"
        );
        let want = FaultPlan {
            silence: Some(plant_emulator::faults::SilenceFault {
                from_cycle: 7,
                cycles: Some(3),
                ..Default::default()
            }),
            ..FaultPlan::default()
        };
        for (text, seed) in [(inline, 0), (sub, 2)] {
            let plan = Plan::parse(&text, Path::new("dir/p.toml")).unwrap();
            let f = plan.steps[0].faults.as_ref().unwrap();
            assert_eq!(f.load(&plan.base_dir).unwrap(), FaultPlan { seed, ..want });
        }
        let file = format!("{head}faults = \"f/silence.toml\"\n");
        let plan = Plan::parse(&file, Path::new("dir/p.toml")).unwrap();
        assert_eq!(
            plan.steps[0].faults,
            Some(StepFaults::File(PathBuf::from("f/silence.toml")))
        );
        let e = plan.steps[0].faults.as_ref().unwrap().load(&plan.base_dir);
        assert!(e.unwrap_err().contains("dir/f/silence.toml"));
        let e = Plan::parse(&format!("{head}faults = 3\n"), Path::new("p.toml")).unwrap_err();
        assert!(e.to_string().contains("fault-plan table"), "{e}");
    }

    #[test]
    fn plans_parse_and_refuse_duplicates_and_unknown_keys() {
        let ok = "[plan]\nname = \"p\"\n[[step]]\nname = \"a\"\ncase = 1\ncontroller = \"C1\"\nrate_hz = 1000.0\ncriteria = [\"stable == true\"]\n";
        let plan = Plan::parse(ok, Path::new("p.toml")).unwrap();
        assert_eq!(plan.bench_of(&plan.steps[0]), BenchKind::Offline);
        let dup =
            format!("{ok}[[step]]\nname = \"a\"\ncase = 2\ncontroller = \"C2\"\nrate_hz = 1.0\n");
        let e = Plan::parse(&dup, Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.toml") && e.contains("\"a\""), "{e}");
        let typo = ok.replace("rate_hz", "rate");
        let e = Plan::parse(&typo, Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("rate"), "{e}");
        // a step without rate_hz: the error says it is required, and which keys are
        let missing = ok.replace("rate_hz = 1000.0\n", "");
        let e = Plan::parse(&missing, Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`rate_hz`") && e.contains("required in every [[step]]"),
            "{e}"
        );
    }
}
