//! candump log files (`candump -l` / `canplayer` format), read and written without allocation
//! per record: `(1700000000.123456) can0 123#DEADBEEF`, 6 or 9 fraction digits, 3-digit
//! standard and 8-digit extended identifiers, remote `123#R` / `123#R4`, FD `123##<flags><data>`,
//! error frames (8-digit identifier with the 0x20000000 bit), an optional trailing `R`/`T`.
//!
//! socketcan 4's own `dump::Reader` accepts exactly 6 fraction digits and allocates per line,
//! so this module has its own parser; a test checks the two agree on 6-digit logs.

use crate::frame::{
    is_fd_len, CanFrame, CanId, FrameError, FrameKind, CANFD_BRS, CANFD_ESI, CAN_EFF_MASK,
    CAN_ERR_FLAG, CAN_SFF_MASK, FD_MAX_LEN,
};
use std::fmt;
use std::io;
use thiserror::Error;

/// Longest interface name (Linux IFNAMSIZ - 1).
pub const MAX_INTERFACE_LEN: usize = 15;

/// An interface name stored inline (no allocation).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Interface {
    bytes: [u8; MAX_INTERFACE_LEN],
    len: u8,
}

impl Interface {
    /// A name of 1..=15 printable non-space ASCII characters.
    pub fn new(name: &str) -> Result<Self, CandumpError> {
        if name.is_empty()
            || name.len() > MAX_INTERFACE_LEN
            || !name.bytes().all(|b| b.is_ascii_graphic())
        {
            return Err(CandumpError::Interface { len: name.len() });
        }
        let mut bytes = [0u8; MAX_INTERFACE_LEN];
        bytes[..name.len()].copy_from_slice(name.as_bytes());
        Ok(Self {
            bytes,
            len: name.len() as u8,
        })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Only ASCII is ever stored.
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl fmt::Debug for Interface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl fmt::Display for Interface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The `candump -x` direction field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// `R`: received.
    Rx,
    /// `T`: transmitted.
    Tx,
}

/// Digits after the decimal point of the timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Precision {
    /// 6 digits, as `candump -l` writes (the fraction is truncated to microseconds).
    #[default]
    Micros,
    /// 9 digits.
    Nanos,
}

/// One line of a candump log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// Timestamp, ns since the Unix epoch (CLOCK_REALTIME).
    pub timestamp_ns: u64,
    /// Interface name.
    pub interface: Interface,
    /// The frame.
    pub frame: CanFrame,
    /// Direction, when logged (`candump -x`).
    pub direction: Option<Direction>,
}

/// Why a line is not a candump record. Columns are 0-based byte offsets in the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CandumpError {
    /// The line has fewer than three fields.
    #[error("missing field {field} (expected `(secs.frac) iface id#data [R|T]`)")]
    MissingField {
        /// The missing field's name.
        field: &'static str,
    },
    /// More than four fields.
    #[error("unexpected fifth field at column {column}")]
    TooManyFields {
        /// Where it starts.
        column: usize,
    },
    /// The timestamp is not `(digits.6-or-9-digits)` or overflows.
    #[error("bad timestamp: {reason}")]
    Timestamp {
        /// What is wrong.
        reason: &'static str,
    },
    /// Interface name empty, longer than 15 bytes, or with non-printable bytes.
    #[error("bad interface name ({len} bytes; 1..=15 printable ASCII expected)")]
    Interface {
        /// Its length.
        len: usize,
    },
    /// No `#` in the frame field.
    #[error("frame field has no '#'")]
    NoHash,
    /// The identifier is neither 3 nor 8 hex digits, not hex, or too large.
    #[error("bad CAN id {reason} ({digits} digits)")]
    Id {
        /// What is wrong.
        reason: &'static str,
        /// Digits given.
        digits: usize,
    },
    /// The payload has an odd number of digits or a non-hex character.
    #[error("bad data at byte offset {offset} of the payload: {reason}")]
    Data {
        /// Offset in the payload text.
        offset: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// The frame fields parsed but describe no valid frame.
    #[error("invalid frame: {0}")]
    Frame(#[from] FrameError),
    /// The fourth field is not `R` or `T`.
    #[error("direction field is not R or T")]
    Direction,
}

fn hex_val(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

fn parse_hex_u32(s: &str) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    s.bytes()
        .try_fold(0u32, |acc, b| Some((acc << 4) | u32::from(hex_val(b)?)))
}

/// Parses hex pairs into `out`; returns the byte count.
fn parse_data(s: &str, out: &mut [u8; FD_MAX_LEN]) -> Result<usize, CandumpError> {
    let bytes = s.as_bytes();
    if !bytes.len().is_multiple_of(2) {
        return Err(CandumpError::Data {
            offset: bytes.len(),
            reason: "odd number of hex digits",
        });
    }
    if bytes.len() / 2 > FD_MAX_LEN {
        return Err(CandumpError::Data {
            offset: 2 * FD_MAX_LEN,
            reason: "more than 64 bytes",
        });
    }
    for (i, pair) in bytes.chunks_exact(2).enumerate() {
        let hi = hex_val(pair[0]);
        let lo = hex_val(pair[1]);
        match (hi, lo) {
            (Some(h), Some(l)) => out[i] = (h << 4) | l,
            (None, _) => {
                return Err(CandumpError::Data {
                    offset: 2 * i,
                    reason: "not a hex digit",
                })
            }
            (_, None) => {
                return Err(CandumpError::Data {
                    offset: 2 * i + 1,
                    reason: "not a hex digit",
                })
            }
        }
    }
    Ok(bytes.len() / 2)
}

fn parse_timestamp(field: &str) -> Result<u64, CandumpError> {
    let bad = |reason| CandumpError::Timestamp { reason };
    let inner = field
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or(bad("not in parentheses"))?;
    let (secs, frac) = inner.split_once('.').ok_or(bad("no decimal point"))?;
    if secs.is_empty() || !secs.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad("seconds are not decimal digits"));
    }
    if !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad("fraction is not decimal digits"));
    }
    let frac_ns: u64 = match frac.len() {
        6 => frac.parse::<u64>().map_err(|_| bad("fraction"))? * 1_000,
        9 => frac.parse::<u64>().map_err(|_| bad("fraction"))?,
        _ => return Err(bad("fraction must have 6 or 9 digits")),
    };
    let secs: u64 = secs.parse().map_err(|_| bad("seconds overflow"))?;
    secs.checked_mul(1_000_000_000)
        .and_then(|ns| ns.checked_add(frac_ns))
        .ok_or(bad("timestamp overflows u64 nanoseconds"))
}

