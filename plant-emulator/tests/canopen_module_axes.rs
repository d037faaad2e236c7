//! The emulated CiA 401 module with two spools (`axes = 2`): axis i on analog input / output
//! sub `first + i`, each spool its own plant driven by its own output; an axis whose channel
//! the EDS lacks is refused naming it; the CiA 408 valve stays one axis, refused by name.

use std::path::Path;

use plant_emulator::canopen_valve::{CanopenError, CanopenValve};
use plant_emulator::emulator::EmulatorConfig;

fn config(text: &str) -> Result<EmulatorConfig, String> {
    EmulatorConfig::parse(text, Path::new("plant.toml")).map_err(|e| e.to_string())
}

#[test]
fn a_two_axis_module_has_a_plant_per_axis_and_a_channel_pair_each() {
    let cfg = config("axes = 2\n[device]\nprofile = \"cia401\"\n").unwrap();
    let valve = CanopenValve::new(&cfg).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(valve.axes(), 2);
    assert!(valve.plant_of(1).is_some() && valve.plant_of(2).is_none());
    assert_eq!(valve.pilot_in_force_of(1), Some(0.0));
    assert_eq!(valve.pilot_in_force_of(2), None);
    let one = config("[device]\nprofile = \"cia401\"\n").unwrap();
    assert_eq!(CanopenValve::new(&one).unwrap().axes(), 1);
}

#[test]
fn an_axis_whose_channel_the_eds_lacks_is_refused_naming_it() {
    // the shipped module has analog outputs 0x6411 sub 1..=2: axis 1 from output 2 needs sub 3
    let cfg =
        config("axes = 2\n[device]\nprofile = \"cia401\"\n[device.cia401]\noutput_channel = 2\n")
            .unwrap();
    let e = CanopenValve::new(&cfg).unwrap_err();
    assert!(matches!(e, CanopenError::Object { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains("0x6411 sub 3") && text.contains("axis 1"),
        "{text}"
    );
}

#[test]
fn the_cia408_valve_stays_one_axis_and_says_why() {
    let e = config("axes = 2\n[device]\nprofile = \"cia408\"\n").unwrap_err();
    assert!(e.contains("`axes`") && e.contains("one axis"), "{e}");
    let e = config(
        "axes = 2\n[supply_coupling]\nresistance_pa_s_m3 = 1e9\n[device]\nprofile = \"cia401\"\n",
    )
    .unwrap_err();
    assert!(e.contains("supply_coupling"), "{e}");
}
