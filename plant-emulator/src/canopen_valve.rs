//! The valve as a CANopen device, without I/O: a CiA 408 proportional valve or a CiA 401 I/O
//! module in front of it, built from `canopen::Device` (object dictionary from the EDS, SDO
//! server, NMT with boot-up and heartbeat, SYNC, PDOs, EMCY) around the same physics and timing
//! model as the spoolbench profile.
//!
//! # Timing (the offline simulation's with delta = T, bit for bit)
//!
//! The period T is 0x1006 as the master wrote it, checked when the node enters Operational
//! (0 or outside the bench's range of rates: EMCY 0x6300, back to Pre-operational). The first
//! SYNC in Operational is cycle 0; each later SYNC is the next cycle, or, when the master sends
//! the SYNC counter (0x1019 > 0), the cycle its counter says (a jump of the counter = SYNCs that
//! never came, integrated with the command in force). At SYNC(k) the device applies the RPDOs
//! received since SYNC(k-1) (CiA 301: synchronous RPDOs act at the next SYNC), integrates the
//! plant over [t_{k-1}, t_k) with the command that was in force, makes the RPDO's command the
//! one in force from t_k, and samples the position into its TPDOs. So the command computed
//! from the sample of t_k acts from t_{k+1} = t_k + T: the bench's delta = T, from the protocol.
//!
//! # CiA 408
//!
//! The device state machine (`cia408::ValveDevice`) follows the control word 0x6040 (by SDO or
//! RPDO) and reports in 0x6041. The set-point 0x6300 sub 1 is the pilot drive when ACTIVE
//! (0x6042 device mode 1, set-point via bus; 0x6043 control mode 1, spool open loop: the bench
//! closes the position loop); the hold set-point 0x6314 sub 1 in HOLD and FAULT_HOLD; pilot 0
//! otherwise. ACTIVE with another device or control mode is a fault (EMCY 0x6300: the emulator
//! has no spool controller of its own). Faults: the RPDO event timer running out (the command
//! watchdog, EMCY 0x8250 from `Device`), the master's heartbeat lost (0x1016, EMCY 0x8130), an
//! injected internal fault: fault reaction, then FAULT_DISABLED with pilot 0; a rising R with the
//! cause gone returns to DISABLED.
//!
//! # CiA 401
//!
//! Axis i (the emulator's `axes`, 1 or 2: one spool each, its own instance of Eq. 1-3) has its
//! pilot on analog output 0x6411 sub `output_channel + i` through the output's calibration and
//! its LVDT on analog input 0x6401 sub `input_channel + i` (the master maps them in axis order
//! into one RPDO and one TPDO). RPDO timeout or the master's heartbeat lost: every output goes
//! to 0 V until the RPDOs (heartbeat) come back.

use std::collections::VecDeque;
use std::path::PathBuf;

use crate::emulator::config::MAX_EMULATOR_AXES;

use can_protocol::profile::{DeviceProfile, Profile, CIA408_REFERENCE_RAW};
use canopen::cia408::{self, FaultReaction, ValveDevice, ValveState};
use canopen::emcy::ErrorRegister;
use canopen::pdo::Direction;
use canopen::{
    DataType, Device, DeviceEvent, DeviceSettings, Frame, NmtCommand, NmtState, NodeId,
    ObjectDictionary, ResetKind, Service, Value, WriteSource,
};
use timing::RunTiming;
use valve_model::ValvePlant;

use crate::emulator::EmulatorConfig;
use crate::faults::{FaultPlan, SdoAccess};

mod reports;
pub use reports::{emcy_code, CanopenCounters, CanopenError, CanopenFaultStats, ValveEvent};

/// Fault causes of the CiA 408 state machine (the fault stays present while any is).
mod cause {
    pub const RPDO: u8 = 1;
    pub const HEARTBEAT: u8 = 2;
    pub const MODE: u8 = 4;
    pub const INJECTED: u8 = 8;
}

#[derive(Debug, Clone, Copy)]
enum Run {
    /// Not Operational, or 0x1006 refused.
    Idle,
    Running {
        timing: RunTiming,
        /// Cycle of the last SYNC of the run.
        k: Option<u64>,
        last_counter: Option<u8>,
        overflow: u8,
    },
}

