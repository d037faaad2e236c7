//! `spoolbench sim --axis hp --axis lp:controller=C1,case=1`: the offline closed loop of a valve
//! with several axes (`sim::axes`), all in one cycle, one result row per axis named by its axis.

use std::io::Write;
use std::process::ExitCode;

use anyhow::bail;
use controllers::ControllerKind;
use daemon::axes_settings::{validate_scenario_axes, ValidAxis};
use ipc_contract::AxisArgs;
use reference::Case;
use sim::axes::{run_axes, AxisSim};
use sim::SimConfig;

use crate::sim::Args;

/// One value of a list flag (`--case 3`), or `base` when it is not given; a list is refused.
fn single<T: Copy>(
    values: &[String],
    flag: &str,
    base: T,
    parse: impl Fn(&str) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    match values {
        [] => Ok(base),
        [v] if v != "all" => parse(v),
        _ => bail!("{flag}: with --axis, one value (each axis may name its own)"),
    }
}

/// The per-axis configurations: `base` (the `--config` file with the effects) with each axis's
/// controller, case and nominal valve, the flags' rate, delay and duration.
pub fn axis_configs(args: &Args, base: &SimConfig) -> anyhow::Result<Vec<(ValidAxis, SimConfig)>> {
    ipc_contract::check_axis_count("--axis", args.axes.len()).map_err(anyhow::Error::msg)?;
    let controller = single(&args.controller, "--controller", base.controller, |s| {
        Ok(s.parse::<ControllerKind>()?)
    })?;
    let case = single(&args.case, "--case", base.case, |s| Ok(s.parse::<Case>()?))?;
    let one = |v: &[f64], flag: &str, base: f64| match v {
        [] => Ok(base),
        [x] => Ok(*x),
        _ => bail!("{flag}: with --axis, one value"),
    };
    let rate_hz = one(&args.rate, "--rate", base.rate_hz)?;
    let delay_periods = one(&args.delay, "--delay", base.delay_periods)?;
    let base_axis = AxisArgs {
        controller,
        case,
        stimulus: base.stimulus.clone(),
        params: Some(base.nominal_params),
    };
    let axes = validate_scenario_axes(&args.axes, &base_axis, rate_hz)
        .map_err(|e| anyhow::anyhow!("--axis: {e}"))?;
    Ok(axes
        .into_iter()
        .map(|a| {
            let cfg = SimConfig {
                case: a.args.case,
                controller: a.args.controller,
                stimulus: a.args.stimulus.clone(),
                nominal_params: a.args.nominal_params(),
                rate_hz,
                delay_periods,
                duration_s: args.duration.or(base.duration_s),
                ..base.clone()
            };
            (a, cfg)
        })
        .collect())
}

/// Runs `spoolbench sim --axis ...`: one row per axis (JSON: the `RunSummary` with `axis`).
pub fn run(args: &Args, base: &SimConfig) -> anyhow::Result<ExitCode> {
    let configs = axis_configs(args, base)?;
    let sims: Vec<AxisSim> = configs
        .iter()
        .map(|(a, cfg)| AxisSim {
            name: a.name.clone(),
            cfg: cfg.clone(),
        })
        .collect();
    let outcomes = run_axes(&sims, 0)?;
    let mut out = std::io::stdout().lock();
    let mut rows = vec![];
    for (s, o) in sims.iter().zip(&outcomes) {
        let summary = analysis::RunSummary::new(
            s.cfg.case.number(),
            s.cfg.controller.name(),
            s.cfg.rate_hz,
            s.cfg.delay_periods,
            &o.metrics,
        );
        let mut v = serde_json::to_value(&summary)?;
        if let Some(obj) = v.as_object_mut() {
            obj.insert("axis".into(), s.name.clone().into());
        }
        rows.push(v);
        if args.format != crate::sim::Format::Json {
            writeln!(
                out,
                "axis {:<6} case {} {:<8} {} Hz delay {}: max {:.3} %  rms {:.3} %{}",
                s.name,
                s.cfg.case,
                s.cfg.controller,
                s.cfg.rate_hz,
                s.cfg.delay_periods,
                o.metrics.max_err_pct,
                o.metrics.rms_err_pct,
                o.diverged
                    .as_ref()
                    .map_or(String::new(), |d| format!("  diverged: {d}"))
            )?;
        }
    }
    if args.format == crate::sim::Format::Json {
        serde_json::to_writer_pretty(&mut out, &rows)?;
        writeln!(out)?;
    }
    Ok(ExitCode::SUCCESS)
}
