//! The valve-characterisation stimuli beside the paper's cases: steps, sine dwells, a chirp, a
//! slow triangle, small reversals and a user trajectory from a CSV file. A [`StimulusSpec`] is
//! the serialisable request (TOML, JSON, a command line); [`StimulusSpec::build`] checks it
//! against the valve's stroke and the loop's rate and makes the [`Stimulus`] that is sampled.
//!
//! Every stimulus has the analytic derivatives the backstepping law needs: it is a sum of level
//! changes blended with the C3 polynomial S (steps, reversals, the approach to an offset),
//! polylines whose corners are rounded with S (the triangle, the CSV file), and sines whose
//! amplitude fades in and out with S (dwells, the chirp). Each starts at 0 at rest (the spool
//! does), rests [`LEAD_S`], then moves to its offset if it has one.
//!
//! What the smoothing costs: a blended step of width w rises 10-90 % in
//! [`STEP_RISE_PER_WIDTH`] w (0.44 w: 2.2 ms at the default 5 ms). A loop with feedforward of
//! the reference's derivatives (C1, C2 and the variants) follows that ramp, so its measured rise
//! time is at least that of the stimulus; a loop without (C3) adds it to its own in quadrature,
//! roughly (a 33 ms first-order rise gains less than 0.2 ms: `tests::smoothing_cost`).

mod build;
pub mod csv;
pub mod shape;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::blend;
use crate::sample::RefSample;
use build::{
    build_chirp, build_csv, build_dwells, build_reversals, build_step, build_triangle, Check,
};
use shape::{sample_dwells, sample_moves, ChirpSegment, Derivs, DwellSegment, Move, Polyline};

/// Highest frequency a stimulus may carry, as a fraction of the Nyquist frequency: 0.2, i.e.
/// ten samples per period. The reference reaches the loop sampled and held, so at f the
/// sampled sine is already sinc(f / f_s) smaller and pi f / f_s behind (-0.14 dB and 18 deg at
/// a fifth of Nyquist); above it the figures would describe the sampling more than the valve.
pub const MAX_FREQUENCY_FRACTION_OF_NYQUIST: f64 = 0.2;
/// Shortest blend (step, reversal, corner, fade) in control periods: the law sees a blend
/// through its samples, and below two a step's jerk falls between them.
pub const MIN_BLEND_PERIODS: f64 = 2.0;
/// Longest stimulus, s (the bench's longest run).
pub const MAX_DURATION_S: f64 = 3600.0;
/// Most frequencies, amplitudes or cycles a stimulus lists.
pub const MAX_ITEMS: usize = 1000;

/// Rest at 0 before anything moves, s: the observers' start-up (the run metrics leave out the
/// first 0.1 s for the same reason).
pub const LEAD_S: f64 = 0.1;
/// Duration of the blended move from the centre to an offset, s (6 mm at 26 mm/s peak).
pub const APPROACH_S: f64 = 0.5;
/// Rest at the offset before the stimulus proper, s.
pub const APPROACH_REST_S: f64 = 0.3;
/// 10-90 % rise of a blended step, per unit of its width (S crosses 0.1 at x = 0.2786).
pub const STEP_RISE_PER_WIDTH: f64 = 0.442_8;

fn default_step_hold_s() -> f64 {
    // the slowest loop here (C1-pred at 1 kHz, a lightly damped 17 rad/s mode) settles within
    // it to 2 %, and its last 10 % is the step analysis's evidence of a steady state
    1.0
}
fn default_step_rest_s() -> f64 {
    0.3
}
fn default_transition_s() -> f64 {
    // small against any loop's rise time (C3: 33 ms), five periods at the bench's 1 kHz
    0.005
}
fn default_settle_s() -> f64 {
    // ~10 time constants of the slowest loop mode that a dwell excites (C3: 1/67 s); the
    // least-squares drift term absorbs what is left
    0.3
}
fn default_fit_s() -> f64 {
    0.2
}
fn default_min_fit_cycles() -> u32 {
    2
}
fn default_fade_s() -> f64 {
    0.05
}
fn default_chirp_rest_s() -> f64 {
    // one Welch segment at the analysis's default 1 Hz resolution on either side
    1.0
}
fn default_chirp_fade_s() -> f64 {
    0.1
}
fn default_triangle_period_s() -> f64 {
    // slow: at +-90 % of 6 mm the slope is 1.1 mm/s, so a loop lagging 15 ms (C3) widens the
    // loop by 2 v lag = 0.5 % of the stroke; ISO 10770-1's hysteresis cycle is as slow
    20.0
}
fn default_triangle_cycles() -> u32 {
    2
}
fn default_corner_s() -> f64 {
    crate::DEFAULT_CORNER_WIDTH_S
}
fn default_reversal_hold_s() -> f64 {
    0.2
}

