//! `spoolbench report --html` of a two-axis run log: one named figure set and one metrics
//! column per axis, each from that axis's own `/control` records; a one-axis report has none.

// the log tests' synthetic run, one copy for both crates
#[path = "../../mcap-log/tests/mcap_support/mod.rs"]
mod mcap_support;

use std::path::{Path, PathBuf};
use std::process::Command;

use mcap_log::{CycleRecord, LogOptions, RunLog};
use mcap_support::{log_all, synthetic_run, temp_path};

const FIGURES: [&str; 5] = [
    "fig-tracking",
    "fig-error",
    "fig-disturbance",
    "fig-disturbance-error",
    "fig-pilot",
];

/// Axis 1 of the synthetic run: axis 0's records with the error mirrored and tripled and the
/// pilot scaled, so that its metrics and its lines differ from axis 0's.
fn axis1(c: &CycleRecord) -> CycleRecord {
    CycleRecord {
        axis: 1,
        position_m: c.ref_position_m - 3.0 * (c.position_m - c.ref_position_m),
        error_m: -3.0 * c.error_m,
        pilot_command_v: -0.5 * c.pilot_command_v,
        ..*c
    }
}

/// A two-axis run named `hp` and `lp`, logged as the daemon does (per cycle: its frames, axis
/// 0's record, axis 1's, then timing, histograms and events).
fn write_two_axis_run(name: &str) -> (PathBuf, mcap_support::SyntheticRun) {
    let mut run = synthetic_run(1000.0, 2.0);
    run.meta.run.axes = 2;
    run.meta.extra.insert(
        daemon::run_metadata::AXIS_NAMES_KEY.to_owned(),
        r#"["hp","lp"]"#.to_owned(),
    );
    run.meta.extra.insert(
        daemon::run_metadata::AXIS_CONTROLLERS_KEY.to_owned(),
        r#"[{"kind":"C1-pred"},{"kind":"C1-qs"}]"#.to_owned(),
    );
    let path = temp_path(name);
    let log = RunLog::create_with_options(&path, &run.meta, &LogOptions::default()).unwrap();
    let mut frames = run.frames.iter();
    let mut timing = run.timing.iter().peekable();
    let mut hist = run.histograms.iter().peekable();
    let mut events = run.events.iter().peekable();
    for c in &run.cycles {
        for f in frames.by_ref().take(3) {
            assert!(log.log_frame(f), "queue full in a test");
        }
        assert!(log.log_cycle(c));
        assert!(log.log_cycle(&axis1(c)));
        while let Some(t) = timing.next_if(|t| t.cycle <= c.cycle) {
            assert!(log.log_timing(t));
        }
        while let Some(h) = hist.next_if(|h| h.cycle <= c.cycle) {
            assert!(log.log_histogram(h));
        }
        while let Some(e) = events.next_if(|e| e.cycle <= c.cycle) {
            assert!(log.log_event(e));
        }
    }
    for e in events {
        assert!(log.log_event(e));
    }
    log.finish(&run.summary).unwrap();
    (path, run)
}

fn html_report(mcap: &Path, name: &str) -> String {
    let out = temp_path(&format!("{name}-report")).with_extension("html");
    let status = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .args(["report", "--html"])
        .arg(&out)
        .arg(mcap)
        .output()
        .expect("run spoolbench");
    assert_eq!(
        status.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let html = std::fs::read_to_string(&out).expect("the HTML report was written");
    std::fs::remove_file(&out).ok();
    html
}

/// The text of the element that opens at `id="<id>"` up to its closing `</tag>`.
fn element<'a>(html: &'a str, id: &str, tag: &str) -> &'a str {
    let at = html
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("#{id} missing"));
    let end = html[at..]
        .find(&format!("</{tag}>"))
        .unwrap_or_else(|| panic!("#{id} not closed"));
    &html[at..at + end]
}

/// The `points="..."` lists of every polyline in `html`, as point lists.
fn polylines(html: &str) -> Vec<&str> {
    html.split("<polyline")
        .skip(1)
        .map(|p| {
            let start = p.find("points=\"").expect("polyline has points") + 8;
            &p[start..start + p[start..].find('"').unwrap()]
        })
        .collect()
}

