//! The valve characterisation of a data sheet (step response, frequency response, hysteresis,
//! threshold) for whichever controller closes the loop: the stimuli a test needs ([`TestSpec`]),
//! the analysis of a run's samples into its figures ([`analyse`], the same for an offline run
//! and a bench log), and the offline runs themselves ([`run_jobs`], in parallel, results in
//! job order).
//!
//! Amplitudes and offsets are % of the valve's stroke (`ValveParams::stroke_m`, 6 mm either
//! side of the centre). Offline, the plant has no disturbance by default: a data sheet is
//! measured on a test stand without load, and the paper's d2 would hold C3 0.67 mm off its
//! set-point (11 % of the stroke), more than a small-signal step.

use std::str::FromStr;

use analysis::{
    chirp_response, frequency_response, hysteresis, step_response, threshold, ChirpConfig,
    ChirpReport, ChirpSpec, ConfigError, FrequencyConfig, FrequencyReport, HysteresisConfig,
    HysteresisReport, Samples, SineDwell, StepConfig, StepReport, ThresholdConfig, ThresholdReport,
    Unmeasured,
};
use reference::stimulus::{
    log_spaced, ChirpStimulusSpec, DwellSpec, Limits, ReversalSpec, StepSpec, TriangleSpec,
};
use reference::{Stimulus, StimulusSpec};
use serde::{Deserialize, Serialize};
use valve_model::Disturbance;

use crate::{SimConfig, Simulation};

/// A data-sheet test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Test {
    StepResponse,
    FrequencyResponse,
    Hysteresis,
    Threshold,
}

impl Test {
    pub const ALL: [Test; 4] = [
        Test::StepResponse,
        Test::FrequencyResponse,
        Test::Hysteresis,
        Test::Threshold,
    ];

    /// As JSON and test plans write it: `step_response`, `frequency_response`, ...
    pub fn name(self) -> &'static str {
        match self {
            Test::StepResponse => "step_response",
            Test::FrequencyResponse => "frequency_response",
            Test::Hysteresis => "hysteresis",
            Test::Threshold => "threshold",
        }
    }

    /// As the command line writes it: `step`, `frequency-response`, ...
    pub fn flag_name(self) -> &'static str {
        match self {
            Test::StepResponse => "step",
            Test::FrequencyResponse => "frequency-response",
            Test::Hysteresis => "hysteresis",
            Test::Threshold => "threshold",
        }
    }

    /// The amplitudes run when none are given, % of the stroke: a data sheet's small, medium
    /// and large signal (+-5, 25 and 90 %) for steps and Bode plots; a near-full slow cycle
    /// for hysteresis; for the threshold the reversals, 0.002 % (a tenth of a micrometre, one
    /// quantum of the bus's position) growing by 1.6 to 0.9 %.
    pub fn default_amplitudes_pct(self) -> Vec<f64> {
        match self {
            Test::StepResponse | Test::FrequencyResponse => vec![5.0, 25.0, 90.0],
            Test::Hysteresis => vec![90.0],
            Test::Threshold => (0..14).map(|i| 0.002 * 1.6f64.powi(i)).collect(),
        }
    }
}

/// A name that is no test.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("no test {0:?}: the tests are step, frequency-response, hysteresis and threshold")]
pub struct UnknownTest(pub String);

impl FromStr for Test {
    type Err = UnknownTest;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        Test::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(t) || k.flag_name().eq_ignore_ascii_case(t))
            .ok_or_else(|| UnknownTest(s.to_owned()))
    }
}

/// How a frequency response is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrequencyMethod {
    /// Sine dwells at log-spaced frequencies, a least-squares fit per frequency.
    #[default]
    Dwell,
    /// One linear chirp, H1 from Welch-averaged spectra.
    Chirp,
}

/// Frequencies of a frequency response per decade when none are given.
pub const FREQUENCIES_PER_DECADE: u32 = 5;
/// Lowest default frequency, Hz (below every controller's bandwidth here: C3's is ~10 Hz).
pub const LOWEST_FREQUENCY_HZ: f64 = 1.0;
/// Highest default frequency, Hz, when the rate allows it (a servo valve's Bode plot ends
/// near here).
pub const HIGHEST_FREQUENCY_HZ: f64 = 1000.0;
/// The chirp's duration, s, when it is the method.
pub const CHIRP_DURATION_S: f64 = 20.0;

