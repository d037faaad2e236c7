//! CiA 408 proportional valves (CANopen) as a device profile, one node per axis (slot i: node
//! `node_id + i`, the paper's two spools as two valves under one SYNC): per node, bring-up =
//! NMT reset node, the boot-up, the SDO configuration read back (`canopen::Configurator`,
//! checked against the EDS), the status word read as DISABLED, NMT start; the trigger is one
//! SYNC for all, the feedback each node's TPDO1 (status word, actual value), the command each
//! node's RPDO1 (control word, set-point); heartbeat loss, an EMCY, an unexpected boot-up,
//! leaving Operational or a FAULT status word of any node are device events (one safe state
//! for the whole valve).

use can_protocol::profile::DeviceProfile as Scaling;
use can_protocol::CanFrame;
use canopen::cia408::{self, cw, ValveController, ValveState as Cia408State};
use canopen::nmt::HeartbeatProducer;
use canopen::{NmtState, NodeId, Value};
use controllers::Actuator;
use timing::RunTiming;

use super::cia301::{Cia301Link, ProfileObjects};
use super::pdo_data::rpdo1_pilots_v;
use super::profile::{
    Axes, AxisSpec, CycleFeedback, DeviceError, DeviceEvent, DeviceProfile, DeviceRx, Frames,
    Refusal, Reject, SensorSpec, Stream, ValveAux, AXIS_NAMES, MAX_AXES,
};
use crate::canopen_link::to_can;
use crate::device_settings::{DeviceSettings, DeviceSettingsError, LoadedEds};

pub use super::cia301::SYNC_COB_ID;

/// Node `i`'s TPDO1 frames (status word + actual value), one per SYNC: stream `i`.
pub fn feedback_stream(slot: usize) -> Stream {
    Stream(slot as u8)
}

/// One valve of the bench: one node, one axis.
#[derive(Debug)]
struct Valve {
    link: Cia301Link,
    controller: ValveController,
    /// The last status word received (0: none yet).
    status_word: u16,
    last_state: Option<Cia408State>,
    /// Its bring-up's result once the link gave it (None: under way).
    ready: Option<Result<(), DeviceError>>,
}

/// The CiA 408 valves as the bench drives them (master side, I/O-free).
#[derive(Debug)]
pub struct Cia408Profile {
    /// Axis i's valve at slot i.
    valves: Vec<Valve>,
    scaling: Scaling,
    master: NodeId,
    master_heartbeat_ms: u16,
    /// The master's heartbeat, one for the bus: every node watches it (0x1016), so it starts
    /// when all are started and stops when the last has stopped watching it.
    heartbeat: Option<HeartbeatProducer>,
    heartbeat_frame: Option<CanFrame>,
    /// This cycle's TPDOs so far (bit i: axis i's) and their positions, m.
    got: u8,
    positions_m: [f64; MAX_AXES],
    bring_up_reported: bool,
}

/// What CiA 408 maps and writes: RPDO1 control word + set-point, TPDO1 status word + actual
/// value; device mode = set-point via bus, spool open loop, DISABLED before the start; the
/// status word read before NMT start; DISABLED by SDO at the end of a run.
fn objects() -> ProfileObjects {
    ProfileObjects {
        rpdo: vec![cia408::mapping::CONTROL_WORD, cia408::mapping::SET_POINT],
        tpdo: vec![cia408::mapping::STATUS_WORD, cia408::mapping::ACTUAL_VALUE],
        writes: vec![
            (
                cia408::objects::DEVICE_MODE.0,
                0,
                Value::Int(i64::from(cia408::DEVICE_MODE_BUS_SET_POINT)),
            ),
            (
                cia408::objects::CONTROL_MODE.0,
                0,
                Value::Int(cia408::ControlMode::SpoolOpenLoop as i64),
            ),
            // INIT -> DISABLED before the start: the run begins from the safe state
            (
                cia408::objects::CONTROL_WORD.0,
                0,
                Value::Uint(u64::from(cw::D)),
            ),
        ],
        check: Some(cia408::objects::STATUS_WORD),
        safe_writes: vec![(
            cia408::objects::CONTROL_WORD.0,
            cia408::objects::CONTROL_WORD.1,
            cw::D.to_le_bytes().to_vec(),
        )],
    }
}

