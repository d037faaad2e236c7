//! The valve's axes (its main spools) as the bench TOML names them (`[[axes]]`: name and slot
//! in the device's frames) and as a scenario asks for them (`axes` of `POST /runs`: controller,
//! reference and nominal valve per axis), each checked once with errors naming the field.

use std::str::FromStr;

use controllers::ControllerKind;
use ipc_contract::{AxisArgs, MAX_AXES};
use reference::{Case, Limits, StimulusSpec};
use serde::{Deserialize, Serialize};
use valve_model::ValveParams;

use crate::scenario::{ScenarioError, ValidScenario};

/// One axis of the valve on the bench (`[[axes]]`): what it is called and where the device
/// carries it (our profile: its index in the feedback and command frames).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchAxis {
    /// `hp`, `lp`, ...: `[a-z0-9_-]`, 1-16 characters, unique.
    pub name: String,
    /// The axis's index in the device's frames, 0..N for N axes (each once).
    pub slot: usize,
}

/// The bench's axes checked: at most `MAX_AXES`, names valid and unique, slots 0..N each once
/// (none: the one axis of today's bench). The error is (field, problem).
pub fn validate_bench_axes(axes: &[BenchAxis]) -> Result<(), (String, String)> {
    if axes.len() > MAX_AXES {
        return Err((
            "axes".into(),
            format!("{} axes, the bench carries 1..={MAX_AXES}", axes.len()),
        ));
    }
    for (i, a) in axes.iter().enumerate() {
        check_name(&a.name).map_err(|p| (format!("axes[{i}].name"), p))?;
        if axes[..i].iter().any(|b| b.name == a.name) {
            return Err((
                format!("axes[{i}].name"),
                format!("{:?} is named twice", a.name),
            ));
        }
        if a.slot >= axes.len() || axes[..i].iter().any(|b| b.slot == a.slot) {
            return Err((
                format!("axes[{i}].slot"),
                format!(
                    "{} is not a free slot of 0..{} (one slot per axis)",
                    a.slot,
                    axes.len()
                ),
            ));
        }
    }
    Ok(())
}

fn check_name(name: &str) -> Result<(), String> {
    let ok = (1..=16).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || matches!(b, b'_' | b'-'));
    if ok {
        Ok(())
    } else {
        Err(format!("{name:?} is not 1-16 characters of [a-z0-9_-]"))
    }
}

/// One axis of a scenario: every field but the name defaults to the scenario's own (its
/// `controller`, `case`, `stimulus`; Table 2 as the nominal valve).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioAxis {
    /// The bench axis this is (`hp`, `lp`); default `axis<i>`.
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub controller: Option<String>,
    #[serde(default)]
    pub case: Option<u8>,
    #[serde(default)]
    pub stimulus: Option<StimulusSpec>,
    /// The nominal valve this axis's controller is designed for (Table 2's fields, each
    /// defaulting to Table 2).
    #[serde(default)]
    pub params: Option<ValveParams>,
}

/// A checked axis of a run: its name and what the core builds for it.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidAxis {
    pub name: String,
    pub args: AxisArgs,
}

/// A scenario's axes checked (`base`: the scenario's own controller, case and stimulus); none
/// given: one axis, `base`. Errors name the field (`axes[1].controller`).
pub fn validate_scenario_axes(
    axes: &[ScenarioAxis],
    base: &AxisArgs,
    rate_hz: f64,
) -> Result<Vec<ValidAxis>, ScenarioError> {
    if axes.is_empty() {
        return Ok(vec![ValidAxis {
            name: "axis0".into(),
            args: base.clone(),
        }]);
    }
    if axes.len() > MAX_AXES {
        return Err(ScenarioError {
            field: "axes".into(),
            problem: format!("{} axes, the bench carries 1..={MAX_AXES}", axes.len()),
        });
    }
    let mut out: Vec<ValidAxis> = vec![];
    for (i, a) in axes.iter().enumerate() {
        let bad = |key: &str, problem: String| ScenarioError {
            field: format!("axes[{i}].{key}"),
            problem,
        };
        let name = a.name.clone().unwrap_or_else(|| format!("axis{i}"));
        check_name(&name).map_err(|p| bad("name", p))?;
        if out.iter().any(|o| o.name == name) {
            return Err(bad("name", format!("{name:?} is named twice")));
        }
        let controller = match &a.controller {
            Some(c) => ControllerKind::from_str(c).map_err(|e| bad("controller", e.to_string()))?,
            None => base.controller,
        };
        let case = match a.case {
            Some(c) => Case::from_str(&c.to_string()).map_err(|e| bad("case", e.to_string()))?,
            None => base.case,
        };
        if let Some(p) = &a.params {
            p.validate().map_err(|e| bad("params", e.to_string()))?;
        }
        let args = AxisArgs {
            controller,
            case,
            stimulus: a.stimulus.clone().or_else(|| base.stimulus.clone()),
            params: a.params.or(base.params),
        };
        if let Some(spec) = &args.stimulus {
            let limits = Limits {
                stroke_m: args.nominal_params().stroke_m,
                rate_hz,
            };
            spec.build(&limits)
                .map_err(|e| bad("stimulus", e.to_string()))?;
        }
        out.push(ValidAxis { name, args });
    }
    Ok(out)
}

