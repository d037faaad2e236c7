//! The figures of a characterisation, one per test, controller, rate and delay with a curve
//! per amplitude: the Bode plot, the step responses, the hysteresis loop (the threshold has
//! its table of reversals, no figure).

use std::path::{Path, PathBuf};

use anyhow::Context;
use sim::characterise::{Figures, Test, TestResult};

use crate::figures::characterise::{bode, hysteresis_loop, palette, step_responses, BodeCurve};
use crate::figures::Series;

/// One figure: its file stem, its caption, the SVG and the runs it shows (indices into the
/// results).
#[derive(Debug, Clone)]
pub struct Figure {
    pub stem: String,
    pub caption: String,
    pub svg: String,
    pub runs: Vec<usize>,
}

fn amplitude_label(r: &TestResult) -> String {
    r.amplitude_pct
        .map_or("reversals".to_owned(), |a| format!("+-{a} %"))
}

/// The figures of `results`, grouped by test, controller, rate, delay and bench in the order
/// met.
pub fn figures(results: &[TestResult]) -> anyhow::Result<Vec<Figure>> {
    type Key = (Test, String, u64, u64, &'static str);
    let mut groups: Vec<(Key, Vec<usize>)> = Vec::new();
    for (i, r) in results.iter().enumerate() {
        let key = (
            r.test,
            r.controller.clone(),
            r.rate_hz.to_bits(),
            r.delay_periods.to_bits(),
            r.bench,
        );
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(i),
            None => groups.push((key, vec![i])),
        }
    }
    let mut out = Vec::new();
    for ((test, controller, rate, delay, bench), runs) in groups {
        let (rate, delay) = (f64::from_bits(rate), f64::from_bits(delay));
        let title = format!("{controller} at {rate} Hz, delay {delay} ({bench})");
        let stem_of = |what: &str| {
            format!("{what}_{controller}_{rate}Hz_delay{delay}_{bench}").replace(['/', ' '], "_")
        };
        let picked: Vec<&TestResult> = runs.iter().map(|&i| &results[i]).collect();
        let figure = match test {
            Test::FrequencyResponse => Some((
                stem_of("bode"),
                format!("Frequency response, {title}: gain and phase of the position over the set-point, one curve per amplitude"),
                bode(&title, &bode_curves(&picked))?,
            )),
            Test::StepResponse => {
                let (set_point, curves) = step_curves(&picked);
                Some((
                    stem_of("steps"),
                    format!("Step responses, {title}: the first step of each run, % of the step against the time from it"),
                    step_responses(&title, &set_point, &curves)?,
                ))
            }
            Test::Hysteresis => {
                let (branches, gaps) = loop_curves(&picked);
                Some((
                    stem_of("hysteresis"),
                    format!("Hysteresis, {title}: the mean rising and falling branches and the gap between them"),
                    hysteresis_loop(&title, &branches, &gaps)?,
                ))
            }
            Test::Threshold => None,
        };
        if let Some((stem, caption, svg)) = figure {
            out.push(Figure {
                stem,
                caption,
                svg,
                runs,
            });
        }
    }
    Ok(out)
}

fn bode_curves(runs: &[&TestResult]) -> Vec<BodeCurve> {
    runs.iter()
        .map(|r| BodeCurve {
            label: amplitude_label(r),
            points: match &r.figures {
                Figures::Frequency(f) => f
                    .points
                    .iter()
                    .filter_map(|p| Some((p.frequency_hz, p.gain_db?, p.phase_deg?)))
                    .collect(),
                Figures::Chirp(c) => c
                    .points
                    .iter()
                    .map(|p| (p.frequency_hz, p.gain_db, p.phase_deg))
                    .collect(),
                _ => Vec::new(),
            },
        })
        .collect()
}

/// The first step of each run, % of its step against the time from it, and the set-point's
/// own (the same for every amplitude).
fn step_curves(runs: &[&TestResult]) -> (Series, Vec<Series>) {
    let mut set_point = Vec::new();
    let mut curves = Vec::new();
    // long enough to see every curve settle (three times the slowest settling), the whole
    // window when one did not settle
    let span_s = runs
        .iter()
        .map(|r| match &r.figures {
            Figures::Step(rep) => rep
                .steps
                .first()
                .and_then(|s| s.settling_time_s)
                .map_or(f64::INFINITY, |t| (3.0 * t).max(0.05)),
            _ => 0.0,
        })
        .fold(0.0, f64::max);
    for (i, r) in runs.iter().enumerate() {
        let Figures::Step(rep) = &r.figures else {
            continue;
        };
        let Some(step) = rep.steps.first() else {
            continue;
        };
        let t = &r.trace;
        let span = step.to_m - step.from_m;
        let from_s = step.step_at_s - 0.02;
        let mut pos = Vec::new();
        for (k, (&y, &x)) in t.position_m.iter().zip(&t.reference_m).enumerate() {
            let tk = t.t0_s + k as f64 * t.period_s;
            if tk < from_s || tk > step.window_end_s.min(step.step_at_s + span_s) {
                continue;
            }
            pos.push((tk - step.step_at_s, 100.0 * (y - step.from_m) / span));
            if i == 0 {
                set_point.push((tk - step.step_at_s, 100.0 * (x - step.from_m) / span));
            }
        }
        curves.push(Series::new(&amplitude_label(r), palette(i), &pos));
    }
    (
        Series::new(
            "set-point",
            crate::figures::characterise::SET_POINT,
            &set_point,
        ),
        curves,
    )
}

fn loop_curves(runs: &[&TestResult]) -> (Vec<Series>, Vec<Series>) {
    let (mut branches, mut gaps) = (Vec::new(), Vec::new());
    for (i, r) in runs.iter().enumerate() {
        let Figures::Hysteresis(h) = &r.figures else {
            continue;
        };
        let label = amplitude_label(r);
        let mm = |v: f64| v * 1e3;
        let rising: Vec<(f64, f64)> = h
            .loop_points
            .iter()
            .map(|p| (mm(p.reference_m), mm(p.rising_m)))
            .collect();
        let falling: Vec<(f64, f64)> = h
            .loop_points
            .iter()
            .map(|p| (mm(p.reference_m), mm(p.falling_m)))
            .collect();
        let gap: Vec<(f64, f64)> = h
            .loop_points
            .iter()
            .map(|p| (mm(p.reference_m), (p.falling_m - p.rising_m) * 1e6))
            .collect();
        branches.push(Series::new(
            &format!("{label} rising"),
            palette(2 * i),
            &rising,
        ));
        branches.push(Series::new(
            &format!("{label} falling"),
            palette(2 * i + 1),
            &falling,
        ));
        gaps.push(Series::new(&label, palette(i), &gap));
    }
    (branches, gaps)
}

/// Writes every figure as `<stem>.svg` into `dir`; returns the files.
pub fn write_svgs(dir: &Path, figures: &[Figure]) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    for f in figures {
        let path = dir.join(format!("{}.svg", f.stem));
        std::fs::write(&path, &f.svg).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}
