//! The CiA 401 profile against the plant emulator's CiA 401 module (`CanopenValve`) on a
//! virtual clock: bring-up with its transcript, the closed loop equal to `sim --profile cia401`
//! bit for bit, the end of a run (output 0 V, pre-operational, no EMCY afterwards), and each
//! device fault as its named event.

use can_protocol::profile::Profile;
use controllers::ControllerKind;
use reference::Case;

use super::super::canopen_test_bus::{axes_equal_their_offline_simulations, MS};
use super::*;

type Bus = super::super::canopen_test_bus::Bus<Cia401Profile>;

fn settings() -> DeviceSettings {
    let mut s = DeviceSettings {
        profile: Profile::Cia401,
        ..DeviceSettings::default()
    };
    // not the defaults: an input offset and an LVDT offset, so the calibration chain is used
    s.cia401.input_offset_v = 0.25;
    s.cia401.lvdt_offset_m = -2e-4;
    s.cia401.lvdt_m_per_v = 0.8e-3;
    s
}

/// The emulator's `[device.cia401]` for [`settings`].
fn emulator_scaling() -> String {
    let c = settings().cia401;
    format!(
        "[device.cia401]\ninput_offset_v = {}\nlvdt_offset_m = {}\nlvdt_m_per_v = {}\n",
        c.input_offset_v, c.lvdt_offset_m, c.lvdt_m_per_v
    )
}

fn new_bus(faults: &str) -> Bus {
    let s = settings();
    let p = Cia401Profile::new(&s, s.load_eds().unwrap(), 1).unwrap_or_else(|e| panic!("{e}"));
    let device = format!("[device]\nprofile = \"cia401\"\n{}", emulator_scaling());
    Bus::new(&device, faults, p)
}

#[test]
fn bring_up_configures_both_channels_and_reads_every_write_back() {
    let mut bus = new_bus("");
    bus.bring_up(1000.0).unwrap();
    assert_eq!(bus.valve().nmt_state(), canopen::NmtState::Operational);
    let notes = bus.notes();
    assert!(
        notes
            .iter()
            .any(|n| n.starts_with("EDS canopen/eds/cia401_io.eds")),
        "{notes:?}"
    );
    let sdo: Vec<&&str> = notes
        .iter()
        .filter(|n| n.starts_with("node 32: SDO 0x"))
        .collect();
    assert_eq!(sdo.len(), bus.p.plan(1000).unwrap().len(), "{notes:?}");
    // RPDO1 maps the output 0x6411 sub 1, TPDO1 the input 0x6401 sub 1 (16 bits each)
    let mapped = |want: &str| sdo.iter().any(|n| n.contains(want));
    assert!(mapped("0x64110110"), "{sdo:?}");
    assert!(mapped("0x64010110"), "{sdo:?}");
    assert!(notes.iter().any(|n| n.contains("configured; NMT start")));
}

#[test]
fn the_closed_loop_through_the_module_equals_the_offline_simulation_bit_for_bit() {
    let device = settings().scaling();
    let actuator = sim::profile_actuator(&device).unwrap();
    assert_eq!(Cia401Profile::axis(&device).actuator, actuator);
    let mut bus = new_bus("");
    bus.bring_up(1000.0).unwrap();
    assert!(bus.p.safe_command(0).as_slice().is_empty());
    let ys = axes_equal_their_offline_simulations(
        &mut bus,
        device,
        &[(ControllerKind::C3, Case::Three)],
        400,
    );
    assert!(ys[0].iter().any(|y| y.abs() > 1e-3), "the spool followed");
}

