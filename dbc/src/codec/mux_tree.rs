//! The byte-slice decoder: any frame length (CAN FD up to 64 bytes), any signal position, and
//! multiplexing as a tree (simple `M`/`mN`, extended `SG_MUL_VAL_`, nested `mNM`), with the
//! semantics of cantools' `decode_message`:
//!
//! - the signals are grouped in nodes: the root (signals of no multiplexor) and, for every
//!   multiplexor value, the signals it selects; a multiplexor's value is `int()` of its
//!   physical value; a value that selects nothing and is not in the multiplexor's value table
//!   makes the frame a decode error;
//! - cantools unpacks each node's Intel signals and its Motorola signals with one bit format
//!   each; when two signals of one format overlap, or one runs past the frame, the format is
//!   longer than the frame and every frame that reaches the node fails to unpack. Such nodes
//!   are marked `broken` at load time (with a warning) and decode to the same error here.

use super::ByteOrder;
use super::bit_layout::BitLayout;

/// Where a signal's bits are in a byte slice: the bytes `first .. first + nbytes` read as one
/// integer in the signal's byte order, shifted right by `shift`, masked.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SlicePos {
    pub(crate) first: u16,
    pub(crate) nbytes: u8,
    pub(crate) shift: u8,
}

impl SlicePos {
    /// The position of a signal given its DBC start bit, length and byte order.
    pub(crate) fn new(start_bit: u64, len: u64, order: ByteOrder) -> Self {
        let (lo_bit, hi_bit, shift) = match order {
            ByteOrder::Intel => (start_bit, start_bit + len - 1, start_bit % 8),
            ByteOrder::Motorola => {
                // Network bit numbering: bit 0 is the first byte's most significant bit.
                let msb = (start_bit / 8) * 8 + 7 - (start_bit % 8);
                let lsb = msb + len - 1;
                (msb, lsb, 7 - lsb % 8)
            }
        };
        let first = lo_bit / 8;
        let last = hi_bit / 8;
        SlicePos {
            first: first.min(u64::from(u16::MAX)) as u16,
            nbytes: (last - first + 1).min(9) as u8,
            shift: shift as u8,
        }
    }

    /// The raw bits from `data`; bytes past the end read as 0 (never panics).
    #[inline]
    pub(crate) fn extract(&self, data: &[u8], order: ByteOrder, mask: u64) -> u64 {
        let first = usize::from(self.first);
        let n = usize::from(self.nbytes);
        let bytes = data.get(first..).unwrap_or(&[]);
        let mut w: u128 = 0;
        match order {
            ByteOrder::Intel => {
                for (k, &b) in bytes.iter().take(n).enumerate() {
                    w |= u128::from(b) << (8 * k);
                }
            }
            ByteOrder::Motorola => {
                for k in 0..n {
                    w = (w << 8) | u128::from(bytes.get(k).copied().unwrap_or(0));
                }
            }
        }
        ((w >> self.shift) as u64) & mask
    }

    /// Writes the raw bits into `data`, leaving its other bits as they are: the inverse of
    /// [`extract`](Self::extract). Bits past the end of `data` are dropped (never panics; the
    /// encoder only writes signals that lie in the frame).
    pub(crate) fn insert(&self, data: &mut [u8], order: ByteOrder, mask: u64, raw: u64) {
        let first = usize::from(self.first);
        let n = usize::from(self.nbytes);
        let Some(bytes) = data.get_mut(first..) else {
            return;
        };
        let m = u128::from(mask) << self.shift;
        let v = u128::from(raw & mask) << self.shift;
        let n = n.min(bytes.len());
        let bytes = &mut bytes[..n];
        match order {
            ByteOrder::Intel => {
                for (k, b) in bytes.iter_mut().enumerate() {
                    let (mk, vk) = ((m >> (8 * k)) as u8, (v >> (8 * k)) as u8);
                    *b = (*b & !mk) | vk;
                }
            }
            ByteOrder::Motorola => {
                for (k, b) in bytes.iter_mut().enumerate() {
                    let s = 8 * (n - 1 - k);
                    let (mk, vk) = ((m >> s) as u8, (v >> s) as u8);
                    *b = (*b & !mk) | vk;
                }
            }
        }
    }
}

/// One node of the multiplexing tree.
#[derive(Debug, Clone, Default)]
pub(crate) struct MuxNode {
    /// Signals decoded when the node is reached (DBC order).
    pub(crate) signals: Vec<u32>,
    /// cantools cannot unpack this node (overlap within one byte order, or out of the frame).
    pub(crate) broken: bool,
    /// Multiplexors of this node: (signal, sorted (value, child node)).
    pub(crate) muxes: Vec<(u32, Vec<(i64, u32)>)>,
}

/// Why a frame did not decode through the tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TreeError {
    /// A broken node was reached.
    Unpack,
    /// Multiplexor `signal` has `value`, which selects nothing.
    UnknownMux { signal: u32, value: i64 },
}

