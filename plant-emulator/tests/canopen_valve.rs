//! The CANopen device of the emulator (CiA 408 valve, CiA 401 module) against a master made of
//! the canopen crate's parts, on a virtual clock: the closed loop equals the offline simulation
//! bit for bit with delta = T from the protocol, the RPDO acts at the next SYNC, the period from
//! 0x1006, the state machine and its faults, and every injected CANopen fault.

use std::path::Path;

use can_protocol::profile::{DeviceProfile, Profile};
use canopen::cia408::{self, ValveState};
use canopen::config::{ConfigEvent, Configurator, DeviceConfig, PdoConfig};
use canopen::{
    AbortCode, Frame, MappingEntry, NmtCommand, NmtState, NodeId, SdoClient, SdoError, Value,
};
use controllers::{Controller, ControllerKind};
use plant_emulator::canopen_valve::{CanopenValve, ValveEvent};
use plant_emulator::emulator::EmulatorConfig;
use plant_emulator::faults::FaultPlan;
use reference::{Case, Reference, DEFAULT_CORNER_WIDTH_S};
use sim::SimConfig;
use timing::RunTiming;

const MS: u64 = 1_000_000;
const NODE: u8 = 32;

fn node() -> NodeId {
    NodeId::new(NODE).unwrap()
}

fn emulator_config(profile: Profile, faults: &str) -> EmulatorConfig {
    let text = format!(
        "[device]\nprofile = \"{profile}\"\nnode_id = {NODE}\n{}",
        if faults.is_empty() {
            String::new()
        } else {
            format!("[faults]\n{faults}\n")
        }
    );
    EmulatorConfig::parse(&text, Path::new("plant.toml")).unwrap_or_else(|e| panic!("{e}"))
}

/// The PDOs a bench master sets up: synchronous (type 1) both ways, the RPDO's event timer as
/// the device's command watchdog.
fn device_config(profile: Profile, period_us: u32, rpdo_timer_ms: u16) -> DeviceConfig {
    let n = u16::from(NODE);
    let (rpdo, tpdo, writes) = match profile {
        Profile::Cia408 => (
            vec![cia408::mapping::CONTROL_WORD, cia408::mapping::SET_POINT],
            vec![cia408::mapping::STATUS_WORD, cia408::mapping::ACTUAL_VALUE],
            vec![(0x6042, 0, Value::Int(1)), (0x6043, 0, Value::Int(1))],
        ),
        _ => (
            vec![MappingEntry::new(0x6411, 1, 16)],
            vec![MappingEntry::new(0x6401, 1, 16)],
            vec![],
        ),
    };
    DeviceConfig {
        sync_cob_id: 0x80,
        cycle_period_us: period_us,
        producer_heartbeat_ms: 100,
        consumer_heartbeats: vec![],
        rpdos: vec![PdoConfig {
            number: 0,
            can_id: 0x200 + n,
            transmission_type: 1,
            event_timer_ms: Some(rpdo_timer_ms),
            inhibit_time_100us: None,
            mapping: rpdo,
        }],
        tpdos: vec![PdoConfig {
            number: 0,
            can_id: 0x180 + n,
            transmission_type: 1,
            event_timer_ms: Some(0),
            inhibit_time_100us: None,
            mapping: tpdo,
        }],
        profile_writes: writes,
    }
}

/// The device and everything it sent, with the time.
struct Bench {
    now: u64,
    /// Origin of the test's own times (after the configuration took its time).
    t0: u64,
    valve: CanopenValve,
    sent: Vec<(u64, Frame)>,
    events: Vec<ValveEvent>,
}

impl Bench {
    fn new(cfg: &EmulatorConfig) -> Self {
        let mut b = Self {
            now: 0,
            t0: 0,
            valve: CanopenValve::new(cfg).unwrap_or_else(|e| panic!("{e}")),
            sent: Vec::new(),
            events: Vec::new(),
        };
        b.valve.power_on(0);
        b.collect();
        b
    }

    fn collect(&mut self) {
        while let Some(f) = self.valve.poll_transmit() {
            self.sent.push((self.now, f));
        }
        while let Some(e) = self.valve.poll_event() {
            self.events.push(e);
        }
    }