/// The profile's process objects.
#[derive(Debug, Clone, Copy)]
enum Objects {
    Cia408 {
        hold: bool,
        modes: bool,
    },
    /// Axis i on input `input + i`, output `output + i`.
    Cia401 {
        input: u8,
        output: u8,
        axes: u8,
    },
}

/// The CANopen device with the valve behind it. Inputs: [`Self::power_on`],
/// [`Self::handle_frame`], [`Self::handle_timeout`]; outputs: [`Self::poll_transmit`],
/// [`Self::poll_event`], [`Self::poll_timeout`].
#[derive(Debug)]
pub struct CanopenValve {
    scaling: DeviceProfile,
    node: NodeId,
    dev: Device,
    /// One spool per axis (CiA 408: one).
    plants: Vec<ValvePlant>,
    objects: Objects,
    valve: ValveDevice,
    causes: u8,
    reaction_pending: bool,
    output_fault: bool,
    run: Run,
    /// Each axis's pilot voltage in force, V.
    u_in_force_v: [f64; MAX_EMULATOR_AXES],
    rpdo_since_sync: bool,
    rpdo_seen_in_run: bool,
    faults: FaultPlan,
    sdo_aborts_left: Option<u32>,
    sdo_silences_left: Option<u32>,
    reset_done: bool,
    emcy_done: bool,
    status_done: bool,
    counters: CanopenCounters,
    fault_stats: CanopenFaultStats,
    tx: VecDeque<Frame>,
    events: VecDeque<ValveEvent>,
}

fn need_var(
    od: &ObjectDictionary,
    profile: Profile,
    index: u16,
    sub: u8,
    types: &[DataType],
) -> Result<(), CanopenError> {
    let err = |why: String| CanopenError::Object {
        file: od.source.clone(),
        what: od.describe(index, sub),
        profile,
        why,
    };
    let v = od
        .variable(index, sub)
        .ok_or_else(|| err("it is missing".to_owned()))?;
    if !types.contains(&v.data_type) {
        let want: Vec<&str> = types.iter().map(|t| t.name()).collect();
        return Err(err(format!(
            "it is {}, the emulator needs {}",
            v.data_type.name(),
            want.join(" or ")
        )));
    }
    Ok(())
}

/// The dictionary `[device]` names: the EDS file, or the shipped one of the profile.
pub fn load_dictionary(
    profile: Profile,
    eds: Option<&PathBuf>,
) -> Result<ObjectDictionary, CanopenError> {
    Ok(match (eds, profile) {
        (Some(path), _) => canopen::eds::load(path)?,
        (None, Profile::Cia401) => canopen::shipped::CIA401_IO.load()?,
        (None, _) => canopen::shipped::CIA408_VALVE.load()?,
    })
}

