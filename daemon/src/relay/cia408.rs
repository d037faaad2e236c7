//! A CiA 408 proportional valve (CANopen) as a device profile: bring-up = NMT reset node, the
//! boot-up, the SDO configuration read back (`canopen::Configurator`, checked against the EDS),
//! the status word read as DISABLED, NMT start; the trigger is SYNC, the feedback TPDO1 (status
//! word, actual value), the command RPDO1 (control word, set-point); heartbeat loss, an EMCY,
//! an unexpected boot-up, leaving Operational or a FAULT status word are device events.

use std::collections::VecDeque;

use can_protocol::profile::DeviceProfile as Scaling;
use can_protocol::{CanFrame, EncodeError};
use canopen::cia408::{self, cw, ValveController, ValveState as Cia408State};
use canopen::config::{ConfigEvent, Configurator, DeviceConfig, PdoConfig, PlanError};
use canopen::{
    cob, emcy, NmtCommand, NmtEvent, NmtMaster, NmtState, NodeId, ObjectDictionary, SdoClient,
    SdoClientConfig, Value,
};
use controllers::Actuator;
use timing::RunTiming;

use super::profile::{
    Axes, AxisSpec, CycleFeedback, DeviceError, DeviceEvent, DeviceProfile, DeviceRx, Frames,
    Refusal, Reject, SensorSpec, Stream, ValveAux,
};
use crate::canopen_link::{from_can, to_can};
use crate::device_settings::{DeviceSettings, DeviceSettingsError, LoadedEds};

/// TPDO1's frames (status word + actual value), one per SYNC.
pub const FEEDBACK: Stream = Stream(0);
/// The SYNC COB-ID the master produces and writes to 0x1005.
pub const SYNC_COB_ID: u16 = cob::SYNC;
/// The period the EDS check at start plans with (the run's own is planned at bring-up), us.
const CHECK_PERIOD_US: u32 = 1000;

/// Where the bring-up stands.
#[derive(Debug)]
enum BringUp {
    Idle,
    /// NMT reset node sent; the boot-up is awaited (NmtMaster's boot deadline).
    Booting,
    /// The SDO configuration, each write read back.
    Configuring(Box<Configurator>),
    /// Reading the status word 0x6041 (DISABLED expected).
    Checking(Box<SdoClient>),
    /// Finished; the result until polled.
    Done(Option<Result<(), DeviceError>>),
}

/// The CiA 408 valve as the bench drives it (master side, I/O-free).
#[derive(Debug)]
pub struct Cia408Profile {
    settings: DeviceSettings,
    node: NodeId,
    master: NodeId,
    od: ObjectDictionary,
    eds: (String, String),
    scaling: Scaling,
    nmt: NmtMaster,
    bring_up: BringUp,
    /// Bring-up done, run in progress: the device's liveness is supervised.
    supervising: bool,
    period_us: u32,
    controller: ValveController,
    /// The last status word received (0: none yet).
    status_word: u16,
    last_state: Option<Cia408State>,
    /// The last cycle triggered: TPDOs carry no cycle, a TPDO answers the last SYNC.
    last_sync: Option<u64>,
    /// The device's heartbeat is due by then (armed at NMT start: a device that never sends
    /// one is lost too, where CiA 301's consumer would start watching at its first).
    heartbeat_deadline_ns: Option<u64>,
    /// After a run: the SDO write of 0x6040 = DISABLED (the last RPDO needs a SYNC to act).
    closing: Option<SdoClient>,
    tx: VecDeque<CanFrame>,
    events: VecDeque<DeviceEvent>,
}

fn node_id(field: &'static str, id: u8) -> Result<NodeId, DeviceSettingsError> {
    NodeId::new(id).map_err(|e| DeviceSettingsError {
        field,
        problem: e.to_string(),
    })
}