    fn deliver(&mut self, f: &Frame) {
        self.valve.handle_frame(self.now, f);
        self.collect();
    }

    /// Test time 0 is now.
    fn zero(&mut self) {
        self.t0 = self.now;
    }

    /// Runs the device's timers up to test time `t`.
    fn at(&mut self, t: u64) {
        self.advance(self.t0 + t);
    }

    /// Runs the device's timers up to `t`.
    fn advance(&mut self, t: u64) {
        while let Some(next) = self.valve.poll_timeout().filter(|&n| n <= t) {
            self.now = self.now.max(next);
            self.valve.handle_timeout(self.now);
            self.collect();
        }
        self.now = self.now.max(t);
    }

    fn sent_since(&self, i: usize, cob: u16) -> Vec<Vec<u8>> {
        self.sent[i..]
            .iter()
            .filter(|(_, f)| f.cob_id() == cob)
            .map(|(_, f)| f.data().to_vec())
            .collect()
    }

    /// One SDO transfer, the answers delivered at once.
    fn sdo(&mut self, write: Option<&[u8]>, index: u16, sub: u8) -> Result<Vec<u8>, SdoError> {
        let mut c = SdoClient::new(node(), Default::default());
        match write {
            Some(d) => c.download(self.now, index, sub, d),
            None => c.upload(self.now, index, sub),
        };
        for _ in 0..5000 {
            if let Some(done) = c.poll_event() {
                return done.result;
            }
            while let Some(f) = c.poll_transmit() {
                let i = self.sent.len();
                self.deliver(&f);
                for (_, a) in &self.sent[i..] {
                    if a.cob_id() == 0x580 + u16::from(NODE) {
                        c.handle_frame(self.now, a);
                    }
                }
            }
            self.now += MS;
            c.handle_timeout(self.now);
        }
        panic!("SDO never finished");
    }

    fn configure(&mut self, dc: &DeviceConfig) -> Vec<ConfigEvent> {
        let steps = canopen::plan(self.valve.store().od(), dc).unwrap_or_else(|e| panic!("{e}"));
        let mut cfg = Configurator::new(node(), Default::default(), steps);
        cfg.start(self.now);
        let mut events = Vec::new();
        // 3 s of 0.1 ms steps: past one SDO timeout (1 s) of an unanswered request
        for _ in 0..30_000 {
            while let Some(ev) = cfg.poll_event() {
                let done = matches!(ev, ConfigEvent::Done | ConfigEvent::Failed(_));
                events.push(ev);
                if done {
                    return events;
                }
            }
            while let Some(f) = cfg.poll_transmit() {
                let i = self.sent.len();
                self.deliver(&f);
                for (_, a) in &self.sent[i..] {
                    if a.cob_id() == 0x580 + u16::from(NODE) {
                        cfg.handle_frame(self.now, a);
                    }
                }
            }
            self.now += MS / 10;
            cfg.handle_timeout(self.now);
        }
        panic!("configuration never finished");
    }

    fn nmt(&mut self, cmd: NmtCommand) {
        self.deliver(&cmd.frame(Some(node())));
    }

    /// SYNC at test time `t`; the TPDO data it triggered.
    fn sync_at(&mut self, t: u64, counter: Option<u8>) -> Vec<Vec<u8>> {
        self.at(t);
        let i = self.sent.len();
        let f = match counter {
            Some(c) => Frame::new(0x80, &[c]).unwrap(),
            None => Frame::new(0x80, &[]).unwrap(),
        };
        self.deliver(&f);
        self.sent_since(i, 0x180 + u16::from(NODE))
    }

    fn rpdo(&mut self, data: &[u8]) {
        self.deliver(&Frame::new(0x200 + u16::from(NODE), data).unwrap());
    }

    fn emcys(&self) -> Vec<u16> {
        self.sent
            .iter()
            .filter(|(_, f)| f.cob_id() == 0x80 + u16::from(NODE))
            .map(|(_, f)| u16::from_le_bytes([f.data()[0], f.data()[1]]))
            .collect()
    }
}