/// The dwell frequencies when none are given: [`LOWEST_FREQUENCY_HZ`] to the rate's limit
/// (or [`HIGHEST_FREQUENCY_HZ`]), [`FREQUENCIES_PER_DECADE`] per decade.
pub fn default_frequencies_hz(limits: &Limits) -> Vec<f64> {
    let top = limits.max_frequency_hz().min(HIGHEST_FREQUENCY_HZ);
    log_spaced(LOWEST_FREQUENCY_HZ, top, FREQUENCIES_PER_DECADE)
}

/// One test as requested: its stimulus parameters (the loop is the [`SimConfig`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TestSpec {
    pub test: Test,
    /// % of the stroke, one run each; for the threshold, the reversal amplitudes of its one run.
    pub amplitudes_pct: Vec<f64>,
    /// % of the stroke, the centre of every stimulus.
    pub offset_pct: f64,
    /// The dwell frequencies (frequency response); `None`: [`default_frequencies_hz`].
    pub frequencies_hz: Option<Vec<f64>>,
    pub method: FrequencyMethod,
}

impl TestSpec {
    /// The test with its default amplitudes, no offset and the default frequencies.
    pub fn new(test: Test) -> Self {
        Self {
            test,
            amplitudes_pct: test.default_amplitudes_pct(),
            offset_pct: 0.0,
            frequencies_hz: None,
            method: FrequencyMethod::Dwell,
        }
    }

    /// The runs the test needs at these limits, each with its stimulus checked. Errors name
    /// the amplitude (or the field) and the limit.
    pub fn runs(&self, limits: &Limits) -> Result<Vec<PlannedRun>, CharacteriseError> {
        let bad = |what: String, problem: String| CharacteriseError::Stimulus { what, problem };
        if self.amplitudes_pct.is_empty() {
            return Err(bad("amplitudes_pct".into(), "no amplitude to run".into()));
        }
        if !self.offset_pct.is_finite() {
            return Err(bad(
                format!("offset {} %", self.offset_pct),
                "must be finite".into(),
            ));
        }
        for &a in &self.amplitudes_pct {
            let reach = a.abs() + self.offset_pct.abs();
            if !(a.is_finite() && a > 0.0) {
                return Err(bad(
                    format!("amplitude {a} %"),
                    "must be finite and > 0".into(),
                ));
            }
            if reach > 100.0 {
                return Err(bad(
                    format!("amplitude {a} %"),
                    format!(
                        "|offset| + amplitude = {reach} % of the stroke is beyond the stroke \
                         ({} m, the valve's stroke_m, is 100 %)",
                        limits.stroke_m
                    ),
                ));
            }
        }
        let m = |pct: f64| pct / 100.0 * limits.stroke_m;
        let offset_m = m(self.offset_pct);
        let specs: Vec<(Option<f64>, StimulusSpec)> = match self.test {
            Test::Threshold => vec![(
                None,
                StimulusSpec::Reversals(ReversalSpec::new(
                    offset_m,
                    self.amplitudes_pct.iter().map(|&a| m(a)).collect(),
                )),
            )],
            _ => self
                .amplitudes_pct
                .iter()
                .map(|&a| (Some(a), self.stimulus(m(a), offset_m, limits)))
                .collect(),
        };
        specs
            .into_iter()
            .map(|(amplitude_pct, spec)| {
                let built = spec.build(limits).map_err(|e| {
                    bad(
                        amplitude_pct
                            .map_or("reversals".to_owned(), |a| format!("amplitude {a} %")),
                        e.to_string(),
                    )
                })?;
                Ok(PlannedRun {
                    amplitude_pct,
                    stimulus: spec,
                    built,
                })
            })
            .collect()
    }

