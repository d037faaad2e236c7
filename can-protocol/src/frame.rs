//! The crate's own CAN frame type (classic, remote, error and FD frames in one `Copy` value) and
//! its conversions to and from socketcan 4's frame types and the Linux `can_id` word.

use thiserror::Error;

/// Linux `CAN_EFF_FLAG`: the identifier is 29 bits wide.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// Linux `CAN_RTR_FLAG`: remote transmission request.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// Linux `CAN_ERR_FLAG`: error frame; the remaining bits are the error class.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Largest 11-bit identifier.
pub const CAN_SFF_MASK: u32 = 0x7FF;
/// Largest 29-bit identifier (also the error-class mask of an error frame).
pub const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
/// Linux `CANFD_BRS`: bit-rate switch.
pub const CANFD_BRS: u8 = 0x01;
/// Linux `CANFD_ESI`: error state indicator of the sender.
pub const CANFD_ESI: u8 = 0x02;
/// Linux `CANFD_FDF`: marks a `canfd_frame` as FD (since 5.14).
pub const CANFD_FDF: u8 = 0x04;
/// Payload bytes of a classic frame.
pub const CLASSIC_MAX_LEN: usize = 8;
/// Payload bytes of an FD frame.
pub const FD_MAX_LEN: usize = 64;

/// A CAN identifier, 11 or 29 bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// 11-bit identifier (CAN 2.0A).
    Standard(u16),
    /// 29-bit identifier (CAN 2.0B).
    Extended(u32),
}

impl CanId {
    /// An 11-bit identifier, checked.
    pub fn standard(id: u16) -> Result<Self, FrameError> {
        if u32::from(id) <= CAN_SFF_MASK {
            Ok(Self::Standard(id))
        } else {
            Err(FrameError::IdOutOfRange {
                id: u32::from(id),
                extended: false,
            })
        }
    }

    /// A 29-bit identifier, checked.
    pub fn extended(id: u32) -> Result<Self, FrameError> {
        if id <= CAN_EFF_MASK {
            Ok(Self::Extended(id))
        } else {
            Err(FrameError::IdOutOfRange { id, extended: true })
        }
    }

    /// The identifier's numeric value without flags.
    pub fn raw(self) -> u32 {
        match self {
            Self::Standard(id) => u32::from(id),
            Self::Extended(id) => id,
        }
    }

    /// `true` for a 29-bit identifier.
    pub fn is_extended(self) -> bool {
        matches!(self, Self::Extended(_))
    }
}

/// What kind of frame a [`CanFrame`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// Classic data frame, 0..=8 bytes.
    Data,
    /// Classic remote frame; `len` is the requested DLC and there is no payload.
    Remote,
    /// Error frame: the identifier holds the error class, the 8 data bytes the details.
    Error,
    /// CAN FD data frame, 0..=64 bytes.
    Fd {
        /// Bit-rate switch.
        brs: bool,
        /// Error state indicator.
        esi: bool,
    },
}

/// Why a frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// The identifier does not fit its width.
    #[error("CAN id 0x{id:X} does not fit {} bits", if *extended { 29 } else { 11 })]
    IdOutOfRange {
        /// The offending value.
        id: u32,
        /// Whether a 29-bit identifier was asked for.
        extended: bool,
    },
    /// Too many payload bytes for the frame kind, or an FD length that is no FD DLC.
    #[error("{len} data bytes are not a valid {kind} frame length")]
    BadLength {
        /// The offending length.
        len: usize,
        /// The frame kind, as text.
        kind: &'static str,
    },
}

/// One CAN frame, without allocation: `Copy`, 64-byte payload buffer.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    kind: FrameKind,
    len: u8,
    data: [u8; FD_MAX_LEN],
}

impl std::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanFrame")
            .field("id", &self.id)
            .field("kind", &self.kind)
            .field("len", &self.len)
            .field("data", &self.data())
            .finish()
    }
}

impl CanFrame {
    /// A classic data frame.
    pub fn new_data(id: CanId, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > CLASSIC_MAX_LEN {
            return Err(FrameError::BadLength {
                len: data.len(),
                kind: "classic",
            });
        }
        Ok(Self::build(id, FrameKind::Data, data))
    }