#[test]
fn each_axis_has_its_own_named_figures_and_metrics() {
    let (path, _run) = write_two_axis_run("html-two-axes");
    let html = html_report(&path, "html-two-axes");
    let file = mcap_log::read_run(&path).unwrap();

    assert!(html.contains("axes hp + lp"), "the title names the axes");
    // One section per axis, in the core's order, named from the log's axis_names.
    assert_eq!(html.matches("<section class=\"axis-figures\"").count(), 2);
    let hp = element(&html, "axis0-figures", "section");
    let lp = element(&html, "axis1-figures", "section");
    assert!(hp.contains("data-axis-name=\"hp\"") && hp.contains("<h3>Axis 0: hp (C1-pred)</h3>"));
    assert!(lp.contains("data-axis-name=\"lp\"") && lp.contains("<h3>Axis 1: lp (C1-qs)</h3>"));
    // the configuration lists the axes with their controllers
    let axes = element(&html, "axes", "table");
    assert!(
        axes.contains("<td>1</td><td>lp</td><td>C1-qs</td>"),
        "{axes}"
    );
    for (i, name, section) in [(0, "hp", hp), (1, "lp", lp)] {
        for fig in FIGURES {
            let id = format!("{fig}-axis{i}");
            assert!(
                section.contains(&format!("id=\"{id}\"")),
                "#{id} not in its section"
            );
            let f = element(&html, &id, "figure");
            assert!(
                f.contains("<svg") && f.contains("<polyline"),
                "#{id} draws nothing"
            );
            assert!(
                f.contains(&format!("axis {name}: ")),
                "#{id} is not named {name}"
            );
        }
        // no unsuffixed (one-axis) figure ids in a multi-axis report
        assert!(!section.contains("id=\"fig-tracking\""));
    }
    // Each axis's lines are its own records: the error panels differ (axis 1's is -3x axis 0's).
    // (the longest polyline of a panel is its data line; the rest are grid and ticks)
    let line = |id: &str| {
        polylines(element(&html, id, "figure"))
            .into_iter()
            .max_by_key(|p| p.split_whitespace().count())
            .expect("a drawn line")
    };
    let (err0, err1) = (line("fig-error-axis0"), line("fig-error-axis1"));
    assert!(err0.split_whitespace().count() > 100, "{err0}");
    assert_ne!(err0, err1);
    // The latency figure is the run's, once.
    assert_eq!(html.matches("id=\"fig-latency\"").count(), 1);

    // The metrics table has one column per axis, with each axis's recomputed numbers.
    let table = element(&html, "axis-metrics", "table");
    assert!(table.contains("axis 0: hp") && table.contains("axis 1: lp"));
    for axis in 0..2u8 {
        let m = file.axis_metrics(axis);
        for needle in [
            format!("{:.6}", m.max_err_pct),
            format!("{:.6}", m.rms_err_pct),
            format!("{:.6e}", m.max_abs_err_m),
        ] {
            assert!(table.contains(&needle), "axis {axis}: {needle} missing");
        }
    }
    let (m0, m1) = (file.axis_metrics(0), file.axis_metrics(1));
    assert!(
        m1.max_abs_err_m > m0.max_abs_err_m,
        "axis 1's error is the larger"
    );
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_one_axis_report_has_no_axis_sections() {
    let run = synthetic_run(1000.0, 1.0);
    let path = temp_path("html-one-axis");
    let log = RunLog::create_with_options(&path, &run.meta, &LogOptions::default()).unwrap();
    log_all(&log, &run);
    log.finish(&run.summary).unwrap();
    let html = html_report(&path, "html-one-axis");
    for fig in FIGURES {
        assert_eq!(html.matches(&format!("id=\"{fig}\"")).count(), 1, "#{fig}");
        assert!(!html.contains(&format!("id=\"{fig}-axis0\"")));
    }
    for absent in ["axis-figures", "axis-metrics", "axes hp", "id=\"axes\""] {
        assert!(!html.contains(absent), "{absent} in a one-axis report");
    }
    std::fs::remove_file(&path).ok();
}

/// `spoolbench report --format csv` of `mcap`: its header and rows, split at commas.
fn csv_report(mcap: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .args(["report", "--format", "csv"])
        .arg(mcap)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(str::to_owned).collect());
    (lines.next().expect("a header"), lines.collect())
}

#[test]
fn the_csv_puts_each_axis_beside_the_other_and_every_value_reads_back_exactly() {
    let (path, run) = write_two_axis_run("csv-two-axes");
    let (header, rows) = csv_report(&path);
    assert_eq!(&header[..2], ["t_s", "cycle"]);
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}: {header:?}"))
    };
    assert_eq!(rows.len(), run.cycles.len(), "one row per cycle");
    for (row, c) in rows.iter().zip(&run.cycles) {
        assert_eq!(row.len(), header.len());
        assert_eq!(row[col("cycle")], c.cycle.to_string());
        let lp = axis1(c);
        for (name, want) in [
            ("hp/position_m", c.position_m),
            ("hp/error_m", c.error_m),
            ("hp/pilot_command_v", c.pilot_command_v),
            ("lp/position_m", lp.position_m),
            ("lp/error_m", lp.error_m),
            ("lp/pilot_command_v", lp.pilot_command_v),
        ] {
            let cell = &row[col(name)];
            if want.is_nan() {
                assert_eq!(cell, "", "cycle {}: {name}: NaN is an empty cell", c.cycle);
            } else {
                let got: f64 = cell.parse().unwrap();
                assert_eq!(got.to_bits(), want.to_bits(), "cycle {}: {name}", c.cycle);
            }
        }
    }
    // the two-spool PlotJuggler layout (for this CSV) plots columns that exist
    let layout = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../dashboards/spoolbench-two-spools.plotjuggler.xml"),
    )
    .unwrap();
    let curves: Vec<&str> = layout
        .split("<curve name=\"")
        .skip(1)
        .map(|s| s.split('"').next().unwrap())
        .collect();
    assert!(curves.len() >= 8, "{curves:?}");
    for c in &curves {
        assert!(
            header.iter().any(|h| h == c),
            "layout curve {c} is no CSV column"
        );
    }
    for axis in ["hp/", "lp/"] {
        assert!(curves.iter().any(|c| c.starts_with(axis)), "{axis} plotted");
    }
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_one_axis_csv_names_its_columns_without_an_axis() {
    let run = synthetic_run(1000.0, 1.0);
    let path = temp_path("csv-one-axis");
    let log = RunLog::create_with_options(&path, &run.meta, &LogOptions::default()).unwrap();
    log_all(&log, &run);
    log.finish(&run.summary).unwrap();
    let (header, rows) = csv_report(&path);
    assert!(header.iter().any(|h| h == "position_m"), "{header:?}");
    assert!(!header.iter().any(|h| h.contains('/')), "{header:?}");
    assert_eq!(rows.len(), run.cycles.len());
    std::fs::remove_file(&path).ok();
}
