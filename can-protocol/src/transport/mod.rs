//! Transports behind one async trait: SocketCAN (`socketcan:vcan0`) and CAN over UDP in the
//! cannelloni v2 format (`udp://127.0.0.1:20000?remote=127.0.0.1:20001`), their shared
//! counters, bus events, and the URL syntax that selects one.
//!
//! Receive timestamps are CLOCK_REALTIME, nanoseconds since the Unix epoch (the clock of
//! candump logs and of SocketCAN's `SO_TIMESTAMPNS`); [`Received::rx_monotonic_ns`] puts one on
//! the bench's clock (CLOCK_MONOTONIC), the one every other stamp of a run uses.

pub mod cannelloni;
pub mod memory;
pub mod socketcan;
pub mod udp;

use crate::frame::{CanFrame, FrameError};
use std::fmt;
use std::future::Future;
use std::net::SocketAddr;
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};
use thiserror::Error;

pub use self::memory::MemoryTransport;
pub use self::socketcan::SocketCanTransport;
pub use self::udp::UdpTransport;

/// Error class bits of a Linux error frame (`linux/can/error.h`).
pub mod err_class {
    /// TX timeout (by netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x0001;
    /// Lost arbitration.
    pub const LOSTARB: u32 = 0x0002;
    /// Controller problems; details in data\[1\].
    pub const CRTL: u32 = 0x0004;
    /// Protocol violations; details in data\[2\], data\[3\].
    pub const PROT: u32 = 0x0008;
    /// Transceiver status; details in data\[4\].
    pub const TRX: u32 = 0x0010;
    /// No ACK on transmission.
    pub const ACK: u32 = 0x0020;
    /// Bus off.
    pub const BUSOFF: u32 = 0x0040;
    /// Bus error (may flood).
    pub const BUSERROR: u32 = 0x0080;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x0100;
    /// data\[1\]: reached RX warning level.
    pub const CRTL_RX_WARNING: u8 = 0x04;
    /// data\[1\]: reached TX warning level.
    pub const CRTL_TX_WARNING: u8 = 0x08;
    /// data\[1\]: reached RX error-passive level.
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    /// data\[1\]: reached TX error-passive level.
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
    /// data\[1\]: recovered to error-active.
    pub const CRTL_ACTIVE: u8 = 0x40;
    /// Every class; the error mask a transport installs.
    pub const ALL: u32 = 0x1FFF_FFFF;
}

/// A bus condition reported by an error frame, the most severe one the frame names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusEvent {
    /// The controller went bus-off: nothing is sent until it restarts.
    BusOff,
    /// Error-passive level reached (TX or RX error counter >= 128).
    ErrorPassive,
    /// Error-warning level reached (counter >= 96).
    ErrorWarning,
    /// The controller restarted after bus-off.
    Restarted,
    /// Back to error-active.
    ErrorActive,
    /// Another error (protocol violation, lost arbitration, no ACK, transceiver, ...).
    Other,
}

impl BusEvent {
    /// Classifies an error frame; `None` if `frame` is not one.
    pub fn from_error_frame(frame: &CanFrame) -> Option<Self> {
        if !frame.is_error() {
            return None;
        }
        let class = frame.id().raw();
        let crtl = frame.data().get(1).copied().unwrap_or(0);
        let crtl_set = class & err_class::CRTL != 0;
        Some(if class & err_class::BUSOFF != 0 {
            BusEvent::BusOff
        } else if crtl_set && crtl & (err_class::CRTL_RX_PASSIVE | err_class::CRTL_TX_PASSIVE) != 0
        {
            BusEvent::ErrorPassive
        } else if crtl_set && crtl & (err_class::CRTL_RX_WARNING | err_class::CRTL_TX_WARNING) != 0
        {
            BusEvent::ErrorWarning
        } else if class & err_class::RESTARTED != 0 {
            BusEvent::Restarted
        } else if crtl_set && crtl & err_class::CRTL_ACTIVE != 0 {
            BusEvent::ErrorActive
        } else {
            BusEvent::Other
        })
    }
}