impl Cia408Profile {
    /// The profile `settings` (validated) describe, with the device's `eds`: the PDO mapping
    /// and every object written are checked against it here, refused by index and name.
    pub fn new(settings: &DeviceSettings, eds: LoadedEds) -> Result<Self, DeviceSettingsError> {
        settings.validate()?;
        let node = node_id("device.node_id", settings.node_id)?;
        let master = node_id("device.master_node_id", settings.master_node_id)?;
        let me = Self {
            settings: settings.clone(),
            node,
            master,
            od: eds.od,
            eds: (eds.file, eds.sha256_hex),
            scaling: settings.scaling(),
            nmt: NmtMaster::new(),
            bring_up: BringUp::Idle,
            supervising: false,
            period_us: CHECK_PERIOD_US,
            controller: ValveController::new(),
            status_word: 0,
            last_state: None,
            last_sync: None,
            heartbeat_deadline_ns: None,
            closing: None,
            tx: VecDeque::with_capacity(16),
            events: VecDeque::with_capacity(16),
        };
        me.plan(CHECK_PERIOD_US).map_err(|e| DeviceSettingsError {
            field: "device.eds",
            problem: format!("{}: {e}", me.eds.0),
        })?;
        Ok(me)
    }

    /// The one axis: the set-point's range and step (100 % = `set_point_100pct_v`, INT16),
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

    /// The EDS file and its SHA-256 (hex).
    pub fn eds(&self) -> (&str, &str) {
        (&self.eds.0, &self.eds.1)
    }

