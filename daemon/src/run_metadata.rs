//! The run log's metadata: the scenario from its one timing, the clock anchor, the bench's
//! configuration, the controller's design as the core builds it, the plant and the device.

use ipc_contract::CoreArgs;
use mcap_log::{ClockAnchor, RunInfo, RunMetadata};

use crate::config::BenchConfig;
use crate::relay::DeviceProfile;
use crate::scenario::ValidScenario;

/// The `spoolbench.extra` key holding the core's argument list (a JSON array of strings).
pub const CORE_ARGS_KEY: &str = "core_args";
/// The `spoolbench.extra` key holding the axes' names in the core's order (a JSON array of
/// strings; only in a run of more than one axis).
pub const AXIS_NAMES_KEY: &str = "axis_names";
/// The `spoolbench.extra` key saying (`"true"`) that each `/control` record's core flags and
/// miss count are its axis's own (`mcap_log::CoreCycle`; only in a run of more than one axis:
/// a log without it has the command's, and its axes cannot be replayed one by one).
pub const AXIS_CORE_VIEW_KEY: &str = "control_core_per_axis";
/// The `spoolbench.extra` key holding each axis's controller design (a JSON array; only in a
/// run of more than one axis: axis 0's is also the run's controller parameters).
pub const AXIS_CONTROLLERS_KEY: &str = "axis_controllers";

/// The run's metadata: the scenario from its one timing, the clock anchor, the bench's
/// configuration, what the core builds its controller from, the plant, the device.
pub fn run_metadata<P: DeviceProfile>(
    cfg: &BenchConfig,
    config_text: &str,
    sc: &ValidScenario,
    core_args: &CoreArgs,
    run_id: u64,
    profile: &P,
) -> Result<RunMetadata, String> {
    let info = RunInfo::new(
        &sc.name,
        sc.case.number(),
        sc.controller.name(),
        &sc.timing,
        sc.delay_periods,
        sc.duration_s,
    );
    let mut meta = RunMetadata::new(RunInfo {
        axes: sc.axes(),
        ..info
    });
    // cycle 0 comes start_lead_ms after the core opens its ports; the anchor is refined
    // from nothing better here, so it is read now plus the lead
    let lead_ns = cfg.core.start_lead_ms * 1_000_000;
    let now = ClockAnchor::now();
    meta.clock = ClockAnchor {
        cycle0_monotonic_ns: now.cycle0_monotonic_ns + lead_ns,
        cycle0_unix_ns: now.cycle0_unix_ns + lead_ns,
    };
    meta.config_toml = config_text.to_owned();
    // what the core builds its controller from: logged from the same arguments it gets
    let plan = core_args
        .run_plan()
        .map_err(|e| format!("core arguments: {e}"))?;
    meta.controller_params = serde_json::to_value(plan.design).unwrap_or_default();
    meta.plant_params = emulator_params_json(cfg);
    let axes = serde_json::to_string(profile.axes().as_slice()).unwrap_or_default();
    // the core's whole command line: its reference and miss policy, for `spoolbench replay`
    let core_argv = serde_json::to_string(&core_args.to_args()).unwrap_or_default();
    for (key, value) in [
        ("bench_id", cfg.bench_id.clone()),
        ("transport", cfg.transport.clone()),
        ("core_run_id", format!("{run_id:#x}")),
        ("core_priority", cfg.core.priority.to_string()),
        (
            "core_feedback_deadline",
            cfg.core.feedback_deadline.to_string(),
        ),
        ("device_profile", profile.name().to_owned()),
        ("device_axes", axes),
        (CORE_ARGS_KEY, core_argv),
    ] {
        meta.extra.insert(key.into(), value);
    }
    if sc.axes() > 1 {
        // each axis's name and controller design, in the core's (the device's slot) order
        let names: Vec<&str> = sc.named_axes.iter().map(|a| a.name.as_str()).collect();
        let designs = (0..sc.axes())
            .map(|i| core_args.axis_design(i))
            .collect::<Result<Vec<_>, String>>()
            .map_err(|e| format!("core arguments: {e}"))?;
        meta.extra.insert(
            AXIS_NAMES_KEY.into(),
            serde_json::to_string(&names).unwrap_or_default(),
        );
        meta.extra.insert(
            AXIS_CONTROLLERS_KEY.into(),
            serde_json::to_string(&designs).unwrap_or_default(),
        );
        meta.extra.insert(AXIS_CORE_VIEW_KEY.into(), "true".into());
    }
    Ok(meta)
}

fn emulator_params_json(cfg: &BenchConfig) -> serde_json::Value {
    let Some(emu) = &cfg.emulator else {
        return serde_json::json!({ "emulated": false });
    };
    let cfg = match &emu.config {
        Some(p) => plant_emulator::emulator::EmulatorConfig::load(p)
            .map(|c| serde_json::to_value(c).unwrap_or_default())
            .unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() })),
        None => serde_json::to_value(plant_emulator::emulator::EmulatorConfig::default())
            .unwrap_or_default(),
    };
    serde_json::json!({ "emulated": true, "emulator": cfg, "transport": emu.transport })
}
