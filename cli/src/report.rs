//! `spoolbench report RUN.mcap`: reads a run log (complete or cut short by a crash), recomputes
//! the metrics from its `/control` messages alone, compares them with the recorded summary, and
//! prints them with the frame, cycle, timing and event statistics.
//!
//! `--html OUT` also writes the HTML certification report ([`crate::report_html`]).
//!
//! Exit status: 0 when the report was made (an incomplete file or a summary mismatch gives a
//! WARNING line, and exit 1 with `--strict`); 2 when the file cannot be read (main's error path).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use analysis::Metrics;
use analysis::RunSummary as SimRow;
use reference::Case;

use mcap_log::{read_run, RunFile};

/// Arguments of `spoolbench report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The run log (.mcap) to report on.
    pub run: PathBuf,
    /// Output format: `text`; `json` (the row of `spoolbench sim --format json`, as a one-element
    /// array); `json-full` (everything this report knows, as one object); `csv` (`/control`,
    /// one row per cycle, each axis's columns side by side: `hp/position_m`, ...).
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
    /// Exit 1 when the file is incomplete (no summary or footer) or the recomputed metrics
    /// differ from the recorded summary.
    #[arg(long)]
    pub strict: bool,
    /// Also write the self-contained HTML certification report (figures, verdicts, the
    /// MCAP's SHA-256) to this file.
    #[arg(long, value_name = "OUT")]
    pub html: Option<PathBuf>,
}

/// How the report is printed on stdout.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Text,
    Json,
    JsonFull,
    Csv,
}