/// Steps from an offset to offset + amplitude and back, each blended over `transition_s` and
/// held `hold_s`, after a rest of `rest_s` at the offset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    /// Height of the step, m (negative: down first).
    pub amplitude_m: f64,
    #[serde(default)]
    pub offset_m: f64,
    #[serde(default = "default_step_hold_s")]
    pub hold_s: f64,
    #[serde(default = "default_step_rest_s")]
    pub rest_s: f64,
    #[serde(default = "default_transition_s")]
    pub transition_s: f64,
}

/// A sine dwell at each frequency, in the order given: per dwell the amplitude fades in over
/// `fade_s` (at most a period), the loop settles for `settle_s` (at least one period, the fade
/// included), `fit_s` (at least `min_fit_cycles` periods) are for the fit, and the amplitude
/// fades out over `fade_s`; the next dwell starts where it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DwellSpec {
    pub amplitude_m: f64,
    #[serde(default)]
    pub offset_m: f64,
    pub frequencies_hz: Vec<f64>,
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    #[serde(default = "default_fit_s")]
    pub fit_s: f64,
    #[serde(default = "default_min_fit_cycles")]
    pub min_fit_cycles: u32,
    #[serde(default = "default_fade_s")]
    pub fade_s: f64,
}

/// A linear chirp from `f_start_hz` to `f_end_hz` over `duration_s`, faded in and out over
/// `fade_s`, with a rest of `rest_s` before and after (one Welch segment of the analysis).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChirpStimulusSpec {
    pub amplitude_m: f64,
    #[serde(default)]
    pub offset_m: f64,
    pub f_start_hz: f64,
    pub f_end_hz: f64,
    pub duration_s: f64,
    #[serde(default = "default_chirp_rest_s")]
    pub rest_s: f64,
    #[serde(default = "default_chirp_fade_s")]
    pub fade_s: f64,
}

/// A slow triangle offset -> +amplitude -> -amplitude -> ... -> offset: a quarter period up,
/// `cycles` full periods, a quarter period back; corners rounded over `corner_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangleSpec {
    pub amplitude_m: f64,
    #[serde(default)]
    pub offset_m: f64,
    #[serde(default = "default_triangle_period_s")]
    pub period_s: f64,
    #[serde(default = "default_triangle_cycles")]
    pub cycles: u32,
    #[serde(default = "default_corner_s")]
    pub corner_s: f64,
}

/// Small reversals around an offset: for each amplitude a (growing), offset -> +a -> offset ->
/// -a -> offset, each move blended over `transition_s` and each level held `hold_s`, so every
/// reversal has amplitude exactly a and starts from a taken-up play.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReversalSpec {
    #[serde(default)]
    pub offset_m: f64,
    pub amplitudes_m: Vec<f64>,
    #[serde(default = "default_reversal_hold_s")]
    pub hold_s: f64,
    #[serde(default = "default_transition_s")]
    pub transition_s: f64,
}

/// A user trajectory: the points of a CSV file ([`csv`]) joined by straight lines, every corner
/// rounded over `corner_s` with the blend the cases use, so that its velocity, acceleration and
/// jerk are analytic (the polyline convolved with S'(t/w)/w: within a corner's window the
/// reference departs from the line by at most 35/512 |dv| w; elsewhere it is the line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CsvSpec {
    pub path: PathBuf,
    #[serde(default = "default_corner_s")]
    pub corner_s: f64,
}

/// A stimulus as requested: `kind = "step" | "sine_dwells" | "chirp" | "triangle" |
/// "reversals" | "csv"` and its fields, lengths in m and times in s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StimulusSpec {
    Step(StepSpec),
    SineDwells(DwellSpec),
    Chirp(ChirpStimulusSpec),
    Triangle(TriangleSpec),
    Reversals(ReversalSpec),
    Csv(CsvSpec),
}

impl StepSpec {
    /// A step of `amplitude_m` from `offset_m` and back, the other fields their defaults.
    pub fn new(amplitude_m: f64, offset_m: f64) -> Self {
        Self {
            amplitude_m,
            offset_m,
            hold_s: default_step_hold_s(),
            rest_s: default_step_rest_s(),
            transition_s: default_transition_s(),
        }
    }
}