impl CanopenValve {
    /// The device `cfg` describes (`[device]`, `[plant]`, `[faults]`), powered off.
    pub fn new(cfg: &EmulatorConfig) -> Result<Self, CanopenError> {
        let profile = cfg.device.profile;
        if !profile.is_canopen() {
            return Err(CanopenError::NotCanopen(profile));
        }
        let scaling = cfg.device.scaling();
        scaling.validate()?;
        let node =
            NodeId::new(cfg.device.node_id).map_err(|_| CanopenError::Node(cfg.device.node_id))?;
        let od = load_dictionary(profile, cfg.device.eds.as_ref())?;
        let u32_types = [DataType::Unsigned32];
        need_var(&od, profile, 0x1006, 0, &u32_types)?;
        let int16 = [DataType::Integer16];
        let objects = match profile {
            Profile::Cia408 => {
                let u16t = [DataType::Unsigned16];
                need_var(&od, profile, 0x6040, 0, &u16t)?;
                need_var(&od, profile, 0x6041, 0, &u16t)?;
                need_var(&od, profile, 0x6300, 1, &int16)?;
                need_var(&od, profile, 0x6301, 1, &int16)?;
                if let Some(v) = od.variable(0x6311, 1) {
                    let reference = v.default_value(node).as_i64();
                    if reference != Some(i64::from(CIA408_REFERENCE_RAW)) {
                        return Err(CanopenError::Object {
                            file: od.source.clone(),
                            what: od.describe(0x6311, 1),
                            profile,
                            why: format!(
                                "its default {reference:?} is not {CIA408_REFERENCE_RAW}: the \
                                 profile's scaling takes 16384 = 100 %"
                            ),
                        });
                    }
                }
                let i8t = [DataType::Integer8];
                let modes = od.variable(0x6042, 0).is_some() || od.variable(0x6043, 0).is_some();
                if modes {
                    need_var(&od, profile, 0x6042, 0, &i8t)?;
                    need_var(&od, profile, 0x6043, 0, &i8t)?;
                }
                let hold = od.variable(0x6314, 1).is_some();
                if hold {
                    need_var(&od, profile, 0x6314, 1, &int16)?;
                }
                Objects::Cia408 { hold, modes }
            }
            _ => {
                let (input, output) = (scaling.cia401.input_channel, scaling.cia401.output_channel);
                let axes = cfg.axes.clamp(1, MAX_EMULATOR_AXES) as u8;
                for i in 0..axes {
                    for (index, first) in [(cia401_input(), input), (cia401_output(), output)] {
                        let sub = first.checked_add(i).ok_or_else(|| CanopenError::Object {
                            file: od.source.clone(),
                            what: format!("0x{index:04X} sub {first} + {i}"),
                            profile,
                            why: format!("axis {i}'s channel is beyond sub-index 255"),
                        })?;
                        need_var(&od, profile, index, sub, &int16).map_err(|e| match e {
                            CanopenError::Object {
                                file,
                                what,
                                profile,
                                why,
                            } => CanopenError::Object {
                                file,
                                what,
                                profile,
                                why: format!("{why} (axis {i}'s channel)"),
                            },
                            e => e,
                        })?;
                    }
                }
                Objects::Cia401 {
                    input,
                    output,
                    axes,
                }
            }
        };
        let axes = match objects {
            Objects::Cia401 { axes, .. } => usize::from(axes),
            Objects::Cia408 { .. } if cfg.axes > 1 => return Err(CanopenError::Axes(cfg.axes)),
            Objects::Cia408 { .. } => 1,
        };
        let plants = (0..axes)
            .map(|i| ValvePlant::new(cfg.spool_plant(i)))
            .collect::<Result<Vec<_>, _>>()?;
        let dev = Device::new(
            od,
            node,
            DeviceSettings {
                auto_tpdo_on_sync: false,
                ..DeviceSettings::default()
            },
        );
        Ok(Self {
            scaling,
            node,
            dev,
            plants,
            objects,
            valve: ValveDevice::new(FaultReaction::Disable),
            causes: 0,
            reaction_pending: false,
            output_fault: false,
            run: Run::Idle,
            u_in_force_v: [0.0; MAX_EMULATOR_AXES],
            rpdo_since_sync: false,
            rpdo_seen_in_run: false,
            faults: cfg.faults,
            sdo_aborts_left: cfg.faults.sdo_abort.and_then(|a| a.times),
            sdo_silences_left: cfg.faults.sdo_silent.and_then(|a| a.times),
            reset_done: false,
            emcy_done: false,
            status_done: false,
            counters: CanopenCounters::default(),
            fault_stats: CanopenFaultStats::default(),
            tx: VecDeque::new(),
            events: VecDeque::new(),
        })
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// The profile and its scaling.
    pub fn scaling(&self) -> &DeviceProfile {
        &self.scaling
    }

    /// The NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.dev.nmt_state()
    }

    /// The CiA 408 state (also kept, unused, for a CiA 401 module).
    pub fn valve_state(&self) -> ValveState {
        self.valve.state()
    }

    /// The device's object store (tests; the process's exit log).
    pub fn store(&self) -> &canopen::ObjectStore {
        self.dev.store()
    }

    /// The plant (axis 0's).
    pub fn plant(&self) -> &ValvePlant {
        &self.plants[0]
    }

