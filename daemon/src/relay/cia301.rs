//! The CiA 301 part every CANopen run profile shares (CiA 408 valve, CiA 401 module): NMT reset
//! and boot-up, the SDO configuration read back (checked against the EDS), an optional profile
//! read before NMT start, SYNC, heartbeat / EMCY / boot-up supervision, and the end of a run
//! (outputs safe by SDO, the device's watch on our heartbeat off, NMT pre-operational).

use std::collections::VecDeque;

use can_protocol::CanFrame;
use canopen::config::{ConfigEvent, Configurator, DeviceConfig, PdoConfig, PlanError};
use canopen::{
    cob, emcy, MappingEntry, NmtCommand, NmtEvent, NmtMaster, NmtState, NodeId, ObjectDictionary,
    SdoClient, SdoClientConfig, SdoError, Value,
};
use timing::RunTiming;

pub use super::pdo_data::PdoData;
use super::profile::{DeviceError, DeviceEvent, Frames};
use crate::canopen_link::{from_can, to_can};
use crate::device_settings::{DeviceSettings, DeviceSettingsError, LoadedEds};

/// The SYNC COB-ID the master produces and writes to 0x1005.
pub const SYNC_COB_ID: u16 = cob::SYNC;
/// The period the EDS check at start plans with (the run's own is planned at bring-up), us.
const CHECK_PERIOD_US: u32 = 1000;
/// 0x1016 sub 1: the device's consumer of the master's heartbeat.
const CONSUMER_HEARTBEAT: (u16, u8) = (0x1016, 1);

/// What a profile maps and writes on top of CiA 301.
#[derive(Debug, Clone)]
pub struct ProfileObjects {
    /// RPDO1's mapping (master -> device), in frame order.
    pub rpdo: Vec<MappingEntry>,
    /// TPDO1's mapping (device -> master), in frame order.
    pub tpdo: Vec<MappingEntry>,
    /// Profile objects written (and read back) after the PDOs.
    pub writes: Vec<(u16, u8, Value)>,
    /// An object read after the configuration, before NMT start (CiA 408: the status word);
    /// its value goes to the profile ([`Cia301Link::take_check`]).
    pub check: Option<(u16, u8)>,
    /// The SDO writes that make the outputs safe at the end of a run (the last RPDO acts only
    /// at a SYNC, and none follows).
    pub safe_writes: Vec<(u16, u8, Vec<u8>)>,
}

/// Where the bring-up stands.
#[derive(Debug)]
enum BringUp {
    Idle,
    /// NMT reset node sent; the boot-up is awaited (NmtMaster's boot deadline).
    Booting,
    /// The SDO configuration, each write read back.
    Configuring(Box<Configurator>),
    /// Reading the profile's check object.
    Checking(Box<SdoClient>),
    /// The check object's value, until the profile takes it.
    Checked(Option<Result<Vec<u8>, SdoError>>),
    /// Finished; the result until polled.
    Done(Option<Result<(), DeviceError>>),
}

/// The end of a run: the SDO writes in turn, then NMT pre-operational.
#[derive(Debug)]
struct Closing {
    sdo: SdoClient,
    /// Writes not yet sent (one at a time: each is noted with its outcome).
    left: VecDeque<(u16, u8, Vec<u8>)>,
}

/// One CANopen node as the bench's master drives it (I/O-free).
#[derive(Debug)]
pub struct Cia301Link {
    settings: DeviceSettings,
    node: NodeId,
    master: NodeId,
    od: ObjectDictionary,
    eds: (String, String),
    objects: ProfileObjects,
    nmt: NmtMaster,
    bring_up: BringUp,
    /// Bring-up done, run in progress: the device's liveness is supervised.
    supervising: bool,
    period_us: u32,
    /// The last cycle triggered: TPDOs carry no cycle, a TPDO answers the last SYNC.
    last_sync: Option<u64>,
    /// The device's heartbeat is due by then (armed at NMT start: a device that never sends
    /// one is lost too, where CiA 301's consumer would start watching at its first).
    heartbeat_deadline_ns: Option<u64>,
    closing: Option<Closing>,
    /// This link produces the master's heartbeat (CiA 408 with a node per axis produces one
    /// for the whole bus instead: [`Self::without_master_heartbeat`]).
    master_heartbeat: bool,
    tx: VecDeque<CanFrame>,
    events: VecDeque<DeviceEvent>,
}