    /// A classic remote frame requesting `dlc` bytes.
    pub fn new_remote(id: CanId, dlc: u8) -> Result<Self, FrameError> {
        if usize::from(dlc) > CLASSIC_MAX_LEN {
            return Err(FrameError::BadLength {
                len: usize::from(dlc),
                kind: "remote",
            });
        }
        let mut frame = Self::build(id, FrameKind::Remote, &[]);
        frame.len = dlc;
        Ok(frame)
    }

    /// An error frame with error class `class` (29 bits, `CAN_ERR_*` of `linux/can/error.h`)
    /// and its 8 detail bytes.
    pub fn new_error(class: u32, data: [u8; 8]) -> Self {
        Self::build(
            CanId::Extended(class & CAN_EFF_MASK),
            FrameKind::Error,
            &data,
        )
    }

    /// A CAN FD data frame; `data.len()` must be an FD length (0..=8, 12, 16, 20, 24, 32, 48, 64).
    pub fn new_fd(id: CanId, data: &[u8], brs: bool, esi: bool) -> Result<Self, FrameError> {
        if !is_fd_len(data.len()) {
            return Err(FrameError::BadLength {
                len: data.len(),
                kind: "CAN FD",
            });
        }
        Ok(Self::build(id, FrameKind::Fd { brs, esi }, data))
    }

    fn build(id: CanId, kind: FrameKind, data: &[u8]) -> Self {
        let mut buf = [0u8; FD_MAX_LEN];
        buf[..data.len()].copy_from_slice(data);
        Self {
            id,
            kind,
            len: data.len() as u8,
            data: buf,
        }
    }

    /// A classic data frame of `len` (<= 8) bytes: the little-endian bytes of `word`. The
    /// codec's fast path: a fixed 8-byte store instead of a runtime-length copy. Bits beyond
    /// `len` bytes are cleared (the buffer past the payload is always zero: `Eq`/`Hash` see it).
    #[inline]
    pub(crate) fn from_classic_word(id: CanId, len: u8, word: u64) -> Self {
        debug_assert!(usize::from(len) <= CLASSIC_MAX_LEN);
        let word = if len >= 8 {
            word
        } else {
            word & ((1u64 << (8 * u32::from(len))) - 1)
        };
        let mut data = [0u8; FD_MAX_LEN];
        data[..8].copy_from_slice(&word.to_le_bytes());
        Self {
            id,
            kind: FrameKind::Data,
            len,
            data,
        }
    }

    /// The first 8 payload bytes as one little-endian word (zero past [`Self::len`]): lets the
    /// codec extract every signal with shifts and masks.
    #[inline]
    pub(crate) fn classic_word(&self) -> u64 {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(&self.data[..8]);
        u64::from_le_bytes(bytes)
    }

    /// The identifier (for an error frame: the error class).
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The frame kind.
    pub fn kind(&self) -> FrameKind {
        self.kind
    }

