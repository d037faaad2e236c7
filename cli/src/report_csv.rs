//! `spoolbench report RUN.mcap --format csv`: the run's `/control` as one row per cycle with
//! every axis's columns side by side (`hp/position_m`, `lp/position_m`, ...), for tools that
//! cannot split `/control` by its `axis` field (PlotJuggler's CSV loader, a spreadsheet, MATLAB).

use std::collections::BTreeMap;
use std::fmt::Write;

use mcap_log::{CycleRecord, RunFile};

/// One column of an axis: its name and how a record gives its cell.
type Column = (&'static str, fn(&CycleRecord) -> String);

/// The columns of each axis, in order.
const COLUMNS: [Column; 9] = [
    ("ref_position_m", |c| num(c.ref_position_m)),
    ("position_m", |c| num(c.position_m)),
    ("error_m", |c| num(c.error_m)),
    ("pilot_command_v", |c| num(c.pilot_command_v)),
    ("x2_hat_m_s", |c| num(c.x2_hat_m_s)),
    ("x4_hat_m_s3", |c| num(c.x4_hat_m_s3)),
    ("true_disturbance_m_s3", |c| num(c.true_disturbance_m_s3)),
    ("enabled", |c| u8::from(c.enabled).to_string()),
    ("stale", |c| u8::from(c.stale).to_string()),
];

/// A float as Rust prints it (the shortest text that reads back to the same value); NaN (no
/// observer, no known disturbance) as an empty cell, which CSV readers take as missing.
fn num(v: f64) -> String {
    if v.is_nan() {
        String::new()
    } else {
        format!("{v}")
    }
}

/// The CSV text: a header `t_s,cycle,` then each axis's columns (named `<axis>/<column>` in a
/// run of several axes, `<column>` in a one-axis run), one row per logged cycle in cycle order;
/// an axis without a record of that cycle has empty cells.
pub fn csv(file: &RunFile, axis_names: &[String]) -> String {
    let many = axis_names.len() > 1;
    let mut rows: BTreeMap<u64, (f64, Vec<Option<&CycleRecord>>)> = BTreeMap::new();
    for (axis, _) in axis_names.iter().enumerate() {
        for c in file.axis_cycles(axis as u8) {
            let row = rows
                .entry(c.cycle)
                .or_insert_with(|| (c.t_s, vec![None; axis_names.len()]));
            // a cycle logged twice keeps its first record, as the report's metrics do
            row.1[axis].get_or_insert(c);
        }
    }
    let mut out = String::from("t_s,cycle");
    for name in axis_names {
        for (column, _) in COLUMNS {
            if many {
                let _ = write!(out, ",{name}/{column}");
            } else {
                let _ = write!(out, ",{column}");
            }
        }
    }
    out.push('\n');
    for (cycle, (t_s, records)) in &rows {
        let _ = write!(out, "{},{cycle}", num(*t_s));
        for r in records {
            for (_, cell) in COLUMNS {
                out.push(',');
                if let Some(c) = r {
                    out.push_str(&cell(c));
                }
            }
        }
        out.push('\n');
    }
    out
}