fn rpdo_408(cw: u16, set_point: i16) -> Vec<u8> {
    [cw.to_le_bytes(), set_point.to_le_bytes()].concat()
}

/// Configured, ACTIVE (CiA 408, by SDO before the start) and Operational.
fn running(profile: Profile, faults: &str, period_us: u32, rpdo_timer_ms: u16) -> Bench {
    let mut b = Bench::new(&emulator_config(profile, faults));
    let events = b.configure(&device_config(profile, period_us, rpdo_timer_ms));
    assert_eq!(events.last(), Some(&ConfigEvent::Done), "{events:?}");
    if profile == Profile::Cia408 {
        b.sdo(Some(&0x0007u16.to_le_bytes()), 0x6040, 0).unwrap();
        assert_eq!(b.valve.valve_state(), ValveState::Active);
    }
    b.nmt(NmtCommand::Start);
    assert_eq!(b.valve.nmt_state(), NmtState::Operational);
    b.zero();
    b
}

/// The closed loop over the device, a master of ours computing the controller's command
/// from each TPDO and sending it back in the RPDO; returns what the controller saw and sent.
fn closed_loop(profile: Profile, kind: ControllerKind, cycles: u64) -> (Vec<f64>, Vec<f64>) {
    let device = DeviceProfile::of(profile);
    let run = RunTiming::new(1000.0).unwrap();
    let mut ctrl = controllers::build(
        kind,
        &valve_model::ValveParams::TABLE_2,
        &sim::profile_actuator(&device).unwrap(),
        &run,
        1.0,
    )
    .unwrap();
    ctrl.reset();
    let reference = Reference::with_corner_width(Case::Three, DEFAULT_CORNER_WIDTH_S).unwrap();
    let mut b = running(profile, "", 1000, 20);
    let (mut ys, mut us) = (Vec::new(), Vec::new());
    for k in 0..cycles {
        let tpdos = b.sync_at(k * MS, None);
        assert_eq!(tpdos.len(), 1, "cycle {k}");
        let d = &tpdos[0];
        let raw = match profile {
            Profile::Cia408 => {
                assert_eq!(
                    ValveState::from_status_word(u16::from_le_bytes([d[0], d[1]])),
                    Some(ValveState::Active),
                    "cycle {k}"
                );
                i16::from_le_bytes([d[2], d[3]])
            }
            _ => i16::from_le_bytes([d[0], d[1]]),
        };
        let y = device.position().to_physical(i32::from(raw));
        let u = ctrl.step(y, &reference.sample(run.t_s(k)));
        let raw_u = device.pilot().to_raw(u) as i16;
        // the master puts the command on the bus as the profile carries it, exactly
        assert_eq!(
            device.pilot().to_physical(i32::from(raw_u)).to_bits(),
            u.to_bits()
        );
        b.at(k * MS + MS / 2);
        match profile {
            Profile::Cia408 => b.rpdo(&rpdo_408(0x0007, raw_u)),
            _ => b.rpdo(&raw_u.to_le_bytes()),
        }
        ys.push(y);
        us.push(u);
    }
    assert_eq!(b.valve.counters().cycles_integrated, cycles - 1);
    assert_eq!(b.valve.counters().rpdo_cycles, cycles - 1);
    assert_eq!(b.valve.counters().cycles_without_rpdo, 0);
    (ys, us)
}

#[test]
fn the_closed_loop_over_canopen_equals_the_offline_simulation_bit_for_bit() {
    for profile in [Profile::Cia408, Profile::Cia401] {
        for kind in [ControllerKind::C3, ControllerKind::C1Qs] {
            let cycles = 600;
            let (ys, us) = closed_loop(profile, kind, cycles);
            let cfg = SimConfig {
                case: Case::Three,
                controller: kind,
                rate_hz: 1000.0,
                delay_periods: 1.0,
                duration_s: Some(cycles as f64 / 1000.0),
                device: DeviceProfile::of(profile),
                ..SimConfig::default()
            };
            let out = sim::run(&cfg, 1).unwrap();
            assert_eq!(out.trace.len(), ys.len(), "{profile} {kind}");
            for (k, s) in out.trace.iter().enumerate() {
                assert_eq!(
                    s.position_m.to_bits(),
                    ys[k].to_bits(),
                    "{profile} {kind} y({k})"
                );
                assert_eq!(
                    s.pilot_v.to_bits(),
                    us[k].to_bits(),
                    "{profile} {kind} u({k})"
                );
            }
            // the loop did something: the spool followed the reference
            assert!(ys.iter().any(|y| y.abs() > 1e-3), "{profile} {kind}");
        }
    }
}

