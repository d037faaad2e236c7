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
/// The `spoolbench.extra` key holding the Syncs per ValvePressures of our profile's run
/// (`[device] pressures_every`; 1: every cycle).
pub const PRESSURES_EVERY_KEY: &str = "pressures_every";
/// The `spoolbench.extra` key saying (`"true"`) that each `/control` record's core flags and
/// miss count are its axis's own (`mcap_log::CoreCycle`; only in a run of more than one axis:
/// a log without it has the command's, and its axes cannot be replayed one by one).
pub const AXIS_CORE_VIEW_KEY: &str = "control_core_per_axis";
/// The `spoolbench.extra` key holding each axis's controller design (a JSON array; only in a
/// run of more than one axis: axis 0's is also the run's controller parameters).
pub const AXIS_CONTROLLERS_KEY: &str = "axis_controllers";
/// The `spoolbench.extra` key holding each axis's true valve as the emulator integrates it (a
/// JSON array of Table 2's fields, the core's axis order; only on a bench that starts one).
pub const PLANT_AXES_KEY: &str = "plant_axes";
/// The `spoolbench.extra` key holding, per axis whose controller's nominal valve is not the
/// emulated plant's, the fields that differ (`{"lp": {"mass_kg": {"nominal": 1.05, "plant":
/// 0.8}}}`); absent when every axis's controller is designed for its plant.
pub const PLANT_MISMATCH_KEY: &str = "plant_mismatch";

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
    let (plant_params, spools) = emulator_params_json(cfg);
    meta.plant_params = plant_params;
    if let Some(spools) = spools {
        meta.extra.insert(
            PLANT_AXES_KEY.into(),
            serde_json::to_string(&spools).unwrap_or_default(),
        );
        let mismatch = plant_mismatch(sc, &spools);
        if !mismatch.is_empty() {
            let text = serde_json::to_string(&mismatch).unwrap_or_default();
            tracing::warn!(
                run = %sc.name,
                "controller designed for another valve than the emulated plant: {text}"
            );
            meta.extra.insert(PLANT_MISMATCH_KEY.into(), text);
        }
    }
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
    if cfg.device.profile == can_protocol::profile::Profile::Spoolbench {
        meta.extra.insert(
            PRESSURES_EVERY_KEY.into(),
            cfg.device.pressures_every.to_string(),
        );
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

/// The emulated plant as the run's metadata records it, and each spool's true parameters in
/// the core's axis order (None: no emulator, or its configuration cannot be read).
fn emulator_params_json(
    cfg: &BenchConfig,
) -> (serde_json::Value, Option<Vec<valve_model::ValveParams>>) {
    use plant_emulator::emulator::EmulatorConfig;
    let Some(emu) = &cfg.emulator else {
        return (serde_json::json!({ "emulated": false }), None);
    };
    let read = match &emu.config {
        Some(p) => EmulatorConfig::read(p).and_then(|mut c| {
            // the emulator gets the bench's axis count on its command line (`--axes`)
            if cfg.axis_count() > 1 {
                c.axes = cfg.axis_count();
            }
            c.validate(p).map(|()| c)
        }),
        None => Ok(EmulatorConfig {
            axes: cfg.axis_count(),
            ..EmulatorConfig::default()
        }),
    };
    let (json, spools) = match read {
        Ok(c) => (
            serde_json::to_value(&c).unwrap_or_default(),
            Some(c.spool_params()),
        ),
        Err(e) => (serde_json::json!({ "error": e.to_string() }), None),
    };
    (
        serde_json::json!({ "emulated": true, "emulator": json, "transport": emu.transport }),
        spools,
    )
}

/// Per axis (by name) whose controller's nominal valve differs from its spool's true one: each
/// differing field's two values.
fn plant_mismatch(
    sc: &ValidScenario,
    spools: &[valve_model::ValveParams],
) -> serde_json::Map<String, serde_json::Value> {
    let mut out = serde_json::Map::new();
    for (a, plant) in sc.named_axes.iter().zip(spools) {
        let nominal = a.args.nominal_params();
        if nominal == *plant {
            continue;
        }
        let (serde_json::Value::Object(n), serde_json::Value::Object(p)) = (
            serde_json::to_value(nominal).unwrap_or_default(),
            serde_json::to_value(plant).unwrap_or_default(),
        ) else {
            continue;
        };
        let fields: serde_json::Map<_, _> = n
            .iter()
            .filter(|(k, v)| p.get(*k) != Some(*v))
            .map(|(k, v)| {
                let plant = p.get(k).cloned().unwrap_or_default();
                (
                    k.clone(),
                    serde_json::json!({ "nominal": v, "plant": plant }),
                )
            })
            .collect();
        out.insert(a.name.clone(), serde_json::Value::Object(fields));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::axes_settings::{validate_scenario_axes, ScenarioAxis};
    use valve_model::ValveParams;

    #[test]
    fn a_controller_designed_for_another_valve_than_its_spool_is_named_by_axis_and_field() {
        let base = ipc_contract::AxisArgs {
            controller: controllers::ControllerKind::C1Pred,
            case: reference::Case::Three,
            stimulus: None,
            params: None,
        };
        let lp_nominal = ValveParams {
            mass_kg: 0.6,
            ..ValveParams::TABLE_2
        };
        let axes = [
            ScenarioAxis {
                name: Some("hp".into()),
                ..Default::default()
            },
            ScenarioAxis {
                name: Some("lp".into()),
                params: Some(lp_nominal),
                ..Default::default()
            },
        ];
        let named_axes = validate_scenario_axes(&axes, &base, 1000.0).unwrap();
        let sc = ValidScenario {
            case: base.case,
            controller: base.controller,
            timing: timing::RunTiming::new(1000.0).unwrap(),
            delay_periods: 1.0,
            duration_s: 1.0,
            cycles: 1000,
            name: "m".into(),
            stimulus: None,
            named_axes,
        };
        // both spools Table 2: lp's controller expects 0.6 kg
        let same = [ValveParams::TABLE_2; 2];
        let m = plant_mismatch(&sc, &same);
        assert_eq!(m.keys().collect::<Vec<_>>(), ["lp"]);
        assert_eq!(
            m["lp"],
            serde_json::json!({ "mass_kg": { "nominal": 0.6, "plant": 1.05 } })
        );
        // the plant's lp spool is the valve lp's controller is designed for: no mismatch
        assert!(plant_mismatch(&sc, &[ValveParams::TABLE_2, lp_nominal]).is_empty());
    }

    #[test]
    fn the_plant_of_each_axis_is_the_emulators_with_the_benchs_axis_count() {
        let dir =
            std::env::temp_dir().join(format!("spoolbench-plant-axes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let plant = dir.join("plant.toml");
        // the file says nothing of `axes`: the bench's two `[[axes]]` give the emulator `--axes 2`
        std::fs::write(&plant, "[spools.1.params]\nmass_kg = 0.6\n").unwrap();
        let mut cfg = BenchConfig::parse(
            "[[axes]]\nname = \"hp\"\nslot = 0\n[[axes]]\nname = \"lp\"\nslot = 1\n",
            std::path::Path::new("b.toml"),
        )
        .unwrap();
        cfg.emulator = Some(crate::config::EmulatorSettings {
            config: Some(plant.clone()),
            ..Default::default()
        });
        let (json, spools) = emulator_params_json(&cfg);
        let spools = spools.unwrap_or_else(|| panic!("{json}"));
        assert_eq!(spools.len(), 2);
        assert_eq!((spools[0], spools[1].mass_kg), (ValveParams::TABLE_2, 0.6));
        assert_eq!(json["emulator"]["axes"], 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