    /// Axis `axis`'s plant, if the device has it.
    pub fn plant_of(&self, axis: usize) -> Option<&ValvePlant> {
        self.plants.get(axis)
    }

    /// The spools behind the device (CiA 408: 1; CiA 401: the emulator's `axes`).
    pub fn axes(&self) -> usize {
        self.plants.len()
    }

    /// The cycle of the last SYNC of the current run.
    pub fn cycle(&self) -> Option<u64> {
        match self.run {
            Run::Running { k, .. } => k,
            Run::Idle => None,
        }
    }

    /// The pilot voltage in force now (from the last SYNC on), V (axis 0's).
    pub fn pilot_in_force_v(&self) -> f64 {
        self.u_in_force_v[0]
    }

    /// Axis `axis`'s pilot voltage in force now, V.
    pub fn pilot_in_force_of(&self, axis: usize) -> Option<f64> {
        self.u_in_force_v[..self.plants.len()].get(axis).copied()
    }

    /// The counters.
    pub fn counters(&self) -> &CanopenCounters {
        &self.counters
    }

    /// What the injected faults did.
    pub fn fault_stats(&self) -> &CanopenFaultStats {
        &self.fault_stats
    }

    /// Ends initialisation: boot-up, Pre-operational (not with the `no_boot` fault).
    pub fn power_on(&mut self, now_ns: u64) {
        if self.faults.no_boot.is_some() {
            return;
        }
        self.dev.power_on(now_ns);
        self.valve = ValveDevice::new(FaultReaction::Disable);
        self.valve.ready();
        self.write_status();
        self.drain(now_ns);
    }

    /// Takes a received frame.
    pub fn handle_frame(&mut self, now_ns: u64, frame: &Frame) {
        self.counters.frames_received += 1;
        if self.faults.no_boot.is_some() {
            self.fault_stats.ignored_unbooted += 1;
            return;
        }
        if self.inject_sdo_abort(frame) || self.inject_sdo_silence(frame) {
            return;
        }
        self.dev.handle_frame(now_ns, frame);
        self.drain(now_ns);
    }

    /// Advances the clock (heartbeat, RPDO deadlines, SDO and SYNC timeouts).
    pub fn handle_timeout(&mut self, now_ns: u64) {
        if self.faults.no_boot.is_some() {
            return;
        }
        self.dev.handle_timeout(now_ns);
        self.drain(now_ns);
    }

    /// The next frame to send.
    #[must_use]
    pub fn poll_transmit(&mut self) -> Option<Frame> {
        self.tx.pop_front()
    }

    /// The next event.
    #[must_use]
    pub fn poll_event(&mut self) -> Option<ValveEvent> {
        self.events.pop_front()
    }