#[test]
fn an_rpdo_acts_from_the_next_sync_and_the_tpdo_samples_at_sync() {
    let mut b = running(Profile::Cia408, "", 1000, 0);
    let step = DeviceProfile::of(Profile::Cia408).pilot().step;
    b.sync_at(0, None);
    b.at(MS / 2);
    b.rpdo(&rpdo_408(0x0007, 4096)); // 25 % = 2.5 V
                                     // not before the next SYNC
    assert_eq!(b.valve.pilot_in_force_v(), 0.0);
    let at1 = b.sync_at(MS, None);
    assert_eq!(b.valve.pilot_in_force_v(), 4096.0 * step);
    // the cycle [t0, t1) ran with the command in force before it: the spool is still at rest
    assert_eq!(i16::from_le_bytes([at1[0][2], at1[0][3]]), 0);
    let at2 = b.sync_at(2 * MS, None);
    assert!(i16::from_le_bytes([at2[0][2], at2[0][3]]) > 0, "{at2:?}");
    // the status word is in the TPDO: ACTIVE
    assert_eq!(u16::from_le_bytes([at2[0][0], at2[0][1]]) & 0xF, 0b1111);
}

#[test]
fn the_sync_counter_gives_the_cycle_and_a_gap_is_integrated() {
    let mut b = Bench::new(&emulator_config(Profile::Cia408, ""));
    let dc = device_config(Profile::Cia408, 1000, 0);
    assert_eq!(b.configure(&dc).last(), Some(&ConfigEvent::Done));
    b.sdo(Some(&[10]), 0x1019, 0).unwrap();
    b.sdo(Some(&0x0007u16.to_le_bytes()), 0x6040, 0).unwrap();
    b.nmt(NmtCommand::Start);
    b.zero();
    for (t, c) in [(0, 1), (1, 2), (2, 3), (5, 6), (6, 7)] {
        b.sync_at(t * MS, Some(c));
    }
    assert_eq!(b.valve.cycle(), Some(6));
    assert_eq!(b.valve.counters().cycles_integrated, 6);
    assert_eq!(b.valve.counters().syncs_skipped, 2);
    // the counter wraps at 0x1019 = 10: 10 -> 1 is one cycle
    for (t, c) in [(7, 8), (8, 9), (9, 10), (10, 1)] {
        b.sync_at(t * MS, Some(c));
    }
    assert_eq!(b.valve.cycle(), Some(10));
    assert_eq!(b.valve.counters().syncs_skipped, 2);
}

#[test]
fn a_period_of_0_or_absurd_is_refused_with_an_emcy_and_the_node_stays_pre_operational() {
    for period_us in [0u32, 5, 2_000_000] {
        let mut b = Bench::new(&emulator_config(Profile::Cia408, ""));
        let dc = device_config(Profile::Cia408, period_us, 0);
        assert_eq!(b.configure(&dc).last(), Some(&ConfigEvent::Done));
        b.nmt(NmtCommand::Start);
        b.zero();
        assert_eq!(b.valve.nmt_state(), NmtState::PreOperational, "{period_us}");
        assert!(b.events.contains(&ValveEvent::PeriodRefused { period_us }));
        assert_eq!(b.emcys(), [0x6300], "{period_us}");
        assert_eq!(b.valve.counters().period_refusals, 1);
        // SYNCs move nothing
        b.sync_at(MS, None);
        assert_eq!(b.valve.counters().cycles_integrated, 0);
        assert_eq!(b.valve.counters().syncs_outside_run, 1);
    }
}