fn node_id(field: &'static str, id: u8) -> Result<NodeId, DeviceSettingsError> {
    NodeId::new(id).map_err(|e| DeviceSettingsError {
        field,
        problem: e.to_string(),
    })
}

impl Cia301Link {
    /// The link `settings` (validated) describe, with the device's `eds`: the PDO mapping and
    /// every object written are checked against it here, refused by index and name.
    pub fn new(
        settings: &DeviceSettings,
        eds: LoadedEds,
        objects: ProfileObjects,
    ) -> Result<Self, DeviceSettingsError> {
        settings.validate()?;
        let me = Self {
            settings: settings.clone(),
            node: node_id("device.node_id", settings.node_id)?,
            master: node_id("device.master_node_id", settings.master_node_id)?,
            od: eds.od,
            eds: (eds.file, eds.sha256_hex),
            objects,
            nmt: NmtMaster::new(),
            bring_up: BringUp::Idle,
            supervising: false,
            period_us: CHECK_PERIOD_US,
            last_sync: None,
            heartbeat_deadline_ns: None,
            closing: None,
            master_heartbeat: true,
            tx: VecDeque::with_capacity(16),
            events: VecDeque::with_capacity(16),
        };
        me.plan(CHECK_PERIOD_US).map_err(|e| DeviceSettingsError {
            field: "device.eds",
            problem: format!("{}: {e}", me.eds.0),
        })?;
        Ok(me)
    }

    /// The same link leaving the master's heartbeat to its owner: several nodes on one bus hear
    /// one heartbeat of the master, which must outlive every node's end of a run (each stops
    /// watching it, 0x1016, before it stops).
    pub fn without_master_heartbeat(mut self) -> Self {
        self.master_heartbeat = false;
        self
    }

    /// The node driven.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// The EDS file and its SHA-256 (hex).
    pub fn eds(&self) -> (&str, &str) {
        (&self.eds.0, &self.eds.1)
    }

    /// Bring-up done and the run not ended: device events count.
    pub fn supervising(&self) -> bool {
        self.supervising
    }

    /// The cycle of the last SYNC sent (a TPDO answers it).
    pub fn last_sync(&self) -> Option<u64> {
        self.last_sync
    }

    /// What the master writes before a run at `period_us`.
    fn device_config(&self, period_us: u32) -> DeviceConfig {
        let s = &self.settings;
        let n = u16::from(self.node.get());
        let pdo = |can_id, event_timer_ms, mapping: &[MappingEntry]| PdoConfig {
            number: 0,
            can_id,
            transmission_type: 1,
            event_timer_ms: Some(event_timer_ms),
            inhibit_time_100us: None,
            mapping: mapping.to_vec(),
        };
        DeviceConfig {
            sync_cob_id: u32::from(SYNC_COB_ID),
            cycle_period_us: period_us,
            producer_heartbeat_ms: s.heartbeat_ms,
            consumer_heartbeats: if s.master_heartbeat_ms > 0 {
                vec![(self.master, s.master_heartbeat_timeout_ms)]
            } else {
                vec![]
            },
            rpdos: vec![pdo(cob::RPDO[0] + n, s.rpdo_timeout_ms, &self.objects.rpdo)],
            tpdos: vec![pdo(cob::TPDO[0] + n, 0, &self.objects.tpdo)],
            profile_writes: self.objects.writes.clone(),
        }
    }

    /// The configuration's SDO writes at `period_us`, checked against the EDS.
    pub fn plan(&self, period_us: u32) -> Result<Vec<canopen::ConfigStep>, PlanError> {
        canopen::plan(&self.od, &self.device_config(period_us))
    }

    /// A note for the run log.
    pub fn note(&mut self, text: String) {
        self.events.push_back(DeviceEvent::Note(text));
    }

    /// A device event (lost, fault) for the relay.
    pub fn event(&mut self, e: DeviceEvent) {
        self.events.push_back(e);
    }

    fn finish(&mut self, result: Result<(), String>) {
        self.bring_up = BringUp::Done(Some(result.map_err(DeviceError)));
    }

