//! SocketCAN through socketcan 4's tokio `CanFdSocket`: error frames enabled and surfaced as
//! bus events, kernel receive timestamps, and latest-value-wins handling of a full TX queue.
//!
//! socketcan 4 returns ENOBUFS (qdisc full) or EAGAIN (socket buffer full) instead of waiting.
//! Queueing frames behind them would send stale commands later; instead each identifier has
//! one pending slot: a newer frame with the same identifier overwrites it (counted in
//! `dropped_latest_wins`), and pending slots are retried on every `send` and, while any is
//! occupied, every [`RETRY_INTERVAL`] inside `recv`.

use super::{realtime_ns, CanTransport, Received, TransportCounters, TransportError};
use crate::frame::CanFrame;
use socketcan::SocketOptions;
use std::io;
use std::sync::Arc;
use std::time::{Duration, UNIX_EPOCH};

/// How often `recv` retries parked frames while the TX queue is full (tokio's timer rounds
/// it up to its 1 ms resolution; every `send` retries as well).
pub const RETRY_INTERVAL: Duration = Duration::from_micros(200);

/// Identifiers that can wait at the same time; a bus with more distinct identifiers in flight
/// than this loses the newest ones (counted as dropped).
pub const PENDING_SLOTS: usize = 16;

/// Frames waiting for room in the TX queue, one per identifier, flushed in identifier order
/// (CAN priority order).
#[derive(Debug, Clone, Default)]
pub struct PendingSlots {
    slots: [Option<CanFrame>; PENDING_SLOTS],
}

/// What [`PendingSlots::park`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Parked {
    /// The frame took a free slot.
    New,
    /// The frame replaced an older one with the same identifier (the older is lost).
    Replaced,
    /// Every slot holds another identifier: the frame is lost.
    Full,
}

impl PendingSlots {
    /// `true` when nothing waits.
    pub fn is_empty(&self) -> bool {
        self.slots.iter().all(Option::is_none)
    }

    /// Number of waiting frames.
    pub fn len(&self) -> usize {
        self.slots.iter().filter(|s| s.is_some()).count()
    }

    /// Whether a frame with this frame's identifier waits.
    pub fn contains_id_of(&self, frame: &CanFrame) -> bool {
        let key = frame.linux_id();
        self.slots.iter().flatten().any(|f| f.linux_id() == key)
    }

    /// Parks a frame, replacing one with the same identifier.
    pub fn park(&mut self, frame: CanFrame) -> Parked {
        let key = frame.linux_id();
        if let Some(slot) = self
            .slots
            .iter_mut()
            .find(|s| s.is_some_and(|f| f.linux_id() == key))
        {
            *slot = Some(frame);
            return Parked::Replaced;
        }
        match self.slots.iter_mut().find(|s| s.is_none()) {
            Some(slot) => {
                *slot = Some(frame);
                Parked::New
            }
            None => Parked::Full,
        }
    }

    /// Removes and returns the waiting frame with the lowest identifier.
    pub fn take_first(&mut self) -> Option<CanFrame> {
        let index = self
            .slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.map(|f| (i, f.id())))
            .min_by_key(|&(_, id)| id)
            .map(|(i, _)| i)?;
        self.slots[index].take()
    }

    /// Puts a frame back that could not be written (it keeps its identifier's slot).
    pub fn restore(&mut self, frame: CanFrame) {
        // A frame just taken out always finds its slot free again.
        let _ = self.park(frame);
    }
}

/// `true` for the errors that mean "TX queue full, try later".
pub fn is_queue_full(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::WouldBlock || e.raw_os_error() == Some(libc::ENOBUFS)
}

/// A SocketCAN interface.
#[derive(Debug)]
pub struct SocketCanTransport {
    socket: socketcan::tokio::CanFdSocket,
    interface: String,
    tx: LatestWinsTx,
    counters: Arc<TransportCounters>,
}

/// The latest-value-wins send logic, separate from the socket so tests can drive it with a
/// writer that reports a full queue.
#[derive(Debug)]
pub struct LatestWinsTx {
    pending: Box<PendingSlots>,
    counters: Arc<TransportCounters>,
}

impl LatestWinsTx {
    /// Counts into `counters`.
    pub fn new(counters: Arc<TransportCounters>) -> Self {
        Self {
            pending: Box::default(),
            counters,
        }
    }

    /// Frames waiting.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Writes parked frames (lowest identifier first) until `write` reports a full queue.
    pub fn flush(
        &mut self,
        mut write: impl FnMut(&CanFrame) -> io::Result<()>,
    ) -> Result<(), TransportError> {
        while let Some(frame) = self.pending.take_first() {
            match write(&frame) {
                Ok(()) => TransportCounters::add(&self.counters.sent, 1),
                Err(e) if is_queue_full(&e) => {
                    self.pending.restore(frame);
                    return Ok(());
                }
                Err(e) => return Err(TransportError::Send(e)),
            }
        }
        Ok(())
    }