#[test]
fn active_needs_spool_open_loop_else_fault_and_emcy() {
    let mut b = Bench::new(&emulator_config(Profile::Cia408, ""));
    let mut dc = device_config(Profile::Cia408, 1000, 0);
    dc.profile_writes.clear(); // 0x6043 stays at the EDS default 2 (closed loop)
    assert_eq!(b.configure(&dc).last(), Some(&ConfigEvent::Done));
    b.sdo(Some(&0x0007u16.to_le_bytes()), 0x6040, 0).unwrap();
    assert_eq!(b.valve.valve_state(), ValveState::FaultReaction);
    assert_eq!(b.emcys(), [0x6300]);
    assert!(b.events.contains(&ValveEvent::ModeRefused {
        device_mode: 1,
        control_mode: 2
    }));
    b.nmt(NmtCommand::Start);
    b.zero();
    b.sync_at(0, None);
    assert_eq!(b.valve.valve_state(), ValveState::FaultDisabled);
    // fixing the mode and a rising R recover
    b.sdo(Some(&[1]), 0x6043, 0).unwrap();
    b.sdo(Some(&0x0009u16.to_le_bytes()), 0x6040, 0).unwrap();
    assert_eq!(b.valve.valve_state(), ValveState::Disabled);
    b.sdo(Some(&0x0007u16.to_le_bytes()), 0x6040, 0).unwrap();
    assert_eq!(b.valve.valve_state(), ValveState::Active);
}

#[test]
fn the_rpdo_event_timer_is_the_command_watchdog() {
    for profile in [Profile::Cia408, Profile::Cia401] {
        let mut b = running(profile, "", 1000, 10);
        let cmd = |b: &mut Bench| match profile {
            Profile::Cia408 => b.rpdo(&rpdo_408(0x0007, 1000)),
            _ => b.rpdo(&1000i16.to_le_bytes()),
        };
        for k in 0..5 {
            b.sync_at(k * MS, None);
            cmd(&mut b);
        }
        b.sync_at(5 * MS, None);
        assert!(b.valve.pilot_in_force_v() > 0.0);
        // the master goes silent; SYNCs go on (another producer)
        for k in 6..20 {
            b.sync_at(k * MS, None);
        }
        assert_eq!(b.valve.counters().rpdo_timeouts, 1, "{profile}");
        assert_eq!(b.emcys(), [0x8250], "{profile}");
        assert_eq!(b.valve.pilot_in_force_v(), 0.0, "{profile}");
        if profile == Profile::Cia408 {
            assert_eq!(b.valve.valve_state(), ValveState::FaultDisabled);
            // commands come back: a fault state (D+H: FAULT_HOLD, M ignored) until a rising
            // R, then HOLD, then ACTIVE
            cmd(&mut b);
            b.sync_at(20 * MS, None);
            assert_eq!(b.valve.valve_state(), ValveState::FaultHold);
            assert_eq!(b.valve.pilot_in_force_v(), 0.0, "hold set-point 0");
            b.rpdo(&rpdo_408(0x000B, 0));
            b.sync_at(21 * MS, None);
            assert_eq!(b.valve.valve_state(), ValveState::Hold);
            cmd(&mut b);
            b.sync_at(22 * MS, None);
            assert_eq!(b.valve.valve_state(), ValveState::Active);
        } else {
            cmd(&mut b);
            b.sync_at(20 * MS, None);
            assert!(b.valve.pilot_in_force_v() > 0.0);
        }
    }
}

#[test]
fn the_heartbeat_is_produced_from_0x1017_and_boot_up_is_sent() {
    let mut b = Bench::new(&emulator_config(Profile::Cia401, ""));
    assert_eq!(b.sent_since(0, 0x720), [vec![0u8]]);
    b.sdo(Some(&100u16.to_le_bytes()), 0x1017, 0).unwrap();
    let i = b.sent.len();
    b.zero();
    b.at(1000 * MS);
    let hb = b.sent_since(i, 0x720);
    assert!((9..=11).contains(&hb.len()), "{}", hb.len());
    assert!(hb.iter().all(|d| d == &[0x7F]), "pre-operational: {hb:?}");
}