#[test]
fn the_end_of_a_run_zeroes_the_output_and_leaves_the_module_pre_operational_and_quiet() {
    let mut bus = new_bus("");
    bus.bring_up(1000.0).unwrap();
    let t0 = bus.now + MS;
    for k in 0..20 {
        bus.cycle(k, t0 + k * MS, |_| 2.0);
    }
    let out = (canopen::cia401::ANALOG_OUTPUT_16, 1);
    assert_ne!(bus.valve().store().get_i64(out.0, out.1), 0);
    bus.p.end_run(bus.now);
    bus.exchange();
    assert_eq!(bus.valve().store().get_i64(out.0, out.1), 0, "output 0 V");
    assert_eq!(
        bus.valve().store().get_u64(0x1016, 1),
        0,
        "our heartbeat unwatched"
    );
    assert_eq!(bus.valve().nmt_state(), canopen::NmtState::PreOperational);
    let notes = bus.notes();
    assert!(
        notes
            .iter()
            .any(|n| n.contains("end of run: SDO write 0x6411 sub 1: done")),
        "{notes:?}"
    );
    assert!(notes
        .iter()
        .any(|n| n.contains("NMT enter pre-operational")));
    assert_eq!(bus.p.poll_timeout(), None, "nothing left to supervise");
    // well past the RPDO event timer and the master heartbeat's consumer time: no EMCY
    let before = *bus.valve().counters();
    bus.advance(bus.now + 3_000 * MS);
    let after = bus.valve().counters();
    assert_eq!(after.rpdo_timeouts, before.rpdo_timeouts);
    assert_eq!(after.heartbeat_losses, before.heartbeat_losses);
    assert!(bus.events.iter().all(|e| matches!(e, DeviceEvent::Note(_))));
    assert!(
        !bus.notes().iter().any(|n| n.contains("EMCY")),
        "{:?}",
        bus.notes()
    );
}