    /// Payload length; for a remote frame the requested DLC.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// `true` when [`Self::len`] is 0 (for a remote frame: it requests no bytes).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The payload (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            _ => &self.data[..usize::from(self.len)],
        }
    }

    /// `true` for a remote frame.
    pub fn is_remote(&self) -> bool {
        self.kind == FrameKind::Remote
    }

    /// `true` for an error frame.
    pub fn is_error(&self) -> bool {
        self.kind == FrameKind::Error
    }

    /// `true` for an FD frame.
    pub fn is_fd(&self) -> bool {
        matches!(self.kind, FrameKind::Fd { .. })
    }

    /// The Linux `can_id` word: identifier plus EFF/RTR/ERR flags.
    pub fn linux_id(&self) -> u32 {
        match self.kind {
            FrameKind::Error => CAN_ERR_FLAG | (self.id.raw() & CAN_EFF_MASK),
            _ => {
                let eff = if self.id.is_extended() {
                    CAN_EFF_FLAG
                } else {
                    0
                };
                let rtr = if self.is_remote() { CAN_RTR_FLAG } else { 0 };
                self.id.raw() | eff | rtr
            }
        }
    }

    /// The FD flags byte (`CANFD_BRS | CANFD_ESI`; 0 for classic frames).
    pub fn fd_flags(&self) -> u8 {
        match self.kind {
            FrameKind::Fd { brs, esi } => {
                (if brs { CANFD_BRS } else { 0 }) | (if esi { CANFD_ESI } else { 0 })
            }
            _ => 0,
        }
    }

    /// Builds a frame from a Linux `can_id` word, the payload, and, for FD, the flags byte.
    ///
    /// For a remote frame `data` is ignored and `remote_dlc` is the requested length.
    pub fn from_linux(
        can_id: u32,
        data: &[u8],
        remote_dlc: u8,
        fd_flags: Option<u8>,
    ) -> Result<Self, FrameError> {
        if can_id & CAN_ERR_FLAG != 0 {
            let mut bytes = [0u8; 8];
            if data.len() > 8 {
                return Err(FrameError::BadLength {
                    len: data.len(),
                    kind: "error",
                });
            }
            bytes[..data.len()].copy_from_slice(data);
            return Ok(Self::new_error(can_id & CAN_EFF_MASK, bytes));
        }
        let id = if can_id & CAN_EFF_FLAG != 0 {
            CanId::Extended(can_id & CAN_EFF_MASK)
        } else {
            CanId::standard((can_id & CAN_EFF_MASK) as u16).map_err(|_| {
                FrameError::IdOutOfRange {
                    id: can_id & CAN_EFF_MASK,
                    extended: false,
                }
            })?
        };
        match fd_flags {
            Some(flags) => Self::new_fd(id, data, flags & CANFD_BRS != 0, flags & CANFD_ESI != 0),
            None if can_id & CAN_RTR_FLAG != 0 => Self::new_remote(id, remote_dlc),
            None => Self::new_data(id, data),
        }
    }
}