/// Parses a frame field such as `123#DEADBEEF`, `1F334455#R`, `120##1AABB`.
pub fn parse_frame(field: &str) -> Result<CanFrame, CandumpError> {
    let (id_text, rest) = field.split_once('#').ok_or(CandumpError::NoHash)?;
    let digits = id_text.len();
    let raw = parse_hex_u32(id_text).ok_or(CandumpError::Id {
        reason: "is not hex",
        digits,
    })?;
    let mut data = [0u8; FD_MAX_LEN];
    let id = match digits {
        3 if raw <= CAN_SFF_MASK => CanId::Standard(raw as u16),
        3 => {
            return Err(CandumpError::Id {
                reason: "exceeds 0x7FF",
                digits,
            })
        }
        8 if raw & CAN_ERR_FLAG != 0 => {
            if raw & !(CAN_ERR_FLAG | CAN_EFF_MASK) != 0 {
                return Err(CandumpError::Id {
                    reason: "has flag bits besides the error flag",
                    digits,
                });
            }
            if rest.starts_with('#') || rest.starts_with(['R', 'r']) {
                return Err(CandumpError::Id {
                    reason: "is an error frame, which is neither FD nor remote",
                    digits,
                });
            }
            let n = parse_data(rest, &mut data)?;
            if n > 8 {
                return Err(FrameError::BadLength {
                    len: n,
                    kind: "error",
                }
                .into());
            }
            let mut bytes = [0u8; 8];
            bytes[..n].copy_from_slice(&data[..n]);
            return Ok(CanFrame::new_error(raw & CAN_EFF_MASK, bytes));
        }
        8 if raw <= CAN_EFF_MASK => CanId::Extended(raw),
        8 => {
            return Err(CandumpError::Id {
                reason: "exceeds 0x1FFFFFFF",
                digits,
            })
        }
        _ => {
            return Err(CandumpError::Id {
                reason: "must have 3 (standard) or 8 (extended) digits",
                digits,
            })
        }
    };
    if let Some(fd) = rest.strip_prefix('#') {
        let flags = fd
            .bytes()
            .next()
            .and_then(hex_val)
            .ok_or(CandumpError::Data {
                offset: 0,
                reason: "FD flags nibble missing or not hex",
            })?;
        let n = parse_data(&fd[1..], &mut data)?;
        if !is_fd_len(n) {
            return Err(FrameError::BadLength {
                len: n,
                kind: "CAN FD",
            }
            .into());
        }
        return Ok(CanFrame::new_fd(
            id,
            &data[..n],
            flags & CANFD_BRS != 0,
            flags & CANFD_ESI != 0,
        )?);
    }
    if let Some(dlc) = rest.strip_prefix(['R', 'r']) {
        let dlc = match dlc.as_bytes() {
            [] => 0,
            [d] => hex_val(*d).ok_or(CandumpError::Data {
                offset: 1,
                reason: "remote DLC is not a hex digit",
            })?,
            _ => {
                return Err(CandumpError::Data {
                    offset: 2,
                    reason: "remote frame takes at most one DLC digit",
                })
            }
        };
        return Ok(CanFrame::new_remote(id, dlc)?);
    }
    if rest.contains('_') {
        return Err(CandumpError::Data {
            offset: rest.find('_').unwrap_or(0),
            reason: "the _<len8_dlc> suffix is not supported",
        });
    }
    let n = parse_data(rest, &mut data)?;
    Ok(CanFrame::new_data(id, &data[..n])?)
}

