//! The CANopen master's async shell: drives the canopen crate's `SdoClient`s and `NmtMaster`
//! over a `CanTransport` with tokio timers (SDO reads and writes, NMT commands, boot-ups,
//! heartbeats, EMCY), for the bench engineer's tools and the daemon's CANopen profiles.
//!
//! The state machines take the time in ns since the link was opened (`Instant`, monotonic);
//! every frame received goes to all of them, whatever call is waiting, so heartbeats, boot-ups
//! and EMCYs that arrive during an SDO transfer are kept (`heard`, `take_emcys`,
//! `take_nmt_events`). One SDO transfer at a time per node, nodes in parallel
//! ([`CanopenLink::sdo_read_many`]).

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::Duration;

use can_protocol::{CanFrame, CanId, CanTransport, FrameKind, Received, TransportError};
use canopen::emcy::{self, Emcy, EmcyEvent};
use canopen::sdo::SdoRequestId;
use canopen::{
    AbortCode, Frame, NmtCommand, NmtEvent, NmtMaster, NmtState, NodeId, SdoClient,
    SdoClientConfig, SdoError,
};
use tokio::time::Instant;

/// The shell's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkConfig {
    /// How long an SDO client waits for each answer (default 1 s: devices emulated in the
    /// bench's VM answer in 7-45 ms, busy real devices later; python-canopen's 0.3 s is short).
    pub sdo_timeout: Duration,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            sdo_timeout: Duration::from_nanos(canopen::sdo::DEFAULT_TIMEOUT_NS),
        }
    }
}

/// A failure of the link, naming the node and the object.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The transport failed.
    #[error("transport: {0}")]
    Transport(#[from] TransportError),
    /// An SDO transfer failed (abort by the device, timeout, malformed answer).
    #[error("SDO {what} node {node} 0x{index:04X} sub {sub}: {error}")]
    Sdo {
        /// "read" or "write".
        what: &'static str,
        /// The node.
        node: NodeId,
        /// Index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Why.
        error: SdoError,
    },
}

impl LinkError {
    /// The SDO error, if it is one.
    pub fn sdo_error(&self) -> Option<&SdoError> {
        match self {
            LinkError::Sdo { error, .. } => Some(error),
            LinkError::Transport(_) => None,
        }
    }
}

/// What the link heard from one node's error-control id (0x700 + node).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Heard {
    /// The last state a heartbeat or boot-up reported.
    pub state: Option<NmtState>,
    /// Boot-up messages seen.
    pub boot_ups: u32,
    /// Heartbeats seen.
    pub heartbeats: u32,
}

/// Converts a bench frame to a CANopen frame: classic data frames with 11-bit ids only.
pub fn from_can(f: &CanFrame) -> Option<Frame> {
    match (f.kind(), f.id()) {
        (FrameKind::Data, CanId::Standard(id)) => Frame::new(id, f.data()).ok(),
        _ => None,
    }
}

/// Converts a CANopen frame to a bench frame.
pub fn to_can(f: &Frame) -> CanFrame {
    // a CANopen frame's id is 11 bits and its data at most 8 bytes by construction
    CanFrame::new_data(CanId::Standard(f.cob_id()), f.data())
        .unwrap_or_else(|_| unreachable!("an 11-bit id and <= 8 bytes always make a frame"))
}

/// The master's shell over one transport.
#[derive(Debug)]
pub struct CanopenLink<T> {
    transport: T,
    config: LinkConfig,
    start: Instant,
    nmt: NmtMaster,
    sdo: BTreeMap<NodeId, SdoClient>,
    done: HashMap<(NodeId, SdoRequestId), Result<Vec<u8>, SdoError>>,
    heard: BTreeMap<NodeId, Heard>,
    nmt_events: VecDeque<NmtEvent>,
    emcys: VecDeque<(NodeId, Emcy)>,
    other_frames: u64,
}

impl<T: CanTransport> CanopenLink<T> {
    /// A link on `transport` watching the boot-ups and heartbeats of every node.
    pub fn new(transport: T, config: LinkConfig) -> Self {
        let mut nmt = NmtMaster::new();
        for n in 1..=127 {
            if let Ok(node) = NodeId::new(n) {
                nmt.watch(node, 0);
            }
        }
        Self {
            transport,
            config,
            start: Instant::now(),
            nmt,
            sdo: BTreeMap::new(),
            done: HashMap::new(),
            heard: BTreeMap::new(),
            nmt_events: VecDeque::new(),
            emcys: VecDeque::new(),
            other_frames: 0,
        }
    }

    /// Time since the link was opened, ns (the state machines' clock).
    pub fn now_ns(&self) -> u64 {
        self.start.elapsed().as_nanos() as u64
    }

    /// The settings.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// The transport (e.g. its counters).
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// The NMT master (heartbeat consumers, the master's own heartbeat).
    pub fn nmt_master(&mut self) -> &mut NmtMaster {
        &mut self.nmt
    }