impl Cia408Profile {
    /// The profile `settings` (validated) describe for `axes` axes, one valve each (node
    /// `node_id + slot`), with the valves' `eds`: the PDO mapping and every object written are
    /// checked against it here, refused by index and name.
    pub fn new(
        settings: &DeviceSettings,
        eds: LoadedEds,
        axes: usize,
    ) -> Result<Self, DeviceSettingsError> {
        if !(1..=MAX_AXES).contains(&axes) {
            return Err(DeviceSettingsError {
                field: "axes",
                problem: format!("{axes} axes; the CiA 408 profile drives 1..={MAX_AXES} valves"),
            });
        }
        let master = NodeId::new(settings.master_node_id).map_err(|e| DeviceSettingsError {
            field: "device.master_node_id",
            problem: e.to_string(),
        })?;
        let valves = (0..axes)
            .map(|slot| {
                let wanted = usize::from(settings.node_id) + slot;
                let node = can_protocol::profile::axis_node_id(settings.node_id, slot)
                    .filter(|&n| n != settings.master_node_id)
                    .ok_or_else(|| DeviceSettingsError {
                        field: "device.node_id",
                        problem: format!(
                            "axis slot {slot}'s valve would be node {wanted} (node_id {} + the \
                             slot): {}",
                            settings.node_id,
                            if wanted > 127 {
                                "no CANopen node id (1..=127)"
                            } else {
                                "the master's own node id (master_node_id)"
                            }
                        ),
                    })?;
                let own = DeviceSettings {
                    node_id: node,
                    ..settings.clone()
                };
                Ok(Valve {
                    link: Cia301Link::new(&own, eds.clone(), objects())?.without_master_heartbeat(),
                    controller: ValveController::new(),
                    status_word: 0,
                    last_state: None,
                    ready: None,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            valves,
            scaling: settings.scaling(),
            master,
            master_heartbeat_ms: settings.master_heartbeat_ms,
            heartbeat: None,
            heartbeat_frame: None,
            got: 0,
            positions_m: [0.0; MAX_AXES],
            bring_up_reported: false,
        })
    }

    /// One axis: the set-point's range and step (100 % = `set_point_100pct_v`, INT16),
    /// the actual value's (100 % = `actual_value_100pct_m`), from can-protocol's profile.
    pub fn axis(scaling: &Scaling) -> AxisSpec {
        let pos = scaling.position();
        AxisSpec {
            name: "spool",
            actuator: Actuator {
                limit_v: scaling.pilot_limit_v(),
                resolution_v: scaling.pilot_step_v(),
            },
            sensor: SensorSpec {
                limit_m: pos.to_physical(pos.raw_max),
                resolution_m: scaling.position_step_m(),
            },
        }
    }

    /// The EDS file and its SHA-256 (hex), every valve's.
    pub fn eds(&self) -> (&str, &str) {
        self.valves[0].link.eds()
    }

    #[cfg(test)]
    fn plan(&self, period_us: u32) -> Result<Vec<canopen::ConfigStep>, canopen::config::PlanError> {
        self.valves[0].link.plan(period_us)
    }

    /// Every TPDO of this cycle in (bit i: axis i).
    fn all_in(&self) -> u8 {
        (1u8 << self.valves.len()) - 1
    }

    /// Valve `i`'s status word read before NMT start: DISABLED, or its bring-up fails.
    fn on_check(&mut self, i: usize, now_ns: u64) {
        let v = &mut self.valves[i];
        let Some(result) = v.link.take_check() else {
            return;
        };
        let node = v.link.node();
        let word = match result {
            Ok(b) if b.len() == 2 => u16::from_le_bytes([b[0], b[1]]),
            Ok(b) => {
                return v.link.fail(format!(
                    "node {node}: status word 0x6041 read back {} bytes, not 2",
                    b.len()
                ))
            }
            Err(e) => {
                return v
                    .link
                    .fail(format!("node {node}: reading the status word 0x6041: {e}"))
            }
        };
        let state = Cia408State::from_status_word(word);
        let name = state.map_or("no CiA 408 state", Cia408State::name);
        if state != Some(Cia408State::Disabled) {
            return v.link.fail(format!(
                "node {node}: status word 0x6041 = 0x{word:04X} ({name}) after control word \
                 DISABLED, expected DISABLED (is the valve in local mode, 0x604F, or faulted?)"
            ));
        }
        v.status_word = word;
        v.last_state = state;
        v.link.note(format!(
            "node {node}: status word 0x{word:04X} ({name}); NMT start"
        ));
        v.link.start(now_ns);
        if self.master_heartbeat_ms > 0 && self.valves.iter().all(|v| v.link.supervising()) {
            let mut p = HeartbeatProducer::new(self.master, self.master_heartbeat_ms);
            p.start(now_ns);
            self.heartbeat = Some(p);
        }
    }

    /// The master's heartbeat due at `now_ns`; stopped once no valve is closing any more.
    fn pump_heartbeat(&mut self, now_ns: u64) {
        let running = self
            .valves
            .iter()
            .any(|v| v.link.supervising() || v.link.is_closing());
        if !running {
            self.heartbeat = None;
        }
        if let Some(f) = self
            .heartbeat
            .as_mut()
            .and_then(|p| p.poll(now_ns, NmtState::Operational))
        {
            self.heartbeat_frame = to_can(&f).into();
        }
    }

    fn on_tpdo(&mut self, i: usize, t_rx_ns: u64, data: &[u8]) -> DeviceRx {
        let [s0, s1, a0, a1] = *data else {
            return DeviceRx::Rejected {
                stream: Some(feedback_stream(i)),
                counter_seen: false,
                why: Reject::Malformed("TPDO1 is not 4 bytes (status word, actual value)"),
            };
        };
        let v = &mut self.valves[i];
        let word = u16::from_le_bytes([s0, s1]);
        let raw = i16::from_le_bytes([a0, a1]);
        v.status_word = word;
        let state = Cia408State::from_status_word(word);
        if state != v.last_state {
            v.last_state = state;
            let name = state.map_or("no CiA 408 state", Cia408State::name);
            if v.link.supervising() && state.is_none_or(Cia408State::is_fault) {
                let node = v.link.node();
                v.link.event(DeviceEvent::Fault(format!(
                    "node {node}: status word 0x{word:04X} ({name})"
                )));
            }
        }
        let last_sync = v.link.last_sync();
        self.positions_m[i] = self.scaling.position().to_physical(i32::from(raw));
        self.got |= 1 << i;
        let complete = self.got == self.all_in();
        let n = self.valves.len();
        DeviceRx::Periodic {
            stream: feedback_stream(i),
            cycle: last_sync,
            alive_lost: None,
            feedback: last_sync.filter(|_| complete).map(|cycle| CycleFeedback {
                cycle,
                t_rx_ns,
                positions_m: Axes::from_slice(&self.positions_m[..n])
                    .unwrap_or_else(|| Axes::one(self.positions_m[0])),
                state: self.valve_state(),
                aux: ValveAux::UNKNOWN,
            }),
        }
    }

    /// The whole valve's state: its least ready spool's (a fault anywhere is the valve's).
    fn valve_state(&self) -> can_protocol::ValveState {
        use can_protocol::ValveState as B;
        let rank = |s: B| match s {
            B::Fault => 0,
            B::Init => 1,
            B::Disabled => 2,
            B::Hold => 3,
            B::Active => 4,
        };
        self.valves
            .iter()
            .map(|v| bench_state(v.last_state))
            .min_by_key(|&s| rank(s))
            .unwrap_or(B::Fault)
    }
}

/// RPDO1 of `valve`: control word and set-point.
fn rpdo(valve: &Valve, control_word: u16, set_point: i16) -> Frames {
    let mut data = [0u8; 4];
    data[..2].copy_from_slice(&control_word.to_le_bytes());
    data[2..].copy_from_slice(&set_point.to_le_bytes());
    valve.link.rpdo(&data)
}

/// Appends `more` to `frames` (a command's RPDOs: one per valve, within `MAX_FRAMES`).
fn append(frames: &mut Frames, more: Frames) {
    for f in more.as_slice() {
        frames.push(*f);
    }
}

/// A CiA 408 state in the bench's vocabulary.
fn bench_state(state: Option<Cia408State>) -> can_protocol::ValveState {
    use can_protocol::ValveState as B;
    match state {
        Some(Cia408State::Disabled) => B::Disabled,
        Some(Cia408State::Hold) => B::Hold,
        Some(Cia408State::Active) => B::Active,
        Some(Cia408State::NotReady | Cia408State::Init) => B::Init,
        Some(_) | None => B::Fault,
    }
}

impl DeviceProfile for Cia408Profile {
    fn name(&self) -> &'static str {
        "cia408"
    }

    fn axes(&self) -> Axes<AxisSpec> {
        Self::axis(&self.scaling).named(self.valves.len())
    }

    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        self.heartbeat = None;
        self.heartbeat_frame = None;
        self.got = 0;
        self.bring_up_reported = false;
        let many = self.valves.len() > 1;
        for (slot, v) in self.valves.iter_mut().enumerate() {
            v.controller = ValveController::new();
            v.status_word = 0;
            v.last_state = None;
            v.ready = None;
            if many {
                let node = v.link.node();
                v.link.note(format!(
                    "CiA 408 axis {} (slot {slot}): the valve at node {node}",
                    AXIS_NAMES[slot]
                ));
            }
            v.link.begin_bring_up(now_ns, timing);
        }
    }

    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        if self.bring_up_reported {
            return None;
        }
        for v in &mut self.valves {
            if v.ready.is_none() {
                v.ready = v.link.poll_bring_up();
            }
        }
        let failed = self
            .valves
            .iter()
            .find_map(|v| v.ready.as_ref().and_then(|r| r.as_ref().err()));
        let result = match failed {
            Some(e) => Err(e.clone()),
            None if self.valves.iter().all(|v| v.ready.is_some()) => Ok(()),
            None => return None,
        };
        self.bring_up_reported = true;
        Some(result)
    }

    fn end_run(&mut self, now_ns: u64) {
        for v in &mut self.valves {
            v.link.end_run(now_ns);
        }
        self.pump_heartbeat(now_ns);
    }

    fn is_closing(&self) -> bool {
        self.valves.iter().any(|v| v.link.is_closing())
    }

    fn trigger(&mut self, cycle: u64) -> Frames {
        self.got = 0;
        // one SYNC for the bus; every valve's TPDO answers it
        for v in &mut self.valves[1..] {
            let _ = v.link.trigger(cycle);
        }
        self.valves[0].link.trigger(cycle)
    }

    fn command(
        &mut self,
        _cycle: u64,
        enable: bool,
        pilot_v: &Axes<f64>,
    ) -> Result<Frames, Refusal> {
        let v = rpdo1_pilots_v(
            pilot_v,
            self.valves.len(),
            self.scaling.pilot_limit_v(),
            "set-point 0x6300:1 (beyond 100 %)",
        )?;
        let pilot = self.scaling.pilot();
        let want = if enable {
            Cia408State::Active
        } else {
            Cia408State::Disabled
        };
        let mut frames = Frames::none();
        for (valve, &v) in self.valves.iter_mut().zip(v.as_slice()) {
            // within 100 %, the INT16 holds it: no saturation
            let raw = pilot.to_raw(v) as i16;
            let word = valve.controller.next(valve.status_word, want);
            append(&mut frames, rpdo(valve, word, if enable { raw } else { 0 }));
        }
        Ok(frames)
    }

    fn safe_command(&mut self, _cycle: u64) -> Frames {
        if self.valves[0].link.last_sync().is_none() {
            // before the run's first SYNC the valves are DISABLED by the bring-up's SDO write,
            // and an RPDO now would start its event timer (the device's command watchdog)
            // long before the core's first command: it would fault
            return Frames::none();
        }
        let mut frames = Frames::none();
        for valve in &mut self.valves {
            let word = valve
                .controller
                .next(valve.status_word, Cia408State::Disabled);
            append(&mut frames, rpdo(valve, word, 0));
        }
        frames
    }

    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        let mut rx = DeviceRx::Foreign;
        for i in 0..self.valves.len() {
            rx = match self.valves[i].link.on_frame(t_rx_ns, frame) {
                Err(tpdo) => self.on_tpdo(i, t_rx_ns, tpdo.as_slice()),
                Ok(true) => DeviceRx::Consumed,
                Ok(false) => continue,
            };
            self.on_check(i, t_rx_ns);
            break;
        }
        self.pump_heartbeat(t_rx_ns);
        rx
    }

    fn on_timeout(&mut self, now_ns: u64) {
        for i in 0..self.valves.len() {
            self.valves[i].link.on_timeout(now_ns);
            self.on_check(i, now_ns);
        }
        self.pump_heartbeat(now_ns);
    }

    fn poll_timeout(&self) -> Option<u64> {
        self.valves
            .iter()
            .filter_map(|v| v.link.poll_timeout())
            .chain(self.heartbeat.as_ref().and_then(HeartbeatProducer::next_ns))
            .min()
    }

    fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.valves
            .iter_mut()
            .find_map(|v| v.link.poll_transmit())
            .or_else(|| self.heartbeat_frame.take())
    }

    fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.valves.iter_mut().find_map(|v| v.link.poll_event())
    }
}

#[cfg(test)]
#[path = "cia408_tests.rs"]
mod tests;

#[cfg(test)]
#[path = "cia408_axes_tests.rs"]
mod axes_tests;
