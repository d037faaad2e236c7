//! `spoolbench demo` with both spools of the paper's valve: the axes it runs (the HP spool on the
//! paper's case 3, the LP spool on case 2, a reference of its own), and each axis's `identical`
//! cell: its `/control` bit for bit against `sim --timing-from` of the run.

use analysis::RunSummary;
use controllers::ControllerKind;
use daemon::axes_settings::BenchAxis;
use daemon::scenario::ScenarioAxis;
use daemon::RunResult;
use mcap_log::RunFile;
use reference::Case;
use sim::{SimConfig, SimOutcome, Simulation};

use crate::demo::{Row, DEMO_CONTROLLERS};
use crate::demo_table::{pct, Table};

/// One spool of the demo's valve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoAxis {
    /// The axis's name, as the bench TOML and the API name it.
    pub name: &'static str,
    pub case: Case,
    /// What the output says about it.
    pub what: &'static str,
}

/// The paper's valve, both spools, in the frames' slot order: the HP (inlet) core on the
/// paper's case 3, the case of Table 4 the one-axis demo runs; the LP (return) core on case 2,
/// the paper's triangle, so that the two spools move differently in the same cycles (the paper
/// gives the LP core no reference of its own: it controls one spool).
pub const DEMO_AXES: [DemoAxis; 2] = [
    DemoAxis {
        name: "hp",
        case: Case::Three,
        what: "the HP (inlet) spool on the paper's case 3 (0.006 sin(1.57 t) m)",
    },
    DemoAxis {
        name: "lp",
        case: Case::Two,
        what: "the LP (return) spool on a reference of its own, case 2 (the paper's triangle, \
               0-6 mm every 5 s)",
    },
];

/// The bench's `[[axes]]` for the demo's valve.
pub fn bench_axes() -> Vec<BenchAxis> {
    DEMO_AXES
        .iter()
        .enumerate()
        .map(|(slot, a)| BenchAxis {
            name: a.name.into(),
            slot,
        })
        .collect()
}

/// The run's axes: `kind` on every spool, each on its own case.
pub fn scenario_axes(kind: ControllerKind) -> Vec<ScenarioAxis> {
    DEMO_AXES
        .iter()
        .map(|a| ScenarioAxis {
            name: Some(a.name.into()),
            controller: Some(kind.name().into()),
            case: Some(a.case.number()),
            ..ScenarioAxis::default()
        })
        .collect()
}

/// The offline simulation of one axis alone with ideal timing (the table's sim columns).
pub fn offline_axis(cfg: &SimConfig) -> anyhow::Result<SimOutcome> {
    let controller = cfg
        .build_controller()
        .map_err(|e| anyhow::anyhow!("offline {}: {e}", cfg.controller))?;
    Ok(Simulation::new(cfg, controller, 1)
        .map_err(|e| anyhow::anyhow!("offline {}: {e}", cfg.controller))?
        .run())
}

/// Each axis's `identical` cell, from `sim --timing-from`'s verdict on the run (the offline
/// closed loop with the run's recorded timing, both spools in one valve), and why when it is
/// not a plain "yes": "no @k" on the axis that differed first (on both when the cause is the
/// valve's), "to @k" on the other (compared up to cycle k, where the replay stopped), "?" when
/// the log could not be replayed. One axis: the one-axis demo's cell.
pub(crate) fn identical_cells(file: &RunFile, axes: usize) -> Vec<(String, Option<String>)> {
    let verdict = match crate::timing_from::timing_from(file) {
        Ok(v) => v,
        Err(e) => return vec![("?".to_owned(), Some(daemon::error_chain(&e))); axes],
    };
    let Some(d) = &verdict.first_difference else {
        return vec![("yes".to_owned(), None); axes];
    };
    DEMO_AXES
        .iter()
        .take(axes)
        .map(|a| match verdict.difference_axis.as_deref() {
            Some(name) if name != a.name => (
                format!("to @{}", d.cycle),
                Some(format!(
                    "equal up to cycle {}, where axis {name} differed",
                    d.cycle
                )),
            ),
            _ => (format!("no @{}", d.cycle), Some(d.to_string())),
        })
        .collect()
}

