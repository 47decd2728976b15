//! Received frames and identifier filters.

use std::time::Duration;

use wipcar_dbc::{CanFrame, CanId};

/// A frame as received from a bus, with the time it arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RxFrame {
    /// The frame.
    pub frame: CanFrame,
    /// Arrival time on the receiving transport's [`Clock`](crate::Clock) (time since the
    /// clock's epoch). For SocketCAN this is the kernel receive timestamp mapped onto the clock.
    pub timestamp: Duration,
}

/// SocketCAN's flag for a 29-bit identifier inside a filter id or mask.
pub const EFF_FLAG: u32 = 0x8000_0000;
/// Mask of the 29 identifier bits of an extended id.
pub const EFF_MASK: u32 = 0x1FFF_FFFF;
/// Mask of the 11 identifier bits of a standard id.
pub const SFF_MASK: u32 = 0x7FF;

/// An acceptance filter with SocketCAN semantics: a frame passes when
/// `(frame_id & mask) == (id & mask)`, where both ids carry [`EFF_FLAG`] for extended frames.
///
/// A set of filters accepts a frame when any one of them does; an empty set accepts nothing
/// (as in SocketCAN). [`IdFilter::ACCEPT_ALL`] is what every transport starts with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct IdFilter {
    /// The identifier to compare with, in SocketCAN encoding (bit 31 = extended).
    pub id: u32,
    /// The bits that must match, in SocketCAN encoding (bit 31 = the format must match).
    pub mask: u32,
}

impl IdFilter {
    /// Accept every frame (mask 0).
    pub const ACCEPT_ALL: IdFilter = IdFilter { id: 0, mask: 0 };

    /// Accept exactly one identifier (and only in its format).
    pub fn exact(id: CanId) -> Self {
        match id {
            CanId::Standard(_) => IdFilter {
                id: encode(id),
                mask: EFF_FLAG | SFF_MASK,
            },
            CanId::Extended(_) => IdFilter {
                id: encode(id),
                mask: EFF_FLAG | EFF_MASK,
            },
        }
    }

    /// Accept ids of the same format as `id` whose bits under `mask` (identifier bits only,
    /// e.g. `0x7F0`) equal those of `id`.
    pub fn masked(id: CanId, mask: u32) -> Self {
        let bits = if id.is_extended() { EFF_MASK } else { SFF_MASK };
        IdFilter {
            id: encode(id),
            mask: EFF_FLAG | (mask & bits),
        }
    }

    /// Whether this filter accepts the identifier.
    pub fn matches(&self, id: CanId) -> bool {
        (encode(id) & self.mask) == (self.id & self.mask)
    }

    /// Whether any filter of the set accepts the identifier (false for an empty set).
    pub fn any_matches(filters: &[IdFilter], id: CanId) -> bool {
        filters.iter().any(|f| f.matches(id))
    }
}

/// The SocketCAN encoding of an identifier (bit 31 set for extended ids).
pub fn encode(id: CanId) -> u32 {
    match id {
        CanId::Standard(raw) => u32::from(raw) & SFF_MASK,
        CanId::Extended(raw) => (raw & EFF_MASK) | EFF_FLAG,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_follow_socketcan_semantics() {
        let s80 = CanId::Standard(0x80);
        let s81 = CanId::Standard(0x81);
        let e80 = CanId::Extended(0x80);
        let exact = IdFilter::exact(s80);
        assert!(exact.matches(s80));
        assert!(!exact.matches(s81));
        assert!(!exact.matches(e80), "format must match");
        let block = IdFilter::masked(CanId::Standard(0x120), 0x7F0);
        assert!(block.matches(CanId::Standard(0x121)));
        assert!(!block.matches(CanId::Standard(0x110)));
        assert!(IdFilter::ACCEPT_ALL.matches(e80));
        assert!(IdFilter::ACCEPT_ALL.matches(s81));
        assert!(
            !IdFilter::any_matches(&[], s80),
            "empty set accepts nothing"
        );
        assert!(IdFilter::any_matches(
            &[exact, block],
            CanId::Standard(0x12F)
        ));
        let ext = IdFilter::exact(CanId::Extended(0x1ABC_DEF0));
        assert!(ext.matches(CanId::Extended(0x1ABC_DEF0)));
        assert!(!ext.matches(CanId::Extended(0x1ABC_DEF1)));
    }
}
