//! `spoolbench report` per axis: each axis's metrics from its own `/control` records and its
//! name (the run's `axis_names`), for a run of more than one axis (a one-axis report is as before).

use std::fmt::Write;

use mcap_log::RunFile;

/// The run's axes by name, in the core's order (`axis<i>` where the log names none).
pub fn axis_names(file: &RunFile) -> Vec<String> {
    let n = file.metadata.as_ref().map_or(1, |m| m.run.axes.max(1));
    let named: Vec<String> = file
        .metadata
        .as_ref()
        .and_then(|m| m.extra.get(daemon::run_metadata::AXIS_NAMES_KEY))
        .and_then(|t| serde_json::from_str(t).ok())
        .unwrap_or_default();
    (0..n)
        .map(|i| named.get(i).cloned().unwrap_or_else(|| format!("axis{i}")))
        .collect()
}

/// `[{axis, name, metrics}]` of a multi-axis run; None for one axis.
pub fn axes_json(
    file: &RunFile,
    metrics_json: impl Fn(&analysis::Metrics) -> serde_json::Value,
) -> Option<serde_json::Value> {
    let names = axis_names(file);
    (names.len() > 1).then(|| {
        names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                serde_json::json!({
                    "axis": i,
                    "name": name,
                    "metrics": metrics_json(&file.axis_metrics(i as u8)),
                })
            })
            .collect()
    })
}

/// One line per axis of a multi-axis run (empty for one axis).
pub fn axes_text(file: &RunFile) -> String {
    let names = axis_names(file);
    let mut s = String::new();
    if names.len() < 2 {
        return s;
    }
    let _ = writeln!(
        s,
        "axes:      {} in one cycle, each from its own /control records",
        names.len()
    );
    for (i, name) in names.iter().enumerate() {
        let m = file.axis_metrics(i as u8);
        let _ = writeln!(
            s,
            "  {i} {name:<6} max {:.3} %  rms {:.3} %  max |e| {:.3e} m  {} samples{}",
            m.max_err_pct,
            m.rms_err_pct,
            m.max_abs_err_m,
            m.samples,
            if m.stable { "" } else { "  UNSTABLE" }
        );
    }
    s
}