/// `sc`'s axes in the device's slot order (the core's axis i is the device's slot i), matched
/// to the bench's `[[axes]]` by name; a bench without `[[axes]]` takes them in order.
pub fn order_for_device(sc: &mut ValidScenario, bench: &[BenchAxis]) -> Result<(), String> {
    if bench.is_empty() {
        return Ok(());
    }
    let names = || {
        bench
            .iter()
            .map(|b| b.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if sc.named_axes.len() != bench.len() {
        return Err(format!(
            "run {}: {} axes asked, the bench has {} ({})",
            sc.name,
            sc.named_axes.len(),
            bench.len(),
            names()
        ));
    }
    let mut slotted: Vec<Option<ValidAxis>> = vec![None; bench.len()];
    for a in &sc.named_axes {
        let Some(b) = bench.iter().find(|b| b.name == a.name) else {
            return Err(format!(
                "run {}: axis {:?} is not one of the bench's axes ({})",
                sc.name,
                a.name,
                names()
            ));
        };
        slotted[b.slot] = Some(a.clone());
    }
    // names unique on both sides and counts equal: every slot is filled
    sc.named_axes = slotted.into_iter().flatten().collect();
    // the run's labels are axis 0's (the device's first slot)
    let first = &sc.named_axes[0].args;
    (sc.controller, sc.case, sc.stimulus) = (first.controller, first.case, first.stimulus.clone());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> AxisArgs {
        AxisArgs {
            controller: ControllerKind::C1Pred,
            case: Case::Three,
            stimulus: None,
            params: None,
        }
    }

    #[test]
    fn bench_axes_need_unique_names_and_one_slot_each() {
        let ax = |name: &str, slot| BenchAxis {
            name: name.into(),
            slot,
        };
        validate_bench_axes(&[]).unwrap();
        validate_bench_axes(&[ax("hp", 1), ax("lp", 0)]).unwrap();
        let e = validate_bench_axes(&[ax("hp", 0), ax("hp", 1)]).unwrap_err();
        assert_eq!(e.0, "axes[1].name", "{e:?}");
        let e = validate_bench_axes(&[ax("hp", 0), ax("lp", 0)]).unwrap_err();
        assert_eq!(e.0, "axes[1].slot", "{e:?}");
        let e = validate_bench_axes(&[ax("hp", 2), ax("lp", 0)]).unwrap_err();
        assert_eq!(e.0, "axes[0].slot", "{e:?}");
        let e = validate_bench_axes(&[ax("HP!", 0)]).unwrap_err();
        assert_eq!(e.0, "axes[0].name", "{e:?}");
        let e = validate_bench_axes(&[ax("a", 0), ax("b", 1), ax("c", 2)]).unwrap_err();
        assert_eq!(e.0, "axes", "{e:?}");
    }

    #[test]
    fn scenario_axes_default_to_the_scenario_and_name_their_bad_field() {
        let one = validate_scenario_axes(&[], &base(), 1000.0).unwrap();
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].args, base());
        let axes = [
            ScenarioAxis {
                name: Some("hp".into()),
                ..Default::default()
            },
            ScenarioAxis {
                name: Some("lp".into()),
                controller: Some("C1".into()),
                case: Some(1),
                ..Default::default()
            },
        ];
        let v = validate_scenario_axes(&axes, &base(), 1000.0).unwrap();
        assert_eq!(v[0].args, base());
        assert_eq!(
            (v[1].name.as_str(), v[1].args.controller, v[1].args.case),
            ("lp", ControllerKind::C1, Case::One)
        );
        for (axis, field) in [
            (
                ScenarioAxis {
                    controller: Some("PID".into()),
                    ..Default::default()
                },
                "axes[1].controller",
            ),
            (
                ScenarioAxis {
                    case: Some(7),
                    ..Default::default()
                },
                "axes[1].case",
            ),
            (
                ScenarioAxis {
                    name: Some("hp".into()),
                    ..Default::default()
                },
                "axes[1].name",
            ),
            (
                ScenarioAxis {
                    params: Some(ValveParams {
                        mass_kg: -1.0,
                        ..ValveParams::TABLE_2
                    }),
                    ..Default::default()
                },
                "axes[1].params",
            ),
            (
                ScenarioAxis {
                    stimulus: Some(StimulusSpec::Step(reference::stimulus::StepSpec::new(
                        7e-3, 0.0,
                    ))),
                    ..Default::default()
                },
                "axes[1].stimulus",
            ),
        ] {
            let e = validate_scenario_axes(&[axes[0].clone(), axis], &base(), 1000.0).unwrap_err();
            assert_eq!(e.field, field, "{e}");
        }
        let three = vec![ScenarioAxis::default(); 3];
        let e = validate_scenario_axes(&three, &base(), 1000.0).unwrap_err();
        assert_eq!(e.field, "axes");
    }
}
