//! The one CAN frame type shared by every wipcar crate: classic CAN, up to 8 data bytes.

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

/// A classic CAN data frame (no remote or error frames: transports report those separately).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A frame with the given id and payload (0..=8 bytes).
    pub fn new(id: CanId, payload: &[u8]) -> Result<Self, FrameError> {
        if payload.len() > 8 {
            return Err(FrameError::TooLong { len: payload.len() });
        }
        let mut data = [0u8; 8];
        data[..payload.len()].copy_from_slice(payload);
        Ok(CanFrame {
            id,
            len: payload.len() as u8,
            data,
        })
    }

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The data length in bytes (0..=8).
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// True when the frame carries no data bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The payload bytes (exactly `len()` of them).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// All 8 data bytes; the bytes past `len()` are always 0 (frames are built zero-padded
    /// and only the first `len()` bytes can be changed). Lets decoders read whole words
    /// without copying.
    pub fn padded_data(&self) -> &[u8; 8] {
        &self.data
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
    #[error("{len} data bytes do not fit a classic CAN frame (at most 8)")]
    TooLong {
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
    }
}
