//! The certification report of one run: a single self-contained HTML file (inline CSS and SVG,
//! no script, no external URL) with the configuration, software, figures, statistics and
//! every verdict with its numbers, and the SHA-256 of the MCAP it was made from.

pub mod characterise;
mod checks;
mod run_figures;

use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};

use analysis::Metrics;
use sha2::{Digest, Sha256};

use crate::report::warnings;
use mcap_log::RunFile;

pub use checks::{checks, Check};

use crate::figures::FigureError;

/// What can go wrong making the report; each names the file or the figure.
#[derive(Debug, thiserror::Error)]
pub enum HtmlReportError {
    #[error("cannot read {path} to hash it")]
    Hash {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write the HTML report {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Figure(#[from] FigureError),
}

/// SHA-256 of the file at `path`, lower-case hex.
pub fn sha256_file(path: &Path) -> Result<String, HtmlReportError> {
    let err = |source| HtmlReportError::Hash {
        path: path.to_owned(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(err)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(err)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        }))
}

/// Hashes the MCAP `file` was read from, renders the report and writes it to `out`.
pub fn write_report(file: &RunFile, out: &Path) -> Result<(), HtmlReportError> {
    write_report_with(file, &[], out)
}

/// [`write_report`] with `extra` verdicts (a test plan's criteria) listed first.
pub fn write_report_with(
    file: &RunFile,
    extra: &[Check],
    out: &Path,
) -> Result<(), HtmlReportError> {
    let sha = sha256_file(&file.path)?;
    let html = render_with(file, &sha, extra)?;
    std::fs::write(out, html).map_err(|source| HtmlReportError::Write {
        path: out.to_owned(),
        source,
    })
}

/// `<`, `>`, `&` and quotes escaped for text and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A number as the text report prints it (6 decimals), or its name when not finite.
pub fn fmt_f64(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.6}")
    } else {
        format!("{x}")
    }
}

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_owned(), fmt_f64)
}

