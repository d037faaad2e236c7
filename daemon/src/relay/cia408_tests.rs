//! The CiA 408 profile against the plant emulator's CiA 408 valve (`CanopenValve`) on a virtual
//! clock: bring-up with its transcript, the closed loop equal to the offline simulation bit for
//! bit, and each device fault reported as its named event.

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

fn profile(s: &DeviceSettings) -> Cia408Profile {
    Cia408Profile::new(s, s.load_eds().unwrap(), 1).unwrap_or_else(|e| panic!("{e}"))
}

type Bus = super::super::canopen_test_bus::Bus<Cia408Profile>;

fn new_bus(faults: &str) -> Bus {
    Bus::new(
        "[device]\nprofile = \"cia408\"",
        faults,
        profile(&settings()),
    )
}

#[test]
fn bring_up_configures_reads_back_and_starts_the_valve_disabled() {
    let mut bus = new_bus("");
    bus.bring_up(1000.0).unwrap();
    assert_eq!(bus.valve().nmt_state(), canopen::NmtState::Operational);
    assert_eq!(bus.valve().valve_state(), Cia408State::Disabled);
    let notes = bus.notes();
    assert!(
        notes[0].starts_with("EDS canopen/eds/cia408_valve.eds"),
        "{notes:?}"
    );
    assert!(notes[0].contains(&bus.p.eds().1.to_owned()));
    // the transcript: every write read back, 0x1006 the run's period
    let sdo: Vec<&&str> = notes
        .iter()
        .filter(|n| n.starts_with("node 32: SDO 0x"))
        .collect();
    let steps = bus.p.plan(1000).unwrap().len();
    assert_eq!(sdo.len(), steps, "{notes:?}");
    let period = sdo
        .iter()
        .find(|n| n.starts_with("node 32: SDO 0x1006 "))
        .unwrap();
    assert!(period.contains("wrote 0x3E8, read back 0x3E8"), "{period}");
    assert!(
        sdo.iter()
            .any(|n| n.starts_with("node 32: SDO 0x1A00 sub 1")),
        "{sdo:?}"
    );
    assert!(notes.iter().any(|n| n.contains("(DISABLED); NMT start")));
}

#[test]
fn the_closed_loop_through_the_profile_equals_the_offline_simulation_bit_for_bit() {
    let device = settings().scaling();
    let actuator = sim::profile_actuator(&device).unwrap();
    assert_eq!(Cia408Profile::axis(&device).actuator, actuator);
    let mut bus = new_bus("");
    bus.bring_up(1000.0).unwrap();
    // the relay's first command, the safe one, is none before the first SYNC (the valve is
    // DISABLED already, and an RPDO would start its watchdog before the core's commands)
    assert!(bus.p.safe_command(0).as_slice().is_empty());
    let ys = axes_equal_their_offline_simulations(
        &mut bus,
        device,
        &[(ControllerKind::C3, Case::Three)],
        400,
    );
    assert!(ys[0].iter().any(|y| y.abs() > 1e-3), "the spool followed");
}

/// Runs 800 cycles of 0 V at 1 kHz on a valve with `faults`; the profile's non-note events
/// (800 ms: past the heartbeat timeout after a heartbeat stop at cycle 250).
fn faulted_run(faults: &str) -> Vec<DeviceEvent> {
    let mut bus = new_bus(faults);
    bus.bring_up(1000.0).unwrap();
    let t0 = bus.now + MS;
    for k in 0..800 {
        bus.cycle(k, t0 + k * MS, |_| 0.0);
    }
    bus.events
        .into_iter()
        .filter(|e| !matches!(e, DeviceEvent::Note(_)))
        .collect()
}

