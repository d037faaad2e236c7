//! The characterisation's results as text: one line per run (`table`), or one Markdown table
//! with a row per controller, rate, delay and amplitude and a column per figure (`markdown`:
//! the README's and docs/reproduction.md's table is made with it).

use std::fmt::Write as _;

use analysis::Reason;
use sim::characterise::{Figures, Test, TestResult};

/// The figures printed for a test, with their column heads and the unit factor from the
/// figure's own unit.
pub fn columns(test: Test) -> &'static [(&'static str, &'static str, f64)] {
    match test {
        Test::FrequencyResponse => &[
            ("bandwidth_3db_hz", "-3 dB (Hz)", 1.0),
            ("phase_90_hz", "-90 deg (Hz)", 1.0),
        ],
        Test::StepResponse => &[
            ("rise_time_s", "rise (ms)", 1e3),
            ("overshoot_pct", "overshoot (%)", 1.0),
            ("settling_time_s", "settling 2 % (ms)", 1e3),
        ],
        Test::Hysteresis => &[("hysteresis_pct", "hysteresis (% of stroke)", 1.0)],
        Test::Threshold => &[("threshold_pct", "threshold (% of stroke)", 1.0)],
    }
}

/// Three significant digits, no exponent for the sizes met here.
pub fn sig3(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// The reason behind a missing figure, unwrapped from a step's.
fn reason<'a>(figures: &'a Figures, key: &str) -> Option<&'a Reason> {
    let mut r = figures.unmeasured().get(key)?;
    while let Reason::Step { reason, .. } = r {
        r = reason;
    }
    Some(r)
}

/// A figure as a table cell: its value in the column's unit, or what bounds it (`> 1000` for
/// a curve that never crosses within the frequencies measured), or why it is missing; marked
/// `(incomplete)` when the run ended early.
pub fn cell(r: &TestResult, key: &str, factor: f64) -> String {
    let text = match r.figures.figure(key) {
        None => String::new(),
        Some(Ok(v)) => sig3(v * factor),
        Some(Err(_)) => match reason(&r.figures, key) {
            Some(Reason::NeverCrosses { highest_hz, .. }) => format!("> {}", sig3(*highest_hz)),
            Some(Reason::NotSettled { .. }) | Some(Reason::NotSteady { .. }) => {
                "not settled".to_owned()
            }
            Some(Reason::NotReached { .. }) => "not reached".to_owned(),
            Some(Reason::BelowAtLowest { lowest_hz, .. }) => format!("< {}", sig3(*lowest_hz)),
            _ => "not measured".to_owned(),
        },
    };
    if r.figures.incomplete() {
        format!("{text} (incomplete)")
    } else {
        text
    }
}

/// One line per run: what ran and its figures (a missing one with the analysis's reason).
pub fn table(results: &[TestResult]) -> String {
    let mut out = String::new();
    for r in results {
        let amplitude = r
            .amplitude_pct
            .map_or("reversals".to_owned(), |a| format!("{a} %"));
        let _ = write!(
            out,
            "{:<18} {:<7} {:>6} Hz delay {:<3} {:<10} [{}]",
            r.test.name(),
            r.controller,
            r.rate_hz,
            r.delay_periods,
            amplitude,
            r.bench
        );
        for (key, head, factor) in columns(r.test) {
            let _ = write!(out, " | {head} {}", cell(r, key, *factor));
        }
        out.push('\n');
        for (key, _, _) in columns(r.test) {
            if let Some(Err(why)) = r.figures.figure(key) {
                let _ = writeln!(out, "    {key}: {why}");
            }
        }
        if let Some(why) = &r.stopped_early {
            let _ = writeln!(out, "    ended early: {why}");
        }
    }
    out
}

/// One Markdown table: a row per (controller, rate, delay, amplitude) in the order met, a
/// column per figure of the tests that ran.
pub fn markdown(results: &[TestResult]) -> String {
    let mut tests: Vec<Test> = Vec::new();
    for r in results {
        if !tests.contains(&r.test) {
            tests.push(r.test);
        }
    }
    tests.sort();
    // step response first, then the frequency response: the order a data sheet has
    let heads: Vec<(Test, &str, &str, f64)> = tests
        .iter()
        .flat_map(|&t| columns(t).iter().map(move |(k, h, f)| (t, *k, *h, *f)))
        .collect();
    type Key = (String, u64, u64, Option<u64>);
    let key_of = |r: &TestResult| -> Key {
        (
            r.controller.clone(),
            r.rate_hz.to_bits(),
            r.delay_periods.to_bits(),
            r.amplitude_pct.map(f64::to_bits),
        )
    };
    let mut rows: Vec<Key> = Vec::new();
    for r in results {
        let k = key_of(r);
        if !rows.contains(&k) {
            rows.push(k);
        }
    }
    let mut out =
        String::from("| controller | rate (Hz) | delay (periods) | amplitude (% of stroke) |");
    for (_, _, head, _) in &heads {
        let _ = write!(out, " {head} |");
    }
    out.push_str("\n|---|---:|---:|---:|");
    for _ in &heads {
        out.push_str("---:|");
    }
    out.push('\n');
    for key in rows {
        let (controller, rate, delay, amplitude) = &key;
        let _ = write!(
            out,
            "| {controller} | {} | {} | {} |",
            f64::from_bits(*rate),
            f64::from_bits(*delay),
            amplitude.map_or("sweep".to_owned(), |a| f64::from_bits(a).to_string())
        );
        for (test, k, _, factor) in &heads {
            let text = results
                .iter()
                .find(|r| key_of(r) == key && r.test == *test)
                .map_or(String::new(), |r| cell(r, k, *factor));
            let _ = write!(out, " {text} |");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_significant_digits() {
        assert_eq!(sig3(10.5825), "10.6");
        assert_eq!(sig3(676.69), "677");
        assert_eq!(sig3(1.2336), "1.23");
        assert_eq!(sig3(0.0163 * 1e3), "16.3");
        assert_eq!(sig3(1234.5), "1234");
        assert_eq!(sig3(0.002_11), "0.00211");
    }
}