    /// Flushes, then writes `frame` or parks it (replacing an older frame of its identifier).
    pub fn send(
        &mut self,
        frame: &CanFrame,
        mut write: impl FnMut(&CanFrame) -> io::Result<()>,
    ) -> Result<(), TransportError> {
        self.flush(&mut write)?;
        if self.pending.contains_id_of(frame) {
            // An older frame of this identifier still waits: the new one replaces it rather
            // than queueing behind it.
            self.park(*frame);
            return Ok(());
        }
        match write(frame) {
            Ok(()) => {
                TransportCounters::add(&self.counters.sent, 1);
                Ok(())
            }
            Err(e) if is_queue_full(&e) => {
                self.park(*frame);
                Ok(())
            }
            Err(e) => Err(TransportError::Send(e)),
        }
    }

    fn park(&mut self, frame: CanFrame) {
        match self.pending.park(frame) {
            Parked::New => TransportCounters::add(&self.counters.deferred, 1),
            Parked::Replaced | Parked::Full => {
                TransportCounters::add(&self.counters.dropped_latest_wins, 1)
            }
        }
    }
}

fn write_now(socket: &socketcan::tokio::CanFdSocket, frame: &CanFrame) -> io::Result<()> {
    let any = socketcan::CanAnyFrame::try_from(frame)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
    socket.try_write_frame(&any)
}

fn open_hint(e: &io::Error) -> &'static str {
    match e.raw_os_error() {
        Some(libc::ENODEV) => {
            " (no such interface; for a virtual bus: ip link add dev vcan0 type vcan && ip link set up vcan0)"
        }
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => {
            " (this kernel has no SocketCAN (AF_CAN): load the can/can_raw modules or use a udp:// transport)"
        }
        Some(libc::ENETDOWN) => " (interface is down: ip link set up <iface>)",
        _ => "",
    }
}

impl SocketCanTransport {
    /// Opens `interface` (e.g. `vcan0`). Must run inside a tokio runtime with I/O enabled.
    pub fn open(interface: &str) -> Result<Self, TransportError> {
        let url = format!("socketcan:{interface}");
        super::validate_interface(&url, interface)?;
        let fail = |source: io::Error| TransportError::Open {
            what: url.clone(),
            hint: open_hint(&source),
            source,
        };
        if tokio::runtime::Handle::try_current().is_err() {
            return Err(fail(io::Error::other(
                "SocketCanTransport::open needs a running tokio runtime",
            )));
        }
        let socket = socketcan::tokio::CanFdSocket::open(interface).map_err(fail)?;
        socket
            .set_error_filter_accept_all()
            .and_then(|()| socket.set_recv_timestamp(true))
            .map_err(fail)?;
        let counters: Arc<TransportCounters> = Arc::default();
        Ok(Self {
            socket,
            interface: interface.to_owned(),
            tx: LatestWinsTx::new(Arc::clone(&counters)),
            counters,
        })
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.interface
    }

    /// Frames waiting for room in the TX queue.
    pub fn pending(&self) -> usize {
        self.tx.pending()
    }

    fn flush_pending(&mut self) -> Result<(), TransportError> {
        let socket = &self.socket;
        self.tx.flush(|f| write_now(socket, f))
    }

    fn deliver(
        &mut self,
        result: io::Result<(socketcan::CanAnyFrame, socketcan::CanTimestamps)>,
    ) -> Result<Option<Received>, TransportError> {
        match result {
            Ok((any, stamps)) => {
                let rx_time_ns = stamps
                    .socket
                    .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                    .map_or_else(realtime_ns, |d| d.as_nanos() as u64);
                match CanFrame::try_from(&any) {
                    Ok(frame) => {
                        TransportCounters::add(&self.counters.received, 1);
                        Ok(Some(Received::classify(frame, rx_time_ns)))
                    }
                    Err(_) => {
                        TransportCounters::add(&self.counters.decode_failures, 1);
                        Ok(None)
                    }
                }
            }
            Err(e) => {
                TransportCounters::add(&self.counters.rx_errors, 1);
                Err(TransportError::Recv(e))
            }
        }
    }
}