    /// What the master writes before a run at `period_us`.
    fn device_config(&self, period_us: u32) -> DeviceConfig {
        let s = &self.settings;
        let n = u16::from(self.node.get());
        DeviceConfig {
            sync_cob_id: u32::from(SYNC_COB_ID),
            cycle_period_us: period_us,
            producer_heartbeat_ms: s.heartbeat_ms,
            consumer_heartbeats: if s.master_heartbeat_ms > 0 {
                vec![(self.master, s.master_heartbeat_timeout_ms)]
            } else {
                vec![]
            },
            rpdos: vec![PdoConfig {
                number: 0,
                can_id: cob::RPDO[0] + n,
                transmission_type: 1,
                event_timer_ms: Some(s.rpdo_timeout_ms),
                inhibit_time_100us: None,
                mapping: vec![cia408::mapping::CONTROL_WORD, cia408::mapping::SET_POINT],
            }],
            tpdos: vec![PdoConfig {
                number: 0,
                can_id: cob::TPDO[0] + n,
                transmission_type: 1,
                event_timer_ms: Some(0),
                inhibit_time_100us: None,
                mapping: vec![cia408::mapping::STATUS_WORD, cia408::mapping::ACTUAL_VALUE],
            }],
            profile_writes: vec![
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
        }
    }

    fn plan(&self, period_us: u32) -> Result<Vec<canopen::ConfigStep>, PlanError> {
        canopen::plan(&self.od, &self.device_config(period_us))
    }

    fn note(&mut self, text: String) {
        self.events.push_back(DeviceEvent::Note(text));
    }

    fn finish(&mut self, result: Result<(), String>) {
        self.bring_up = BringUp::Done(Some(result.map_err(DeviceError)));
    }

    /// Takes in what the CANopen machines produced, until they are quiet.
    fn pump(&mut self, now_ns: u64) {
        while let Some(f) = self.nmt.poll_transmit() {
            self.tx.push_back(to_can(&f));
        }
        while let Some(ev) = self.nmt.poll_event() {
            self.on_nmt(now_ns, ev);
            while let Some(f) = self.nmt.poll_transmit() {
                self.tx.push_back(to_can(&f));
            }
        }
        if let BringUp::Configuring(c) = &mut self.bring_up {
            while let Some(f) = c.poll_transmit() {
                self.tx.push_back(to_can(&f));
            }
            if let Some(ev) = c.poll_event() {
                let transcript: Vec<String> =
                    c.transcript().iter().map(|t| format!("SDO {t}")).collect();
                for line in transcript {
                    self.note(line);
                }
                match ev {
                    ConfigEvent::Done => self.check_status(now_ns),
                    ConfigEvent::Failed(e) => self.finish(Err(format!("node {}: {e}", self.node))),
                }
            }
        }
        if let BringUp::Checking(c) = &mut self.bring_up {
            while let Some(f) = c.poll_transmit() {
                self.tx.push_back(to_can(&f));
            }
            if let Some(done) = c.poll_event() {
                self.on_status_read(now_ns, done.result);
            }
        }
        if let Some(c) = &mut self.closing {
            while let Some(f) = c.poll_transmit() {
                self.tx.push_back(to_can(&f));
            }
            while c.poll_event().is_some() {}
            if c.is_idle() {
                self.closing = None;
            }
        }
    }

    fn sdo_client(&self) -> SdoClient {
        let timeout_ns = u64::from(self.settings.sdo_timeout_ms) * 1_000_000;
        SdoClient::new(self.node, SdoClientConfig { timeout_ns })
    }

    fn check_status(&mut self, now_ns: u64) {
        let mut c = self.sdo_client();
        let (index, sub) = cia408::objects::STATUS_WORD;
        c.upload(now_ns, index, sub);
        self.bring_up = BringUp::Checking(Box::new(c));
        self.pump(now_ns);
    }

    fn on_status_read(&mut self, now_ns: u64, result: Result<Vec<u8>, canopen::SdoError>) {
        let word = match result {
            Ok(b) if b.len() == 2 => u16::from_le_bytes([b[0], b[1]]),
            Ok(b) => {
                return self.finish(Err(format!(
                    "node {}: status word 0x6041 read back {} bytes, not 2",
                    self.node,
                    b.len()
                )))
            }
            Err(e) => {
                return self.finish(Err(format!(
                    "node {}: reading the status word 0x6041: {e}",
                    self.node
                )))
            }
        };
        let state = Cia408State::from_status_word(word);
        let name = state.map_or("no CiA 408 state", Cia408State::name);
        if state != Some(Cia408State::Disabled) {
            return self.finish(Err(format!(
                "node {}: status word 0x6041 = 0x{word:04X} ({name}) after control word \
                 DISABLED, expected DISABLED (is the valve in local mode, 0x604F, or faulted?)",
                self.node
            )));
        }
        self.status_word = word;
        self.last_state = state;
        self.note(format!(
            "node {}: status word 0x{word:04X} ({name}); NMT start",
            self.node
        ));
        self.nmt.command(NmtCommand::Start, Some(self.node));
        self.heartbeat_deadline_ns = Some(now_ns + self.heartbeat_timeout_ns());
        if self.settings.master_heartbeat_ms > 0 {
            self.nmt
                .produce_heartbeat(now_ns, self.master, self.settings.master_heartbeat_ms);
        }
        self.supervising = true;
        self.finish(Ok(()));
        self.pump(now_ns);
    }

    fn heartbeat_timeout_ns(&self) -> u64 {
        u64::from(self.settings.heartbeat_timeout_ms) * 1_000_000
    }

    fn on_heartbeat(&mut self, now_ns: u64, f: &canopen::Frame) {
        self.nmt.handle_frame(now_ns, f);
        if self.supervising {
            if self.heartbeat_deadline_ns.is_none() {
                self.note(format!("node {}: heartbeat back", self.node));
            }
            self.heartbeat_deadline_ns = Some(now_ns + self.heartbeat_timeout_ns());
        }
    }

    fn on_nmt(&mut self, now_ns: u64, ev: NmtEvent) {
        let node = self.node;
        match ev {
            NmtEvent::BootUp { .. } if matches!(self.bring_up, BringUp::Booting) => {
                self.note(format!("node {node}: boot-up, pre-operational"));
                match self.plan(self.period_us) {
                    Ok(steps) => {
                        let timeout_ns = u64::from(self.settings.sdo_timeout_ms) * 1_000_000;
                        let mut c = Configurator::new(node, SdoClientConfig { timeout_ns }, steps);
                        c.start(now_ns);
                        self.bring_up = BringUp::Configuring(Box::new(c));
                    }
                    Err(e) => self.finish(Err(format!("{}: {e}", self.eds.0))),
                }
            }
            NmtEvent::BootUp { .. } if self.supervising => {
                self.events.push_back(DeviceEvent::Lost(format!(
                    "unexpected boot-up of node {node} mid-run: the device reset itself"
                )));
            }
            NmtEvent::BootUp { .. } => {
                if matches!(
                    self.bring_up,
                    BringUp::Configuring(_) | BringUp::Checking(_)
                ) {
                    self.finish(Err(format!(
                        "node {node} booted again during its configuration (it reset itself)"
                    )));
                }
            }
            NmtEvent::BootTimeout { .. } => {
                if matches!(self.bring_up, BringUp::Booting) {
                    self.finish(Err(format!(
                        "node {node} sent no boot-up within {} ms of the NMT reset: is the \
                         device on the bus with node id {node}?",
                        self.settings.boot_timeout_ms
                    )));
                }
            }
            NmtEvent::StateChanged { state, .. } => {
                self.note(format!("node {node}: NMT state {state:?}"));
                if self.supervising && state != NmtState::Operational {
                    self.events.push_back(DeviceEvent::Lost(format!(
                        "node {node} left Operational (now {state:?})"
                    )));
                }
            }
            other => self.note(format!("node {node}: {other:?}")),
        }
    }

    fn on_tpdo(&mut self, t_rx_ns: u64, data: &[u8]) -> DeviceRx {
        let [s0, s1, a0, a1] = *data else {
            return DeviceRx::Rejected {
                stream: Some(FEEDBACK),
                counter_seen: false,
                why: Reject::Malformed("TPDO1 is not 4 bytes (status word, actual value)"),
            };
        };
        let word = u16::from_le_bytes([s0, s1]);
        let raw = i16::from_le_bytes([a0, a1]);
        self.status_word = word;
        let state = Cia408State::from_status_word(word);
        if state != self.last_state {
            self.last_state = state;
            let name = state.map_or("no CiA 408 state", Cia408State::name);
            if self.supervising && state.is_none_or(Cia408State::is_fault) {
                self.events.push_back(DeviceEvent::Fault(format!(
                    "node {}: status word 0x{word:04X} ({name})",
                    self.node
                )));
            }
        }
        let bench_state = bench_state(state);
        DeviceRx::Periodic {
            stream: FEEDBACK,
            cycle: self.last_sync,
            alive_lost: None,
            feedback: self.last_sync.map(|cycle| CycleFeedback {
                cycle,
                t_rx_ns,
                positions_m: Axes::one(self.scaling.position().to_physical(i32::from(raw))),
                state: bench_state,
                aux: ValveAux::UNKNOWN,
            }),
        }
    }

    fn rpdo(&self, control_word: u16, set_point: i16) -> Frames {
        let n = u16::from(self.node.get());
        let mut data = [0u8; 4];
        data[..2].copy_from_slice(&control_word.to_le_bytes());
        data[2..].copy_from_slice(&set_point.to_le_bytes());
        canopen::Frame::new(cob::RPDO[0] + n, &data)
            .map_or(Frames::none(), |f| Frames::one(to_can(&f)))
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
        Axes::one(Self::axis(&self.scaling))
    }

    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        self.supervising = false;
        self.closing = None;
        self.controller = ValveController::new();
        self.status_word = 0;
        self.last_state = None;
        self.last_sync = None;
        self.nmt = NmtMaster::new();
        let period_ns = timing.period_ns();
        let (file, sha) = self.eds.clone();
        self.note(format!("EDS {file} sha256 {sha}"));
        if !period_ns.is_multiple_of(1000) || period_ns / 1000 > u64::from(u32::MAX) {
            return self.finish(Err(format!(
                "the run's period {period_ns} ns is no whole number of microseconds: 0x1006 \
                 (communication cycle period, us) cannot carry it; pick another rate"
            )));
        }
        self.period_us = (period_ns / 1000) as u32;
        self.note(format!(
            "node {}: NMT reset node, boot-up awaited within {} ms",
            self.node, self.settings.boot_timeout_ms
        ));
        self.nmt.command(NmtCommand::ResetNode, Some(self.node));
        self.nmt
            .expect_boot(now_ns, self.node, self.settings.boot_timeout_ms);
        self.bring_up = BringUp::Booting;
        self.pump(now_ns);
    }

    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        match &mut self.bring_up {
            BringUp::Done(r) => r.take(),
            _ => None,
        }
    }

    fn end_run(&mut self, now_ns: u64) {
        self.supervising = false;
        self.bring_up = BringUp::Idle;
        self.heartbeat_deadline_ns = None;
        self.nmt.produce_heartbeat(now_ns, self.master, 0);
        // the last (safe) RPDO acts only at a SYNC, and none follows: disable by SDO now (the
        // RPDO event timer, the device's own watchdog, would otherwise fault it)
        let mut c = self.sdo_client();
        let (index, sub) = cia408::objects::CONTROL_WORD;
        c.download(now_ns, index, sub, &cw::D.to_le_bytes());
        self.closing = Some(c);
        self.pump(now_ns);
    }

    fn trigger(&mut self, cycle: u64) -> Frames {
        self.last_sync = Some(cycle);
        canopen::Frame::new(SYNC_COB_ID, &[]).map_or(Frames::none(), |f| Frames::one(to_can(&f)))
    }

    fn command(
        &mut self,
        _cycle: u64,
        enable: bool,
        pilot_v: &Axes<f64>,
    ) -> Result<Frames, Refusal> {
        Refusal::unless_axes(pilot_v, 1)?;
        let v = *pilot_v.first();
        // NaN fails the comparison too
        if v.is_nan() || v.abs() > self.scaling.pilot_limit_v() {
            return Err(Refusal::Encode(EncodeError::NotRepresentable {
                message: "RPDO1",
                signal: "set-point 0x6300:1 (beyond 100 %)",
                value: v,
            }));
        }
        // within 100 %, the INT16 holds it: no saturation
        let raw = self.scaling.pilot().to_raw(v) as i16;
        let want = if enable {
            Cia408State::Active
        } else {
            Cia408State::Disabled
        };
        let word = self.controller.next(self.status_word, want);
        Ok(self.rpdo(word, if enable { raw } else { 0 }))
    }

    fn safe_command(&mut self, _cycle: u64) -> Frames {
        if self.last_sync.is_none() {
            // before the run's first SYNC the valve is DISABLED by the bring-up's SDO write,
            // and an RPDO now would start its event timer (the device's command watchdog)
            // long before the core's first command: it would fault
            return Frames::none();
        }
        let word = self
            .controller
            .next(self.status_word, Cia408State::Disabled);
        self.rpdo(word, 0)
    }

    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        let Some(f) = from_can(frame) else {
            return DeviceRx::Foreign;
        };
        let id = f.cob_id();
        let n = self.node;
        let rx = if id == n.cob(cob::TPDO[0]) {
            self.on_tpdo(t_rx_ns, f.data())
        } else if id == n.cob(cob::HEARTBEAT) {
            self.on_heartbeat(t_rx_ns, &f);
            DeviceRx::Consumed
        } else if id == n.cob(cob::SDO_TX) {
            match &mut self.bring_up {
                BringUp::Configuring(c) => c.handle_frame(t_rx_ns, &f),
                BringUp::Checking(c) => c.handle_frame(t_rx_ns, &f),
                _ => {}
            }
            if let Some(c) = &mut self.closing {
                c.handle_frame(t_rx_ns, &f);
            }
            DeviceRx::Consumed
        } else if id == n.cob(cob::EMCY) {
            match emcy::consume(&f) {
                Some(emcy::EmcyEvent::Emergency { emcy, .. }) if emcy.code == 0 => {
                    self.note(format!("node {n}: {emcy}"));
                }
                Some(emcy::EmcyEvent::Emergency { emcy, .. }) if self.supervising => {
                    self.events
                        .push_back(DeviceEvent::Fault(format!("node {n}: {emcy}")));
                }
                Some(emcy::EmcyEvent::Emergency { emcy, .. }) => {
                    self.note(format!("node {n} outside a run: {emcy}"));
                }
                Some(emcy::EmcyEvent::Malformed(e)) => self.note(format!("node {n}: {e}")),
                None => {}
            }
            DeviceRx::Consumed
        } else {
            DeviceRx::Foreign
        };
        self.pump(t_rx_ns);
        rx
    }

    fn on_timeout(&mut self, now_ns: u64) {
        self.nmt.handle_timeout(now_ns);
        if self.supervising && self.heartbeat_deadline_ns.is_some_and(|d| now_ns >= d) {
            self.heartbeat_deadline_ns = None;
            self.events.push_back(DeviceEvent::Lost(format!(
                "heartbeat of node {} lost: none for {} ms",
                self.node, self.settings.heartbeat_timeout_ms
            )));
        }
        match &mut self.bring_up {
            BringUp::Configuring(c) => c.handle_timeout(now_ns),
            BringUp::Checking(c) => c.handle_timeout(now_ns),
            _ => {}
        }
        if let Some(c) = &mut self.closing {
            c.handle_timeout(now_ns);
        }
        self.pump(now_ns);
    }

    fn poll_timeout(&self) -> Option<u64> {
        let bring_up = match &self.bring_up {
            BringUp::Configuring(c) => c.poll_timeout(),
            BringUp::Checking(c) => c.poll_timeout(),
            _ => None,
        };
        [
            self.nmt.poll_timeout(),
            self.heartbeat_deadline_ns.filter(|_| self.supervising),
            bring_up,
            self.closing.as_ref().and_then(SdoClient::poll_timeout),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.tx.pop_front()
    }

    fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.events.pop_front()
    }
}

#[cfg(test)]
#[path = "cia408_tests.rs"]
mod tests;