/// What a transport delivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// A data, remote or FD frame.
    Frame {
        /// The frame.
        frame: CanFrame,
        /// Receive time, CLOCK_REALTIME ns since the Unix epoch.
        rx_time_ns: u64,
    },
    /// An error frame, classified.
    Event {
        /// The condition.
        event: BusEvent,
        /// The error frame with all details.
        error_frame: CanFrame,
        /// Receive time, CLOCK_REALTIME ns since the Unix epoch.
        rx_time_ns: u64,
    },
}

impl Received {
    /// Wraps a frame received at `rx_time_ns`: error frames become events.
    pub fn classify(frame: CanFrame, rx_time_ns: u64) -> Self {
        match BusEvent::from_error_frame(&frame) {
            Some(event) => Received::Event {
                event,
                error_frame: frame,
                rx_time_ns,
            },
            None => Received::Frame { frame, rx_time_ns },
        }
    }

    /// Receive time, CLOCK_REALTIME ns.
    pub fn rx_time_ns(&self) -> u64 {
        match self {
            Received::Frame { rx_time_ns, .. } | Received::Event { rx_time_ns, .. } => *rx_time_ns,
        }
    }

    /// Receive time on the bench's clock, CLOCK_MONOTONIC ns ([`realtime_to_monotonic_ns`]);
    /// call it when the frame is taken from the transport.
    pub fn rx_monotonic_ns(&self) -> u64 {
        realtime_to_monotonic_ns(self.rx_time_ns())
    }
}

/// CLOCK_REALTIME now, ns since the Unix epoch.
pub fn realtime_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A CLOCK_REALTIME stamp of the recent past mapped onto CLOCK_MONOTONIC: the monotonic clock
/// now less the stamp's age (a step of the wall clock in between shifts it, which the short age
/// of a received frame makes harmless).
pub fn realtime_to_monotonic_ns(t_realtime_ns: u64) -> u64 {
    let mono = timing::monotonic_ns();
    let age = realtime_ns().saturating_sub(t_realtime_ns);
    mono.saturating_sub(age)
}

/// Counters of one transport, shared (`Arc`) so a monitor can read them while the owner is
/// blocked in `recv`. Relaxed atomics: they are statistics, not synchronisation.
#[derive(Debug, Default)]
pub struct TransportCounters {
    sent: AtomicU64,
    received: AtomicU64,
    dropped_latest_wins: AtomicU64,
    deferred: AtomicU64,
    rx_errors: AtomicU64,
    decode_failures: AtomicU64,
    rx_sequence_gaps: AtomicU64,
    rx_foreign: AtomicU64,
}

/// A copy of the counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CounterSnapshot {
    /// Frames handed to the kernel / network.
    pub sent: u64,
    /// Frames and events delivered by `recv`.
    pub received: u64,
    /// Pending frames overwritten by a newer frame of the same identifier (full TX queue).
    pub dropped_latest_wins: u64,
    /// Frames that met a full TX queue and were parked in their identifier's slot.
    pub deferred: u64,
    /// I/O errors on receive.
    pub rx_errors: u64,
    /// Wire data that did not parse (malformed datagram, impossible frame).
    pub decode_failures: u64,
    /// Missing cannelloni sequence numbers (UDP datagrams lost or reordered).
    pub rx_sequence_gaps: u64,
    /// Datagrams from an address other than the configured peer (ignored).
    pub rx_foreign: u64,
}

impl TransportCounters {
    /// A copy of all counters.
    pub fn snapshot(&self) -> CounterSnapshot {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        CounterSnapshot {
            sent: get(&self.sent),
            received: get(&self.received),
            dropped_latest_wins: get(&self.dropped_latest_wins),
            deferred: get(&self.deferred),
            rx_errors: get(&self.rx_errors),
            decode_failures: get(&self.decode_failures),
            rx_sequence_gaps: get(&self.rx_sequence_gaps),
            rx_foreign: get(&self.rx_foreign),
        }
    }

