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
use sim::replay::{replay, CycleFlags, LoggedCycle, ReplayOutcome};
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

/// The one line `replay`, `report` and the HTML report print.
pub fn verdict_line(out: &ReplayOutcome) -> String {
    match &out.first_difference {
        None => format!(
            "controller behaviour reproduced from the log: yes ({} cycles, {} without feedback, \
             {} skipped, {} resets, {} safe)",
            out.cycles_matched, out.missed, out.skipped, out.resets, out.safe_cycles
        ),
        Some(d) => format!("controller behaviour reproduced from the log: no ({d})"),
    }
}

/// What a run log says the core ran: its controller, timing, reference, miss policy and
/// cycles (everything from the log; an error names what it lacks).
pub struct LoggedSetup {
    pub controller: AnyController,
    pub timing: RunTiming,
    pub trajectory: Trajectory,
    pub max_misses: u32,
    pub cycles: Vec<LoggedCycle>,
}

/// The run's controller and core as the log describes them.
pub fn logged_setup(file: &RunFile) -> anyhow::Result<LoggedSetup> {
    let meta = file
        .metadata
        .as_ref()
        .ok_or_else(|| anyhow!("the log has no `spoolbench.run` metadata"))?;
    let controller = logged_controller(&meta.controller_params)?;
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
    let trajectory = core
        .trajectory()
        .map_err(|e| anyhow!("logged core args: {e}"))?;
    Ok(LoggedSetup {
        controller,
        timing,
        trajectory,
        max_misses: core.max_misses,
        cycles: logged_cycles(file)?,
    })
}

/// Replays a run log; an error says what the log lacks for it.
pub fn replay_run(file: &RunFile) -> anyhow::Result<ReplayOutcome> {
    let LoggedSetup {
        mut controller,
        timing,
        trajectory,
        max_misses,
        cycles,
    } = logged_setup(file)?;
    let mut reference = |k: u64| trajectory.sample(timing.t_s(k));
    Ok(replay(&mut controller, &mut reference, max_misses, &cycles))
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

/// The `/control` records as the replay's input; every one must carry the core's view.
fn logged_cycles(file: &RunFile) -> anyhow::Result<Vec<LoggedCycle>> {
    if file.cycles.is_empty() {
        return Err(anyhow!("the log has no /control records"));
    }
    file.cycles
        .iter()
        .map(|c| {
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
                // the core clears its miss count exactly when it had Feedback(k)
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
        })
        .collect()
}