impl DwellSpec {
    /// Dwells of `amplitude_m` around `offset_m` at `frequencies_hz`, the rest defaults.
    pub fn new(amplitude_m: f64, offset_m: f64, frequencies_hz: Vec<f64>) -> Self {
        Self {
            amplitude_m,
            offset_m,
            frequencies_hz,
            settle_s: default_settle_s(),
            fit_s: default_fit_s(),
            min_fit_cycles: default_min_fit_cycles(),
            fade_s: default_fade_s(),
        }
    }
}

impl ChirpStimulusSpec {
    /// A chirp of `amplitude_m` around `offset_m` over the band in `duration_s`, the rests and
    /// fades their defaults.
    pub fn new(
        amplitude_m: f64,
        offset_m: f64,
        f_start_hz: f64,
        f_end_hz: f64,
        duration_s: f64,
    ) -> Self {
        Self {
            amplitude_m,
            offset_m,
            f_start_hz,
            f_end_hz,
            duration_s,
            rest_s: default_chirp_rest_s(),
            fade_s: default_chirp_fade_s(),
        }
    }
}

impl TriangleSpec {
    /// A slow triangle of `amplitude_m` around `offset_m`, the rest defaults.
    pub fn new(amplitude_m: f64, offset_m: f64) -> Self {
        Self {
            amplitude_m,
            offset_m,
            period_s: default_triangle_period_s(),
            cycles: default_triangle_cycles(),
            corner_s: default_corner_s(),
        }
    }
}

impl ReversalSpec {
    /// Reversals of `amplitudes_m` around `offset_m`, the rest defaults.
    pub fn new(offset_m: f64, amplitudes_m: Vec<f64>) -> Self {
        Self {
            offset_m,
            amplitudes_m,
            hold_s: default_reversal_hold_s(),
            transition_s: default_transition_s(),
        }
    }
}

/// What a stimulus must keep within: the valve's stroke (the set-point's range either side of
/// the centre) and the loop's rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// m (valve-model's `ValveParams::stroke_m`).
    pub stroke_m: f64,
    pub rate_hz: f64,
}

impl Limits {
    /// [`MAX_FREQUENCY_FRACTION_OF_NYQUIST`] of rate / 2.
    pub fn max_frequency_hz(&self) -> f64 {
        MAX_FREQUENCY_FRACTION_OF_NYQUIST * 0.5 * self.rate_hz
    }

    /// [`MIN_BLEND_PERIODS`] periods.
    pub fn min_blend_s(&self) -> f64 {
        MIN_BLEND_PERIODS / self.rate_hz
    }
}

/// A stimulus that cannot be made; names the field (or the file and line) and the limit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StimulusError {
    #[error("stimulus `{field}` = {value}: {rule}")]
    Field {
        field: String,
        value: f64,
        rule: String,
    },
    #[error("stimulus limits: {0}")]
    Limits(String),
    #[error("trajectory file {}, line {line}: {problem}", path.display())]
    Csv {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    #[error("trajectory file {}: {problem}", path.display())]
    File { path: PathBuf, problem: String },
}

/// One sine dwell as the frequency-response analysis takes it (`analysis::SineDwell`'s fields):
/// a sine of `frequency_hz` from `start_s` for `settling_cycles + cycles` periods.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Dwell {
    pub frequency_hz: f64,
    pub start_s: f64,
    pub settling_cycles: u32,
    pub cycles: u32,
}

/// The chirp as the chirp analysis takes it (`analysis::ChirpSpec`'s fields).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ChirpWindow {
    pub start_s: f64,
    pub duration_s: f64,
    pub f_start_hz: f64,
    pub f_end_hz: f64,
}

/// A checked stimulus, ready to sample: the sum of its pieces.
#[derive(Debug, Clone, PartialEq)]
pub struct Stimulus {
    kind: &'static str,
    moves: Vec<Move>,
    polyline: Option<Polyline>,
    dwell_segments: Vec<DwellSegment>,
    dwells: Vec<Dwell>,
    chirp: Option<ChirpSegment>,
    offset_m: f64,
    measure_from_s: f64,
    duration_s: f64,
}