/// The table of a demo with both spools: one row per controller and axis, the offline
/// simulation of the axis alone beside the bench's `/control` of it; late, missed, ovr and
/// the verdict are the run's (both spools share its cycles).
pub fn table(
    sims: &[Vec<anyhow::Result<(RunSummary, SimOutcome)>>],
    results: &[anyhow::Result<RunResult>],
) -> Table {
    crate::demo_table::print_header(true);
    let mut out = AxesTable {
        rows: vec![],
        causes: vec![],
        failures: 0,
    };
    for ((&kind, per_axis), res) in DEMO_CONTROLLERS.iter().zip(sims).zip(results) {
        let file = res.as_ref().map_err(|e| format!("{e:#}")).and_then(|r| {
            mcap_log::read_run(&r.mcap).map_err(|e| format!("{}: {e}", r.mcap.display()))
        });
        let cells = file
            .as_ref()
            .ok()
            .map(|f| identical_cells(f, DEMO_AXES.len()));
        if res.is_err() {
            out.failures += 1;
        }
        for (i, (axis, sim)) in DEMO_AXES.iter().zip(per_axis).enumerate() {
            let (smax, srms, sst) = match sim {
                Ok((s, _)) => (pct(s.max_err_pct), pct(s.rms_err_pct), s.stable.to_string()),
                Err(_) => (pct(f64::NAN), pct(f64::NAN), "?".into()),
            };
            let lead = format!(
                "{:<8} | {:<4} | {} {} {:>6} |",
                kind.name(),
                axis.name,
                smax,
                srms,
                sst
            );
            let (Ok(r), Ok(f)) = (res, &file) else {
                {
                    let e = file.as_ref().err().map_or("", String::as_str);
                    println!("{lead} bench run failed: {e}");
                    out.rows.push(Row {
                        kind,
                        axis: Some(axis.name),
                        sim_stable: sim.as_ref().ok().map(|(s, _)| s.stable),
                        bench: None,
                    });
                    continue;
                }
            };
            let m = f.axis_metrics(i as u8);
            let (identical, why) = cells
                .as_ref()
                .and_then(|c| c.get(i).cloned())
                .unwrap_or_else(|| ("?".to_owned(), None));
            if let Some(why) = why {
                // the run's disturbed cycle is the same for both axes: one note for the run
                let text = format!("{identical}: {why}");
                match out.causes.last_mut() {
                    Some((k, axes, t)) if *k == kind && *t == text => axes.push(axis.name),
                    _ => out.causes.push((kind, vec![axis.name], text)),
                }
            }
            let none = m.samples == 0;
            let or_nan = |x: f64| if none { f64::NAN } else { x };
            println!(
                "{lead} {} {} {:>6} | {:>9} | {:>5} {:>6} {:>5} | {:<12} | {}",
                pct(or_nan(m.max_err_pct)),
                pct(or_nan(m.rms_err_pct)),
                m.stable,
                identical,
                r.late_feedback,
                r.missed_feedback,
                r.overruns,
                r.verdict,
                r.mcap.display()
            );
            out.rows.push(Row {
                kind,
                axis: Some(axis.name),
                sim_stable: sim.as_ref().ok().map(|(s, _)| s.stable),
                bench: Some((m.stable, or_nan(m.max_err_pct))),
            });
        }
    }
    Table {
        rows: out.rows,
        causes: out
            .causes
            .into_iter()
            .map(|(k, axes, text)| format!("{} ({}): {text}", k.name(), axes.join(", ")))
            .collect(),
        failures: out.failures,
    }
}

/// [`Table`] while it is filled: the causes by controller, with the axes they apply to.
struct AxesTable {
    rows: Vec<Row>,
    causes: Vec<(ControllerKind, Vec<&'static str>, String)>,
    failures: usize,
}

/// What `identical` means in a demo with both spools (printed under its table).
pub fn print_notes() {
    println!("identical (per axis) = every cycle of the axis's /control equals the offline closed loop run with the bench's recorded");
    println!("timing (`spoolbench sim --timing-from RUN.mcap`: both spools in one valve) bit for bit; `no @k` names the cycle and cause,");
    println!("`to @k` = equal up to cycle k, where the other axis differed. The sim columns are the offline simulation of the axis");
    println!("alone with ideal timing (`spoolbench sim --axis hp --axis lp:case=2 ...`); late, missed, ovr and verdict are the run's.");
}
