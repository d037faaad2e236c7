//! The verdicts the report shows, each with the numbers it was decided on: the daemon's own
//! verdict, whether the log is whole, whether its summary reproduces, and the run's integrity.

use mcap_log::{RunFile, Verdict};

use super::fmt_f64;

/// One verdict and its evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub name: String,
    pub verdict: Verdict,
    /// The numbers behind the verdict, as one line.
    pub evidence: String,
}

fn check(name: &str, verdict: Verdict, evidence: String) -> Check {
    Check {
        name: name.to_owned(),
        verdict,
        evidence,
    }
}

/// A count that must be zero: pass when it is, fail when not, inconclusive when unknown.
fn zero(name: &str, value: Option<u64>, source: &str) -> Check {
    match value {
        Some(0) => check(name, Verdict::Pass, format!("0 ({source})")),
        Some(n) => check(name, Verdict::Fail, format!("{n} ({source})")),
        None => check(
            name,
            Verdict::Inconclusive,
            format!("not recorded ({source})"),
        ),
    }
}

/// Every verdict of the run, in the order the report prints them.
pub fn checks(file: &RunFile) -> Vec<Check> {
    let mut out = Vec::new();
    let summary = file.summary.as_ref();
    let recomputed = file.recompute_metrics();

    out.push(match summary {
        Some(s) => check(
            "daemon verdict (spoolbench.summary)",
            s.verdict,
            format!(
                "end reason {:?}; max_err_pct {}, rms_err_pct {}, stable {}",
                s.end_reason,
                fmt_f64(s.metrics.max_err_pct),
                fmt_f64(s.metrics.rms_err_pct),
                s.metrics.stable
            ),
        ),
        None => check(
            "daemon verdict (spoolbench.summary)",
            Verdict::Inconclusive,
            "no summary record: the run did not end through the daemon's finish".to_owned(),
        ),
    });

    out.push(replay_check(file));

    let c = &file.completeness;
    out.push(check(
        "log complete (footer, CRCs, summary)",
        if file.is_complete() {
            Verdict::Pass
        } else {
            Verdict::Inconclusive
        },
        format!(
            "footer_ok {}, summary_present {}, problem {}; {} bytes",
            c.footer_ok,
            c.summary_present,
            c.problem.as_deref().unwrap_or("none"),
            file.file_bytes
        ),
    ));

    out.push(match file.compare_with_summary() {
        Some(cmp) if cmp.differing.is_empty() => check(
            "summary reproduces from /control",
            Verdict::Pass,
            format!(
                "recomputed = recorded: max_err_pct {}, rms_err_pct {}, max_abs_err_m {:.6e}, \
                 samples {}",
                fmt_f64(cmp.recomputed.max_err_pct),
                fmt_f64(cmp.recomputed.rms_err_pct),
                cmp.recomputed.max_abs_err_m,
                cmp.recomputed.samples
            ),
        ),
        Some(cmp) => {
            let r = &cmp.recomputed;
            let s = &cmp.recorded;
            let fields: Vec<String> = cmp
                .differing
                .iter()
                .map(|&f| {
                    let (a, b) = match f {
                        "max_err_pct" => (fmt_f64(r.max_err_pct), fmt_f64(s.max_err_pct)),
                        "rms_err_pct" => (fmt_f64(r.rms_err_pct), fmt_f64(s.rms_err_pct)),
                        "max_abs_err_m" => (
                            format!("{:.6e}", r.max_abs_err_m),
                            format!("{:.6e}", s.max_abs_err_m),
                        ),
                        "dist_est_err_pct" => (
                            format!("{:?}", r.dist_est_err_pct),
                            format!("{:?}", s.dist_est_err_pct),
                        ),
                        "stable" => (r.stable.to_string(), s.stable.to_string()),
                        _ => (r.samples.to_string(), s.samples.to_string()),
                    };
                    format!("{f}: recomputed {a}, recorded {b}")
                })
                .collect();
            check(
                "summary reproduces from /control",
                Verdict::Fail,
                fields.join("; "),
            )
        }
        None => check(
            "summary reproduces from /control",
            Verdict::Inconclusive,
            format!(
                "no summary to compare; recomputed max_err_pct {}, samples {}",
                fmt_f64(recomputed.max_err_pct),
                recomputed.samples
            ),
        ),
    });

    out.push(check(
        "closed loop stable (recomputed)",
        if recomputed.samples == 0 {
            Verdict::Inconclusive
        } else if recomputed.stable {
            Verdict::Pass
        } else {
            Verdict::Fail
        },
        format!(
            "stable {}, max_abs_err_m {:.6e}, {} samples after the {} s transient",
            recomputed.stable,
            recomputed.max_abs_err_m,
            recomputed.samples,
            file.transient_s()
        ),
    ));

    let timing_last = file.timing.last();
    out.push(zero(
        "overruns == 0",
        summary
            .map(|s| s.overruns)
            .or(timing_last.map(|t| t.overruns_total)),
        if summary.is_some() {
            "summary"
        } else {
            "last /timing record"
        },
    ));
    out.push(zero(
        "lost_frames == 0",
        summary.map(|s| s.lost_frames),
        "summary",
    ));
    out.push(zero(
        "missed_feedback == 0",
        summary
            .map(|s| s.missed_feedback)
            .or(timing_last.map(|t| t.missed_feedback_total)),
        if summary.is_some() {
            "summary"
        } else {
            "last /timing record"
        },
    ));
    let cs = file.cycle_stats();
    out.push(match summary {
        Some(s) if s.cycles_logged == s.cycles_expected && cs.logged == s.cycles_logged => check(
            "every cycle logged",
            Verdict::Pass,
            format!(
                "expected {}, logged {}, on /control {}, missing {}",
                s.cycles_expected, s.cycles_logged, cs.logged, cs.missing
            ),
        ),
        Some(s) => check(
            "every cycle logged",
            Verdict::Fail,
            format!(
                "expected {}, logged {}, on /control {}, missing {}",
                s.cycles_expected, s.cycles_logged, cs.logged, cs.missing
            ),
        ),
        None => check(
            "every cycle logged",
            Verdict::Inconclusive,
            format!(
                "no summary; on /control {}, missing between first and last {}",
                cs.logged, cs.missing
            ),
        ),
    });
    out.push(zero(
        "log records dropped == 0",
        file.writer_records_dropped,
        "writer's count in the summary",
    ));
    out
}

/// Whether the run's controller replays from the log alone (`spoolbench replay`).
fn replay_check(file: &RunFile) -> Check {
    let name = "controller behaviour reproduced from the log";
    match crate::replay::replay_run(file) {
        Ok(out) => check(
            name,
            if out.reproduced() {
                Verdict::Pass
            } else {
                Verdict::Fail
            },
            crate::replay::verdict_line(&out),
        ),
        Err(e) => check(
            name,
            Verdict::Inconclusive,
            format!("cannot replay: {}", daemon::error_chain(&e)),
        ),
    }
}