/// The metrics as (name, recomputed, recorded) text, for the text and the HTML report alike.
pub fn metric_rows(
    m: &Metrics,
    recorded: Option<&Metrics>,
) -> [(&'static str, String, Option<String>); 6] {
    let exp = |x: f64| format!("{x:.6e}");
    [
        (
            "max_err_pct",
            fmt_f64(m.max_err_pct),
            recorded.map(|r| fmt_f64(r.max_err_pct)),
        ),
        (
            "rms_err_pct",
            fmt_f64(m.rms_err_pct),
            recorded.map(|r| fmt_f64(r.rms_err_pct)),
        ),
        (
            "max_abs_err_m",
            exp(m.max_abs_err_m),
            recorded.map(|r| exp(r.max_abs_err_m)),
        ),
        (
            "dist_est_err_pct",
            fmt_opt(m.dist_est_err_pct),
            recorded.map(|r| fmt_opt(r.dist_est_err_pct)),
        ),
        (
            "stable",
            m.stable.to_string(),
            recorded.map(|r| r.stable.to_string()),
        ),
        (
            "samples",
            m.samples.to_string(),
            recorded.map(|r| r.samples.to_string()),
        ),
    ]
}

const CSS: &str = "
body { font-family: sans-serif; margin: 2em auto; max-width: 1150px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: .5em 0; }
td, th { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
td.num { text-align: right; font-family: monospace; }
code, pre, .mono { font-family: monospace; }
pre { background: #f6f6f6; padding: .6em; white-space: pre-wrap; word-break: break-all; }
.banner { padding: .8em 1em; margin: 1em 0; font-weight: bold; border-radius: 4px; }
.incomplete { background: #fdd; border: 2px solid #c00; color: #900; }
.warning { background: #ffe9b3; border: 1px solid #d90; }
.ok { background: #dfd; border: 1px solid #393; }
.verdict { font-weight: bold; text-transform: uppercase; padding: 0 .4em; border-radius: 3px; }
.v-pass { background: #cfc; color: #060; } .v-fail { background: #fcc; color: #900; }
.v-inconclusive { background: #eee; color: #555; } .v-error { background: #f9c; color: #603; }
figure { margin: 1em 0; } figure svg { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #555; }
";

/// The whole report for `file`, whose bytes hash to `mcap_sha256` (hex).
pub fn render(file: &RunFile, mcap_sha256: &str) -> Result<String, HtmlReportError> {
    render_with(file, mcap_sha256, &[])
}

/// [`render`] with `extra` verdicts (e.g. a test plan's criteria) before the report's own.
pub fn render_with(
    file: &RunFile,
    mcap_sha256: &str,
    extra: &[Check],
) -> Result<String, HtmlReportError> {
    let mut h = String::new();
    let title = match &file.metadata {
        Some(m) => format!(
            "spoolbench run {}: case {} {} at {} Hz",
            m.run.run_id, m.run.case, m.run.controller, m.run.rate_hz
        ),
        None => format!("spoolbench run {}", file.path.display()),
    };
    let names = crate::report_axes::axis_names(file);
    // the run's case and controller are axis 0's; the axes' own are in the metadata records
    let title = match names.len() {
        1 => title,
        _ => format!("{title}, axes {}", names.join(" + ")),
    };
    // Writing into a String cannot fail: the results are ignored on purpose.
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{}</h1>\n",
        escape(&title),
        escape(&title)
    );
    header(&mut h, file, mcap_sha256);
    configuration(&mut h, file);
    verdicts(&mut h, file, extra);
    run_figures::figures_section(&mut h, file)?;
    metrics_section(&mut h, file);
    frames_section(&mut h, file);
    timing_section(&mut h, file);
    events_section(&mut h, file);
    metadata_records(&mut h, file);
    h.push_str("</body>\n</html>\n");
    Ok(h)
}

fn row(h: &mut String, cells: &[&str]) {
    h.push_str("<tr>");
    for c in cells {
        let _ = write!(h, "<td>{}</td>", escape(c));
    }
    h.push_str("</tr>\n");
}

fn kv_table(h: &mut String, id: &str, rows: &[(&str, String)]) {
    let _ = writeln!(h, "<table id=\"{id}\">");
    for (k, v) in rows {
        row(h, &[k, v]);
    }
    h.push_str("</table>\n");
}

fn header(h: &mut String, file: &RunFile, sha: &str) {
    let ws = warnings(file);
    if !file.is_complete() {
        let _ = writeln!(
            h,
            "<div class=\"banner incomplete\" id=\"incomplete\">INCOMPLETE run log: the run did not \
             end cleanly; every figure and number below covers only the {} cycles that reached \
             the file, and no verdict of the daemon was recorded.</div>",
            file.cycles.len()
        );
    }
    for w in &ws {
        let _ = writeln!(
            h,
            "<div class=\"banner warning\">WARNING: {}</div>",
            escape(w)
        );
    }
    if ws.is_empty() {
        h.push_str("<div class=\"banner ok\">Complete run log; the recorded summary matches the metrics recomputed from /control.</div>\n");
    }
    let mut rows = vec![
        ("MCAP file", file.path.display().to_string()),
        ("size (bytes)", file.file_bytes.to_string()),
        ("SHA-256", sha.to_owned()),
        ("written by", file.library.clone()),
        (
            "complete",
            if file.is_complete() { "yes" } else { "NO" }.to_owned(),
        ),
    ];
    if let Some(m) = &file.metadata {
        rows.push(("software version", m.software.version.clone()));
        rows.push(("git revision", m.software.git_revision.clone()));
    }
    rows.push((
        "report made by",
        format!(
            "spoolbench {} (git {})",
            env!("CARGO_PKG_VERSION"),
            mcap_log::GIT_REVISION
        ),
    ));
    h.push_str("<h2>Provenance</h2>\n");
    kv_table(h, "provenance", &rows);
}

fn verdicts(h: &mut String, file: &RunFile, extra: &[Check]) {
    h.push_str("<h2>Verdicts</h2>\n<table id=\"verdicts\">\n<tr><th>check</th><th>verdict</th><th>numbers behind it</th></tr>\n");
    for c in extra.iter().cloned().chain(checks(file)) {
        let v = c.verdict.as_str();
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td><span class=\"verdict v-{v}\">{v}</span></td><td class=\"mono\">{}</td></tr>",
            escape(&c.name),
            escape(&c.evidence)
        );
    }
    h.push_str("</table>\n");
}

fn metrics_section(h: &mut String, file: &RunFile) {
    let m = file.recompute_metrics();
    let recorded = file.summary.as_ref().map(|s| s.metrics);
    let differing = file
        .compare_with_summary()
        .map(|c| c.differing)
        .unwrap_or_default();
    let _ = writeln!(
        h,
        "<h2>Metrics</h2>\n<p>Recomputed from the /control messages alone (t &gt;= {} s, {} samples), \
         against the daemon's recorded summary.</p>",
        file.transient_s(),
        m.samples
    );
    h.push_str("<table id=\"metrics\">\n<tr><th>metric</th><th>recomputed</th><th>recorded</th><th>comparison</th></tr>\n");
    let rows = metric_rows(&m, recorded.as_ref());
    for (name, now, rec) in rows {
        let cmp = match &rec {
            None => "no summary",
            Some(_) if differing.contains(&name) => "DIFFERS",
            Some(_) => "same",
        };
        let _ = writeln!(
            h,
            "<tr><td>{name}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{cmp}</td></tr>",
            escape(&now),
            escape(rec.as_deref().unwrap_or("-"))
        );
    }
    h.push_str("</table>\n");
    axis_metrics(h, file);
    if let Some(s) = &file.summary {
        kv_table(
            h,
            "summary",
            &[
                ("daemon verdict", s.verdict.as_str().to_owned()),
                ("end reason", s.end_reason.clone()),
                ("lost frames", s.lost_frames.to_string()),
                ("late frames", s.late_frames.to_string()),
                ("rejected frames", s.rejected_frames.to_string()),
                ("foreign frames", s.foreign_frames.to_string()),
                ("alive-counter mismatches", s.alive_mismatches.to_string()),
                ("sensor stuck", s.sensor_stuck.to_string()),
                ("commands refused", s.refused_commands.to_string()),
                ("overruns", s.overruns.to_string()),
                ("missed feedback", s.missed_feedback.to_string()),
                ("cycles expected", s.cycles_expected.to_string()),
                ("cycles logged", s.cycles_logged.to_string()),
            ],
        );
    }
    let cs = file.cycle_stats();
    let opt = |c: Option<u64>| c.map_or("-".to_owned(), |c| c.to_string());
    kv_table(
        h,
        "cycles",
        &[
            ("cycles on /control", cs.logged.to_string()),
            (
                "first .. last",
                format!("{} .. {}", opt(cs.first_cycle), opt(cs.last_cycle)),
            ),
            ("missing", cs.missing.to_string()),
            ("out of order", cs.out_of_order.to_string()),
            ("stale", cs.stale.to_string()),
            ("disabled", cs.disabled.to_string()),
        ],
    );
}

/// Each axis's metrics from its own `/control` records, one column per axis (a multi-axis run
/// only: the table above, like the daemon's summary, is axis 0's).
fn axis_metrics(h: &mut String, file: &RunFile) {
    let names = crate::report_axes::axis_names(file);
    if names.len() < 2 {
        return;
    }
    let _ = writeln!(
        h,
        "<p>A run of {} axes: the table above and the daemon's summary are axis 0's ({}); each \
         axis's metrics from its own /control records:</p>\n<table id=\"axis-metrics\">",
        names.len(),
        escape(&names[0])
    );
    h.push_str("<tr><th>metric</th>");
    for (i, name) in names.iter().enumerate() {
        let _ = write!(h, "<th data-axis=\"{i}\">axis {i}: {}</th>", escape(name));
    }
    h.push_str("</tr>\n");
    let per_axis: Vec<_> = (0..names.len())
        .map(|i| metric_rows(&file.axis_metrics(i as u8), None))
        .collect();
    for (r, (metric, _, _)) in per_axis[0].iter().enumerate() {
        let _ = write!(h, "<tr><td>{metric}</td>");
        for rows in &per_axis {
            let _ = write!(h, "<td class=\"num\">{}</td>", escape(&rows[r].1));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
}

fn frames_section(h: &mut String, file: &RunFile) {
    let fs = file.frame_stats();
    let _ = writeln!(
        h,
        "<h2>Frame statistics</h2>\n<p>{} received, {} sent; {} error, {} remote, {} CAN FD, {} extended-id frames.</p>",
        fs.rx, fs.tx, fs.error_frames, fs.rtr_frames, fs.fd_frames, fs.extended_frames
    );
    h.push_str("<table id=\"frames\">\n<tr><th>direction</th><th>id</th><th>frames</th><th>rate (Hz)</th><th>payload bytes</th></tr>\n");
    for (&(dir, id, ext), st) in &fs.by_id {
        let rate = st.rate_text();
        let id_text = mcap_log::can_id_text(id, ext);
        let _ = writeln!(
            h,
            "<tr><td>{dir}</td><td class=\"num\">{id_text}</td><td class=\"num\">{}</td><td class=\"num\">{rate}</td><td class=\"num\">{}</td></tr>",
            st.count, st.payload_bytes
        );
    }
    h.push_str("</table>\n");
}

fn timing_section(h: &mut String, file: &RunFile) {
    h.push_str("<h2>Timing</h2>\n");
    let t = &file.timing;
    let Some(last) = t.last() else {
        h.push_str("<p>No /timing records.</p>\n");
        return;
    };
    kv_table(
        h,
        "timing",
        &[
            ("/timing records", t.len().to_string()),
            (
                "wake latency max (ns)",
                t.iter()
                    .map(|r| r.wake_latency_max_ns)
                    .max()
                    .unwrap_or(0)
                    .to_string(),
            ),
            (
                "execution time max (ns)",
                t.iter()
                    .map(|r| r.exec_max_ns)
                    .max()
                    .unwrap_or(0)
                    .to_string(),
            ),
            ("overruns (total)", last.overruns_total.to_string()),
            (
                "missed feedback (total)",
                last.missed_feedback_total.to_string(),
            ),
            ("histogram snapshots", file.histograms.len().to_string()),
        ],
    );
}

/// Events listed in full up to this many (the counts table always covers all of them).
const EVENTS_LISTED: usize = 500;

fn events_section(h: &mut String, file: &RunFile) {
    h.push_str("<h2>Events</h2>\n");
    let counts = file.event_counts();
    if counts.is_empty() {
        h.push_str("<p>No events.</p>\n");
        return;
    }
    h.push_str("<table id=\"event-counts\">\n<tr><th>code</th><th>count</th></tr>\n");
    for (code, n) in &counts {
        row(h, &[code, &n.to_string()]);
    }
    h.push_str("</table>\n<table id=\"events\">\n<tr><th>t (s)</th><th>cycle</th><th>level</th><th>code</th><th>text</th></tr>\n");
    let t0 = file
        .metadata
        .as_ref()
        .map_or(0, |m| m.clock.cycle0_monotonic_ns);
    for e in file.events.iter().take(EVENTS_LISTED) {
        let t = (e.t_monotonic_ns as f64 - t0 as f64) * 1e-9;
        row(
            h,
            &[
                &format!("{t:.6}"),
                &e.cycle.to_string(),
                e.level.as_str(),
                e.code.as_str(),
                &e.text,
            ],
        );
    }
    h.push_str("</table>\n");
    if file.events.len() > EVENTS_LISTED {
        let _ = writeln!(
            h,
            "<p>{} more events are in the MCAP file (/events).</p>",
            file.events.len() - EVENTS_LISTED
        );
    }
}

fn configuration(h: &mut String, file: &RunFile) {
    h.push_str("<h2>Configuration</h2>\n");
    if let Some(m) = &file.metadata {
        let r = &m.run;
        kv_table(
            h,
            "run",
            &[
                ("run id", r.run_id.clone()),
                ("case", r.case.to_string()),
                ("controller", r.controller.clone()),
                ("rate (Hz)", r.rate_hz.to_string()),
                ("delay (periods)", r.delay_periods.to_string()),
                ("planned duration (s)", r.duration_s.to_string()),
                ("transient excluded (s)", r.transient_s.to_string()),
                ("host", m.host.hostname.clone()),
                ("kernel", m.host.kernel.clone()),
                ("clock source", m.host.clock_source.clone()),
            ],
        );
        let names = crate::report_axes::axis_names(file);
        if names.len() > 1 {
            let controllers = run_figures::axis_controllers(file);
            h.push_str(
                "<table id=\"axes\">\n<tr><th>axis</th><th>name</th><th>controller</th></tr>\n",
            );
            for (i, name) in names.iter().enumerate() {
                let c = controllers.get(i).map_or("-", String::as_str);
                row(h, &[&i.to_string(), name, c]);
            }
            h.push_str("</table>\n");
        }
        if !m.config_toml.is_empty() {
            let _ = writeln!(
                h,
                "<h3>Bench configuration (TOML)</h3>\n<pre id=\"config-toml\">{}</pre>",
                escape(&m.config_toml)
            );
        }
    } else {
        h.push_str("<p>No spoolbench.run metadata: not a spoolbench run log?</p>\n");
    }
}

/// Every metadata record as written, so that nothing in the file is left out of the report.
fn metadata_records(h: &mut String, file: &RunFile) {
    h.push_str("<h2>Metadata records</h2>\n");
    for (name, map) in &file.metadata_records {
        let _ = writeln!(
            h,
            "<h4>{}</h4>\n<table class=\"metadata\" data-record=\"{}\">",
            escape(name),
            escape(name)
        );
        for (k, v) in map {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td class=\"mono\">{}</td></tr>",
                escape(k),
                escape(v)
            );
        }
        h.push_str("</table>\n");
    }
}
