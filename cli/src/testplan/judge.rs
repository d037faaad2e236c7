//! Judging a step: its criteria against the run's metrics and figures, and the verdict.

use super::*;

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
            Ok(c)
                if c.axis
                    .as_ref()
                    .is_some_and(|a| !run.axis_metrics.contains_key(a)) =>
            {
                let axes: Vec<&str> = run.axis_metrics.keys().map(String::as_str).collect();
                CriterionResult {
                    text: text.clone(),
                    verdict: Verdict::Error,
                    evidence: format!(
                        "axis `{}` is not one of this step's axes ({})",
                        c.axis.as_deref().unwrap_or_default(),
                        if axes.is_empty() {
                            "it has one, unnamed: no `axes`".to_owned()
                        } else {
                            axes.join(", ")
                        }
                    ),
                }
            }
            Ok(c) => match c
                .axis
                .as_ref()
                .and_then(|a| run.axis_metrics.get(a))
                .unwrap_or(&run.metrics)
                .get(c.metric.as_str())
                .copied()
                .flatten()
            {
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
