//! Pass criteria of a test plan step: `metric comparator number`, e.g. `max_err_pct < 6`,
//! `overruns == 0`, `stable == true`, parsed into a value and evaluated against a step's metrics.

use std::fmt;

/// How a metric is compared with the criterion's number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Comparator {
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
}

impl Comparator {
    pub fn as_str(self) -> &'static str {
        match self {
            Comparator::Lt => "<",
            Comparator::Le => "<=",
            Comparator::Gt => ">",
            Comparator::Ge => ">=",
            Comparator::Eq => "==",
            Comparator::Ne => "!=",
        }
    }

    /// `value <op> threshold`; false for NaN on either side (a NaN passes nothing).
    pub fn holds(self, value: f64, threshold: f64) -> bool {
        match self {
            Comparator::Lt => value < threshold,
            Comparator::Le => value <= threshold,
            Comparator::Gt => value > threshold,
            Comparator::Ge => value >= threshold,
            Comparator::Eq => value == threshold,
            Comparator::Ne => !value.is_nan() && !threshold.is_nan() && value != threshold,
        }
    }
}

/// One parsed criterion.
#[derive(Debug, Clone, PartialEq)]
pub struct Criterion {
    /// The text as written in the plan.
    pub text: String,
    /// The axis the metric is of (`lp.max_err_pct`: `lp`); None: the run's (axis 0's).
    pub axis: Option<String>,
    pub metric: String,
    pub comparator: Comparator,
    /// The threshold (`true`/`false` are 1 and 0).
    pub threshold: f64,
}

impl fmt::Display for Criterion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// A criterion that does not follow `metric comparator number`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("criterion {text:?}: {problem}")]
pub struct CriterionError {
    pub text: String,
    pub problem: String,
}

fn is_ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

impl Criterion {
    /// Parses `metric comparator number`: the metric an identifier (`[A-Za-z_][A-Za-z0-9_]*`),
    /// the comparator one of `< <= > >= == !=`, the number a finite decimal (`6`, `-1.5e-3`)
    /// or `true`/`false`. Spaces are optional around the comparator.
    pub fn parse(text: &str) -> Result<Self, CriterionError> {
        let err = |problem: String| CriterionError {
            text: text.to_owned(),
            problem,
        };
        let s = text.trim();
        // `axis.metric`: the axis's name ([a-z0-9_-]) before one dot
        let (axis, body) = match s.split_once('.') {
            Some((a, rest))
                if !a.is_empty()
                    && a.chars().all(|c| {
                        c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-'
                    }) =>
            {
                (Some(a.to_owned()), rest)
            }
            _ => (None, s),
        };
        let metric_len = body.find(|c: char| !is_ident_char(c)).unwrap_or(body.len());
        let metric = &body[..metric_len];
        if metric.is_empty() || metric.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(err("it must start with a metric name".to_owned()));
        }
        let rest = body[metric_len..].trim_start();
        let (comparator, rest) = [
            ("<=", Comparator::Le),
            (">=", Comparator::Ge),
            ("==", Comparator::Eq),
            ("!=", Comparator::Ne),
            ("<", Comparator::Lt),
            (">", Comparator::Gt),
        ]
        .into_iter()
        .find_map(|(op, c)| rest.strip_prefix(op).map(|r| (c, r)))
        .ok_or_else(|| {
            err(format!(
                "expected a comparator (< <= > >= == !=) after `{metric}`, found {:?}",
                rest
            ))
        })?;
        let number = rest.trim();
        let threshold = match number {
            "true" => 1.0,
            "false" => 0.0,
            "" => return Err(err("the number is missing".to_owned())),
            n => n
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(format!("{n:?} is not a finite number")))?,
        };
        Ok(Self {
            text: s.to_owned(),
            axis,
            metric: metric.to_owned(),
            comparator,
            threshold,
        })
    }

    pub fn holds(&self, value: f64) -> bool {
        self.comparator.holds(value, self.threshold)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_issue_examples() {
        let c = Criterion::parse("max_err_pct < 6").unwrap();
        assert_eq!(
            (c.metric.as_str(), c.comparator, c.threshold),
            ("max_err_pct", Comparator::Lt, 6.0)
        );
        let c = Criterion::parse("  overruns==0 ").unwrap();
        assert_eq!((c.comparator, c.threshold), (Comparator::Eq, 0.0));
        assert_eq!(c.text, "overruns==0");
        let c = Criterion::parse("stable == true").unwrap();
        assert_eq!(c.threshold, 1.0);
        let c = Criterion::parse("max_abs_err_m <= -1.5e-3").unwrap();
        assert_eq!((c.comparator, c.threshold), (Comparator::Le, -1.5e-3));
        assert!(c.holds(-2e-3) && !c.holds(0.0));
    }

    #[test]
    fn a_criterion_can_name_an_axis() {
        let c = Criterion::parse("lp.max_err_pct < 1.5").unwrap();
        assert_eq!(
            (c.axis.as_deref(), c.metric.as_str(), c.threshold),
            (Some("lp"), "max_err_pct", 1.5)
        );
        let c = Criterion::parse("max_err_pct<6.5").unwrap();
        assert_eq!((c.axis, c.threshold), (None, 6.5));
    }

    #[test]
    fn rejects_malformed_text_with_the_reason() {
        for (text, needle) in [
            ("< 6", "metric name"),
            ("6 < max", "metric name"),
            ("max_err_pct 6", "comparator"),
            ("max_err_pct =< 6", "comparator"),
            ("max_err_pct <", "missing"),
            ("max_err_pct < six", "not a finite number"),
            ("max_err_pct < nan", "not a finite number"),
            ("max_err_pct < 6 and overruns == 0", "not a finite number"),
        ] {
            let e = Criterion::parse(text).unwrap_err();
            assert!(e.to_string().contains(needle), "{text}: {e}");
            assert!(e.to_string().contains(text.trim()), "{e}");
        }
    }

    #[test]
    fn nan_passes_no_comparison() {
        for op in ["<", "<=", ">", ">=", "==", "!="] {
            let c = Criterion::parse(&format!("m {op} 1")).unwrap();
            assert!(!c.holds(f64::NAN), "{op}");
        }
    }
}
