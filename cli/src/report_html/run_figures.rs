//! The report's figures as inline SVG: tracking, tracking error and disturbance panels like the
//! paper's Figures 3-10 (one set per axis of a multi-axis run, each named), and the wake-up
//! latency histogram (drawn by [`crate::figures`]).

use std::fmt::Write as _;

use ipc_contract::DurationHistogram;
use mcap_log::{CycleRecord, HistogramKind, RunFile};

use super::{escape, HtmlReportError};
use crate::figures::{self, Bar, Series, ESTIMATE, MEASURED, OTHER, REFERENCE};

/// Picks a power-of-1000 display scale for values up to `max_abs`: (factor, unit prefix).
fn scale_for(max_abs: f64) -> (f64, &'static str) {
    const STEPS: [(f64, &str); 7] = [
        (1e-9, "1e9 "),
        (1e-6, "1e6 "),
        (1e-3, "1e3 "),
        (1.0, ""),
        (1e3, "1e-3 "),
        (1e6, "1e-6 "),
        (1e9, "1e-9 "),
    ];
    for (factor, name) in STEPS {
        if max_abs * factor >= 1.0 {
            return (factor, name);
        }
    }
    (1.0, "")
}

fn figure(h: &mut String, id: &str, svg: &str, caption: &str) {
    let _ = writeln!(
        h,
        "<figure id=\"{id}\">\n{svg}\n<figcaption>{}</figcaption>\n</figure>",
        escape(caption)
    );
}

pub(super) fn figures_section(h: &mut String, file: &RunFile) -> Result<(), HtmlReportError> {
    h.push_str("<h2>Figures</h2>\n");
    let names = crate::report_axes::axis_names(file);
    if names.len() < 2 {
        let cycles: Vec<&CycleRecord> = file.cycles.iter().collect();
        axis_figures(h, file, &cycles, &AxisLabel::ONE)?;
    } else {
        // One figure set per axis, from that axis's own /control records.
        let controllers = axis_controllers(file);
        for (i, name) in names.iter().enumerate() {
            let cycles: Vec<&CycleRecord> = file.axis_cycles(i as u8).collect();
            let controller = match controllers.get(i).filter(|c| !c.is_empty()) {
                Some(c) => format!(" ({})", escape(c)),
                None => String::new(),
            };
            let _ = writeln!(
                h,
                "<section class=\"axis-figures\" id=\"axis{i}-figures\" data-axis=\"{i}\" \
                 data-axis-name=\"{n}\">\n<h3>Axis {i}: {n}{controller}</h3>",
                n = escape(name)
            );
            let label = AxisLabel {
                id_suffix: format!("-axis{i}"),
                title_prefix: format!("axis {name}: "),
            };
            axis_figures(h, file, &cycles, &label)?;
            h.push_str("</section>\n");
        }
    }
    latency_figure(h, file)?;
    Ok(())
}

/// Each axis's controller as the log records it (`axis_controllers`' `kind`), in axis order;
/// empty where the log names none (a one-axis run: the run's controller is axis 0's).
pub(super) fn axis_controllers(file: &RunFile) -> Vec<String> {
    let designs: Vec<serde_json::Value> = file
        .metadata
        .as_ref()
        .and_then(|m| m.extra.get(daemon::run_metadata::AXIS_CONTROLLERS_KEY))
        .and_then(|t| serde_json::from_str(t).ok())
        .unwrap_or_default();
    designs
        .iter()
        .map(|d| d["kind"].as_str().unwrap_or_default().to_owned())
        .collect()
}

/// How one axis's figures are told apart: a suffix on their ids, a prefix on their titles
/// (both empty in a one-axis run, whose report is as before).
struct AxisLabel {
    id_suffix: String,
    title_prefix: String,
}

impl AxisLabel {
    const ONE: AxisLabel = AxisLabel {
        id_suffix: String::new(),
        title_prefix: String::new(),
    };
}

