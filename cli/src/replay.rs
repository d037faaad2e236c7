//! `spoolbench replay RUN.mcap`: the run's controller rebuilt from the log's design and the
//! core's logged command line, fed the logged measurements, misses and skipped cycles
//! (`sim::replay`); every logged pilot command is checked bit for bit.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Context};
use clap::Parser;
use controllers::{Actuator, AnyController, ControllerGains, ControllerKind};
use ipc_contract::{command_flags, CoreArgs};
use mcap_log::{read_run, RunFile, META_CONTROLLER, META_EXTRA};
use reference::Trajectory;
use sim::replay::{replay_axes, CycleFlags, LoggedCycle, ReplayOutcome};
use timing::RunTiming;
use valve_model::ValveParams;

#[derive(Parser, Debug)]
pub struct Args {
    /// The run log to replay.
    pub mcap: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let file = read_run(&args.mcap).with_context(|| format!("replay {}", args.mcap.display()))?;
    let out = replay_run(&file).with_context(|| format!("replay {}", args.mcap.display()))?;
    println!("{}", verdict_line(&out));
    Ok(if out.reproduced() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// What a replay of a run found, axis by axis (one entry for a one-axis run).
#[derive(Debug, Clone, PartialEq)]
pub struct RunReplay {
    /// Each axis's name (as the log names it) and outcome, in the core's order.
    pub axes: Vec<(String, ReplayOutcome)>,
}

impl RunReplay {
    /// Every axis's every pilot command reproduced.
    pub fn reproduced(&self) -> bool {
        self.axes.iter().all(|(_, o)| o.reproduced())
    }
}

/// The one line `replay`, `report` and the HTML report print: for a run of several axes each
/// axis's counts, or the axis that differed first.
pub fn verdict_line(out: &RunReplay) -> String {
    let counts = |o: &ReplayOutcome| {
        format!(
            "{} cycles, {} without feedback, {} skipped, {} resets, {} safe",
            o.cycles_matched, o.missed, o.skipped, o.resets, o.safe_cycles
        )
    };
    let differs = out
        .axes
        .iter()
        .find_map(|(name, o)| o.first_difference.as_ref().map(|d| (name, d)));
    match (out.axes.as_slice(), differs) {
        ([(_, o)], None) => format!(
            "controller behaviour reproduced from the log: yes ({})",
            counts(o)
        ),
        ([_], Some((_, d))) => format!("controller behaviour reproduced from the log: no ({d})"),
        (axes, None) => format!(
            "controller behaviour reproduced from the log: yes ({})",
            axes.iter()
                .map(|(name, o)| format!("axis {name}: {}", counts(o)))
                .collect::<Vec<_>>()
                .join("; ")
        ),
        (_, Some((name, d))) => {
            format!("controller behaviour reproduced from the log: no (axis {name}, {d})")
        }
    }
}

/// One axis as the log describes it: its name, controller, reference and cycles.
pub struct LoggedAxis {
    pub name: String,
    pub controller: AnyController,
    pub trajectory: Trajectory,
    pub cycles: Vec<LoggedCycle>,
}

/// What a run log says the core ran: its timing, miss policy and axes (everything from the
/// log; an error names what it lacks).
pub struct LoggedSetup {
    pub timing: RunTiming,
    pub max_misses: u32,
    pub axes: Vec<LoggedAxis>,
}

/// A [`LoggedSetup`] taken apart axis by axis (index i: axis i), as a replay drives it.
pub struct SetupParts {
    pub timing: RunTiming,
    pub max_misses: u32,
    pub names: Vec<String>,
    pub controllers: Vec<AnyController>,
    pub trajectories: Vec<Trajectory>,
    pub cycles: Vec<Vec<LoggedCycle>>,
}

impl LoggedSetup {
    pub fn into_parts(self) -> SetupParts {
        let mut p = SetupParts {
            timing: self.timing,
            max_misses: self.max_misses,
            names: vec![],
            controllers: vec![],
            trajectories: vec![],
            cycles: vec![],
        };
        for a in self.axes {
            p.names.push(a.name);
            p.controllers.push(a.controller);
            p.trajectories.push(a.trajectory);
            p.cycles.push(a.cycles);
        }
        p
    }
}

/// The run's controllers and core as the log describes them.
pub fn logged_setup(file: &RunFile) -> anyhow::Result<LoggedSetup> {
    let meta = file
        .metadata
        .as_ref()
        .ok_or_else(|| anyhow!("the log has no `spoolbench.run` metadata"))?;
    let n = meta.run.axes.max(1);
    let names = crate::report_axes::axis_names(file);
    let in_axis = |i: usize, e: anyhow::Error| match n {
        1 => e,
        _ => e.context(format!("axis {i} ({})", names[i])),
    };
    let designs = if n == 1 {
        vec![meta.controller_params.clone()]
    } else {
        axis_designs(meta, n)?
    };
    let controllers = designs
        .iter()
        .enumerate()
        .map(|(i, d)| logged_controller(d).map_err(|e| in_axis(i, e)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let argv = meta
        .extra
        .get(daemon::run_metadata::CORE_ARGS_KEY)
        .ok_or_else(|| {
            anyhow!(
                "metadata record `{META_EXTRA}` has no key `{}` (the core's command line: its \
             reference and miss policy); the log was written before replay was supported",
                daemon::run_metadata::CORE_ARGS_KEY
            )
        })?;
    let core = core_args(argv)?;
    let timing = core
        .run_timing()
        .map_err(|e| anyhow!("logged core args: {e}"))?;
    if timing.period_ns() != meta.run.period_ns {
        return Err(anyhow!(
            "the logged core args run at {} ns per cycle, `spoolbench.run` says {} ns",
            timing.period_ns(),
            meta.run.period_ns
        ));
    }
    if core.axes != n {
        return Err(anyhow!(
            "the logged core args run {} axes, `spoolbench.run` says {n}",
            core.axes
        ));
    }
    let mut axes = Vec::with_capacity(n);
    for (i, controller) in controllers.into_iter().enumerate() {
        axes.push(LoggedAxis {
            name: names[i].clone(),
            controller,
            trajectory: core
                .axis_trajectory(i)
                .map_err(|e| in_axis(i, anyhow!("logged core args: {e}")))?,
            cycles: logged_cycles(file, i as u8).map_err(|e| in_axis(i, e))?,
        });
    }
    Ok(LoggedSetup {
        timing,
        max_misses: core.max_misses,
        axes,
    })
}

/// Each axis's controller design of a run of `n` axes (`axis_controllers`), and the log's
/// word that its `/control` records carry each axis's own core view.
fn axis_designs(meta: &mcap_log::RunMetadata, n: usize) -> anyhow::Result<Vec<serde_json::Value>> {
    use daemon::run_metadata::{AXIS_CONTROLLERS_KEY, AXIS_CORE_VIEW_KEY};
    if meta.extra.get(AXIS_CORE_VIEW_KEY).map(String::as_str) != Some("true") {
        return Err(anyhow!(
            "metadata record `{META_EXTRA}` has no key `{AXIS_CORE_VIEW_KEY}`: the log of this \
             {n}-axis run was written before each axis's core flags and misses were logged (its \
             /control records carry the command's), so its axes cannot be replayed"
        ));
    }
    let text = meta.extra.get(AXIS_CONTROLLERS_KEY).ok_or_else(|| {
        anyhow!("metadata record `{META_EXTRA}` has no key `{AXIS_CONTROLLERS_KEY}` (each axis's controller design)")
    })?;
    let designs: Vec<serde_json::Value> = serde_json::from_str(text).map_err(|e| {
        anyhow!("`{META_EXTRA}` key `{AXIS_CONTROLLERS_KEY}` is not a JSON list: {e}")
    })?;
    if designs.len() != n {
        return Err(anyhow!(
            "`{META_EXTRA}` key `{AXIS_CONTROLLERS_KEY}` has {} designs for {n} axes",
            designs.len()
        ));
    }
    Ok(designs)
}

/// Replays a run log, every axis; an error says what the log lacks for it.
pub fn replay_run(file: &RunFile) -> anyhow::Result<RunReplay> {
    let SetupParts {
        timing,
        max_misses,
        names,
        mut controllers,
        trajectories,
        cycles,
    } = logged_setup(file)?.into_parts();
    let mut reference = |i: usize, k: u64| trajectories[i].sample(timing.t_s(k));
    let outcomes = replay_axes(&mut controllers, &mut reference, max_misses, &cycles);
    Ok(RunReplay {
        axes: names.into_iter().zip(outcomes).collect(),
    })
}

fn core_args(argv_json: &str) -> anyhow::Result<CoreArgs> {
    let argv: Vec<String> = serde_json::from_str(argv_json)
        .map_err(|e| anyhow!("`{META_EXTRA}` key `core_args` is not a JSON list: {e}"))?;
    let full = std::iter::once("spoolbench-core".to_owned()).chain(argv);
    <CoreArgs as Parser>::try_parse_from(full)
        .map_err(|e| anyhow!("`{META_EXTRA}` key `core_args` does not parse: {e}"))
}

/// The controller of the logged design (`spoolbench.controller`), every parameter from it.
fn logged_controller(design: &serde_json::Value) -> anyhow::Result<AnyController> {
    let field = |key: &str| {
        design.get(key).ok_or_else(|| {
            anyhow!(
                "metadata record `{META_CONTROLLER}` has no `{key}`{}",
                if key == "gains" {
                    " (the controller's gains; the log was written before they were logged)"
                } else {
                    ""
                }
            )
        })
    };
    let bad = |key: &str, e: &dyn std::fmt::Display| {
        anyhow!("metadata record `{META_CONTROLLER}`, `{key}`: {e}")
    };
    let kind: ControllerKind = field("kind")?
        .as_str()
        .ok_or_else(|| bad("kind", &"not a string"))?
        .parse()
        .map_err(|e| bad("kind", &e))?;
    let nominal_json = field("nominal_params")?;
    // ValveParams fills absent fields with Table 2: refuse a design that lacks one
    let expected = serde_json::to_value(ValveParams::TABLE_2).unwrap_or_default();
    if let (Some(want), Some(have)) = (expected.as_object(), nominal_json.as_object()) {
        if let Some(missing) = want.keys().find(|k| !have.contains_key(*k)) {
            return Err(bad("nominal_params", &format!("has no `{missing}`")));
        }
    }
    let nominal: ValveParams =
        serde_json::from_value(nominal_json.clone()).map_err(|e| bad("nominal_params", &e))?;
    let gains: ControllerGains =
        serde_json::from_value(field("gains")?.clone()).map_err(|e| bad("gains", &e))?;
    let number =
        |key: &str, v: &serde_json::Value| v.as_f64().ok_or_else(|| bad(key, &"not a number"));
    let act = field("actuator")?;
    let limit_v = number(
        "actuator.limit_v",
        act.get("limit_v").unwrap_or(&serde_json::Value::Null),
    )?;
    let resolution_v = number(
        "actuator.resolution_v",
        act.get("resolution_v").unwrap_or(&serde_json::Value::Null),
    )?;
    let actuator = Actuator::new(limit_v, resolution_v).map_err(|e| bad("actuator", &e))?;
    let rate_hz = number("rate_hz", field("rate_hz")?)?;
    let timing = RunTiming::new(rate_hz).map_err(|e| bad("rate_hz", &e))?;
    let delay = number("delay_periods", field("delay_periods")?)?;
    controllers::build_with_gains(kind, &nominal, &gains, &actuator, &timing, delay)
        .map_err(|e| bad("kind", &e))
}

/// Axis `axis`'s `/control` records as the replay's input; every one must carry the core's
/// view.
fn logged_cycles(file: &RunFile, axis: u8) -> anyhow::Result<Vec<LoggedCycle>> {
    if file.axis_cycles(axis).next().is_none() {
        return Err(anyhow!("the log has no /control records"));
    }
    file.axis_cycles(axis).map(logged_cycle).collect()
}

/// One `/control` record as the replay's input (the core's view of the cycle: its flags and
/// counters, the record's axis's own in a run of several axes); an error when it lacks them.
pub fn logged_cycle(c: &mcap_log::CycleRecord) -> anyhow::Result<LoggedCycle> {
    let core = c.core.ok_or_else(|| {
        anyhow!(
            "/control record of cycle {} has no core_flags, skipped_total, \
             consecutive_missed (the log was written before replay was supported)",
            c.cycle
        )
    })?;
    let has = |bit: u32| core.flags & bit != 0;
    Ok(LoggedCycle {
        cycle: c.cycle,
        // the core clears an axis's miss count exactly when it had its Feedback(k)
        position_m: (core.consecutive_missed == 0).then_some(c.position_m),
        skipped_total: core.skipped_total,
        ref_position_m: c.ref_position_m,
        ref_velocity_m_s: c.ref_velocity_m_s,
        pilot_v: c.pilot_command_v,
        flags: CycleFlags {
            stale: has(command_flags::STALE),
            safe_state: has(command_flags::SAFE_STATE),
            recovered: has(command_flags::RECOVERED),
            controller_fault: has(command_flags::CONTROLLER_FAULT),
        },
        consecutive_missed: core.consecutive_missed,
    })
}
