//! The table of a one-axis `spoolbench demo`: one row per controller, the offline simulation
//! beside the bench run, and the run's `identical` cell (`sim --timing-from`'s verdict).

use analysis::RunSummary;
use daemon::RunResult;

use crate::demo::{Row, DEMO_CONTROLLERS};

/// A percentage cell, `-` when there is none.
pub fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{x:8.3}")
    } else {
        format!("{:>8}", "-")
    }
}

/// The `identical` cell of a bench run: "yes", or "no @k" with the cause for the note below
/// the table (`timing_from`: the offline closed loop with the run's recorded timing).
fn identical(r: &RunResult) -> (String, Option<String>) {
    match mcap_log::read_run(&r.mcap) {
        Ok(f) => crate::demo_axes::identical_cells(&f, 1)
            .into_iter()
            .next()
            .unwrap_or_else(|| ("?".to_owned(), None)),
        Err(e) => ("?".to_owned(), Some(daemon::error_chain(&e.into()))),
    }
}

/// What the table printed: the rows for the line under it, the causes of cells that are not a
/// plain "yes", the bench runs that failed.
pub struct Table {
    pub rows: Vec<Row>,
    pub causes: Vec<String>,
    pub failures: usize,
}

/// The tables' header: the one-axis table's columns, with `axis` after `ctrl` when `per_axis`.
pub(crate) fn print_header(per_axis: bool) {
    let axis = if per_axis {
        format!(" {:<4} |", "axis")
    } else {
        String::new()
    };
    println!(
        "{:<8} |{axis} {:>8} {:>8} {:>6} | {:>8} {:>8} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | log",
        "ctrl",
        "sim max%",
        "sim rms%",
        "stable",
        "hil max%",
        "hil rms%",
        "stable",
        "identical",
        "late",
        "missed",
        "ovr",
        "verdict"
    );
}

/// The one-axis table: one row per controller.
pub fn table_one(sims: &[Option<RunSummary>], results: &[anyhow::Result<RunResult>]) -> Table {
    print_header(false);
    let mut failures = 0;
    let mut causes = Vec::new();
    for ((kind, sim), res) in DEMO_CONTROLLERS.iter().zip(sims).zip(results) {
        let (smax, srms, sst) = match sim {
            Some(s) => (pct(s.max_err_pct), pct(s.rms_err_pct), s.stable.to_string()),
            None => (pct(f64::NAN), pct(f64::NAN), "?".into()),
        };
        match res {
            Ok(r) => {
                let (identical, why) = identical(r);
                if let Some(why) = why {
                    causes.push(format!("{}: {why}", kind.name()));
                }
                println!(
                    "{:<8} | {} {} {:>6} | {} {} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | {}",
                    kind.name(),
                    smax,
                    srms,
                    sst,
                    pct(r.summary.max_err_pct),
                    pct(r.summary.rms_err_pct),
                    r.summary.stable,
                    identical,
                    r.late_feedback,
                    r.missed_feedback,
                    r.overruns,
                    r.verdict,
                    r.mcap.display()
                );
            }
            Err(e) => {
                failures += 1;
                println!(
                    "{:<8} | {} {} {:>6} | bench run failed: {e:#}",
                    kind.name(),
                    smax,
                    srms,
                    sst
                );
            }
        }
    }
    let rows = DEMO_CONTROLLERS
        .iter()
        .zip(sims)
        .zip(results)
        .map(|((&kind, sim), res)| Row {
            kind,
            axis: None,
            sim_stable: sim.as_ref().map(|s| s.stable),
            bench: res
                .as_ref()
                .ok()
                .map(|r| (r.summary.stable, r.summary.max_err_pct)),
        })
        .collect();
    Table {
        rows,
        causes,
        failures,
    }
}
