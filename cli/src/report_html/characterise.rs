//! The characterisation report: one self-contained HTML page (inline CSS and SVG, no script)
//! with every run's figures in a table, each figure with the numbers it shows beside it, the
//! points of each Bode curve, the threshold's reversals and every missing figure's reason.

use std::fmt::Write as _;

use sim::characterise::{Figures, TestResult};

use super::{escape, CSS};
use crate::characterise::format::{cell, columns, sig3};
use crate::characterise::plots::Figure;

const PAIR_CSS: &str = "
.pair { display: flex; flex-wrap: wrap; gap: 1em; align-items: flex-start; }
.pair figure { flex: 3 1 600px; } .pair table { flex: 1 1 250px; }
details { margin: .3em 0 1em; }
";

fn amplitude(r: &TestResult) -> String {
    r.amplitude_pct
        .map_or("reversals".to_owned(), |a| format!("{a} %"))
}

fn numbers(h: &mut String, runs: &[&TestResult]) {
    let Some(first) = runs.first() else { return };
    h.push_str("<table class=\"numbers\">\n<tr><th>amplitude</th>");
    for (_, head, _) in columns(first.test) {
        let _ = write!(h, "<th>{}</th>", escape(head));
    }
    h.push_str("</tr>\n");
    for r in runs {
        let _ = write!(h, "<tr><td>{}</td>", escape(&amplitude(r)));
        for (key, _, factor) in columns(r.test) {
            let _ = write!(
                h,
                "<td class=\"num\">{}</td>",
                escape(&cell(r, key, *factor))
            );
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
}

fn details(h: &mut String, r: &TestResult) {
    match &r.figures {
        Figures::Frequency(f) => {
            let _ = writeln!(
                h,
                "<details><summary>{} points at {}</summary>\n<table><tr><th>f (Hz)</th>\
                 <th>gain (dB)</th><th>phase (deg)</th><th>coherence</th><th>cycles fitted</th></tr>",
                f.points.len(),
                escape(&amplitude(r))
            );
            let opt = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{x:.4}"));
            for p in &f.points {
                let _ = writeln!(
                    h,
                    "<tr><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
                     <td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                    sig3(p.frequency_hz),
                    opt(p.gain_db),
                    opt(p.phase_deg),
                    opt(p.coherence),
                    p.cycles_fitted
                );
            }
            h.push_str("</table></details>\n");
        }
        Figures::Threshold(t) => {
            let _ = writeln!(
                h,
                "<table><tr><th>reversal at (s)</th><th>amplitude (% of stroke)</th>\
                 <th>response (% of the amplitude)</th><th>moved</th></tr>"
            );
            for v in &t.reversals {
                let _ = writeln!(
                    h,
                    "<tr><td class=\"num\">{:.3}</td><td class=\"num\">{}</td>\
                     <td class=\"num\">{:.1}</td><td>{}</td></tr>",
                    v.at_s,
                    sig3(100.0 * v.amplitude_m / t.stroke_m),
                    100.0 * v.response_m / v.amplitude_m,
                    if v.moved { "yes" } else { "no" }
                );
            }
            h.push_str("</table>\n");
        }
        _ => {}
    }
    let unmeasured = r.figures.unmeasured();
    if !unmeasured.is_empty() || r.stopped_early.is_some() {
        h.push_str("<ul>\n");
        if let Some(why) = &r.stopped_early {
            let _ = writeln!(h, "<li>ended early: {}</li>", escape(why));
        }
        for (key, why) in unmeasured {
            let _ = writeln!(
                h,
                "<li>{} at {}: {}</li>",
                escape(key),
                escape(&amplitude(r)),
                escape(&why.to_string())
            );
        }
        h.push_str("</ul>\n");
    }
}

/// The whole page for `results` and their `figures`.
pub fn render(results: &[TestResult], figures: &[Figure]) -> String {
    let mut h = String::new();
    let title = "spoolbench characterisation";
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{title}</title>\n<style>{CSS}{PAIR_CSS}</style>\n</head>\n<body>\n<h1>{title}</h1>\n\
         <p>spoolbench {}: step response, frequency response, hysteresis and threshold (ISO \
         10770-1's tests, the figures a data sheet shows); amplitudes are % of the valve's \
         stroke either side of the centre. A figure marked (incomplete) is of a run that ended \
         early: of what was measured.</p>\n",
        env!("CARGO_PKG_VERSION")
    );
    h.push_str("<h2>Runs</h2>\n<table id=\"runs\">\n<tr><th>test</th><th>controller</th><th>rate (Hz)</th>\
                <th>delay (periods)</th><th>where</th><th>amplitude</th><th>cycles</th><th>figures</th></tr>\n");
    for r in results {
        let figs: Vec<String> = columns(r.test)
            .iter()
            .map(|(key, head, factor)| format!("{head}: {}", cell(r, key, *factor)))
            .collect();
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
             <td>{}</td><td>{}</td><td class=\"num\">{} / {}</td><td>{}</td></tr>",
            r.test.name(),
            escape(&r.controller),
            r.rate_hz,
            r.delay_periods,
            r.bench,
            escape(&amplitude(r)),
            r.cycles_run,
            r.cycles_planned,
            escape(&figs.join("; "))
        );
    }
    h.push_str("</table>\n");
    let mut shown = vec![false; results.len()];
    for f in figures {
        let runs: Vec<&TestResult> = f.runs.iter().map(|&i| &results[i]).collect();
        let _ = writeln!(h, "<h2>{}</h2>\n<div class=\"pair\">", escape(&f.caption));
        let _ = writeln!(
            h,
            "<figure id=\"{}\">\n{}\n<figcaption>{}</figcaption>\n</figure>",
            escape(&f.stem),
            f.svg,
            escape(&f.caption)
        );
        numbers(&mut h, &runs);
        h.push_str("</div>\n");
        for (&i, r) in f.runs.iter().zip(&runs) {
            details(&mut h, r);
            shown[i] = true;
        }
    }
    // the runs without a figure (the threshold's sweeps)
    for (r, _) in results.iter().zip(&shown).filter(|(_, s)| !**s) {
        let _ = writeln!(
            h,
            "<h2>{} of {} at {} Hz, delay {} ({})</h2>",
            r.test.name(),
            escape(&r.controller),
            r.rate_hz,
            r.delay_periods,
            r.bench
        );
        numbers(&mut h, &[r]);
        details(&mut h, r);
    }
    h.push_str("<h2>Stimuli</h2>\n<pre>");
    for r in results {
        let _ = writeln!(
            h,
            "{} {} {} Hz delay {} {}: {}",
            r.test.name(),
            escape(&r.controller),
            r.rate_hz,
            r.delay_periods,
            escape(&amplitude(r)),
            escape(&serde_json::to_string(&r.stimulus).unwrap_or_default())
        );
    }
    h.push_str("</pre>\n</body>\n</html>\n");
    h
}
