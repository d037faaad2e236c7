//! The cannelloni v2 UDP wire format (mguentner/cannelloni `doc/udp_format.md`, `parser.cpp`):
//! a 5-byte header (version 2, op code DATA = 0, sequence number, frame count u16 BE), then per
//! frame the Linux `can_id` (u32 BE, EFF/RTR/ERR flag bits), a length byte (| 0x80 for FD), for
//! FD one flags byte, and the payload. Remote frames carry their DLC in the length byte and no
//! payload, as in cannelloni's parser.

use crate::frame::{is_fd_len, CanFrame, FrameError, FrameKind, CAN_RTR_FLAG, FD_MAX_LEN};
use thiserror::Error;

/// Protocol version byte.
pub const VERSION: u8 = 2;
/// Op code of a data packet.
pub const OP_DATA: u8 = 0;
/// Header length.
pub const HEADER_LEN: usize = 5;
/// Length-byte flag marking an FD frame.
pub const FD_LEN_FLAG: u8 = 0x80;
/// Largest encoding of one frame: id, length, flags, 64 data bytes.
pub const MAX_FRAME_LEN: usize = 4 + 1 + 1 + FD_MAX_LEN;
/// Largest datagram holding one frame.
pub const MAX_SINGLE_DATAGRAM: usize = HEADER_LEN + MAX_FRAME_LEN;

/// Why a datagram did not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CannelloniError {
    /// Shorter than the header.
    #[error("datagram of {len} bytes is shorter than the 5-byte header")]
    ShortHeader {
        /// Datagram length.
        len: usize,
    },
    /// Version byte other than 2.
    #[error("cannelloni version {0}, expected 2")]
    Version(u8),
    /// Op code other than DATA (ACK/NACK are SCTP/TCP only).
    #[error("cannelloni op code {0}, expected DATA (0)")]
    OpCode(u8),
    /// The frames announced by `count` run past the datagram's end.
    #[error("frame {index} of {count} truncated at byte {offset} of {len}")]
    Truncated {
        /// Index of the truncated frame.
        index: u16,
        /// Frames announced.
        count: u16,
        /// Where it was cut.
        offset: usize,
        /// Datagram length.
        len: usize,
    },
    /// The bytes describe no valid frame.
    #[error("frame {index}: {error}")]
    Frame {
        /// Index of the frame.
        index: u16,
        /// What is wrong.
        error: FrameError,
    },
}

/// Writes one frame at `out[0..]`; returns the bytes written. `out` must hold
/// [`MAX_FRAME_LEN`] bytes.
pub fn encode_frame(frame: &CanFrame, out: &mut [u8]) -> usize {
    out[..4].copy_from_slice(&frame.linux_id().to_be_bytes());
    let mut pos = 4;
    match frame.kind() {
        FrameKind::Fd { .. } => {
            out[pos] = frame.len() as u8 | FD_LEN_FLAG;
            out[pos + 1] = frame.fd_flags();
            pos += 2;
        }
        _ => {
            out[pos] = frame.len() as u8;
            pos += 1;
        }
    }
    let data = frame.data(); // empty for remote frames
    out[pos..pos + data.len()].copy_from_slice(data);
    pos + data.len()
}

/// Builds a datagram holding exactly one frame; returns its length.
pub fn encode_datagram(seq: u8, frame: &CanFrame, out: &mut [u8; MAX_SINGLE_DATAGRAM]) -> usize {
    out[0] = VERSION;
    out[1] = OP_DATA;
    out[2] = seq;
    out[3..5].copy_from_slice(&1u16.to_be_bytes());
    HEADER_LEN + encode_frame(frame, &mut out[HEADER_LEN..])
}

/// Iterates over the frames of one datagram without allocating.
#[derive(Debug, Clone)]
pub struct DatagramReader<'a> {
    buf: &'a [u8],
    pos: usize,
    index: u16,
    count: u16,
    seq: u8,
    failed: bool,
}

impl<'a> DatagramReader<'a> {
    /// Checks the header.
    pub fn new(buf: &'a [u8]) -> Result<Self, CannelloniError> {
        if buf.len() < HEADER_LEN {
            return Err(CannelloniError::ShortHeader { len: buf.len() });
        }
        if buf[0] != VERSION {
            return Err(CannelloniError::Version(buf[0]));
        }
        if buf[1] != OP_DATA {
            return Err(CannelloniError::OpCode(buf[1]));
        }
        Ok(Self {
            buf,
            pos: HEADER_LEN,
            index: 0,
            count: u16::from_be_bytes([buf[3], buf[4]]),
            seq: buf[2],
            failed: false,
        })
    }

    /// Continues reading a datagram at a state saved from [`Self::position`] and
    /// [`Self::remaining`] (the header was checked when the state was saved).
    pub fn resume(buf: &'a [u8], position: usize, remaining: u16) -> Self {
        let count = if buf.len() >= HEADER_LEN {
            u16::from_be_bytes([buf[3], buf[4]])
        } else {
            0
        };
        Self {
            buf,
            pos: position.min(buf.len()),
            index: count.saturating_sub(remaining),
            count,
            seq: buf.get(2).copied().unwrap_or(0),
            failed: false,
        }
    }

    /// The datagram's sequence number.
    pub fn seq(&self) -> u8 {
        self.seq
    }

    /// Frames announced in the header.
    pub fn count(&self) -> u16 {
        self.count
    }

    /// Frames not yet read.
    pub fn remaining(&self) -> u16 {
        if self.failed {
            0
        } else {
            self.count - self.index
        }
    }

    /// Byte offset of the next frame.
    pub fn position(&self) -> usize {
        self.pos
    }

