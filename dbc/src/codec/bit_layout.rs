//! The packed per-signal layout the decode loop reads, and the two words it extracts from.

use super::{ByteOrder, Multiplex};

/// Reads the 8 data bytes as the two words the signals are extracted from.
#[inline]
pub(crate) fn words(data: &[u8; 8]) -> (u64, u64) {
    (u64::from_le_bytes(*data), u64::from_be_bytes(*data))
}

/// The part of a signal the decode loop needs, packed (about 48 bytes) so a message's
/// layouts sit in one or two cache lines.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BitLayout {
    pub(crate) mask: u64,
    pub(crate) factor: f64,
    pub(crate) offset: f64,
    pub(crate) shift: u8,
    pub(crate) len: u8,
    pub(crate) order: ByteOrder,
    pub(crate) kind: RawKind,
    pub(crate) mux: Multiplex,
}

/// [`ValueKind`] with unsigned split by width: below 64 bits the raw value converts to f64
/// through i64 (one instruction on x86-64; u64 -> f64 takes several).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum RawKind {
    Unsigned63,
    Unsigned64,
    Signed,
    Float32,
    Float64,
}

impl BitLayout {
    #[inline]
    pub(crate) fn extract(&self, le: u64, be: u64) -> u64 {
        let w = match self.order {
            ByteOrder::Intel => le,
            ByteOrder::Motorola => be,
        };
        (w >> self.shift) & self.mask
    }

    #[inline]
    pub(crate) fn signed(&self, raw: u64) -> i64 {
        let s = 64 - u32::from(self.len);
        (raw << s) as i64 >> s
    }

    #[inline]
    pub(crate) fn physical(&self, raw: u64) -> f64 {
        let v = match self.kind {
            RawKind::Unsigned63 => raw as i64 as f64,
            RawKind::Unsigned64 => raw as f64,
            RawKind::Signed => self.signed(raw) as f64,
            RawKind::Float32 => f64::from(f32::from_bits(raw as u32)),
            RawKind::Float64 => f64::from_bits(raw),
        };
        v * self.factor + self.offset
    }

    #[inline]
    pub(crate) fn raw_as_i64(&self, raw: u64) -> i64 {
        match self.kind {
            RawKind::Signed => self.signed(raw),
            _ => raw as i64,
        }
    }
}