    /// When [`Self::handle_timeout`] must next be called.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<u64> {
        if self.faults.no_boot.is_some() {
            return None;
        }
        self.dev.poll_timeout()
    }

    /// An SDO request the plan says to refuse: answered here with the abort, not served.
    /// Whether `frame` is an SDO request that initiates a transfer of `access` to
    /// `index`/`sub` (`SdoAccess::Any`: either way), as the device would serve now.
    fn is_sdo_request(&self, frame: &Frame, index: u16, sub: u8, access: SdoAccess) -> bool {
        let d = frame.data();
        if frame.cob_id() != self.node.cob(canopen::cob::SDO_RX)
            || d.len() != 8
            || !self.dev.nmt_state().allows(Service::Sdo)
        {
            return false;
        }
        let asked = match d[0] >> 5 {
            1 => SdoAccess::Write,
            2 => SdoAccess::Read,
            _ => return false,
        };
        (u16::from_le_bytes([d[1], d[2]]), d[3]) == (index, sub)
            && (access == SdoAccess::Any || access == asked)
    }

    /// An SDO request the plan says to leave unanswered: taken here, never served.
    fn inject_sdo_silence(&mut self, frame: &Frame) -> bool {
        let Some(a) = self.faults.sdo_silent else {
            return false;
        };
        if self.sdo_silences_left == Some(0)
            || !self.is_sdo_request(frame, a.index, a.sub, a.access)
        {
            return false;
        }
        if let Some(n) = &mut self.sdo_silences_left {
            *n -= 1;
        }
        self.fault_stats.sdo_silenced += 1;
        self.events.push_back(ValveEvent::FaultInjected {
            fault: "faults.sdo_silent",
            cycle: self.cycle().unwrap_or(0),
        });
        true
    }

    fn inject_sdo_abort(&mut self, frame: &Frame) -> bool {
        let Some(a) = self.faults.sdo_abort else {
            return false;
        };
        if self.sdo_aborts_left == Some(0) || !self.is_sdo_request(frame, a.index, a.sub, a.access)
        {
            return false;
        }
        let d = frame.data();
        if let Some(n) = &mut self.sdo_aborts_left {
            *n -= 1;
        }
        let c = a.code.to_le_bytes();
        let reply = [0x80, d[1], d[2], d[3], c[0], c[1], c[2], c[3]];
        if let Ok(f) = Frame::new(self.node.cob(canopen::cob::SDO_TX), &reply) {
            self.tx.push_back(f);
            self.fault_stats.sdo_aborts += 1;
            self.events.push_back(ValveEvent::FaultInjected {
                fault: "faults.sdo_abort",
                cycle: self.cycle().unwrap_or(0),
            });
        }
        true
    }

    /// Reacts to everything the device produced, until it is quiet.
    fn drain(&mut self, now_ns: u64) {
        loop {
            let mut moved = false;
            while let Some(e) = self.dev.poll_event() {
                moved = true;
                self.on_device_event(now_ns, e);
            }
            while let Some(f) = self.dev.poll_transmit() {
                moved = true;
                self.outgoing(f);
            }
            if !moved {
                return;
            }
        }
    }

    /// A frame the device sends, through the injected output faults.
    fn outgoing(&mut self, f: Frame) {
        let id = f.cob_id();
        let cycle = self.cycle().unwrap_or(0);
        let window = |w: Option<crate::faults::CycleWindowFault>| {
            w.is_some_and(|w| w.window().contains(cycle))
        };
        if id == self.node.cob(canopen::cob::HEARTBEAT) {
            if f.data() == [0] {
                self.counters.boot_ups_sent += 1;
            } else if window(self.faults.heartbeat_stop) {
                self.fault_stats.heartbeats_suppressed += 1;
                return;
            } else {
                self.counters.heartbeats_sent += 1;
            }
        } else if self.is_tpdo(id) {
            if window(self.faults.tpdo_stop) {
                self.fault_stats.tpdos_suppressed += 1;
                return;
            }
            self.counters.tpdos_sent += 1;
        } else if id == self.emcy_cob() {
            self.counters.emcys_sent += 1;
        }
        self.tx.push_back(f);
    }

    fn is_tpdo(&self, id: u16) -> bool {
        (0..4).any(|n| {
            self.dev
                .store()
                .pdo_comm(Direction::Tpdo, n)
                .is_some_and(|c| c.valid() && c.can_id() == id)
        })
    }

    fn emcy_cob(&self) -> u16 {
        let s = self.dev.store();
        if s.od().object(0x1014).is_some() {
            (s.get_u64(0x1014, 0) & 0x7FF) as u16
        } else {
            self.node.cob(canopen::cob::EMCY)
        }
    }

    fn on_device_event(&mut self, now_ns: u64, e: DeviceEvent) {
        match e {
            DeviceEvent::Written { index, sub, by } => self.on_written(now_ns, index, sub, by),
            DeviceEvent::Sync { counter } => self.on_sync(now_ns, counter),
            DeviceEvent::SyncTimeout => {
                self.counters.sync_timeouts += 1;
                self.events.push_back(ValveEvent::SyncTimeout);
            }
            DeviceEvent::Nmt(s) => {
                self.events.push_back(ValveEvent::Nmt(s));
                if s == NmtState::Operational {
                    self.start_run(now_ns);
                } else {
                    self.run = Run::Idle;
                }
            }
            DeviceEvent::Reset(kind) => {
                self.counters.resets += 1;
                self.events.push_back(ValveEvent::Reset(kind));
                self.run = Run::Idle;
                if kind == ResetKind::Node {
                    // the application restarts too: NOT_READY -> INIT, outputs 0, no fault
                    let before = self.valve.state();
                    self.valve = ValveDevice::new(FaultReaction::Disable);
                    self.valve.ready();
                    self.causes = 0;
                    self.reaction_pending = false;
                    self.output_fault = false;
                    self.u_in_force_v = [0.0; MAX_EMULATOR_AXES];
                    self.note_state(before);
                }
                self.write_status();
            }
            DeviceEvent::RpdoTimeout(n) => {
                self.counters.rpdo_timeouts += 1;
                self.events.push_back(ValveEvent::RpdoTimeout(n));
                self.fault_on(cause::RPDO);
            }
            DeviceEvent::RpdoResumed(n) => {
                self.events.push_back(ValveEvent::RpdoResumed(n));
                self.fault_off(cause::RPDO);
            }
            DeviceEvent::RpdoLength(_) => self.counters.rpdo_length_errors += 1,
            DeviceEvent::HeartbeatLost(node) => {
                self.counters.heartbeat_losses += 1;
                self.events.push_back(ValveEvent::HeartbeatLost(node));
                self.fault_on(cause::HEARTBEAT);
            }
            DeviceEvent::HeartbeatResumed(node) => {
                self.events.push_back(ValveEvent::HeartbeatResumed(node));
                self.fault_off(cause::HEARTBEAT);
            }
        }
    }

    fn on_written(&mut self, now_ns: u64, index: u16, _sub: u8, by: WriteSource) {
        if matches!(by, WriteSource::Rpdo(_)) {
            self.rpdo_since_sync = true;
        }
        if !matches!(self.objects, Objects::Cia408 { .. }) {
            return;
        }
        match index {
            0x6040 => {
                let before = self.valve.state();
                let word = self.dev.store().get_u64(0x6040, 0) as u16;
                self.valve.on_control_word(word);
                self.note_state(before);
                self.check_modes(now_ns);
                self.write_status();
            }
            0x6042 | 0x6043 => self.check_modes(now_ns),
            0x604F => {
                self.valve
                    .set_local(self.dev.store().get_i64(0x604F, 0) != 0);
                self.write_status();
            }
            _ => {}
        }
    }

    /// CiA 408: ACTIVE needs the set-point via the bus (0x6042 = 1) in spool open loop
    /// (0x6043 = 1); anything else is a fault (this emulator has no spool controller).
    fn check_modes(&mut self, now_ns: u64) {
        let Objects::Cia408 { modes: true, .. } = self.objects else {
            return;
        };
        let s = self.dev.store();
        let (device_mode, control_mode) = (s.get_i64(0x6042, 0), s.get_i64(0x6043, 0));
        let ok = device_mode == i64::from(cia408::DEVICE_MODE_BUS_SET_POINT)
            && control_mode == cia408::ControlMode::SpoolOpenLoop as i64;
        if ok {
            self.fault_off(cause::MODE);
        } else if self.valve.state() == ValveState::Active && self.causes & cause::MODE == 0 {
            self.counters.mode_refusals += 1;
            self.events.push_back(ValveEvent::ModeRefused {
                device_mode,
                control_mode,
            });
            self.dev.raise_emcy(
                now_ns,
                emcy_code::PARAMETER,
                ErrorRegister::GENERIC | ErrorRegister::DEVICE_PROFILE,
                [0x43, 0x60, control_mode as u8, device_mode as u8, 0],
            );
            self.fault_on(cause::MODE);
        }
    }

    fn fault_on(&mut self, c: u8) {
        self.causes |= c;
        match self.objects {
            Objects::Cia408 { .. } => {
                let before = self.valve.state();
                self.valve.raise_fault();
                if self.valve.state() == ValveState::FaultReaction {
                    self.reaction_pending = true;
                }
                self.note_state(before);
                self.write_status();
            }
            Objects::Cia401 { .. } => self.output_fault = true,
        }
    }

    fn fault_off(&mut self, c: u8) {
        self.causes &= !c;
        if self.causes != 0 {
            return;
        }
        match self.objects {
            Objects::Cia408 { .. } => self.valve.clear_fault(),
            Objects::Cia401 { .. } => self.output_fault = false,
        }
    }

    fn note_state(&mut self, before: ValveState) {
        let to = self.valve.state();
        if to != before && matches!(self.objects, Objects::Cia408 { .. }) {
            self.events
                .push_back(ValveEvent::ValveState { from: before, to });
        }
    }

    fn write_status(&mut self) {
        if let Objects::Cia408 { .. } = self.objects {
            let word = self.valve.status_word();
            let _ = self
                .dev
                .store_mut()
                .set(0x6041, 0, Value::Uint(u64::from(word)));
        }
    }

    fn start_run(&mut self, now_ns: u64) {
        let s = self.dev.store();
        let period_us = s.get_u64(0x1006, 0) as u32;
        let overflow = if s.od().object(0x1019).is_some() {
            s.get_u64(0x1019, 0) as u8
        } else {
            0
        };
        let timing = (period_us > 0)
            .then(|| RunTiming::for_field("0x1006", 1e6 / f64::from(period_us)).ok())
            .flatten();
        let Some(timing) = timing else {
            self.counters.period_refusals += 1;
            self.events
                .push_back(ValveEvent::PeriodRefused { period_us });
            let p = period_us.to_le_bytes();
            self.dev.raise_emcy(
                now_ns,
                emcy_code::PARAMETER,
                ErrorRegister::GENERIC,
                [0x06, 0x10, p[0], p[1], p[2]],
            );
            // the device does not run without a period: back to Pre-operational, as a node
            // that detects an error may (CiA 301 error behaviour)
            let back = NmtCommand::EnterPreOperational.frame(Some(self.node));
            self.dev.handle_frame(now_ns, &back);
            return;
        };
        for plant in &mut self.plants {
            plant.reset();
        }
        self.u_in_force_v = [0.0; MAX_EMULATOR_AXES];
        self.rpdo_since_sync = false;
        self.rpdo_seen_in_run = false;
        self.run = Run::Running {
            timing,
            k: None,
            last_counter: None,
            overflow,
        };
        self.counters.runs += 1;
        self.events.push_back(ValveEvent::RunStarted { period_us });
    }

    fn on_sync(&mut self, now_ns: u64, counter: Option<u8>) {
        self.counters.syncs += 1;
        let Run::Running {
            timing,
            k: prev,
            last_counter,
            overflow,
        } = self.run
        else {
            self.counters.syncs_outside_run += 1;
            self.rpdo_since_sync = false;
            return;
        };
        let steps = match (counter, last_counter) {
            (Some(c), Some(l)) if overflow > 1 => {
                let d = (i32::from(c) - i32::from(l)).rem_euclid(i32::from(overflow)) as u64;
                if d == 0 {
                    self.counters.sync_counter_repeats += 1;
                    1
                } else {
                    d
                }
            }
            _ => 1,
        };
        let k = prev.map_or(0, |p| p + steps);
        if let Some(p) = prev {
            let period_s = timing.period_s();
            for c in p..k {
                // delta = T: the command in force acts over the whole cycle, on each spool
                let mut refused = None;
                for (plant, &u) in self.plants.iter_mut().zip(&self.u_in_force_v) {
                    if let Err(e) = plant.advance_cycle(timing.t_s(c), period_s, period_s, u, u) {
                        refused.get_or_insert(e);
                    }
                }
                if let Some(e) = refused {
                    self.counters.plant_errors += 1;
                    self.events
                        .push_back(ValveEvent::PlantRefused(e.to_string()));
                    self.run = Run::Idle;
                    return;
                }
                self.counters.cycles_integrated += 1;
                if c != p {
                    self.counters.syncs_skipped += 1;
                }
            }
        }
        self.run = Run::Running {
            timing,
            k: Some(k),
            last_counter: counter,
            overflow,
        };
        if self.rpdo_since_sync {
            self.counters.rpdo_cycles += 1;
            self.rpdo_seen_in_run = true;
        } else if self.rpdo_seen_in_run {
            self.counters.cycles_without_rpdo += 1;
        }
        self.rpdo_since_sync = false;
        if self.reaction_pending {
            let before = self.valve.state();
            self.valve.fault_reaction_done();
            self.reaction_pending = false;
            // the injected fault is latched by the state machine: the master resets it with R
            self.fault_off(cause::INJECTED);
            self.note_state(before);
            self.write_status();
        }
        if self.inject_at(now_ns, k) {
            return;
        }
        for axis in 0..self.plants.len() {
            self.u_in_force_v[axis] = self.command_v(axis);
            self.sample(axis);
        }
        self.dev.send_sync_tpdos();
    }

    /// The plan's one-shot faults due at cycle `k`; true if the device reset (nothing more
    /// happens at this SYNC).
    fn inject_at(&mut self, now_ns: u64, k: u64) -> bool {
        if let Some(f) = self
            .faults
            .emcy
            .filter(|f| !self.emcy_done && k >= f.at_cycle)
        {
            self.emcy_done = true;
            self.fault_stats.emcys_injected += 1;
            self.events.push_back(ValveEvent::FaultInjected {
                fault: "faults.emcy",
                cycle: k,
            });
            self.dev.raise_emcy(now_ns, f.code, f.register, [0; 5]);
        }
        if let Some(f) = self.faults.status_fault {
            if !self.status_done && k >= f.at_cycle {
                self.status_done = true;
                self.fault_stats.status_faults += 1;
                self.events.push_back(ValveEvent::FaultInjected {
                    fault: "faults.status_fault",
                    cycle: k,
                });
                self.dev.raise_emcy(
                    now_ns,
                    emcy_code::INTERNAL,
                    ErrorRegister::GENERIC | ErrorRegister::MANUFACTURER,
                    [0; 5],
                );
                self.fault_on(cause::INJECTED);
            }
        }
        if let Some(f) = self.faults.device_reset {
            if !self.reset_done && k >= f.at_cycle {
                self.reset_done = true;
                self.fault_stats.device_resets += 1;
                self.events.push_back(ValveEvent::FaultInjected {
                    fault: "faults.device_reset",
                    cycle: k,
                });
                // as if its electronics restarted: reset node, a new boot-up
                let reset = NmtCommand::ResetNode.frame(Some(self.node));
                self.dev.handle_frame(now_ns, &reset);
                return true;
            }
        }
        false
    }

    /// Axis `axis`'s pilot voltage in force from this SYNC on.
    fn command_v(&self, axis: usize) -> f64 {
        let s = self.dev.store();
        let raw = match self.objects {
            Objects::Cia408 { hold, .. } => {
                let bus = s.get_i64(0x6300, 1) as i16;
                let hold = if hold { s.get_i64(0x6314, 1) as i16 } else { 0 };
                self.valve.effective_set_point(bus, hold)
            }
            Objects::Cia401 { output, .. } => {
                (!self.output_fault).then(|| s.get_i64(cia401_output(), output + axis as u8) as i16)
            }
        };
        raw.map_or(0.0, |r| self.scaling.pilot().to_physical(i32::from(r)))
    }

    /// Axis `axis`'s position at this SYNC into the actual value / its analog input,
    /// quantised as the profile says.
    fn sample(&mut self, axis: usize) {
        let pos = self.scaling.position();
        let y = self.plants[axis].lvdt_position_m();
        let raw = pos.to_raw(y);
        if raw == pos.raw_min || raw == pos.raw_max {
            self.counters.position_saturated += 1;
        }
        let (index, sub) = match self.objects {
            Objects::Cia408 { .. } => cia408::objects::ACTUAL_VALUE,
            Objects::Cia401 { input, .. } => (cia401_input(), input + axis as u8),
        };
        let _ = self
            .dev
            .store_mut()
            .set_raw(index, sub, &(raw as i16).to_le_bytes());
    }
}

fn cia401_input() -> u16 {
    canopen::cia401::ANALOG_INPUT_16
}

fn cia401_output() -> u16 {
    canopen::cia401::ANALOG_OUTPUT_16
}