    fn truncated(&self) -> CannelloniError {
        CannelloniError::Truncated {
            index: self.index,
            count: self.count,
            offset: self.pos,
            len: self.buf.len(),
        }
    }

    fn parse_next(&mut self) -> Result<CanFrame, CannelloniError> {
        let buf = self.buf;
        let rest = &buf[self.pos..];
        if rest.len() < 5 {
            return Err(self.truncated());
        }
        let can_id = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]);
        let len_byte = rest[4];
        let mut at = 5;
        let fd_flags = if len_byte & FD_LEN_FLAG != 0 {
            let flags = *rest.get(at).ok_or_else(|| self.truncated())?;
            at += 1;
            Some(flags)
        } else {
            None
        };
        let len = usize::from(len_byte & !FD_LEN_FLAG);
        let frame_error = |error| CannelloniError::Frame {
            index: self.index,
            error,
        };
        let remote = can_id & CAN_RTR_FLAG != 0 && fd_flags.is_none();
        let data: &[u8] = if remote {
            &[]
        } else {
            if fd_flags.is_some() && !is_fd_len(len) {
                return Err(frame_error(FrameError::BadLength {
                    len,
                    kind: "CAN FD",
                }));
            }
            let data = rest.get(at..at + len).ok_or_else(|| self.truncated())?;
            at += len;
            data
        };
        let frame = CanFrame::from_linux(can_id, data, len.min(255) as u8, fd_flags)
            .map_err(frame_error)?;
        self.pos += at;
        Ok(frame)
    }
}

impl Iterator for DatagramReader<'_> {
    type Item = Result<CanFrame, CannelloniError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.index >= self.count {
            return None;
        }
        let result = self.parse_next();
        // After a bad frame the offsets of the following ones are unknown: stop.
        self.failed = result.is_err();
        self.index += 1;
        Some(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    #[test]
    fn matches_the_documented_byte_layout() {
        let f = CanFrame::new_data(CanId::Standard(0x123), &[0xDE, 0xAD]).unwrap();
        let mut out = [0u8; MAX_SINGLE_DATAGRAM];
        let n = encode_datagram(7, &f, &mut out);
        assert_eq!(&out[..n], &[2, 0, 7, 0, 1, 0, 0, 0x01, 0x23, 2, 0xDE, 0xAD]);

        let e = CanFrame::new_data(CanId::Extended(0x1ABC_DEF0), &[]).unwrap();
        let n = encode_datagram(0, &e, &mut out);
        assert_eq!(&out[HEADER_LEN..n], &[0x9A, 0xBC, 0xDE, 0xF0, 0]);

        let r = CanFrame::new_remote(CanId::Standard(0x7FF), 3).unwrap();
        let n = encode_datagram(0, &r, &mut out);
        assert_eq!(&out[HEADER_LEN..n], &[0x40, 0, 0x07, 0xFF, 3]);

        let fd = CanFrame::new_fd(CanId::Standard(0x10), &[0xAA; 12], true, true).unwrap();
        let n = encode_datagram(0, &fd, &mut out);
        assert_eq!(
            &out[HEADER_LEN..HEADER_LEN + 6],
            &[0, 0, 0, 0x10, 0x8C, 0x03]
        );
        assert_eq!(n, HEADER_LEN + 6 + 12);
    }

    #[test]
    fn multi_frame_datagrams_parse_in_order() {
        let frames = [
            CanFrame::new_data(CanId::Standard(1), &[1, 2, 3]).unwrap(),
            CanFrame::new_remote(CanId::Extended(0x12345), 8).unwrap(),
            CanFrame::new_fd(CanId::Standard(2), &[9; 64], false, true).unwrap(),
            CanFrame::new_error(0x40, [0, 0x20, 0, 0, 0, 0, 0, 0]),
        ];
        let mut buf = vec![2, 0, 42, 0, frames.len() as u8];
        for f in &frames {
            let mut tmp = [0u8; MAX_FRAME_LEN];
            let n = encode_frame(f, &mut tmp);
            buf.extend_from_slice(&tmp[..n]);
        }
        let reader = DatagramReader::new(&buf).unwrap();
        assert_eq!(reader.seq(), 42);
        let parsed: Vec<_> = reader.map(Result::unwrap).collect();
        assert_eq!(parsed, frames);
    }

    #[test]
    fn malformed_datagrams_are_errors() {
        assert_eq!(
            DatagramReader::new(&[2, 0, 0]).unwrap_err(),
            CannelloniError::ShortHeader { len: 3 }
        );
        assert_eq!(
            DatagramReader::new(&[1, 0, 0, 0, 0]).unwrap_err(),
            CannelloniError::Version(1)
        );
        assert_eq!(
            DatagramReader::new(&[2, 1, 0, 0, 0]).unwrap_err(),
            CannelloniError::OpCode(1)
        );
        let mut r = DatagramReader::new(&[2, 0, 0, 0, 2, 0, 0, 1, 0x23, 4, 1, 2]).unwrap();
        assert!(matches!(
            r.next(),
            Some(Err(CannelloniError::Truncated { index: 0, .. }))
        ));
        assert!(r.next().is_none());
        let mut r =
            DatagramReader::new(&[2, 0, 0, 0, 1, 0, 0, 1, 0x23, 9, 0, 0, 0, 0, 0, 0, 0, 0, 0])
                .unwrap();
        assert!(matches!(
            r.next(),
            Some(Err(CannelloniError::Frame { index: 0, .. }))
        ));
        let mut r = DatagramReader::new(&[2, 0, 0, 0, 1, 0, 0, 0x08, 0x00, 1, 0]).unwrap();
        assert!(matches!(
            r.next(),
            Some(Err(CannelloniError::Frame {
                error: FrameError::IdOutOfRange { id: 0x800, .. },
                ..
            }))
        ));
    }
}