    fn stimulus(&self, amplitude_m: f64, offset_m: f64, limits: &Limits) -> StimulusSpec {
        match (self.test, self.method) {
            (Test::StepResponse, _) => StimulusSpec::Step(StepSpec::new(amplitude_m, offset_m)),
            (Test::FrequencyResponse, FrequencyMethod::Dwell) => {
                StimulusSpec::SineDwells(DwellSpec::new(
                    amplitude_m,
                    offset_m,
                    self.frequencies_hz
                        .clone()
                        .unwrap_or_else(|| default_frequencies_hz(limits)),
                ))
            }
            (Test::FrequencyResponse, FrequencyMethod::Chirp) => {
                let band = self
                    .frequencies_hz
                    .clone()
                    .unwrap_or_else(|| default_frequencies_hz(limits));
                let lo = band.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = band.iter().copied().fold(0.0, f64::max);
                StimulusSpec::Chirp(ChirpStimulusSpec::new(
                    amplitude_m,
                    offset_m,
                    lo,
                    hi,
                    CHIRP_DURATION_S,
                ))
            }
            (Test::Hysteresis, _) => {
                StimulusSpec::Triangle(TriangleSpec::new(amplitude_m, offset_m))
            }
            (Test::Threshold, _) => unreachable!("the threshold is one run of reversals"),
        }
    }
}

/// One run of a test: its label amplitude (none for the threshold's sweep) and its stimulus.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun {
    pub amplitude_pct: Option<f64>,
    pub stimulus: StimulusSpec,
    pub built: Stimulus,
}

/// A characterisation that cannot be set up or analysed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CharacteriseError {
    #[error("{what}: {problem}")]
    Stimulus { what: String, problem: String },
    #[error("{0}")]
    Sim(String),
    #[error("analysis: {0}")]
    Analysis(#[from] ConfigError),
    #[error("samples: {0}")]
    Samples(String),
}

/// One run's samples, one pair per control cycle at t0 + k T, and whether it stopped early.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    pub t0_s: f64,
    pub period_s: f64,
    pub reference_m: Vec<f64>,
    pub position_m: Vec<f64>,
    /// The run ended before its planned end (diverged offline; safe state, lost or missing
    /// cycles on the bench): the figures are of what was measured, marked incomplete.
    pub ended_early: bool,
}

/// A test's figures, as the analysis gives them (serialised with its stable keys).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Figures {
    Step(StepReport),
    Frequency(FrequencyReport),
    Chirp(ChirpReport),
    Hysteresis(HysteresisReport),
    Threshold(ThresholdReport),
}

/// The figures a test-plan criterion may name, with what they are.
pub const FIGURES: [(&str, &str); 10] = [
    (
        "bandwidth_3db_hz",
        "frequency response: where the gain falls 3 dB below 0 dB, Hz",
    ),
    (
        "phase_90_hz",
        "frequency response: where the phase lag reaches 90 deg, Hz",
    ),
    ("rise_time_s", "step response: 10-90 % rise, s (worst step)"),
    (
        "response_time_90_s",
        "step response: from the step to 90 %, s (worst step)",
    ),
    (
        "overshoot_pct",
        "step response: overshoot, % of the step (worst step)",
    ),
    (
        "settling_time_s",
        "step response: to within 2 % for good, s (worst step)",
    ),
    (
        "steady_state_error_pct",
        "step response: position minus set-point at the end of the plateau, % of the step",
    ),
    (
        "hysteresis_pct",
        "hysteresis: widest gap between rising and falling branches, % of the stroke",
    ),
    (
        "threshold_pct",
        "threshold: smallest reversal that moves the spool by 10 % of it, % of the stroke",
    ),
    (
        "incomplete",
        "1 when the run ended early (the figures are of what was measured), else 0",
    ),
];

fn why(unmeasured: &Unmeasured, key: &str) -> String {
    unmeasured
        .get(key)
        .map_or_else(|| format!("`{key}` was not measured"), ToString::to_string)
}

impl Figures {
    /// Why each missing figure is missing.
    pub fn unmeasured(&self) -> &Unmeasured {
        match self {
            Figures::Step(r) => &r.unmeasured,
            Figures::Frequency(r) => &r.unmeasured,
            Figures::Chirp(r) => &r.unmeasured,
            Figures::Hysteresis(r) => &r.unmeasured,
            Figures::Threshold(r) => &r.unmeasured,
        }
    }

    /// Whether the analysis judged only part of the run.
    pub fn incomplete(&self) -> bool {
        match self {
            Figures::Step(r) => r.coverage.incomplete,
            Figures::Frequency(r) => r.coverage.incomplete,
            Figures::Chirp(r) => r.coverage.incomplete,
            Figures::Hysteresis(r) => r.coverage.incomplete,
            Figures::Threshold(r) => r.coverage.incomplete,
        }
    }