    pub(crate) fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }
}

/// Why a transport failed.
#[derive(Debug, Error)]
pub enum TransportError {
    /// The URL does not name a transport.
    #[error("invalid transport URL {url:?}: {reason}")]
    BadUrl {
        /// The URL given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The transport could not be opened.
    #[error("cannot open {what}: {source}{hint}")]
    Open {
        /// What was opened.
        what: String,
        /// Why it probably failed, if known.
        hint: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Sending failed for a reason other than a full queue.
    #[error("send failed: {0}")]
    Send(#[source] std::io::Error),
    /// Receiving failed.
    #[error("receive failed: {0}")]
    Recv(#[source] std::io::Error),
    /// The frame cannot travel over this transport.
    #[error("frame not representable: {0}")]
    Frame(#[from] FrameError),
    /// A UDP transport without `remote=` has not heard from its peer yet.
    #[error("no peer address yet: give remote= or wait for the peer's first datagram")]
    NoPeer,
}

/// One CAN transport. Used generically (`impl CanTransport`); [`AnyTransport`] is the enum for
/// code that picks the transport at run time.
///
/// `recv` is cancel-safe (a frame is either returned or left in the socket), so a single task
/// can `tokio::select!` between `recv` and its send schedule.
pub trait CanTransport {
    /// Sends one frame now. A full TX queue is not an error: the frame waits in its
    /// identifier's slot and a newer frame with the same identifier replaces it (latest wins).
    fn send(&mut self, frame: &CanFrame)
        -> impl Future<Output = Result<(), TransportError>> + Send;

    /// The next frame or bus event.
    fn recv(&mut self) -> impl Future<Output = Result<Received, TransportError>> + Send;

    /// The transport's counters.
    fn counters(&self) -> Arc<TransportCounters>;

    /// Whether the medium has real bit timing (a physical CAN bus). `false` for vcan and UDP,
    /// where a bus-load budget is advisory only.
    fn has_bit_timing(&self) -> bool;
}

/// A transport selected at run time.
#[derive(Debug)]
pub enum AnyTransport {
    /// SocketCAN.
    SocketCan(SocketCanTransport),
    /// cannelloni over UDP.
    Udp(UdpTransport),
}

impl AnyTransport {
    /// Opens the transport a URL names; see [`TransportConfig`] for the syntax.
    pub async fn open(url: &str) -> Result<Self, TransportError> {
        Self::open_config(&url.parse()?).await
    }

    /// Opens a parsed configuration.
    pub async fn open_config(config: &TransportConfig) -> Result<Self, TransportError> {
        Ok(match config {
            TransportConfig::SocketCan { interface } => {
                AnyTransport::SocketCan(SocketCanTransport::open(interface)?)
            }
            TransportConfig::Udp { local, remote } => {
                AnyTransport::Udp(UdpTransport::bind(*local, *remote).await?)
            }
        })
    }
}

impl CanTransport for AnyTransport {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        match self {
            AnyTransport::SocketCan(t) => t.send(frame).await,
            AnyTransport::Udp(t) => t.send(frame).await,
        }
    }

    async fn recv(&mut self) -> Result<Received, TransportError> {
        match self {
            AnyTransport::SocketCan(t) => t.recv().await,
            AnyTransport::Udp(t) => t.recv().await,
        }
    }

    fn counters(&self) -> Arc<TransportCounters> {
        match self {
            AnyTransport::SocketCan(t) => t.counters(),
            AnyTransport::Udp(t) => t.counters(),
        }
    }

    fn has_bit_timing(&self) -> bool {
        match self {
            AnyTransport::SocketCan(t) => t.has_bit_timing(),
            AnyTransport::Udp(t) => t.has_bit_timing(),
        }
    }
}

/// Which transport, parsed from a URL:
///
/// - `socketcan:IFACE` (also `socketcan://IFACE`): a SocketCAN interface such as `can0` or
///   `vcan0` (1..=15 characters, no `/`, whitespace or `:`).
/// - `udp://LOCAL_ADDR:PORT[?remote=PEER_ADDR:PORT]`: cannelloni v2 over UDP, bound to the local
///   address; frames go to `remote`. Without `remote` the peer is the sender of the first
///   well-formed datagram received (a server such as the plant emulator), locked from then on,
///   and sending before that fails with [`TransportError::NoPeer`]. Either way, datagrams from
///   other addresses are ignored and counted (`rx_foreign`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TransportConfig {
    /// SocketCAN.
    SocketCan {
        /// Interface name.
        interface: String,
    },
    /// cannelloni over UDP.
    Udp {
        /// Local bind address.
        local: SocketAddr,
        /// The peer, if fixed.
        remote: Option<SocketAddr>,
    },
}

impl TransportConfig {
    /// Whether the medium has bit timing: SocketCAN interfaces other than `vcan*`/`vxcan*`.
    /// (The interface kind is judged by name: the kernel's netlink link kind would need
    /// privileges and a live interface.)
    pub fn has_bit_timing(&self) -> bool {
        match self {
            TransportConfig::SocketCan { interface } => !is_virtual_interface(interface),
            TransportConfig::Udp { .. } => false,
        }
    }
}

/// `true` for `vcan*` and `vxcan*` interfaces (no bit timing).
pub fn is_virtual_interface(name: &str) -> bool {
    name.starts_with("vcan") || name.starts_with("vxcan")
}

fn bad(url: &str, reason: impl Into<String>) -> TransportError {
    TransportError::BadUrl {
        url: url.to_owned(),
        reason: reason.into(),
    }
}

pub(crate) fn validate_interface(url: &str, name: &str) -> Result<(), TransportError> {
    if name.is_empty() {
        return Err(bad(url, "missing interface name, e.g. socketcan:vcan0"));
    }
    if name.len() > 15 {
        return Err(bad(
            url,
            format!("interface name {name:?} is longer than 15 characters (IFNAMSIZ)"),
        ));
    }
    if let Some(c) = name
        .chars()
        .find(|c| c.is_whitespace() || *c == '/' || *c == ':' || *c == '?')
    {
        return Err(bad(url, format!("interface name {name:?} contains {c:?}")));
    }
    Ok(())
}

impl FromStr for TransportConfig {
    type Err = TransportError;

    fn from_str(url: &str) -> Result<Self, TransportError> {
        if let Some(rest) = url.strip_prefix("socketcan:") {
            let interface = rest.strip_prefix("//").unwrap_or(rest);
            validate_interface(url, interface)?;
            return Ok(TransportConfig::SocketCan {
                interface: interface.to_owned(),
            });
        }
        if let Some(rest) = url.strip_prefix("udp://") {
            let (addr, query) = match rest.split_once('?') {
                Some((a, q)) => (a, Some(q)),
                None => (rest, None),
            };
            let local: SocketAddr = addr.parse().map_err(|e| {
                bad(
                    url,
                    format!(
                        "local address {addr:?} is not IP:PORT ({e}); e.g. udp://127.0.0.1:20000"
                    ),
                )
            })?;
            let mut remote = None;
            for pair in query.into_iter().flat_map(|q| q.split('&')) {
                match pair.split_once('=') {
                    Some(("remote", value)) => {
                        if remote.is_some() {
                            return Err(bad(url, "remote= given twice"));
                        }
                        remote = Some(value.parse::<SocketAddr>().map_err(|e| {
                            bad(
                                url,
                                format!("remote address {value:?} is not IP:PORT ({e})"),
                            )
                        })?);
                    }
                    _ => {
                        return Err(bad(
                            url,
                            format!("unknown option {pair:?}; the only option is remote=IP:PORT"),
                        ))
                    }
                }
            }
            if let Some(r) = remote {
                if r.port() == 0 {
                    return Err(bad(url, "remote port 0 cannot be sent to"));
                }
            }
            return Ok(TransportConfig::Udp { local, remote });
        }
        Err(bad(
            url,
            "expected socketcan:IFACE or udp://IP:PORT[?remote=IP:PORT]",
        ))
    }
}

impl fmt::Display for TransportConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TransportConfig::SocketCan { interface } => write!(f, "socketcan:{interface}"),
            TransportConfig::Udp { local, remote } => {
                write!(f, "udp://{local}")?;
                if let Some(r) = remote {
                    write!(f, "?remote={r}")?;
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    #[test]
    fn urls_parse_and_print_back() {
        for url in [
            "socketcan:vcan0",
            "socketcan:can0",
            "udp://127.0.0.1:20000?remote=127.0.0.1:20001",
            "udp://0.0.0.0:20001",
            "udp://[::1]:20000?remote=[::1]:20001",
        ] {
            let c: TransportConfig = url.parse().unwrap();
            assert_eq!(c.to_string(), url);
        }
        assert_eq!(
            "socketcan://vcan0".parse::<TransportConfig>().unwrap(),
            TransportConfig::SocketCan {
                interface: "vcan0".into()
            }
        );
        assert!(!"socketcan:vcan0"
            .parse::<TransportConfig>()
            .unwrap()
            .has_bit_timing());
        assert!("socketcan:can0"
            .parse::<TransportConfig>()
            .unwrap()
            .has_bit_timing());
        assert!(!"udp://127.0.0.1:1"
            .parse::<TransportConfig>()
            .unwrap()
            .has_bit_timing());
    }

    #[test]
    fn bad_urls_say_what_is_wrong() {
        let reason = |url: &str| match url.parse::<TransportConfig>() {
            Err(TransportError::BadUrl { reason, .. }) => reason,
            other => panic!("{url}: {other:?}"),
        };
        assert!(reason("socketcan:").contains("missing interface"));
        assert!(reason("socketcan:averyveryverylongname0").contains("15 characters"));
        assert!(reason("socketcan:can 0").contains("' '"));
        assert!(reason("udp://localhost").contains("not IP:PORT"));
        assert!(reason("udp://127.0.0.1:1?remote=nowhere").contains("remote address"));
        assert!(reason("udp://127.0.0.1:1?peer=1.2.3.4:5").contains("unknown option"));
        assert!(reason("udp://127.0.0.1:1?remote=127.0.0.1:0").contains("port 0"));
        assert!(reason("tcp://127.0.0.1:1").contains("expected socketcan"));
    }

    #[test]
    fn error_frames_are_classified_by_severity() {
        let ev = |class, crtl| {
            BusEvent::from_error_frame(&CanFrame::new_error(class, [0, crtl, 0, 0, 0, 0, 0, 0]))
        };
        assert_eq!(
            ev(
                err_class::BUSOFF | err_class::CRTL,
                err_class::CRTL_TX_PASSIVE
            ),
            Some(BusEvent::BusOff)
        );
        assert_eq!(
            ev(err_class::CRTL, err_class::CRTL_RX_PASSIVE),
            Some(BusEvent::ErrorPassive)
        );
        assert_eq!(
            ev(err_class::CRTL, err_class::CRTL_TX_WARNING),
            Some(BusEvent::ErrorWarning)
        );
        assert_eq!(ev(err_class::RESTARTED, 0), Some(BusEvent::Restarted));
        assert_eq!(
            ev(err_class::CRTL, err_class::CRTL_ACTIVE),
            Some(BusEvent::ErrorActive)
        );
        assert_eq!(ev(err_class::ACK, 0), Some(BusEvent::Other));
        let data = CanFrame::new_data(CanId::Standard(1), &[]).unwrap();
        assert_eq!(BusEvent::from_error_frame(&data), None);
        assert!(matches!(
            Received::classify(data, 5),
            Received::Frame { rx_time_ns: 5, .. }
        ));
    }
}