/// `true` when `len` is a CAN FD payload length.
pub fn is_fd_len(len: usize) -> bool {
    matches!(len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
}

fn to_embedded_id(id: CanId) -> Result<socketcan::Id, FrameError> {
    Ok(match id {
        CanId::Standard(raw) => socketcan::StandardId::new(raw)
            .ok_or(FrameError::IdOutOfRange {
                id: u32::from(raw),
                extended: false,
            })?
            .into(),
        CanId::Extended(raw) => socketcan::ExtendedId::new(raw)
            .ok_or(FrameError::IdOutOfRange {
                id: raw,
                extended: true,
            })?
            .into(),
    })
}

impl TryFrom<&CanFrame> for socketcan::CanAnyFrame {
    type Error = FrameError;

    fn try_from(f: &CanFrame) -> Result<Self, FrameError> {
        use socketcan::EmbeddedFrame;
        let bad = |kind| FrameError::BadLength { len: f.len(), kind };
        Ok(match f.kind {
            FrameKind::Error => {
                let mut bytes = [0u8; 8];
                bytes[..f.len()].copy_from_slice(f.data());
                socketcan::CanAnyFrame::Error(
                    socketcan::CanErrorFrame::new_error(f.id.raw(), &bytes)
                        .map_err(|_| bad("error"))?,
                )
            }
            FrameKind::Remote => socketcan::CanAnyFrame::Remote(
                socketcan::CanRemoteFrame::new_remote(to_embedded_id(f.id)?, f.len())
                    .ok_or(bad("remote"))?,
            ),
            FrameKind::Data => socketcan::CanAnyFrame::Normal(
                socketcan::CanDataFrame::new(to_embedded_id(f.id)?, f.data())
                    .ok_or(bad("classic"))?,
            ),
            FrameKind::Fd { brs, esi } => {
                let mut flags = socketcan::id::FdFlags::empty();
                flags.set(socketcan::id::FdFlags::BRS, brs);
                flags.set(socketcan::id::FdFlags::ESI, esi);
                let frame =
                    socketcan::CanFdFrame::with_flags(to_embedded_id(f.id)?, f.data(), flags)
                        .ok_or(bad("CAN FD"))?;
                // `with_flags` rounds a length up to the next FD DLC; ours are already valid.
                debug_assert_eq!(frame.data().len(), f.len());
                socketcan::CanAnyFrame::Fd(frame)
            }
        })
    }
}

impl TryFrom<&socketcan::CanAnyFrame> for CanFrame {
    type Error = FrameError;

    fn try_from(f: &socketcan::CanAnyFrame) -> Result<Self, FrameError> {
        use socketcan::{EmbeddedFrame, Frame as _};
        match f {
            socketcan::CanAnyFrame::Normal(d) => {
                CanFrame::from_linux(d.id_word(), d.data(), 0, None)
            }
            socketcan::CanAnyFrame::Remote(r) => {
                CanFrame::from_linux(r.id_word(), &[], r.dlc() as u8, None)
            }
            socketcan::CanAnyFrame::Error(e) => {
                CanFrame::from_linux(e.id_word(), e.data(), 0, None)
            }
            socketcan::CanAnyFrame::Fd(fd) => {
                CanFrame::from_linux(fd.id_word(), fd.data(), 0, Some(fd.flags().bits()))
            }
        }
    }
}

impl TryFrom<&CanFrame> for socketcan::CanFrame {
    type Error = FrameError;

    fn try_from(f: &CanFrame) -> Result<Self, FrameError> {
        match socketcan::CanAnyFrame::try_from(f)? {
            socketcan::CanAnyFrame::Normal(d) => Ok(socketcan::CanFrame::Data(d)),
            socketcan::CanAnyFrame::Remote(r) => Ok(socketcan::CanFrame::Remote(r)),
            socketcan::CanAnyFrame::Error(e) => Ok(socketcan::CanFrame::Error(e)),
            socketcan::CanAnyFrame::Fd(_) => Err(FrameError::BadLength {
                len: f.len(),
                kind: "classic (an FD frame needs an FD socket)",
            }),
        }
    }
}

impl TryFrom<&socketcan::CanFrame> for CanFrame {
    type Error = FrameError;

    fn try_from(f: &socketcan::CanFrame) -> Result<Self, FrameError> {
        CanFrame::try_from(&socketcan::CanAnyFrame::from(*f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> Vec<CanFrame> {
        vec![
            CanFrame::new_data(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
            CanFrame::new_data(CanId::Standard(0x7FF), &[]).unwrap(),
            CanFrame::new_data(CanId::Extended(0x1FFF_FFFF), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            CanFrame::new_data(CanId::Extended(0x12), &[9]).unwrap(),
            CanFrame::new_remote(CanId::Standard(0x104), 4).unwrap(),
            CanFrame::new_remote(CanId::Extended(0x80080), 0).unwrap(),
            CanFrame::new_error(0x0000_0004, [0, 0x0C, 0, 0, 0, 0, 0, 0]),
            CanFrame::new_fd(CanId::Standard(0x120), &[0x11; 12], true, false).unwrap(),
            CanFrame::new_fd(CanId::Extended(0x1234_5678), &[0x22; 64], false, true).unwrap(),
        ]
    }

    #[test]
    fn socketcan_round_trip_preserves_every_field() {
        for f in samples() {
            let sc = socketcan::CanAnyFrame::try_from(&f).unwrap();
            let back = CanFrame::try_from(&sc).unwrap();
            assert_eq!(back, f, "{sc:?}");
            if !f.is_fd() {
                let classic = socketcan::CanFrame::try_from(&f).unwrap();
                assert_eq!(CanFrame::try_from(&classic).unwrap(), f);
            }
        }
    }

    #[test]
    fn linux_id_round_trip() {
        for f in samples() {
            let fd = f.is_fd().then(|| f.fd_flags());
            let back = CanFrame::from_linux(f.linux_id(), f.data(), f.len() as u8, fd).unwrap();
            assert_eq!(back, f);
        }
    }

    #[test]
    fn invalid_frames_are_rejected_with_the_numbers() {
        assert_eq!(
            CanId::standard(0x800),
            Err(FrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        assert!(CanId::extended(0x2000_0000).is_err());
        assert!(matches!(
            CanFrame::new_data(CanId::Standard(1), &[0; 9]),
            Err(FrameError::BadLength { len: 9, .. })
        ));
        assert!(CanFrame::new_fd(CanId::Standard(1), &[0; 13], false, false).is_err());
        assert!(CanFrame::new_remote(CanId::Standard(1), 9).is_err());
        let fd = CanFrame::new_fd(CanId::Standard(1), &[0; 12], false, false).unwrap();
        assert!(socketcan::CanFrame::try_from(&fd).is_err());
    }
}
