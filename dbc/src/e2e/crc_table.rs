//! A message's E2E CRC as one table lookup per byte, none depending on another.
//!
//! Every profile's CRC is a CRC over a fixed number of bytes (the Data ID's and the frame's but
//! the CRC's own) from a fixed start register, and such a CRC is affine over GF(2) in those
//! bytes: `crc(x ^ y) = crc(x) ^ crc(y) ^ crc(0)`. So for a frame of the message's length,
//! `crc(data) = crc(0) ^ rows[0][data[0]] ^ ... ^ rows[n-1][data[n-1]]`, where `rows[i][b]` is
//! `crc(0)` XOR the CRC of the frame that is all zero but byte `i = b`. The CRC's own bytes
//! have rows of zeros. Only the start register differs between an even and an odd counter in
//! Profile 1B (the Data ID byte it mixes in), and that changes `crc(0)` alone, so there are two
//! constants and one set of rows.
//!
//! The byte-at-a-time CRC is a chain in which each step waits for the one before; these
//! lookups are independent, so a CPU does them side by side. A classic frame's table is 2 KiB
//! (8-bit CRCs) or 4 KiB (Profile 5); a message longer than 8 bytes (a CAN FD length in the
//! DBC) gets no table and keeps the byte-at-a-time CRC, as does a frame of a length other than
//! the message's.

/// The affine form of one message's CRC (module docs).
#[derive(Debug, Clone)]
pub(super) enum CrcTable {
    /// An 8-bit CRC.
    Crc8 {
        zero: [u8; 2],
        rows: Box<[[u8; 256]]>,
    },
    /// A 16-bit CRC (Profile 5).
    Crc16 {
        zero: [u16; 2],
        rows: Box<[[u16; 256]]>,
    },
}

/// Frames longer than this keep the byte-at-a-time CRC (a table per byte of a 64-byte frame
/// would be 16-32 KiB per message).
pub(super) const MAX_TABLE_LEN: usize = 8;

impl CrcTable {
    /// The table of a CRC over `len` frame bytes, given `crc(data, parity)`: the CRC of a frame
    /// with those bytes whose counter has that parity (0 or 1). `crc_bytes` are the positions
    /// of the CRC's own bytes. `wide`: a 16-bit CRC.
    pub(super) fn build(
        len: usize,
        crc_bytes: std::ops::Range<usize>,
        wide: bool,
        crc: impl Fn(&[u8], usize) -> u16,
    ) -> Option<Self> {
        if len > MAX_TABLE_LEN {
            return None;
        }
        let zeros = [0u8; MAX_TABLE_LEN];
        let zero = [crc(&zeros[..len], 0), crc(&zeros[..len], 1)];
        let row = |i: usize, b: u8| {
            if crc_bytes.contains(&i) {
                return 0;
            }
            let mut d = zeros;
            d[i] = b;
            crc(&d[..len], 0) ^ zero[0]
        };
        let rows = || (0..len).map(move |i| std::array::from_fn(move |b| row(i, b as u8)));
        Some(if wide {
            CrcTable::Crc16 {
                zero,
                rows: rows().collect(),
            }
        } else {
            // An 8-bit CRC's rows and constants have no high byte.
            let narrow = |row: [u16; 256]| row.map(|w| w as u8);
            CrcTable::Crc8 {
                zero: zero.map(|w| w as u8),
                rows: rows().map(narrow).collect(),
            }
        })
    }

    /// The CRC of `data` (exactly the table's length) for a counter of this `parity` (0 or 1).
    #[inline]
    pub(super) fn crc(&self, data: &[u8], parity: usize) -> u16 {
        match self {
            CrcTable::Crc8 { zero, rows } => {
                let mut c = zero[parity & 1];
                for (row, &b) in rows.iter().zip(data) {
                    c ^= row[usize::from(b)];
                }
                u16::from(c)
            }
            CrcTable::Crc16 { zero, rows } => {
                let mut c = zero[parity & 1];
                for (row, &b) in rows.iter().zip(data) {
                    c ^= row[usize::from(b)];
                }
                c
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use crate::{CanFrame, Database, E2eLayout, E2eProfile};

    /// The table gives the byte-at-a-time CRC on every message of both databases under every
    /// profile it fits, for random frames of both counter parities.
    #[test]
    fn the_table_is_the_byte_at_a_time_crc() {
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut random = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut checked = 0;
        for file in ["wipcar.dbc", "fixtures/e2e_profiles.dbc"] {
            let db = Database::from_path(format!("{}/{file}", env!("CARGO_MANIFEST_DIR"))).unwrap();
            for codec in db.messages() {
                for (name, profile) in E2eProfile::ALL {
                    let Ok(layout) = E2eLayout::with_profile(codec, profile, Some(0x0123)) else {
                        continue;
                    };
                    assert!(layout.table.is_some(), "{} {name}", codec.name());
                    for _ in 0..500 {
                        let bytes = random().to_le_bytes();
                        let frame = CanFrame::new(codec.id(), &bytes[..codec.len()]).unwrap();
                        let data = &frame.padded_data()[..frame.len()];
                        let parity = usize::from(layout.counter(&frame) & 1);
                        assert_eq!(
                            layout.compute_crc(&frame),
                            layout.digest_crc(data, parity),
                            "{} {name} {bytes:02X?}",
                            codec.name()
                        );
                    }
                    checked += 1;
                }
            }
        }
        // wipcar.dbc's 8 messages under wipcar and p01a/b, the fixtures' under theirs.
        assert!(checked >= 20, "{checked} layouts checked");
    }
}