impl CanTransport for SocketCanTransport {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let socket = &self.socket;
        self.tx.send(frame, |f| write_now(socket, f))
    }

    async fn recv(&mut self) -> Result<Received, TransportError> {
        loop {
            let result = if self.tx.pending() == 0 {
                self.socket.read_frame_with_timestamps().await
            } else {
                let read = tokio::select! {
                    r = self.socket.read_frame_with_timestamps() => Some(r),
                    () = tokio::time::sleep(RETRY_INTERVAL) => None,
                };
                match read {
                    Some(r) => r,
                    None => {
                        self.flush_pending()?;
                        continue;
                    }
                }
            };
            if let Some(received) = self.deliver(result)? {
                return Ok(received);
            }
        }
    }

    fn counters(&self) -> Arc<TransportCounters> {
        Arc::clone(&self.counters)
    }

    fn has_bit_timing(&self) -> bool {
        !super::is_virtual_interface(&self.interface)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    fn frame(id: u16, byte: u8) -> CanFrame {
        CanFrame::new_data(CanId::Standard(id), &[byte]).unwrap()
    }

    #[test]
    fn latest_value_wins_per_identifier() {
        let mut p = PendingSlots::default();
        assert_eq!(p.park(frame(0x201, 1)), Parked::New);
        assert_eq!(p.park(frame(0x080, 1)), Parked::New);
        assert_eq!(p.park(frame(0x201, 2)), Parked::Replaced);
        assert_eq!(p.len(), 2);
        assert!(p.contains_id_of(&frame(0x201, 9)));
        // Extended 0x201 is another identifier.
        let ext = CanFrame::new_data(CanId::Extended(0x201), &[3]).unwrap();
        assert!(!p.contains_id_of(&ext));
        // Lowest identifier first, newest value of each.
        assert_eq!(p.take_first(), Some(frame(0x080, 1)));
        assert_eq!(p.take_first(), Some(frame(0x201, 2)));
        assert_eq!(p.take_first(), None);
        assert!(p.is_empty());
    }

    #[test]
    fn slots_overflow_is_reported() {
        let mut p = PendingSlots::default();
        for id in 0..PENDING_SLOTS as u16 {
            assert_eq!(p.park(frame(id, 0)), Parked::New);
        }
        assert_eq!(p.park(frame(0x700, 0)), Parked::Full);
        assert_eq!(p.park(frame(3, 1)), Parked::Replaced);
    }

    #[test]
    fn a_full_queue_never_sends_stale_commands() {
        let counters: Arc<TransportCounters> = Arc::default();
        let mut tx = LatestWinsTx::new(Arc::clone(&counters));
        let mut wire: Vec<CanFrame> = Vec::new();
        let mut full = true;
        let write = |f: &CanFrame, full: bool, wire: &mut Vec<CanFrame>| {
            if full {
                Err(io::Error::from_raw_os_error(libc::ENOBUFS))
            } else {
                wire.push(*f);
                Ok(())
            }
        };
        // Queue full: commands 1..=5 of 0x201 and one Sync; only the newest of each survives.
        for value in 1..=5u8 {
            tx.send(&frame(0x201, value), |f| write(f, full, &mut wire))
                .unwrap();
        }
        tx.send(&frame(0x080, 9), |f| write(f, full, &mut wire))
            .unwrap();
        assert!(wire.is_empty());
        assert_eq!(tx.pending(), 2);
        let c = counters.snapshot();
        assert_eq!((c.deferred, c.dropped_latest_wins, c.sent), (2, 4, 0));
        // Room again: the next send flushes the parked frames first, in priority order, then
        // its own frame; the stale values 1..=4 never reach the wire.
        full = false;
        tx.send(&frame(0x181, 7), |f| write(f, full, &mut wire))
            .unwrap();
        assert_eq!(
            wire,
            vec![frame(0x080, 9), frame(0x201, 5), frame(0x181, 7)]
        );
        assert_eq!(counters.snapshot().sent, 3);
        // Other errors are reported, not parked.
        let err = tx
            .send(&frame(0x1, 0), |_| {
                Err(io::Error::from_raw_os_error(libc::ENETDOWN))
            })
            .unwrap_err();
        assert!(matches!(err, TransportError::Send(_)));
        assert_eq!(tx.pending(), 0);
    }

    #[test]
    fn queue_full_errors_are_recognised() {
        assert!(is_queue_full(&io::Error::from_raw_os_error(libc::ENOBUFS)));
        assert!(is_queue_full(&io::Error::from(io::ErrorKind::WouldBlock)));
        assert!(!is_queue_full(&io::Error::from_raw_os_error(
            libc::ENETDOWN
        )));
    }

    #[test]
    fn open_without_runtime_is_an_error_not_a_panic() {
        let err = SocketCanTransport::open("vcan0").unwrap_err();
        assert!(err.to_string().contains("tokio runtime"), "{err}");
    }

    #[tokio::test]
    async fn opening_a_missing_interface_fails_clearly() {
        // On a host without AF_CAN and in a VM with SocketCAN alike: the interface is absent.
        let err = SocketCanTransport::open("sbnone0").unwrap_err();
        let text = err.to_string();
        assert!(text.starts_with("cannot open socketcan:sbnone0"), "{text}");
        assert!(matches!(err, TransportError::Open { .. }));
        // An interface that exists but is no CAN device (or no AF_CAN at all, as on the host).
        let err = SocketCanTransport::open("lo").unwrap_err();
        assert!(matches!(err, TransportError::Open { .. }), "{err}");
        let err = SocketCanTransport::open("bad/name").unwrap_err();
        assert!(matches!(err, TransportError::BadUrl { .. }), "{err}");
    }
}