#[test]
fn the_eds_values_answer_sdo_and_a_read_only_object_refuses_writes() {
    let mut b = Bench::new(&emulator_config(Profile::Cia408, ""));
    assert_eq!(b.sdo(None, 0x1000, 0).unwrap(), 0x0198u32.to_le_bytes());
    assert_eq!(
        b.sdo(None, 0x1008, 0).unwrap(),
        b"spoolbench CiA 408 proportional valve"
    );
    assert_eq!(
        b.sdo(Some(&[1, 0]), 0x6041, 0),
        Err(SdoError::ServerAbort(AbortCode::READ_ONLY))
    );
}

#[test]
fn a_node_that_never_boots_sends_and_answers_nothing() {
    let mut b = Bench::new(&emulator_config(Profile::Cia408, "no_boot = {}"));
    assert!(b.sent.is_empty());
    assert!(matches!(
        b.sdo(None, 0x1000, 0),
        Err(SdoError::Timeout { .. })
    ));
    b.nmt(NmtCommand::ResetNode);
    b.at(5000 * MS);
    assert!(b.sent.is_empty());
    assert!(b.valve.fault_stats().ignored_unbooted >= 2);
}

#[test]
fn an_injected_sdo_abort_stops_the_configuration_with_its_code() {
    let faults = "[faults.sdo_abort]\nindex = 0x1006\naccess = \"write\"\ncode = 0x06090030\n";
    let mut b = Bench::new(&emulator_config(Profile::Cia408, faults));
    let events = b.configure(&device_config(Profile::Cia408, 1000, 0));
    let last = format!("{:?}", events.last());
    assert!(last.contains("Failed"), "{last}");
    assert!(last.contains("0x1006") || last.contains("4102"), "{last}");
    assert_eq!(b.valve.fault_stats().sdo_aborts, 1);
    // reads are not hit, and the abort is on the wire with the code
    assert_eq!(b.sdo(None, 0x1006, 0).unwrap(), 0u32.to_le_bytes());
    assert!(b.sent.iter().any(|(_, f)| f.cob_id() == 0x5A0
        && f.data()[0] == 0x80
        && f.data()[4..] == 0x0609_0030u32.to_le_bytes()));
}

#[test]
fn an_injected_sdo_silence_leaves_the_request_unanswered_until_the_master_times_out() {
    let faults = "[faults.sdo_silent]\nindex = 0x1006\naccess = \"write\"\ntimes = 1\n";
    let mut b = Bench::new(&emulator_config(Profile::Cia408, faults));
    let events = b.configure(&device_config(Profile::Cia408, 1000, 0));
    let last = format!("{:?}", events.last());
    assert!(
        last.contains("Failed") && last.contains("Timeout"),
        "{last}"
    );
    assert!(last.contains("0x1006") || last.contains("4102"), "{last}");
    assert_eq!(b.valve.fault_stats().sdo_silenced, 1);
    // `times = 1`: the next write of the object is served
    assert!(!b
        .sent
        .iter()
        .any(|(_, f)| f.cob_id() == 0x5A0 && f.data()[1..3] == [0x06, 0x10]));
    b.sdo(Some(&1000u32.to_le_bytes()), 0x1006, 0).unwrap();
    assert_eq!(b.sdo(None, 0x1006, 0).unwrap(), 1000u32.to_le_bytes());
}

#[test]
fn an_injected_reset_sends_a_new_boot_up_mid_run() {
    let mut b = running(Profile::Cia408, "device_reset = { at_cycle = 5 }", 1000, 0);
    let i = b.sent.len();
    for k in 0..8 {
        b.sync_at(k * MS, None);
        b.rpdo(&rpdo_408(0x0007, 100));
    }
    assert_eq!(b.sent_since(i, 0x720), [vec![0u8]]);
    assert_eq!(b.valve.nmt_state(), NmtState::PreOperational);
    assert_eq!(b.valve.valve_state(), ValveState::Init);
    assert_eq!(b.valve.fault_stats().device_resets, 1);
    // TPDOs of cycles 0-4 only
    assert_eq!(b.sent_since(i, 0x1A0).len(), 5);
    // the dictionary is back at the EDS defaults (0x1006 = 0): a new start is refused
    b.nmt(NmtCommand::Start);
    assert_eq!(b.valve.nmt_state(), NmtState::PreOperational);
}