#[test]
fn device_faults_are_named_events() {
    let text = |e: &DeviceEvent| format!("{e:?}");
    let ev = faulted_run("heartbeat_stop = { from_cycle = 250 }");
    assert!(
        matches!(&ev[0], DeviceEvent::Lost(t) if t.contains("heartbeat of node 32 lost")),
        "{ev:?}"
    );
    let ev = faulted_run("emcy = { at_cycle = 30, code = 0x4210, register = 9 }");
    assert!(
        matches!(&ev[0], DeviceEvent::Fault(t) if t.contains("EMCY 0x4210")),
        "{ev:?}"
    );
    let ev = faulted_run("device_reset = { at_cycle = 40 }");
    assert!(
        matches!(&ev[0], DeviceEvent::Lost(t) if t.contains("unexpected boot-up of node 32")),
        "{ev:?}"
    );
    let ev = faulted_run("status_fault = { at_cycle = 60 }");
    assert!(
        ev.iter()
            .any(|e| matches!(e, DeviceEvent::Fault(t) if t.contains("FAULT_"))),
        "{:?}",
        ev.iter().map(text).collect::<Vec<_>>()
    );
}

#[test]
fn bring_up_failures_name_their_cause() {
    let mut bus = new_bus("no_boot = {}");
    let e = bus.bring_up(1000.0).unwrap_err().to_string();
    assert!(e.contains("no boot-up within 2000 ms"), "{e}");
    let mut bus =
        new_bus("[faults.sdo_abort]\nindex = 0x1006\naccess = \"write\"\ncode = 0x06090030\n");
    let e = bus.bring_up(1000.0).unwrap_err().to_string();
    assert!(
        e.contains("0x1006") || e.contains("Communication cycle period"),
        "{e}"
    );
    // a period of no whole microsecond cannot be written to 0x1006
    let mut bus = new_bus("");
    let e = bus.bring_up(3000.0).unwrap_err().to_string();
    assert!(e.contains("whole number of microseconds"), "{e}");
}

#[test]
fn commands_beyond_100_percent_are_refused_and_the_safe_command_disables() {
    let mut p = profile(&settings());
    let _ = p.trigger(0);
    assert!(matches!(
        p.command(0, true, &Axes::one(10.5)),
        Err(Refusal::Encode(_))
    ));
    let f = p.command(0, true, &Axes::one(-2.5)).unwrap();
    let d = f.as_slice()[0].data().to_vec();
    assert_eq!(u16::from_le_bytes([d[0], d[1]]), cw::D | cw::H | cw::M);
    assert_eq!(i16::from_le_bytes([d[2], d[3]]), -4096);
    let d = p.safe_command(0).as_slice()[0].data().to_vec();
    assert_eq!(
        (u16::from_le_bytes([d[0], d[1]]), &d[2..]),
        (cw::D, &[0u8, 0][..])
    );
}

#[test]
fn the_end_of_a_run_disables_the_valve_by_sdo() {
    let mut bus = new_bus("");
    bus.bring_up(1000.0).unwrap();
    let t0 = bus.now + MS;
    for k in 0..20 {
        bus.cycle(k, t0 + k * MS, |_| 1.0);
    }
    assert_eq!(bus.valve().valve_state(), Cia408State::Active);
    bus.p.end_run(bus.now);
    bus.exchange();
    // no SYNC follows the last RPDO: the SDO write of the control word disables the valve
    assert_eq!(bus.valve().valve_state(), Cia408State::Disabled);
    // then the valve stops watching our heartbeat, and goes pre-operational
    assert_eq!(bus.valve().store().get_u64(0x1016, 1), 0);
    assert_eq!(bus.valve().nmt_state(), canopen::NmtState::PreOperational);
    assert_eq!(bus.p.poll_timeout(), None, "nothing left to supervise");
    // well past the RPDO event timer and the heartbeat consumer time: no EMCY, no FAULT
    let before = *bus.valve().counters();
    bus.advance(bus.now + 3_000 * MS);
    assert_eq!(bus.valve().counters().rpdo_timeouts, before.rpdo_timeouts);
    assert_eq!(
        bus.valve().counters().heartbeat_losses,
        before.heartbeat_losses
    );
    assert_eq!(bus.valve().valve_state(), Cia408State::Disabled);
    assert!(
        !bus.notes().iter().any(|n| n.contains("EMCY")),
        "{:?}",
        bus.notes()
    );
}
