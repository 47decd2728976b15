//! The one CAN frame type shared by every wipcar crate: classic CAN (up to 8 data bytes) and
//! CAN FD (up to 64).

use std::fmt;

/// A CAN identifier: 11-bit standard or 29-bit extended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// 11-bit identifier (0..=0x7FF).
    Standard(u16),
    /// 29-bit identifier (0..=0x1FFF_FFFF).
    Extended(u32),
}

impl CanId {
    /// A standard id, checked to fit in 11 bits.
    pub fn standard(id: u16) -> Result<Self, FrameError> {
        if id <= 0x7FF {
            Ok(CanId::Standard(id))
        } else {
            Err(FrameError::IdOutOfRange {
                id: u32::from(id),
                extended: false,
            })
        }
    }

    /// An extended id, checked to fit in 29 bits.
    pub fn extended(id: u32) -> Result<Self, FrameError> {
        if id <= 0x1FFF_FFFF {
            Ok(CanId::Extended(id))
        } else {
            Err(FrameError::IdOutOfRange { id, extended: true })
        }
    }

    /// The raw numeric identifier, without the extended flag.
    pub fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => u32::from(id),
            CanId::Extended(id) => id,
        }
    }

    /// True for a 29-bit identifier.
    pub fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

impl fmt::Display for CanId {
    /// candump style: three hex digits for standard ids, eight for extended ids.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanId::Standard(id) => write!(f, "{id:03X}"),
            CanId::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// The largest payload of a frame: 64 bytes (CAN FD; classic CAN carries at most 8).
pub const MAX_FD_LEN: usize = 64;

/// The payload lengths a CAN FD frame can have: 0 to 8 bytes, then 12, 16, 20, 24, 32, 48 and
/// 64 (the DLCs 9 to 15).
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The two flags a CAN FD frame carries besides its data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FdFlags {
    /// Bit rate switch: the data phase is sent at the faster data bit rate.
    pub brs: bool,
    /// Error state indicator: the sender was error passive (set by the sending controller).
    pub esi: bool,
}

impl FdFlags {
    /// The flags as candump writes them after `##` (Linux's `CANFD_BRS` = 1, `CANFD_ESI` = 2).
    pub fn bits(self) -> u8 {
        u8::from(self.brs) | (u8::from(self.esi) << 1)
    }

    /// The flags from candump's digit (other bits, such as `CANFD_FDF` = 4, are ignored).
    pub fn from_bits(bits: u8) -> Self {
        FdFlags {
            brs: bits & 1 != 0,
            esi: bits & 2 != 0,
        }
    }
}

/// A CAN data frame, classic or FD (no remote or error frames: transports report those
/// separately). A classic frame carries 0 to 8 bytes; an FD frame one of [`FD_LENGTHS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    len: u8,
    /// `Some` for a CAN FD frame.
    fd: Option<FdFlags>,
    data: [u8; MAX_FD_LEN],
}

impl CanFrame {
    /// A classic frame with the given id and payload (0..=8 bytes).
    pub fn new(id: CanId, payload: &[u8]) -> Result<Self, FrameError> {
        if payload.len() > 8 {
            return Err(FrameError::TooLong { len: payload.len() });
        }
        Ok(Self::build(id, payload, None))
    }

    /// A CAN FD frame with the given id, payload (one of [`FD_LENGTHS`]) and flags.
    pub fn new_fd(id: CanId, payload: &[u8], flags: FdFlags) -> Result<Self, FrameError> {
        if !FD_LENGTHS.contains(&payload.len()) {
            return Err(FrameError::FdLength { len: payload.len() });
        }
        Ok(Self::build(id, payload, Some(flags)))
    }

    fn build(id: CanId, payload: &[u8], fd: Option<FdFlags>) -> Self {
        let mut data = [0u8; MAX_FD_LEN];
        data[..payload.len()].copy_from_slice(payload);
        CanFrame {
            id,
            len: payload.len() as u8,
            fd,
            data,
        }
    }

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The data length in bytes (0..=8 classic, one of [`FD_LENGTHS`] FD).
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// True when the frame carries no data bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True for a CAN FD frame (whatever its length).
    pub fn is_fd(&self) -> bool {
        self.fd.is_some()
    }

    /// The FD flags of a CAN FD frame; `None` for a classic frame.
    pub fn fd_flags(&self) -> Option<FdFlags> {
        self.fd
    }

    /// The payload bytes (exactly `len()` of them).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The first 8 data bytes; the bytes past `len()` are always 0 (frames are built
    /// zero-padded and only the first `len()` bytes can be changed). Lets decoders of frames
    /// of at most 8 bytes read whole words without copying.
    pub fn padded_data(&self) -> &[u8; 8] {
        let (first, _) = self.data.split_first_chunk::<8>().unwrap_or((&[0; 8], &[]));
        first
    }

    /// The payload bytes, mutable (exactly `len()` of them).
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..usize::from(self.len)]
    }
}

/// Errors building a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit its format.
    #[error("CAN id {id:#X} out of range for {} frame", if *extended { "an extended" } else { "a standard" })]
    IdOutOfRange {
        /// The identifier given.
        id: u32,
        /// Whether an extended frame was asked for.
        extended: bool,
    },
    /// More than 8 data bytes for a classic CAN frame.
    #[error("{len} data bytes do not fit a classic CAN frame (at most 8; CAN FD carries up to 64)")]
    TooLong {
        /// The length given.
        len: usize,
    },
    /// A length that no CAN FD frame has.
    #[error("{len} data bytes is not a CAN FD length (0 to 8, 12, 16, 20, 24, 32, 48 or 64)")]
    FdLength {
        /// The length given.
        len: usize,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_range_checked() {
        assert!(CanId::standard(0x7FF).is_ok());
        assert_eq!(
            CanId::standard(0x800),
            Err(FrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        assert!(CanId::extended(0x1FFF_FFFF).is_ok());
        assert!(CanId::extended(0x2000_0000).is_err());
    }

    #[test]
    fn frames_keep_their_payload() {
        let f = CanFrame::new(CanId::Standard(0x80), &[1, 2, 3]).expect("3 bytes fit");
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.len(), 3);
        assert_eq!(format!("{}", f.id()), "080");
        assert_eq!(format!("{}", CanId::Extended(0x1ABCDEF)), "01ABCDEF");
        assert_eq!(
            CanFrame::new(CanId::Standard(1), &[0; 9]),
            Err(FrameError::TooLong { len: 9 })
        );
        assert!(!f.is_fd());
        assert_eq!(f.fd_flags(), None);
    }

    #[test]
    fn fd_frames_have_fd_lengths_and_flags() {
        let flags = FdFlags {
            brs: true,
            esi: false,
        };
        for len in 0..=MAX_FD_LEN + 1 {
            let payload: Vec<u8> = (0..len as u8).collect();
            let f = CanFrame::new_fd(CanId::Extended(0x1234), &payload, flags);
            if FD_LENGTHS.contains(&len) {
                let f = f.expect("an FD length");
                assert_eq!(f.data(), &payload[..]);
                assert_eq!(f.fd_flags(), Some(flags));
                assert!(f.is_fd());
                let head: Vec<u8> = payload.iter().copied().chain([0; 8]).take(8).collect();
                assert_eq!(f.padded_data()[..], head[..], "first 8 bytes, zero-padded");
            } else {
                assert_eq!(f, Err(FrameError::FdLength { len }));
            }
        }
        for bits in 0..8u8 {
            assert_eq!(FdFlags::from_bits(bits).bits(), bits & 3);
        }
    }
}