    /// The bring-up fails with `why` (the profile refused its check object).
    pub fn fail(&mut self, why: String) {
        self.finish(Err(why));
    }

    /// The check object's value once read (then the profile calls [`Self::start`] or
    /// [`Self::fail`]).
    pub fn take_check(&mut self) -> Option<Result<Vec<u8>, SdoError>> {
        match &mut self.bring_up {
            BringUp::Checked(r) => r.take(),
            _ => None,
        }
    }

    /// NMT start: the run's supervision is armed, the master's heartbeat produced.
    pub fn start(&mut self, now_ns: u64) {
        self.nmt.command(NmtCommand::Start, Some(self.node));
        self.heartbeat_deadline_ns = Some(now_ns + self.heartbeat_timeout_ns());
        if self.master_heartbeat && self.settings.master_heartbeat_ms > 0 {
            self.nmt
                .produce_heartbeat(now_ns, self.master, self.settings.master_heartbeat_ms);
        }
        self.supervising = true;
        self.finish(Ok(()));
        self.pump(now_ns);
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
                // named by node: two valves' transcripts interleave in one log
                let node = self.node;
                let transcript: Vec<String> = c
                    .transcript()
                    .iter()
                    .map(|t| format!("node {node}: SDO {t}"))
                    .collect();
                for line in transcript {
                    self.note(line);
                }
                match ev {
                    ConfigEvent::Done => self.configured(now_ns),
                    ConfigEvent::Failed(e) => self.finish(Err(format!("node {}: {e}", self.node))),
                }
            }
        }
        if let BringUp::Checking(c) = &mut self.bring_up {
            while let Some(f) = c.poll_transmit() {
                self.tx.push_back(to_can(&f));
            }
            if let Some(done) = c.poll_event() {
                self.bring_up = BringUp::Checked(Some(done.result));
            }
        }
        self.pump_closing(now_ns);
    }

    fn configured(&mut self, now_ns: u64) {
        let Some((index, sub)) = self.objects.check else {
            self.note(format!("node {}: configured; NMT start", self.node));
            return self.start(now_ns);
        };
        let mut c = self.sdo_client();
        c.upload(now_ns, index, sub);
        self.bring_up = BringUp::Checking(Box::new(c));
        self.pump(now_ns);
    }

    fn pump_closing(&mut self, now_ns: u64) {
        let Some(c) = &mut self.closing else {
            return;
        };
        while let Some(f) = c.sdo.poll_transmit() {
            self.tx.push_back(to_can(&f));
        }
        let mut notes = vec![];
        while let Some(done) = c.sdo.poll_event() {
            notes.push(format!("end of run: {done}"));
        }
        let next = c.sdo.is_idle().then(|| c.left.pop_front());
        for n in notes {
            self.note(n);
        }
        match next {
            Some(Some((index, sub, data))) => {
                let c = self.closing.as_mut().expect("closing");
                c.sdo.download(now_ns, index, sub, &data);
                while let Some(f) = c.sdo.poll_transmit() {
                    self.tx.push_back(to_can(&f));
                }
            }
            Some(None) => {
                // outputs safe and the device no longer watching our heartbeat: PDOs and the
                // RPDO event timer stop, SDO stays (CiA 301 pre-operational) for the next
                // bring-up or an engineer's `can sdo`; Stopped would cut SDO off too
                self.closing = None;
                self.note(format!(
                    "end of run: node {}: NMT enter pre-operational",
                    self.node
                ));
                self.nmt
                    .command(NmtCommand::EnterPreOperational, Some(self.node));
                self.stop_master_heartbeat(now_ns);
                while let Some(f) = self.nmt.poll_transmit() {
                    self.tx.push_back(to_can(&f));
                }
            }
            None => {}
        }
    }

    fn stop_master_heartbeat(&mut self, now_ns: u64) {
        if self.master_heartbeat {
            self.nmt.produce_heartbeat(now_ns, self.master, 0);
        }
    }

    fn sdo_client(&self) -> SdoClient {
        let timeout_ns = u64::from(self.settings.sdo_timeout_ms) * 1_000_000;
        SdoClient::new(self.node, SdoClientConfig { timeout_ns })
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
                    BringUp::Configuring(_) | BringUp::Checking(_) | BringUp::Checked(_)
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

    /// Starts the bring-up at the run's `timing`: NMT reset node, the boot-up awaited.
    pub fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        self.supervising = false;
        self.closing = None;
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

    /// The bring-up's result, once.
    pub fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        match &mut self.bring_up {
            BringUp::Done(r) => r.take(),
            _ => None,
        }
    }

    /// The run ended: supervision off; the profile's safe writes by SDO, the device's consumer
    /// of our heartbeat off (so our heartbeat may stop without an EMCY), NMT pre-operational.
    pub fn end_run(&mut self, now_ns: u64) {
        let was_started = self.supervising;
        self.supervising = false;
        self.bring_up = BringUp::Idle;
        self.heartbeat_deadline_ns = None;
        if !was_started {
            // never started (a failed bring-up, a stop during it): nothing runs on the device
            self.stop_master_heartbeat(now_ns);
            self.closing = None;
            self.pump(now_ns);
            return;
        }
        let mut left: VecDeque<_> = self.objects.safe_writes.iter().cloned().collect();
        if self.settings.master_heartbeat_ms > 0 {
            let (index, sub) = CONSUMER_HEARTBEAT;
            left.push_back((index, sub, 0u32.to_le_bytes().to_vec()));
        }
        self.closing = Some(Closing {
            sdo: self.sdo_client(),
            left,
        });
        self.pump(now_ns);
    }

    /// Whether the end-of-run steps (safe writes, 0x1016, NMT) are still under way.
    pub fn is_closing(&self) -> bool {
        self.closing.is_some()
    }

    /// The SYNC of cycle `cycle`.
    pub fn trigger(&mut self, cycle: u64) -> Frames {
        self.last_sync = Some(cycle);
        canopen::Frame::new(SYNC_COB_ID, &[]).map_or(Frames::none(), |f| Frames::one(to_can(&f)))
    }

    /// RPDO1 with `data`.
    pub fn rpdo(&self, data: &[u8]) -> Frames {
        let n = u16::from(self.node.get());
        canopen::Frame::new(cob::RPDO[0] + n, data)
            .map_or(Frames::none(), |f| Frames::one(to_can(&f)))
    }

    /// A frame of the node's CiA 301 services (heartbeat, SDO, EMCY) taken in: true if it was
    /// one; TPDO1's data is returned for the profile as `Err(data)`.
    pub fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> Result<bool, PdoData> {
        let Some(f) = from_can(frame) else {
            return Ok(false);
        };
        let id = f.cob_id();
        let n = self.node;
        if id == n.cob(cob::TPDO[0]) {
            return Err(PdoData::of(f.data()));
        }
        let ours = if id == n.cob(cob::HEARTBEAT) {
            self.on_heartbeat(t_rx_ns, &f);
            true
        } else if id == n.cob(cob::SDO_TX) {
            match &mut self.bring_up {
                BringUp::Configuring(c) => c.handle_frame(t_rx_ns, &f),
                BringUp::Checking(c) => c.handle_frame(t_rx_ns, &f),
                _ => {}
            }
            if let Some(c) = &mut self.closing {
                c.sdo.handle_frame(t_rx_ns, &f);
            }
            true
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
            true
        } else {
            false
        };
        self.pump(t_rx_ns);
        Ok(ours)
    }

    /// Its deadline passed.
    pub fn on_timeout(&mut self, now_ns: u64) {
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
            c.sdo.handle_timeout(now_ns);
        }
        self.pump(now_ns);
    }

    /// When [`Self::on_timeout`] is due.
    pub fn poll_timeout(&self) -> Option<u64> {
        let bring_up = match &self.bring_up {
            BringUp::Configuring(c) => c.poll_timeout(),
            BringUp::Checking(c) => c.poll_timeout(),
            _ => None,
        };
        [
            self.nmt.poll_timeout(),
            self.heartbeat_deadline_ns.filter(|_| self.supervising),
            bring_up,
            self.closing.as_ref().and_then(|c| c.sdo.poll_timeout()),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    /// The next frame to send.
    pub fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.tx.pop_front()
    }

    /// The next event.
    pub fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.events.pop_front()
    }
}
