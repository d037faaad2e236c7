//! Two CiA 408 valves, one per spool (nodes 32 and 33), under one SYNC against the plant
//! emulator's two valves on a virtual clock: both brought up, one heartbeat of the master for
//! both, each axis's closed loop equal to its offline simulation bit for bit, a missing or
//! faulted valve named, both made safe at the end.

use can_protocol::profile::Profile;
use controllers::ControllerKind;
use reference::Case;

use super::super::canopen_test_bus::{axes_equal_their_offline_simulations, MS};
use super::*;

fn settings() -> DeviceSettings {
    DeviceSettings {
        profile: Profile::Cia408,
        ..DeviceSettings::default()
    }
}

type Bus = super::super::canopen_test_bus::Bus<Cia408Profile>;

/// The 2-axis profile against `emulated` spools (2: both valves; 1: node 33 missing).
fn new_bus(emulated: usize, faults: &str) -> Bus {
    let s = settings();
    let p = Cia408Profile::new(&s, s.load_eds().unwrap(), 2).unwrap_or_else(|e| panic!("{e}"));
    let device = format!("axes = {emulated}\n[device]\nprofile = \"cia408\"\n");
    Bus::new(&device, faults, p)
}

fn states(bus: &Bus) -> Vec<(canopen::NmtState, Cia408State)> {
    bus.nodes
        .nodes()
        .iter()
        .map(|n| (n.nmt_state(), n.valve_state()))
        .collect()
}

#[test]
fn both_valves_are_brought_up_on_their_nodes_with_one_master_heartbeat() {
    let mut bus = new_bus(2, "");
    let names: Vec<_> = bus.p.axes().as_slice().iter().map(|a| a.name).collect();
    assert_eq!(names, ["spool0", "spool1"]);
    bus.bring_up(1000.0).unwrap();
    use canopen::NmtState::Operational;
    assert_eq!(
        states(&bus),
        [(Operational, Cia408State::Disabled); 2],
        "both valves started, DISABLED"
    );
    let notes = bus.notes();
    assert!(
        notes.contains(&"CiA 408 axis spool1 (slot 1): the valve at node 33"),
        "{notes:?}"
    );
    // each node's whole configuration, each write read back
    let steps = bus.p.plan(1000).unwrap().len();
    for node in [32, 33] {
        let sdo = format!("node {node}: SDO 0x");
        let n = notes.iter().filter(|n| n.starts_with(&sdo)).count();
        assert_eq!(n, steps, "node {node}: {notes:?}");
    }
    for node in [32, 33] {
        let start = format!("node {node}: status word");
        assert!(
            notes
                .iter()
                .any(|n| n.starts_with(&start) && n.ends_with("(DISABLED); NMT start")),
            "node {node}: {notes:?}"
        );
    }
    // one SYNC per cycle for both; the master's heartbeat (node 127) once per 100 ms, not
    // once per valve
    let t0 = bus.now + MS;
    let started = bus.now;
    for k in 0..1000 {
        bus.cycle_axes(k, t0 + k * MS, |_| Axes::from_slice(&[0.0, 0.0]).unwrap());
    }
    let count = |id: u16| {
        bus.sent
            .iter()
            .filter(|(t, c)| *c == id && *t > started)
            .count()
    };
    assert_eq!(count(0x080), 1000, "one SYNC a cycle");
    assert_eq!(
        (count(0x220), count(0x221)),
        (1000, 1000),
        "an RPDO per valve"
    );
    let span_ms = (bus.now - started) / MS;
    let heartbeats = count(0x700 + 127) as u64;
    assert!(
        heartbeats.abs_diff(span_ms / 100) <= 1,
        "{heartbeats} heartbeats of the master in {span_ms} ms"
    );
    assert!(bus.events.iter().all(|e| matches!(e, DeviceEvent::Note(_))));
}