/// Runs `spoolbench report`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let file = read_run(&args.run)?;
    let warnings = warnings(&file);
    if let Some(out) = &args.html {
        crate::report_html::write_report(&file, out)?;
        eprintln!("spoolbench report: wrote {}", out.display());
    }
    match args.format {
        Format::Text => print!("{}", text_report(&file, &warnings)),
        Format::Json => {
            // Warnings go to stderr so that stdout stays one JSON document.
            for w in &warnings {
                eprintln!("WARNING: {w}");
            }
            println!("{}", serde_json::to_string_pretty(&[sim_row(&file)])?);
        }
        Format::JsonFull => {
            for w in &warnings {
                eprintln!("WARNING: {w}");
            }
            println!("{}", serde_json::to_string_pretty(&full_json(&file))?);
        }
        Format::Csv => {
            for w in &warnings {
                eprintln!("WARNING: {w}");
            }
            let names = crate::report_axes::axis_names(&file);
            print!("{}", crate::report_csv::csv(&file, &names));
        }
    }
    Ok(if args.strict && !warnings.is_empty() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// What is wrong with the file, one line each; empty for a complete, consistent run.
pub fn warnings(file: &RunFile) -> Vec<String> {
    let mut out = Vec::new();
    let c = &file.completeness;
    if !file.is_complete() {
        let mut why = Vec::new();
        if !c.summary_present {
            why.push("no spoolbench.summary record".to_owned());
        }
        if !c.footer_ok {
            why.push("no valid MCAP footer".to_owned());
        }
        if let Some(p) = &c.problem {
            why.push(p.clone());
        }
        out.push(format!(
            "INCOMPLETE: {} ({}); the metrics below cover the {} cycles that were flushed",
            file.path.display(),
            why.join("; "),
            file.cycles.len()
        ));
    }
    if file.metadata.is_none() {
        out.push("no spoolbench.run metadata: not a spoolbench run log?".to_owned());
    }
    if let Some(cmp) = file.compare_with_summary() {
        if !cmp.differing.is_empty() {
            out.push(format!(
                "MISMATCH: the metrics recomputed from /control differ from the recorded summary in {}",
                cmp.differing.join(", ")
            ));
        }
    }
    if let Some(d) = file.writer_records_dropped.filter(|&d| d > 0) {
        out.push(format!(
            "the writer dropped {d} records (queue full): the log has gaps"
        ));
    }
    out
}

/// The run's row in the shape of `spoolbench sim --format json`.
pub fn sim_row(file: &RunFile) -> SimRow {
    let m = file.recompute_metrics();
    let (case, controller, rate_hz, delay) = match &file.metadata {
        Some(meta) => (
            meta.run.case,
            meta.run.controller.clone(),
            meta.run.rate_hz,
            meta.run.delay_periods,
        ),
        None => (0, String::new(), f64::NAN, f64::NAN),
    };
    match Case::try_from(case) {
        Ok(_) => SimRow::new(case, &controller, rate_hz, delay, &m),
        // Not one of the paper's cases: same row, built by hand.
        Err(_) => SimRow {
            case,
            controller,
            rate_hz,
            delay_periods: delay,
            max_err_pct: m.max_err_pct,
            rms_err_pct: m.rms_err_pct,
            max_abs_err_m: m.max_abs_err_m,
            dist_est_err_pct: m.dist_est_err_pct.filter(|d| d.is_finite()),
            stable: m.stable,
        },
    }
}

fn metrics_json(m: &Metrics) -> serde_json::Value {
    let num = |x: f64| serde_json::Number::from_f64(x).map_or(serde_json::Value::Null, Into::into);
    serde_json::json!({
        "max_err_pct": num(m.max_err_pct),
        "rms_err_pct": num(m.rms_err_pct),
        "max_abs_err_m": num(m.max_abs_err_m),
        "dist_est_err_pct": m.dist_est_err_pct.and_then(serde_json::Number::from_f64),
        "stable": m.stable,
        "samples": m.samples,
    })
}

/// Everything the report knows, for tools (issue 6's HTML report, test plans).
pub fn full_json(file: &RunFile) -> serde_json::Value {
    use serde_json::json;
    let cs = file.cycle_stats();
    let fs = file.frame_stats();
    let by_id: Vec<_> = fs
        .by_id
        .iter()
        .map(|(&(dir, id, ext), s)| {
            json!({
                "direction": dir, "id": id, "extended": ext, "count": s.count,
                "payload_bytes": s.payload_bytes,
                "first_monotonic_ns": s.first_monotonic_ns,
                "last_monotonic_ns": s.last_monotonic_ns,
            })
        })
        .collect();
    let summary = file.summary.as_ref().map(|s| {
        json!({
            "metrics": metrics_json(&s.metrics),
            "verdict": s.verdict.as_str(),
            "end_reason": s.end_reason,
            "lost_frames": s.lost_frames,
            "late_frames": s.late_frames,
            "rejected_frames": s.rejected_frames,
            "overruns": s.overruns,
            "missed_feedback": s.missed_feedback,
            "cycles_expected": s.cycles_expected,
            "cycles_logged": s.cycles_logged,
            "foreign_frames": s.foreign_frames,
            "sensor_stuck": s.sensor_stuck,
            "alive_mismatches": s.alive_mismatches,
            "refused_commands": s.refused_commands,
        })
    });
    let differing = file.compare_with_summary().map(|c| c.differing);
    let mut out = json!({
        "path": file.path.display().to_string(),
        "file_bytes": file.file_bytes,
        "complete": file.is_complete(),
        "completeness": {
            "footer_ok": file.completeness.footer_ok,
            "summary_present": file.completeness.summary_present,
            "problem": file.completeness.problem,
        },
        "result": sim_row(file),
        "recomputed": metrics_json(&file.recompute_metrics()),
        "recorded": summary,
        "differing": differing,
        "software": file.metadata.as_ref().map(|m| json!({
            "version": m.software.version, "git_revision": m.software.git_revision,
        })),
        "host": file.metadata.as_ref().map(|m| json!({
            "hostname": m.host.hostname, "kernel": m.host.kernel,
            "clock_source": m.host.clock_source,
        })),
        "cycles": {
            "logged": cs.logged, "first": cs.first_cycle, "last": cs.last_cycle,
            "missing": cs.missing, "out_of_order": cs.out_of_order, "stale": cs.stale,
            "disabled": cs.disabled,
        },
        "frames": {
            "rx": fs.rx, "tx": fs.tx, "error_frames": fs.error_frames, "rtr_frames": fs.rtr_frames,
            "fd_frames": fs.fd_frames, "extended_frames": fs.extended_frames, "by_id": by_id,
        },
        "timing": timing_json(file),
        "events": file.event_counts(),
        "writer": {
            "records_written": file.writer_records_written,
            "records_dropped": file.writer_records_dropped,
        },
        "warnings": warnings(file),
    });
    // multi-axis runs only: a one-axis report is unchanged
    if let Some(a) = crate::report_axes::axes_json(file, metrics_json) {
        out["axes"] = a;
    }
    // CANopen runs only: our own profile's report is unchanged
    if let Some(d) = crate::report_device::device_json(file) {
        out["device"] = d;
    }
    out
}

fn timing_json(file: &RunFile) -> serde_json::Value {
    let t = &file.timing;
    serde_json::json!({
        "records": t.len(),
        "wake_latency_max_ns": t.iter().map(|r| r.wake_latency_max_ns).max(),
        "exec_max_ns": t.iter().map(|r| r.exec_max_ns).max(),
        "overruns_total": t.last().map(|r| r.overruns_total),
        "missed_feedback_total": t.last().map(|r| r.missed_feedback_total),
        "histogram_snapshots": file.histograms.len(),
    })
}

/// The replay verdict as `spoolbench replay` prints it, or why the log cannot be replayed.
pub fn replay_line(file: &RunFile) -> String {
    match crate::replay::replay_run(file) {
        Ok(out) => crate::replay::verdict_line(&out),
        Err(e) => format!(
            "controller behaviour reproduced from the log: cannot tell ({})",
            daemon::error_chain(&e)
        ),
    }
}

/// The human-readable report.
pub fn text_report(file: &RunFile, warnings: &[String]) -> String {
    let mut s = String::new();
    // Writing into a String cannot fail; the results are ignored on purpose.
    let _ = writeln!(
        s,
        "spoolbench report: {} ({} bytes, {})",
        file.path.display(),
        file.file_bytes,
        if file.is_complete() {
            "complete"
        } else {
            "INCOMPLETE"
        }
    );
    for w in warnings {
        let _ = writeln!(s, "WARNING: {w}");
    }
    if let Some(meta) = &file.metadata {
        let r = &meta.run;
        let _ = writeln!(
            s,
            "run:       {} case {} {} at {} Hz, delay {} periods, planned {} s, transient {} s",
            r.run_id, r.case, r.controller, r.rate_hz, r.delay_periods, r.duration_s, r.transient_s
        );
        let _ = writeln!(
            s,
            "software:  spoolbench {} (git {}), written by {}",
            meta.software.version, meta.software.git_revision, file.library
        );
        let _ = writeln!(
            s,
            "host:      {}, {}, clock source {}",
            meta.host.hostname, meta.host.kernel, meta.host.clock_source
        );
    }
    let _ = writeln!(s, "replay:    {}", replay_line(file));
    let cs = file.cycle_stats();
    let _ = writeln!(
        s,
        "cycles:    {} logged ({}..{}), {} missing, {} out of order, {} stale, {} disabled",
        cs.logged,
        cs.first_cycle.map_or("-".to_owned(), |c| c.to_string()),
        cs.last_cycle.map_or("-".to_owned(), |c| c.to_string()),
        cs.missing,
        cs.out_of_order,
        cs.stale,
        cs.disabled
    );

    let m = file.recompute_metrics();
    let recorded = file.summary.as_ref().map(|x| x.metrics);
    let differing = file
        .compare_with_summary()
        .map(|c| c.differing)
        .unwrap_or_default();
    let _ = writeln!(
        s,
        "metrics:   recomputed from /control (t >= {} s, {} samples){}",
        file.transient_s(),
        m.samples,
        if recorded.is_some() {
            ", vs the recorded summary"
        } else {
            ""
        }
    );
    let rows = crate::report_html::metric_rows(&m, recorded.as_ref());
    for (name, now, rec) in rows {
        let verdict = match &rec {
            None => "",
            Some(_) if differing.contains(&name) => "  DIFFERS",
            Some(_) => "  same",
        };
        let _ = writeln!(
            s,
            "  {name:<17} {now:>14}   recorded {:>14}{verdict}",
            rec.unwrap_or_else(|| "-".to_owned())
        );
    }
    s.push_str(&crate::report_axes::axes_text(file));
    match &file.summary {
        Some(sum) => {
            let _ = writeln!(
                s,
                "summary:   verdict {}, ended: {}; frames lost {}, late {}, rejected {}, \
                 foreign {}, alive mismatches {}; sensor stuck {}; commands refused {}; \
                 overruns {}; missed feedback {}; cycles expected {}, logged {}",
                sum.verdict.as_str(),
                sum.end_reason,
                sum.lost_frames,
                sum.late_frames,
                sum.rejected_frames,
                sum.foreign_frames,
                sum.alive_mismatches,
                sum.sensor_stuck,
                sum.refused_commands,
                sum.overruns,
                sum.missed_feedback,
                sum.cycles_expected,
                sum.cycles_logged
            );
        }
        None => {
            let _ = writeln!(s, "summary:   none recorded");
        }
    }
    if let (Some(w), Some(d)) = (file.writer_records_written, file.writer_records_dropped) {
        let _ = writeln!(s, "writer:    {w} records written, {d} dropped");
    }

    let fs = file.frame_stats();
    let _ = writeln!(
        s,
        "frames:    {} rx, {} tx; {} error, {} rtr, {} fd, {} extended",
        fs.rx, fs.tx, fs.error_frames, fs.rtr_frames, fs.fd_frames, fs.extended_frames
    );
    if !fs.by_id.is_empty() {
        let _ = writeln!(
            s,
            "  {:<3} {:>10} {:>10} {:>11} {:>10}",
            "dir", "id", "count", "rate_hz", "bytes"
        );
    }
    for (&(dir, id, ext), st) in &fs.by_id {
        let rate = st.rate_text();
        let id_text = mcap_log::can_id_text(id, ext);
        let _ = writeln!(
            s,
            "  {dir:<3} {id_text:>10} {:>10} {rate:>11} {:>10}",
            st.count, st.payload_bytes
        );
    }

    let t = &file.timing;
    if let Some(last) = t.last() {
        let _ = writeln!(
            s,
            "timing:    {} records; wake latency max {} ns, exec max {} ns; overruns {}, \
             missed feedback {}; {} histogram snapshots",
            t.len(),
            t.iter().map(|r| r.wake_latency_max_ns).max().unwrap_or(0),
            t.iter().map(|r| r.exec_max_ns).max().unwrap_or(0),
            last.overruns_total,
            last.missed_feedback_total,
            file.histograms.len()
        );
    } else {
        let _ = writeln!(s, "timing:    none recorded");
    }
    let events = file.event_counts();
    if events.is_empty() {
        let _ = writeln!(s, "events:    none");
    } else {
        let list: Vec<_> = events.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let _ = writeln!(s, "events:    {}", list.join(", "));
    }
    if let Some(d) = crate::report_device::device_text(file) {
        s.push_str(&d);
    }
    if file.unknown_messages > 0 {
        let _ = writeln!(
            s,
            "other:     {} messages on channels this version does not know",
            file.unknown_messages
        );
    }
    s
}