    /// A figure of [`FIGURES`]: `None` when this test has no such figure, `Some(Err(why))`
    /// when it has but could not be measured (the analysis's sentence).
    pub fn figure(&self, key: &str) -> Option<Result<f64, String>> {
        if key == "incomplete" {
            return Some(Ok(f64::from(u8::from(self.incomplete()))));
        }
        let value = match (self, key) {
            (Figures::Frequency(r), "bandwidth_3db_hz") => r.bandwidth_3db_hz,
            (Figures::Frequency(r), "phase_90_hz") => r.phase_90_hz,
            (Figures::Chirp(r), "bandwidth_3db_hz") => r.bandwidth_3db_hz,
            (Figures::Chirp(r), "phase_90_hz") => r.phase_90_hz,
            (Figures::Step(r), "rise_time_s") => r.rise_time_s,
            (Figures::Step(r), "response_time_90_s") => r.response_time_90_s,
            (Figures::Step(r), "overshoot_pct") => r.overshoot_pct,
            (Figures::Step(r), "settling_time_s") => r.settling_time_s,
            (Figures::Step(r), "steady_state_error_pct") => r.steady_state_error_pct,
            (Figures::Hysteresis(r), "hysteresis_pct") => r.hysteresis_pct,
            (Figures::Threshold(r), "threshold_pct") => r.threshold_pct,
            _ => return None,
        };
        Some(value.ok_or_else(|| why(self.unmeasured(), key)))
    }
}

/// The samples from `from_s` on (the stimulus proper, after the approach to its offset).
fn samples_from<'a>(trace: &'a Trace, from_s: f64) -> Result<Samples<'a>, CharacteriseError> {
    let k0 = (((from_s - trace.t0_s) / trace.period_s).ceil().max(0.0) as usize)
        .min(trace.reference_m.len());
    let s = Samples::new(
        trace.t0_s + k0 as f64 * trace.period_s,
        trace.period_s,
        &trace.reference_m[k0..],
        &trace.position_m[k0..],
    )
    .map_err(|e| CharacteriseError::Samples(e.to_string()))?;
    Ok(if trace.ended_early {
        s.ended_early()
    } else {
        s
    })
}

/// The figures of `test` from a run of `stimulus`: the same function judges an offline run and
/// a bench log. `stroke_m` is what hysteresis and threshold are % of.
pub fn analyse(
    test: Test,
    stimulus: &Stimulus,
    trace: &Trace,
    stroke_m: f64,
) -> Result<Figures, CharacteriseError> {
    let whole = samples_from(trace, f64::NEG_INFINITY)?;
    let proper = samples_from(trace, stimulus.measure_from_s())?;
    Ok(match test {
        Test::StepResponse => Figures::Step(step_response(&proper, &StepConfig::default())?),
        Test::FrequencyResponse => match stimulus.chirp() {
            Some(c) => Figures::Chirp(chirp_response(
                &whole,
                &ChirpSpec {
                    start_s: c.start_s,
                    duration_s: c.duration_s,
                    f_start_hz: c.f_start_hz,
                    f_end_hz: c.f_end_hz,
                },
                &ChirpConfig::default(),
            )?),
            None => Figures::Frequency(frequency_response(
                &whole,
                &sine_dwells(stimulus),
                &FrequencyConfig::default(),
            )?),
        },
        Test::Hysteresis => {
            Figures::Hysteresis(hysteresis(&proper, &HysteresisConfig::new(stroke_m))?)
        }
        Test::Threshold => Figures::Threshold(threshold(&proper, &ThresholdConfig::new(stroke_m))?),
    })
}

/// A stimulus's dwells as the analysis takes them.
pub fn sine_dwells(stimulus: &Stimulus) -> Vec<SineDwell> {
    stimulus
        .dwells()
        .iter()
        .map(|d| SineDwell {
            frequency_hz: d.frequency_hz,
            start_s: d.start_s,
            settling_cycles: d.settling_cycles,
            cycles: d.cycles,
        })
        .collect()
}

/// The loop a characterisation runs offline: `controller` at `rate_hz` with `delay_periods`,
/// Table 2 on both sides, no disturbance (see the module docs); the stimulus is set per run.
pub fn offline_loop(
    controller: controllers::ControllerKind,
    rate_hz: f64,
    delay_periods: f64,
) -> SimConfig {
    SimConfig {
        controller,
        rate_hz,
        delay_periods,
        disturbance: Disturbance::NONE,
        ..SimConfig::default()
    }
}