/// The multiplexing tree of one message; node 0 is the root.
#[derive(Debug, Clone, Default)]
pub(crate) struct MuxTree {
    pub(crate) nodes: Vec<MuxNode>,
    pub(crate) pos: Vec<SlicePos>,
}

impl MuxTree {
    /// Decodes `data` into `out` (signals not reached are left as they are) and marks the
    /// decoded signals in `active` when it is long enough.
    pub(crate) fn decode(
        &self,
        layouts: &[BitLayout],
        data: &[u8],
        out: &mut [f64],
        active: &mut [bool],
    ) -> Result<(), TreeError> {
        if self.nodes.is_empty() {
            return Ok(());
        }
        self.decode_node(0, layouts, data, out, active, 0)
    }

    fn decode_node(
        &self,
        node: usize,
        layouts: &[BitLayout],
        data: &[u8],
        out: &mut [f64],
        active: &mut [bool],
        depth: usize,
    ) -> Result<(), TreeError> {
        let Some(n) = self.nodes.get(node) else {
            return Ok(());
        };
        if n.broken {
            return Err(TreeError::Unpack);
        }
        for &i in &n.signals {
            let i = i as usize;
            let (Some(l), Some(p)) = (layouts.get(i), self.pos.get(i)) else {
                continue;
            };
            if let Some(o) = out.get_mut(i) {
                *o = l.physical(p.extract(data, l.order, l.mask));
            }
            if let Some(a) = active.get_mut(i) {
                *a = true;
            }
        }
        // The tree is built acyclic at load time; the depth bound only guards the recursion.
        if depth > 64 {
            return Ok(());
        }
        for (sig, children) in &n.muxes {
            let phys = out.get(*sig as usize).copied().unwrap_or(f64::NAN);
            // cantools: int() of the physical value (truncation toward zero).
            let value = phys.trunc() as i64;
            match children.binary_search_by_key(&value, |&(v, _)| v) {
                Ok(k) => {
                    let child = children[k].1 as usize;
                    self.decode_node(child, layouts, data, out, active, depth + 1)?;
                }
                Err(_) => {
                    return Err(TreeError::UnknownMux {
                        signal: *sig,
                        value,
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slice_positions_match_the_word_extraction() {
        let data = [0x12u8, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0xDE, 0xF0];
        let le = u64::from_le_bytes(data);
        let be = u64::from_be_bytes(data);
        for len in 1..=64u64 {
            let mask = if len == 64 { u64::MAX } else { (1 << len) - 1 };
            for start in 0..64u64 {
                if start + len <= 64 {
                    let p = SlicePos::new(start, len, ByteOrder::Intel);
                    assert_eq!(
                        p.extract(&data, ByteOrder::Intel, mask),
                        (le >> start) & mask,
                        "Intel {start}|{len}"
                    );
                }
                let msb = (start / 8) * 8 + 7 - (start % 8);
                if msb + len <= 64 {
                    let p = SlicePos::new(start, len, ByteOrder::Motorola);
                    let shift = 63 - (msb + len - 1);
                    assert_eq!(
                        p.extract(&data, ByteOrder::Motorola, mask),
                        (be >> shift) & mask,
                        "Motorola {start}|{len}"
                    );
                }
            }
        }
    }

    #[test]
    fn insert_is_extract_inverse_and_leaves_other_bits() {
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for order in [ByteOrder::Intel, ByteOrder::Motorola] {
            for len in 1..=64u64 {
                let mask = if len == 64 { u64::MAX } else { (1 << len) - 1 };
                for start in (0..64 * 8u64).step_by(7) {
                    let end = match order {
                        ByteOrder::Intel => start + len,
                        ByteOrder::Motorola => (start / 8) * 8 + 7 - (start % 8) + len,
                    };
                    if end > 64 * 8 {
                        continue;
                    }
                    let p = SlicePos::new(start, len, order);
                    let before: Vec<u8> = (0..64).map(|_| next() as u8).collect();
                    let raw = next();
                    let mut data = before.clone();
                    p.insert(&mut data, order, mask, raw);
                    assert_eq!(
                        p.extract(&data, order, mask),
                        raw & mask,
                        "{order:?} {start}|{len}"
                    );
                    // Writing back what was there restores every byte.
                    p.insert(&mut data, order, mask, p.extract(&before, order, mask));
                    assert_eq!(data, before, "{order:?} {start}|{len}: other bits kept");
                }
            }
        }
    }

    #[test]
    fn slice_reads_past_the_end_as_zero() {
        let p = SlicePos::new(500, 12, ByteOrder::Intel);
        assert_eq!(p.extract(&[0xFF; 8], ByteOrder::Intel, 0xFFF), 0);
        let p = SlicePos::new(63 * 8 + 3, 16, ByteOrder::Intel);
        let mut data = [0u8; 64];
        data[63] = 0xF8;
        assert_eq!(p.extract(&data, ByteOrder::Intel, 0xFFFF), 0x1F);
    }
}