/// Parses one log line (surrounding whitespace and line ends are ignored).
pub fn parse_line(line: &str) -> Result<Record, CandumpError> {
    let mut fields = line.split_ascii_whitespace();
    let ts = fields
        .next()
        .ok_or(CandumpError::MissingField { field: "timestamp" })?;
    let iface = fields
        .next()
        .ok_or(CandumpError::MissingField { field: "interface" })?;
    let frame = fields
        .next()
        .ok_or(CandumpError::MissingField { field: "frame" })?;
    let direction = match fields.next() {
        None => None,
        Some("R" | "r") => Some(Direction::Rx),
        Some("T" | "t") => Some(Direction::Tx),
        Some(_) => return Err(CandumpError::Direction),
    };
    if let Some(extra) = fields.next() {
        let column = extra.as_ptr() as usize - line.as_ptr() as usize;
        return Err(CandumpError::TooManyFields { column });
    }
    Ok(Record {
        timestamp_ns: parse_timestamp(ts)?,
        interface: Interface::new(iface)?,
        frame: parse_frame(frame)?,
        direction,
    })
}

/// Formats a frame field (`123#DEADBEEF`, ...), uppercase like can-utils.
#[derive(Debug, Clone, Copy)]
pub struct FrameText<'a>(pub &'a CanFrame);

impl fmt::Display for FrameText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let frame = self.0;
        match frame.kind() {
            FrameKind::Error => write!(f, "{:08X}#", frame.linux_id())?,
            _ => match frame.id() {
                CanId::Standard(id) => write!(f, "{id:03X}#")?,
                CanId::Extended(id) => write!(f, "{id:08X}#")?,
            },
        }
        match frame.kind() {
            FrameKind::Remote => {
                f.write_str("R")?;
                if !frame.is_empty() {
                    write!(f, "{:X}", frame.len())?;
                }
                return Ok(());
            }
            FrameKind::Fd { .. } => write!(f, "#{:X}", frame.fd_flags())?,
            FrameKind::Data | FrameKind::Error => {}
        }
        for b in frame.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Formats a whole record as one log line (without the line end).
#[derive(Debug, Clone, Copy)]
pub struct RecordText<'a> {
    /// The record.
    pub record: &'a Record,
    /// Fraction digits.
    pub precision: Precision,
}

impl fmt::Display for RecordText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self.record;
        let secs = r.timestamp_ns / 1_000_000_000;
        let ns = r.timestamp_ns % 1_000_000_000;
        match self.precision {
            Precision::Micros => write!(f, "({secs}.{:06})", ns / 1_000)?,
            Precision::Nanos => write!(f, "({secs}.{ns:09})")?,
        }
        write!(f, " {} {}", r.interface, FrameText(&r.frame))?;
        match r.direction {
            Some(Direction::Rx) => f.write_str(" R"),
            Some(Direction::Tx) => f.write_str(" T"),
            None => Ok(()),
        }
    }
}

impl Record {
    /// The record as a log line with the given precision.
    pub fn text(&self, precision: Precision) -> RecordText<'_> {
        RecordText {
            record: self,
            precision,
        }
    }
}

/// A read error with its 1-based line number.
#[derive(Debug, Error)]
pub enum LogError {
    /// The file could not be read.
    #[error("reading line {line}: {source}")]
    Io {
        /// Line number.
        line: usize,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// A line did not parse.
    #[error("line {line}: {error}")]
    Parse {
        /// Line number.
        line: usize,
        /// What is wrong.
        #[source]
        error: CandumpError,
    },
}

/// Reads records from a log, reusing one line buffer. Blank lines are skipped.
#[derive(Debug)]
pub struct Reader<R> {
    inner: R,
    line: String,
    line_no: usize,
}

impl<R: io::BufRead> Reader<R> {
    /// Wraps a buffered reader.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            line: String::with_capacity(256),
            line_no: 0,
        }
    }

    /// The next record, `None` at the end.
    pub fn next_record(&mut self) -> Result<Option<Record>, LogError> {
        loop {
            self.line.clear();
            self.line_no += 1;
            let n = self
                .inner
                .read_line(&mut self.line)
                .map_err(|source| LogError::Io {
                    line: self.line_no,
                    source,
                })?;
            if n == 0 {
                return Ok(None);
            }
            if self.line.trim().is_empty() {
                continue;
            }
            return parse_line(&self.line)
                .map(Some)
                .map_err(|error| LogError::Parse {
                    line: self.line_no,
                    error,
                });
        }
    }
}

impl<R: io::BufRead> Iterator for Reader<R> {
    type Item = Result<Record, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}

/// Writes records, one per line.
#[derive(Debug)]
pub struct Writer<W> {
    inner: W,
    precision: Precision,
}

impl<W: io::Write> Writer<W> {
    /// Writes with the given precision.
    pub fn new(inner: W, precision: Precision) -> Self {
        Self { inner, precision }
    }

    /// Appends one record.
    pub fn write(&mut self, record: &Record) -> io::Result<()> {
        writeln!(self.inner, "{}", record.text(self.precision))
    }

    /// Flushes and returns the inner writer.
    pub fn into_inner(mut self) -> io::Result<W> {
        self.inner.flush()?;
        Ok(self.inner)
    }
}

#[cfg(test)]
mod tests;
