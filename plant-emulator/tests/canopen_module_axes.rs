//! The emulated CiA 401 module with two spools (`axes = 2`): axis i on analog input / output
//! sub `first + i`, each spool its own plant driven by its own output; an axis whose channel
//! the EDS lacks is refused naming it; a two-spool CiA 408 valve is two valves on one bus
//! (nodes `node_id` and `node_id + 1`), each its own spool.

use std::path::Path;

use plant_emulator::canopen_bus::CanopenBus;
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
fn a_two_spool_cia408_valve_is_a_valve_per_spool_each_with_its_own_parameters() {
    let cfg = config(
        "axes = 2\n[spools.1.params]\nmass_kg = 0.6\n[device]\nprofile = \"cia408\"\n\
         node_id = 40\n",
    )
    .unwrap();
    // one emulated CiA 408 device is one valve with one spool
    assert!(matches!(
        CanopenValve::new(&cfg).unwrap_err(),
        CanopenError::Axes(2)
    ));
    let bus = CanopenBus::new(&cfg).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(bus.axes(), 2);
    let nodes: Vec<u8> = bus.nodes().iter().map(|n| n.node().get()).collect();
    assert_eq!(nodes, [40, 41]);
    for n in bus.nodes() {
        assert_eq!(n.axes(), 1);
    }
    assert_eq!(
        bus.nodes()[1].plant().config().params.mass_kg,
        0.6,
        "spool 1 is [spools.1]"
    );
    assert_ne!(bus.nodes()[0].plant().config().params.mass_kg, 0.6);
    // the device faults act on the node `[faults] node` names, one of the bus's
    let e = CanopenBus::new(
        &config("axes = 2\n[device]\nprofile = \"cia408\"\n[faults]\nnode = 34\n").unwrap(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("node 34") && e.contains("32, 33"), "{e}");
    let faulted =
        config("axes = 2\n[device]\nprofile = \"cia408\"\n[faults]\nnode = 33\nno_boot = {}\n")
            .unwrap();
    let mut bus = CanopenBus::new(&faulted).unwrap();
    bus.power_on(0);
    let mut boot_ups = vec![];
    while let Some(f) = bus.poll_transmit() {
        if f.data() == [0] {
            boot_ups.push(f.cob_id());
        }
    }
    assert_eq!(
        boot_ups,
        [0x720],
        "node 32 boots, node 33 (the faulted) never"
    );
    // the CiA 401 module stays one node with a channel pair per spool
    let module =
        CanopenBus::new(&config("axes = 2\n[device]\nprofile = \"cia401\"\n").unwrap()).unwrap();
    assert_eq!((module.nodes().len(), module.axes()), (1, 2));
    let e = config("axes = 2\n[device]\nprofile = \"cia408\"\nnode_id = 127\n").unwrap_err();
    assert!(
        e.contains("`device.node_id`") && e.contains("node 128"),
        "{e}"
    );
    let e = config(
        "axes = 2\n[supply_coupling]\nresistance_pa_s_m3 = 1e9\n[device]\nprofile = \"cia401\"\n",
    )
    .unwrap_err();
    assert!(e.contains("supply_coupling"), "{e}");
}