/// 800 cycles of 0 V at 1 kHz on a module with `faults`; the profile's non-note events.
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
fn module_faults_are_named_events_and_bring_up_failures_name_their_cause() {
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
    let e = new_bus("no_boot = {}")
        .bring_up(1000.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no boot-up within 2000 ms"), "{e}");
    let e = new_bus("[faults.sdo_abort]\nindex = 0x1A00\naccess = \"write\"\ncode = 0x06040041\n")
        .bring_up(1000.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("0x1A00"), "{e}");
}

#[test]
fn commands_beyond_the_output_range_are_refused_and_disabled_is_0_v() {
    let s = settings();
    let mut p = Cia401Profile::new(&s, s.load_eds().unwrap(), 1).unwrap();
    let _ = p.trigger(0);
    assert!(matches!(
        p.command(0, true, &Axes::one(10.5)),
        Err(Refusal::Encode(_))
    ));
    let f = p.command(0, true, &Axes::one(-2.5)).unwrap();
    let d = f.as_slice()[0].data().to_vec();
    let want = s.scaling().pilot().to_raw(-2.5) as i16;
    assert_eq!(i16::from_le_bytes([d[0], d[1]]), want);
    let f = p.command(0, false, &Axes::one(-2.5)).unwrap();
    assert_eq!(f.as_slice()[0].data(), &[0, 0]);
    assert_eq!(p.safe_command(0).as_slice()[0].data(), &[0, 0]);
}

#[test]
fn an_eds_without_the_channel_is_refused_by_index() {
    let mut s = settings();
    s.cia401.input_channel = 200;
    let e = Cia401Profile::new(&s, s.load_eds().unwrap(), 1).unwrap_err();
    assert_eq!(e.field, "device.eds", "{e}");
    assert!(e.problem.contains("0x6401"), "{e}");
}

/// The 2-axis profile and a 2-spool emulated module (`axes = 2`), both on [`settings`].
fn new_bus2(faults: &str) -> Bus {
    let s = settings();
    let p = Cia401Profile::new(&s, s.load_eds().unwrap(), 2).unwrap_or_else(|e| panic!("{e}"));
    let device = format!(
        "axes = 2\n[device]\nprofile = \"cia401\"\n{}",
        emulator_scaling()
    );
    Bus::new(&device, faults, p)
}

#[test]
fn two_axes_map_both_inputs_into_tpdo1_and_both_outputs_into_rpdo1() {
    let mut bus = new_bus2("");
    assert_eq!(bus.p.axes().len(), 2);
    assert_eq!(bus.p.axes().as_slice()[1].name, "spool1");
    bus.bring_up(1000.0).unwrap();
    assert_eq!(bus.valve().nmt_state(), canopen::NmtState::Operational);
    let notes = bus.notes();
    let sdo: Vec<&&str> = notes
        .iter()
        .filter(|n| n.starts_with("node 32: SDO 0x"))
        .collect();
    assert_eq!(sdo.len(), bus.p.plan(1000).unwrap().len(), "{notes:?}");
    for entry in ["0x64110110", "0x64110210", "0x64010110", "0x64010210"] {
        assert!(sdo.iter().any(|n| n.contains(entry)), "{entry}: {sdo:?}");
    }
    assert!(
        notes
            .iter()
            .any(|n| n.starts_with("CiA 401 axis spool1 (slot 1)") && n.contains("0x6411 sub 2")),
        "{notes:?}"
    );
}

#[test]
fn both_axes_through_the_module_equal_their_offline_simulations_bit_for_bit() {
    let axes = [
        (ControllerKind::C3, Case::Three),
        (ControllerKind::C1Qs, Case::Two),
    ];
    let mut bus = new_bus2("");
    bus.bring_up(1000.0).unwrap();
    let ys = axes_equal_their_offline_simulations(&mut bus, settings().scaling(), &axes, 400);
    // the axes are independent: their own references, their own spools
    assert_ne!(ys[0], ys[1]);
}

#[test]
fn the_end_of_a_two_axis_run_zeroes_both_outputs() {
    let mut bus = new_bus2("");
    bus.bring_up(1000.0).unwrap();
    let t0 = bus.now + MS;
    for k in 0..20 {
        bus.cycle_axes(k, t0 + k * MS, |_| Axes::from_slice(&[2.0, -1.5]).unwrap());
    }
    let out = canopen::cia401::ANALOG_OUTPUT_16;
    let want = |v: f64| i64::from(settings().scaling().pilot().to_raw(v));
    assert_eq!(bus.valve().store().get_i64(out, 1), want(2.0));
    assert_eq!(bus.valve().store().get_i64(out, 2), want(-1.5));
    bus.p.end_run(bus.now);
    bus.exchange();
    assert_eq!(bus.valve().store().get_i64(out, 1), 0, "output 1 at 0 V");
    assert_eq!(bus.valve().store().get_i64(out, 2), 0, "output 2 at 0 V");
    assert_eq!(bus.valve().nmt_state(), canopen::NmtState::PreOperational);
    let notes = bus.notes();
    for sub in [1, 2] {
        let done = format!("end of run: SDO write 0x6411 sub {sub}: done");
        assert!(notes.iter().any(|n| n.contains(&done)), "{notes:?}");
    }
    // a heartbeat loss takes both outputs to 0 V on the module
    let mut bus = new_bus2("heartbeat_stop = { from_cycle = 250 }");
    bus.bring_up(1000.0).unwrap();
    let t0 = bus.now + MS;
    for k in 0..800 {
        bus.cycle_axes(k, t0 + k * MS, |_| Axes::from_slice(&[1.0, 1.0]).unwrap());
    }
    assert!(
        bus.events
            .iter()
            .any(|e| matches!(e, DeviceEvent::Lost(t) if t.contains("heartbeat of node 32"))),
        "{:?}",
        bus.events
    );
}

#[test]
fn two_axis_commands_are_checked_whole_and_a_missing_slot_is_named() {
    let s = settings();
    let mut p = Cia401Profile::new(&s, s.load_eds().unwrap(), 2).unwrap();
    let _ = p.trigger(0);
    assert!(matches!(
        p.command(0, true, &Axes::one(1.0)),
        Err(Refusal::Axes { got: 1, device: 2 })
    ));
    assert!(matches!(
        p.command(0, true, &Axes::from_slice(&[1.0, f64::NAN]).unwrap()),
        Err(Refusal::Encode(_))
    ));
    let f = p
        .command(0, true, &Axes::from_slice(&[-2.5, 3.0]).unwrap())
        .unwrap();
    let d = f.as_slice()[0].data().to_vec();
    let pilot = s.scaling().pilot();
    assert_eq!(d.len(), 4);
    assert_eq!(i16::from_le_bytes([d[0], d[1]]), pilot.to_raw(-2.5) as i16);
    assert_eq!(i16::from_le_bytes([d[2], d[3]]), pilot.to_raw(3.0) as i16);
    assert_eq!(p.safe_command(0).as_slice()[0].data(), &[0, 0, 0, 0]);
    // a 2-byte TPDO on a 2-axis module is refused as malformed
    assert!(matches!(
        p.on_tpdo(0, &[0, 0]),
        DeviceRx::Rejected {
            why: Reject::Malformed(_),
            ..
        }
    ));
    // the shipped module has analog outputs 0x6411 sub 1..=2: slot 1 from output 2 needs sub 3
    let mut s = settings();
    s.cia401.output_channel = 2;
    let e = Cia401Profile::new(&s, s.load_eds().unwrap(), 2).unwrap_err();
    assert_eq!(e.field, "device.eds", "{e}");
    assert!(
        e.problem.contains("axis slot 1") && e.problem.contains("0x6411 sub 3"),
        "{e}"
    );
    let e = Cia401Profile::new(&settings(), settings().load_eds().unwrap(), 3).unwrap_err();
    assert_eq!(e.field, "axes", "{e}");
}