/// One offline run of a test.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    pub base: SimConfig,
    pub test: Test,
    pub run: PlannedRun,
}

/// The jobs of every loop x test: loops outermost, then tests, then amplitudes. A stimulus the
/// loop cannot carry is an error naming the loop and the amplitude.
pub fn plan_jobs(loops: &[SimConfig], tests: &[TestSpec]) -> Result<Vec<Job>, CharacteriseError> {
    let mut jobs = Vec::new();
    for base in loops {
        for spec in tests {
            let context = |e: CharacteriseError| {
                CharacteriseError::Sim(format!(
                    "{} {} at {} Hz, delay {}: {e}",
                    spec.test.flag_name(),
                    base.controller,
                    base.rate_hz,
                    base.delay_periods
                ))
            };
            base.timing()
                .map_err(|e| context(CharacteriseError::Sim(e.to_string())))?;
            for run in spec.runs(&base.stimulus_limits()).map_err(context)? {
                jobs.push(Job {
                    base: base.clone(),
                    test: spec.test,
                    run,
                });
            }
        }
    }
    Ok(jobs)
}

/// What one run of a test produced: where and how it ran, and its figures (JSON: the analysis's
/// stable keys beside these).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TestResult {
    pub test: Test,
    pub controller: String,
    pub rate_hz: f64,
    pub delay_periods: f64,
    /// "offline" (the simulation) or "bench".
    pub bench: &'static str,
    /// % of the stroke (null for the threshold's sweep of reversals).
    pub amplitude_pct: Option<f64>,
    pub offset_pct: f64,
    pub stimulus: StimulusSpec,
    pub cycles_planned: u64,
    pub cycles_run: u64,
    /// Why the run ended before its planned end, if it did.
    pub stopped_early: Option<String>,
    /// The bench run's log.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mcap: Option<std::path::PathBuf>,
    #[serde(flatten)]
    pub figures: Figures,
    /// The samples the figures come from (for the plots).
    #[serde(skip)]
    pub trace: Trace,
}

/// Runs one job offline and analyses it.
pub fn run_job(job: &Job) -> Result<TestResult, CharacteriseError> {
    let cfg = SimConfig {
        stimulus: Some(job.run.stimulus.clone()),
        duration_s: Some(job.run.built.duration_s()),
        ..job.base.clone()
    };
    let sim_err = |e: String| CharacteriseError::Sim(e);
    let controller = cfg.build_controller().map_err(|e| sim_err(e.to_string()))?;
    let planned = cfg.cycles();
    let outcome = Simulation::new(&cfg, controller, 1)
        .map_err(|e| sim_err(e.to_string()))?
        .run();
    let timing = cfg.timing().map_err(|e| sim_err(e.to_string()))?;
    let trace = Trace {
        t0_s: 0.0,
        period_s: timing.period_s(),
        reference_m: outcome.trace.iter().map(|s| s.ref_position_m).collect(),
        position_m: outcome.trace.iter().map(|s| s.position_m).collect(),
        ended_early: outcome.diverged.is_some(),
    };
    let stroke_m = cfg.nominal_params.stroke_m;
    let figures = analyse(job.test, &job.run.built, &trace, stroke_m)?;
    Ok(TestResult {
        test: job.test,
        controller: cfg.controller.name().to_owned(),
        rate_hz: cfg.rate_hz,
        delay_periods: cfg.delay_periods,
        bench: "offline",
        amplitude_pct: job.run.amplitude_pct,
        offset_pct: 100.0 * job.run.built.offset_m() / stroke_m,
        stimulus: job.run.stimulus.clone(),
        cycles_planned: planned,
        cycles_run: outcome.cycles_run,
        stopped_early: outcome.diverged,
        mcap: None,
        figures,
        trace,
    })
}

/// Every job on `threads` workers (the simulations are independent and deterministic: the
/// results are those of a serial run, in job order).
pub fn run_jobs(jobs: &[Job], threads: usize) -> Vec<Result<TestResult, CharacteriseError>> {
    crate::parallel::map_in_order(jobs, threads, run_job)
}