impl StimulusSpec {
    /// Short name of the kind, as in the TOML.
    pub fn kind(&self) -> &'static str {
        match self {
            StimulusSpec::Step(_) => "step",
            StimulusSpec::SineDwells(_) => "sine_dwells",
            StimulusSpec::Chirp(_) => "chirp",
            StimulusSpec::Triangle(_) => "triangle",
            StimulusSpec::Reversals(_) => "reversals",
            StimulusSpec::Csv(_) => "csv",
        }
    }

    /// The checked stimulus; a CSV file is read here.
    pub fn build(&self, limits: &Limits) -> Result<Stimulus, StimulusError> {
        if !(limits.stroke_m.is_finite() && limits.stroke_m > 0.0) {
            return Err(StimulusError::Limits(format!(
                "stroke_m {} must be finite and > 0",
                limits.stroke_m
            )));
        }
        if !(limits.rate_hz.is_finite() && limits.rate_hz > 0.0) {
            return Err(StimulusError::Limits(format!(
                "rate_hz {} must be finite and > 0",
                limits.rate_hz
            )));
        }
        let c = Check { limits };
        let s = match self {
            StimulusSpec::Step(s) => build_step(&c, s)?,
            StimulusSpec::SineDwells(s) => build_dwells(&c, s)?,
            StimulusSpec::Chirp(s) => build_chirp(&c, s)?,
            StimulusSpec::Triangle(s) => build_triangle(&c, s)?,
            StimulusSpec::Reversals(s) => build_reversals(&c, s)?,
            StimulusSpec::Csv(s) => build_csv(&c, s)?,
        };
        if !(s.duration_s.is_finite() && s.duration_s <= MAX_DURATION_S) {
            return Check::fail(
                "duration",
                s.duration_s,
                format!("the stimulus lasts longer than {MAX_DURATION_S} s, the longest run"),
            );
        }
        Ok(s)
    }
}

impl Stimulus {
    fn new(kind: &'static str, offset_m: f64, measure_from_s: f64, duration_s: f64) -> Self {
        Self {
            kind,
            moves: Vec::new(),
            polyline: None,
            dwell_segments: Vec::new(),
            dwells: Vec::new(),
            chirp: None,
            offset_m,
            measure_from_s,
            duration_s,
        }
    }

    /// The kind it was made from (`StimulusSpec::kind`).
    pub fn kind(&self) -> &'static str {
        self.kind
    }

    /// Its length, s: a run of it lasts this long.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Where the stimulus proper starts (after the lead rest and the approach to the offset):
    /// an analysis of the run should take its samples from here.
    pub fn measure_from_s(&self) -> f64 {
        self.measure_from_s
    }

    pub fn offset_m(&self) -> f64 {
        self.offset_m
    }

    /// The sine dwells, in time order (empty unless `sine_dwells`).
    pub fn dwells(&self) -> &[Dwell] {
        &self.dwells
    }

    /// The chirp (only for `chirp`).
    pub fn chirp(&self) -> Option<ChirpWindow> {
        self.chirp.map(|c| ChirpWindow {
            start_s: c.start_s,
            duration_s: c.duration_s,
            f_start_hz: c.f_start_hz,
            f_end_hz: c.f_end_hz,
        })
    }

    /// The stimulus and its first three derivatives at t. Allocates nothing.
    pub fn sample(&self, t_s: f64) -> RefSample {
        let mut d: Derivs = sample_moves(&self.moves, t_s);
        let mut add = |x: Derivs| {
            for i in 0..4 {
                d[i] += x[i];
            }
        };
        if let Some(p) = &self.polyline {
            add(p.sample(t_s));
        }
        if !self.dwell_segments.is_empty() {
            add(sample_dwells(&self.dwell_segments, t_s));
        }
        if let Some(c) = &self.chirp {
            add(c.sample(t_s));
        }
        RefSample {
            t_s,
            position_m: d[0],
            vel_m_s: d[1],
            acc_m_s2: d[2],
            jerk_m_s3: d[3],
        }
    }
}

/// Frequencies from `from_hz` to `to_hz` (both included), `per_decade` per decade, log-spaced
/// (the last one exactly `to_hz`).
pub fn log_spaced(from_hz: f64, to_hz: f64, per_decade: u32) -> Vec<f64> {
    if !(from_hz > 0.0 && to_hz >= from_hz && per_decade > 0) {
        return Vec::new();
    }
    let decades = (to_hz / from_hz).log10();
    let n = (decades * f64::from(per_decade)).round() as usize;
    if n == 0 {
        return vec![from_hz];
    }
    (0..=n)
        .map(|i| from_hz * 10f64.powf(decades * i as f64 / n as f64))
        .collect()
}

/// The 10-90 % rise of a step blended over `width_s` (what a loop that follows the reference
/// exactly would show).
pub fn step_rise_time_s(width_s: f64) -> f64 {
    (blend::crossing(0.9) - blend::crossing(0.1)) * width_s
}

#[cfg(test)]
mod tests;