#[test]
fn both_valves_equal_their_offline_simulations_bit_for_bit() {
    let axes = [
        (ControllerKind::C3, Case::Three),
        (ControllerKind::C1Qs, Case::Two),
    ];
    let cycles = 400;
    let mut bus = new_bus(2, "");
    bus.bring_up(1000.0).unwrap();
    let ys = axes_equal_their_offline_simulations(&mut bus, settings().scaling(), &axes, cycles);
    // the first of each cycle's two TPDOs completes nothing; the second carries both axes
    let periodic: Vec<_> = bus
        .rx
        .iter()
        .filter_map(|r| match r {
            DeviceRx::Periodic {
                stream, feedback, ..
            } => Some((stream.0, feedback.is_some())),
            _ => None,
        })
        .collect();
    assert_eq!(periodic.len(), 2 * cycles as usize);
    assert!(periodic
        .chunks(2)
        .all(|c| !c[0].1 && c[1].1 && c[0].0 != c[1].0));
    assert_ne!(ys[0], ys[1], "each valve its own reference and spool");
}

#[test]
fn a_missing_valve_fails_the_bring_up_by_node_and_a_faulted_one_is_its_event() {
    let mut bus = new_bus(1, "");
    let e = bus.bring_up(1000.0).unwrap_err().to_string();
    assert!(e.contains("node 33 sent no boot-up within 2000 ms"), "{e}");
    // the emulator's device faults act on its first valve (node 32): the valve's event, named
    let mut bus = new_bus(2, "emcy = { at_cycle = 30, code = 0x4210, register = 9 }");
    bus.bring_up(1000.0).unwrap();
    let t0 = bus.now + MS;
    for k in 0..100 {
        bus.cycle_axes(k, t0 + k * MS, |_| Axes::from_slice(&[0.0, 0.0]).unwrap());
    }
    let faults: Vec<_> = bus
        .events
        .iter()
        .filter(|e| !matches!(e, DeviceEvent::Note(_)))
        .collect();
    assert!(
        matches!(faults.as_slice(), [DeviceEvent::Fault(t)] if t.contains("node 32") && t.contains("EMCY 0x4210")),
        "{faults:?}"
    );
}

#[test]
fn commands_carry_both_valves_and_a_one_axis_command_is_refused() {
    let mut p = new_bus(2, "").p;
    let _ = p.trigger(0);
    assert!(matches!(
        p.command(0, true, &Axes::one(1.0)),
        Err(Refusal::Axes { got: 1, device: 2 })
    ));
    let f = p
        .command(0, true, &Axes::from_slice(&[-2.5, 5.0]).unwrap())
        .unwrap();
    let ids: Vec<u32> = f.as_slice().iter().map(|f| f.id().raw()).collect();
    assert_eq!(ids, [0x220, 0x221]);
    let set_points: Vec<i16> = f
        .as_slice()
        .iter()
        .map(|f| i16::from_le_bytes([f.data()[2], f.data()[3]]))
        .collect();
    assert_eq!(set_points, [-4096, 8192]);
    assert_eq!(
        p.safe_command(0).as_slice().len(),
        2,
        "both valves disabled"
    );
}

#[test]
fn the_end_of_a_run_disables_both_valves_and_the_heartbeat_outlives_their_watch() {
    let mut bus = new_bus(2, "");
    bus.bring_up(1000.0).unwrap();
    let t0 = bus.now + MS;
    for k in 0..20 {
        bus.cycle_axes(k, t0 + k * MS, |_| Axes::from_slice(&[1.0, -1.0]).unwrap());
    }
    use canopen::NmtState::{Operational, PreOperational};
    assert_eq!(states(&bus), [(Operational, Cia408State::Active); 2]);
    bus.p.end_run(bus.now);
    bus.exchange();
    assert!(!bus.p.is_closing());
    assert_eq!(states(&bus), [(PreOperational, Cia408State::Disabled); 2]);
    for n in bus.nodes.nodes() {
        assert_eq!(n.store().get_u64(0x1016, 1), 0, "node {}", n.node());
    }
    assert_eq!(
        bus.p.poll_timeout(),
        None,
        "nothing left, the heartbeat stopped"
    );
    let before: Vec<_> = bus.nodes.nodes().iter().map(|n| *n.counters()).collect();
    bus.advance(bus.now + 3_000 * MS);
    for (n, b) in bus.nodes.nodes().iter().zip(&before) {
        assert_eq!(
            n.counters().heartbeat_losses,
            b.heartbeat_losses,
            "node {}",
            n.node()
        );
        assert_eq!(
            n.counters().rpdo_timeouts,
            b.rpdo_timeouts,
            "node {}",
            n.node()
        );
    }
    assert_eq!(states(&bus), [(PreOperational, Cia408State::Disabled); 2]);
}