/// Tracking, error, disturbance and pilot figures of one axis's `/control` records `c`.
fn axis_figures(
    h: &mut String,
    file: &RunFile,
    c: &[&CycleRecord],
    label: &AxisLabel,
) -> Result<(), HtmlReportError> {
    let id = |base: &str| format!("{base}{}", label.id_suffix);
    let title = |t: &str| format!("{}{t}", label.title_prefix);
    if c.is_empty() {
        h.push_str("<p>No /control messages: nothing to plot.</p>\n");
        return Ok(());
    }
    const MM: f64 = 1e3;
    const UM: f64 = 1e6;
    let series = |f: &dyn Fn(&CycleRecord) -> f64| -> Vec<(f64, f64)> {
        c.iter().map(|r| (r.t_s, f(r))).collect()
    };
    let svg = figures::line_panel(
        &title("position tracking: reference x1d and measured y"),
        "position (mm)",
        &[
            Series::new(
                "reference x1d",
                REFERENCE,
                &series(&|r| r.ref_position_m * MM),
            ),
            Series::new("measured y", MEASURED, &series(&|r| r.position_m * MM)),
        ],
    )?;
    figure(
        h,
        &id("fig-tracking"),
        &svg,
        "Tracking (as the paper's Figures 3a, 5a, 7a, 9a).",
    );
    let svg = figures::line_panel(
        &title("tracking error y - x1d"),
        "error (um)",
        &[Series::new("error", MEASURED, &series(&|r| r.error_m * UM))],
    )?;
    figure(
        h,
        &id("fig-error"),
        &svg,
        "Tracking error (as Figures 3b, 5b, 7b, 9c).",
    );

    if c.iter().any(|r| r.x4_hat_m_s3.is_finite()) {
        let has_truth = c.iter().any(|r| r.true_disturbance_m_s3.is_finite());
        let max_abs = c
            .iter()
            .flat_map(|r| [r.x4_hat_m_s3, r.true_disturbance_m_s3])
            .filter(|v| v.is_finite())
            .fold(0.0, |m: f64, v| m.max(v.abs()));
        let (factor, prefix) = scale_for(max_abs);
        let mut lines = Vec::new();
        if has_truth {
            lines.push(Series::new(
                "true D",
                REFERENCE,
                &series(&|r| r.true_disturbance_m_s3 * factor),
            ));
        }
        lines.push(Series::new(
            "estimate x4_hat",
            ESTIMATE,
            &series(&|r| r.x4_hat_m_s3 * factor),
        ));
        let svg = figures::line_panel(
            &title("lumped disturbance D (Eq. 8) and its estimate x4_hat"),
            &format!("D ({prefix}m/s^3)"),
            &lines,
        )?;
        figure(
            h,
            &id("fig-disturbance"),
            &svg,
            if has_truth {
                "Disturbance estimate against the true D (as Figures 4a, 6a, 8a, 10a)."
            } else {
                "Disturbance estimate (as Figures 4a, 6a, 8a, 10a); the true D was not recorded."
            },
        );
        if has_truth {
            // Normalised as dist_est_err_pct: by max|D| after the transient.
            let transient = file.transient_s();
            let max_d = c
                .iter()
                .filter(|r| r.t_s >= transient)
                .map(|r| r.true_disturbance_m_s3.abs())
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max)
                .max(f64::MIN_POSITIVE);
            let pts: Vec<(f64, f64)> = c
                .iter()
                .filter(|r| r.t_s >= transient)
                .map(|r| {
                    (
                        r.t_s,
                        100.0 * (r.x4_hat_m_s3 - r.true_disturbance_m_s3) / max_d,
                    )
                })
                .collect();
            let svg = figures::line_panel(
                &title("estimation error (x4_hat - D) / max|D|, after the transient"),
                "error (%)",
                &[Series::new("estimation error", ESTIMATE, &pts)],
            )?;
            figure(
                h,
                &id("fig-disturbance-error"),
                &svg,
                "Estimation error (as Figures 4b, 6b, 8b, 10b).",
            );
        }
    } else {
        h.push_str("<p>The controller of this axis has no observer (x4_hat is NaN throughout): no disturbance figure.</p>\n");
    }
    let svg = figures::line_panel(
        &title("pilot command u"),
        "pilot voltage (V)",
        &[Series::new(
            "pilot command",
            OTHER,
            &series(&|r| r.pilot_command_v),
        )],
    )?;
    figure(
        h,
        &id("fig-pilot"),
        &svg,
        "The pilot voltage the controller computed in each cycle.",
    );
    Ok(())
}

fn latency_figure(h: &mut String, file: &RunFile) -> Result<(), HtmlReportError> {
    const US: f64 = 1e-3;
    let snapshot = file
        .histograms
        .iter()
        .filter(|r| r.kind == HistogramKind::WakeLatency)
        .max_by_key(|r| (r.cycle, r.total_count));
    let (bars, caption) = if let Some(s) = snapshot {
        let bars: Vec<Bar> = (0..s.counts.len())
            .map(|i| Bar {
                lower: s.bin_lower_ns[i] as f64 * US,
                // The overflow bucket ends at u64::MAX: draw it up to the recorded maximum.
                upper: s.bin_upper_ns[i].min(s.max_ns.max(s.bin_lower_ns[i]) + 1) as f64 * US,
                count: s.counts[i],
            })
            .collect();
        let mean = if s.total_count > 0 {
            s.sum_ns as f64 / s.total_count as f64 * US
        } else {
            f64::NAN
        };
        (
            bars,
            format!(
                "Wake-up latency of the core, the last cumulative snapshot on /timing/histogram \
                 (cycle {}): {} cycles, min {:.3} us, mean {:.3} us, max {:.3} us.",
                s.cycle,
                s.total_count,
                s.min_ns as f64 * US,
                mean,
                s.max_ns as f64 * US
            ),
        )
    } else if !file.timing.is_empty() {
        let mut hist = DurationHistogram::new();
        for t in &file.timing {
            hist.record(t.wake_latency_ns);
        }
        let bars = hist
            .buckets
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(i, &n)| {
                let (lo, hi) = DurationHistogram::bucket_range(i);
                Bar {
                    lower: lo as f64 * US,
                    upper: hi.min(hist.max_ns + 1) as f64 * US,
                    count: n,
                }
            })
            .collect();
        (
            bars,
            format!(
                "Wake-up latency from the {} /timing records (no histogram snapshot was \
                 recorded: one sample per record).",
                file.timing.len()
            ),
        )
    } else {
        h.push_str("<p>No timing was recorded: no latency histogram.</p>\n");
        return Ok(());
    };
    let svg = figures::histogram("wake-up latency", "latency (us)", &bars)?;
    figure(h, "fig-latency", &svg, &caption);
    if !file.timing.is_empty() {
        let anchor = file.metadata.as_ref().map(|m| m.clock.cycle0_monotonic_ns);
        let t0 = anchor.unwrap_or(file.timing[0].t_monotonic_ns);
        let pts: Vec<(f64, f64)> = file
            .timing
            .iter()
            .map(|t| {
                (
                    (t.t_monotonic_ns as f64 - t0 as f64) * 1e-9,
                    t.wake_latency_max_ns as f64 * US,
                )
            })
            .collect();
        let svg = figures::line_panel(
            "largest wake-up latency per /timing record",
            "latency (us)",
            &[Series::new("wake_latency_max", ESTIMATE, &pts)],
        )?;
        figure(h, "fig-latency-time", &svg, "Wake-up latency over the run.");
    }
    Ok(())
}