    /// What was heard from each node so far.
    pub fn heard(&self) -> &BTreeMap<NodeId, Heard> {
        &self.heard
    }

    /// The EMCYs received so far (taken).
    pub fn take_emcys(&mut self) -> Vec<(NodeId, Emcy)> {
        self.emcys.drain(..).collect()
    }

    /// The NMT events (boot-ups, state changes, heartbeat losses) so far (taken).
    pub fn take_nmt_events(&mut self) -> Vec<NmtEvent> {
        self.nmt_events.drain(..).collect()
    }

    /// Frames received that no state machine of the link takes (PDOs, SYNC, other traffic).
    pub fn other_frames(&self) -> u64 {
        self.other_frames
    }

    /// The transport back.
    pub fn into_transport(self) -> T {
        self.transport
    }

    fn client(&mut self, node: NodeId) -> &mut SdoClient {
        let timeout_ns = self.config.sdo_timeout.as_nanos() as u64;
        self.sdo
            .entry(node)
            .or_insert_with(|| SdoClient::new(node, SdoClientConfig { timeout_ns }))
    }

    /// Sends one frame now.
    pub async fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.transport.send(&to_can(frame)).await?;
        Ok(())
    }

    /// Sends an NMT command to `node` (`None`: all nodes).
    pub async fn nmt(&mut self, cmd: NmtCommand, node: Option<NodeId>) -> Result<(), LinkError> {
        self.nmt.command(cmd, node);
        self.flush().await
    }

    /// Reads `index`/`sub` of `node`.
    pub async fn sdo_read(
        &mut self,
        node: NodeId,
        index: u16,
        sub: u8,
    ) -> Result<Vec<u8>, LinkError> {
        let now = self.now_ns();
        let id = self.client(node).upload(now, index, sub);
        self.wait(&[(node, id)]).await?;
        self.done
            .remove(&(node, id))
            .unwrap_or(Err(SdoError::Cancelled {
                sent: AbortCode::GENERAL,
            }))
            .map_err(|error| LinkError::Sdo {
                what: "read",
                node,
                index,
                sub,
                error,
            })
    }

    /// Writes `data` to `index`/`sub` of `node`.
    pub async fn sdo_write(
        &mut self,
        node: NodeId,
        index: u16,
        sub: u8,
        data: &[u8],
    ) -> Result<(), LinkError> {
        let now = self.now_ns();
        let id = self.client(node).download(now, index, sub, data);
        self.wait(&[(node, id)]).await?;
        self.done
            .remove(&(node, id))
            .unwrap_or(Err(SdoError::Cancelled {
                sent: AbortCode::GENERAL,
            }))
            .map(|_| ())
            .map_err(|error| LinkError::Sdo {
                what: "write",
                node,
                index,
                sub,
                error,
            })
    }

    /// Reads many objects at once: one transfer at a time per node, the nodes in parallel
    /// (a scan of 127 nodes waits one timeout, not 127). Results in the order asked.
    pub async fn sdo_read_many(
        &mut self,
        reads: &[(NodeId, u16, u8)],
    ) -> Result<Vec<Result<Vec<u8>, SdoError>>, LinkError> {
        let now = self.now_ns();
        let ids: Vec<(NodeId, SdoRequestId)> = reads
            .iter()
            .map(|&(node, index, sub)| (node, self.client(node).upload(now, index, sub)))
            .collect();
        self.wait(&ids).await?;
        Ok(ids
            .iter()
            .map(|k| {
                self.done.remove(k).unwrap_or(Err(SdoError::Cancelled {
                    sent: AbortCode::GENERAL,
                }))
            })
            .collect())
    }

    /// Takes frames and timers for `d` (heartbeats, boot-ups, EMCYs).
    pub async fn listen(&mut self, d: Duration) -> Result<(), LinkError> {
        let until = Instant::now() + d;
        self.pump(Some(until), |_| false).await
    }

    /// Until every transfer of `ids` finished (each client times out by itself).
    async fn wait(&mut self, ids: &[(NodeId, SdoRequestId)]) -> Result<(), LinkError> {
        self.pump(None, |s| ids.iter().all(|k| s.done.contains_key(k)))
            .await
    }

    /// Sends what the state machines queued.
    async fn flush(&mut self) -> Result<(), LinkError> {
        loop {
            let mut out = Vec::new();
            while let Some(f) = self.nmt.poll_transmit() {
                out.push(f);
            }
            for c in self.sdo.values_mut() {
                while let Some(f) = c.poll_transmit() {
                    out.push(f);
                }
            }
            if out.is_empty() {
                break;
            }
            for f in &out {
                self.transport.send(&to_can(f)).await?;
            }
        }
        self.collect();
        Ok(())
    }

    fn collect(&mut self) {
        for (node, c) in &mut self.sdo {
            while let Some(d) = c.poll_event() {
                self.done.insert((*node, d.id), d.result);
            }
        }
        while let Some(e) = self.nmt.poll_event() {
            self.nmt_events.push_back(e);
        }
    }

    fn next_timeout_ns(&self) -> Option<u64> {
        self.sdo
            .values()
            .filter_map(SdoClient::poll_timeout)
            .chain(self.nmt.poll_timeout())
            .min()
    }

    fn on_frame(&mut self, now: u64, f: &Frame) {
        let id = f.cob_id();
        if (0x701..=0x77F).contains(&id) {
            if let Ok(node) = NodeId::new((id - 0x700) as u8) {
                let h = self.heard.entry(node).or_default();
                match f.data() {
                    [0] => {
                        h.boot_ups += 1;
                        h.state = Some(NmtState::PreOperational);
                    }
                    [b] => {
                        h.heartbeats += 1;
                        h.state = NmtState::from_code(*b).or(h.state);
                    }
                    _ => {}
                }
            }
            self.nmt.handle_frame(now, f);
        } else if (0x581..=0x5FF).contains(&id) {
            if let Some(c) = NodeId::new((id - 0x580) as u8)
                .ok()
                .and_then(|n| self.sdo.get_mut(&n))
            {
                c.handle_frame(now, f);
            }
        } else if let Some(e) = emcy::consume(f) {
            if let EmcyEvent::Emergency { node, emcy } = e {
                self.emcys.push_back((node, emcy));
            }
        } else {
            self.other_frames += 1;
        }
    }

    /// Runs the state machines until `done` says so or `until` passes.
    async fn pump(
        &mut self,
        until: Option<Instant>,
        done: impl Fn(&Self) -> bool,
    ) -> Result<(), LinkError> {
        loop {
            self.flush().await?;
            if done(self) {
                return Ok(());
            }
            let now = Instant::now();
            if until.is_some_and(|u| now >= u) {
                return Ok(());
            }
            let timer = self
                .next_timeout_ns()
                .map(|t| self.start + Duration::from_nanos(t));
            let wake = match (timer, until) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
            tokio::select! {
                r = self.transport.recv() => {
                    if let Received::Frame { frame, .. } = r? {
                        if let Some(f) = from_can(&frame) {
                            let now = self.now_ns();
                            self.on_frame(now, &f);
                        }
                    }
                }
                _ = async {
                    match wake {
                        Some(w) => tokio::time::sleep_until(w).await,
                        None => std::future::pending().await,
                    }
                } => {}
            }
            let now = self.now_ns();
            for c in self.sdo.values_mut() {
                c.handle_timeout(now);
            }
            self.nmt.handle_timeout(now);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::transport::MemoryTransport;

    /// A device on the other end of a memory bus: the shipped valve EDS behind an SdoServer.
    async fn serve(mut bus: MemoryTransport, node: NodeId, answer: bool) {
        let od = canopen::shipped::CIA408_VALVE.load().unwrap();
        let mut store = canopen::ObjectStore::new(od, node);
        let mut server = canopen::SdoServer::new(node, Default::default());
        while let Ok(r) = bus.recv().await {
            let Received::Frame { frame, .. } = r else {
                continue;
            };
            let Some(f) = from_can(&frame) else { continue };
            if !answer {
                continue;
            }
            server.handle_frame(0, &f, &mut store);
            while let Some(a) = server.poll_transmit() {
                if bus.send(&to_can(&a)).await.is_err() {
                    return;
                }
            }
        }
    }

    #[tokio::test]
    async fn reads_writes_aborts_and_timeouts_by_name() {
        let (a, b) = MemoryTransport::pair();
        let node = NodeId::new(32).unwrap();
        tokio::spawn(serve(b, node, true));
        let mut link = CanopenLink::new(
            a,
            LinkConfig {
                sdo_timeout: Duration::from_millis(100),
            },
        );
        assert_eq!(
            link.sdo_read(node, 0x1000, 0).await.unwrap(),
            0x198u32.to_le_bytes()
        );
        // segmented both ways
        link.sdo_write(node, 0x2002, 0, b"bench valve one")
            .await
            .unwrap();
        assert_eq!(
            link.sdo_read(node, 0x2002, 0).await.unwrap(),
            b"bench valve one"
        );
        let e = link.sdo_write(node, 0x1000, 0, &[0; 4]).await.unwrap_err();
        assert_eq!(
            e.sdo_error(),
            Some(&SdoError::ServerAbort(AbortCode::READ_ONLY))
        );
        let text = e.to_string();
        assert!(
            text.contains("0x1000") && text.contains("read only"),
            "{text}"
        );
        // a silent node times out, the others in the same batch answer
        let silent = NodeId::new(33).unwrap();
        let r = link
            .sdo_read_many(&[(silent, 0x1000, 0), (node, 0x1018, 1), (node, 0x1018, 2)])
            .await
            .unwrap();
        assert!(matches!(r[0], Err(SdoError::Timeout { .. })), "{r:?}");
        assert_eq!(r[1], Ok(0u32.to_le_bytes().to_vec()));
        assert_eq!(r[2], Ok(0x408u32.to_le_bytes().to_vec()));
    }
}