#[test]
fn heartbeat_stop_emcy_status_fault_and_tpdo_stop_act_in_their_cycles() {
    let faults = "heartbeat_stop = { from_cycle = 50 }\nemcy = { at_cycle = 3, code = 0x4210, register = 9 }\nstatus_fault = { at_cycle = 10 }\ntpdo_stop = { from_cycle = 20, cycles = 5 }";
    let mut b = running(Profile::Cia408, faults, 10_000, 0);
    let i = b.sent.len();
    let mut states = Vec::new();
    for k in 0..100 {
        let t = b.sync_at(k * 10 * MS, None);
        b.rpdo(&rpdo_408(0x0007, 0));
        states.push((k, t.first().map(|d| u16::from_le_bytes([d[0], d[1]]) & 0xF)));
    }
    // TPDOs stopped for cycles 20-24 only
    let missing: Vec<u64> = states
        .iter()
        .filter(|s| s.1.is_none())
        .map(|s| s.0)
        .collect();
    assert_eq!(missing, [20, 21, 22, 23, 24]);
    assert_eq!(b.valve.fault_stats().tpdos_suppressed, 5);
    // the status word: ACTIVE before cycle 10, FAULT_REACTION at 10, FAULT_DISABLED after
    assert_eq!(states[9].1, Some(0b1111));
    assert_eq!(states[10].1, Some(0b0111));
    assert_eq!(states[11].1, Some(0b0001));
    // the master's D+H (no R) holds it in FAULT_HOLD
    assert_eq!(states[12].1, Some(0b0011));
    assert_eq!(b.emcys(), [0x4210, 0x5000]);
    // heartbeats (100 ms) until cycle 50 (t = 500 ms), none after
    let hb: Vec<u64> = b.sent[i..]
        .iter()
        .filter(|(_, f)| f.cob_id() == 0x720)
        .map(|(t, _)| *t - b.t0)
        .collect();
    assert!(
        !hb.is_empty() && hb.iter().all(|t| *t <= 500 * MS),
        "{hb:?}"
    );
    assert!(b.valve.fault_stats().heartbeats_suppressed >= 4);
    // the master resets the fault with R: FAULT_HOLD -> HOLD
    b.rpdo(&rpdo_408(0x000F, 0));
    b.sync_at(1000 * MS, None);
    assert_eq!(b.valve.valve_state(), ValveState::Hold);
}

#[test]
fn faults_that_do_not_fit_the_profile_are_refused_by_name() {
    for (profile, faults, field) in [
        (Profile::Spoolbench, "no_boot = {}", "faults.no_boot"),
        (
            Profile::Cia401,
            "status_fault = { at_cycle = 1 }",
            "faults.status_fault",
        ),
        (
            Profile::Cia408,
            "stuck_lvdt = { from_cycle = 1 }",
            "faults.stuck_lvdt",
        ),
    ] {
        let text = format!("[device]\nprofile = \"{profile}\"\n[faults]\n{faults}\n");
        let e = EmulatorConfig::parse(&text, Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains(field) && e.contains("p.toml"), "{e}");
    }
    let plan = FaultPlan::parse("[sdo_abort]\ncode = 0\n", Path::new("f.toml"));
    assert!(plan
        .unwrap_err()
        .to_string()
        .contains("faults.sdo_abort.code"));
}

#[test]
fn an_eds_without_the_profiles_objects_is_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("spoolbench-eds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = canopen::shipped::CIA408_VALVE.text.replace(
        "[6301sub1]\nParameterName=Actual value\nObjectType=0x7\nDataType=0x0003",
        "[6301sub1]\nParameterName=Actual value\nObjectType=0x7\nDataType=0x0004",
    );
    let path = dir.join("valve.eds");
    std::fs::write(&path, text).unwrap();
    let mut cfg = emulator_config(Profile::Cia408, "");
    cfg.device.eds = Some(path.clone());
    let e = CanopenValve::new(&cfg).unwrap_err().to_string();
    assert!(
        e.contains("0x6301") && e.contains("INTEGER32") && e.contains("INTEGER16"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
