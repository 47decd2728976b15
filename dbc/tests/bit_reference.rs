//! The compiled bit extraction/insertion against a reference that walks the DBC bit numbering
//! bit by bit (Intel: LSB first upward; Motorola: MSB first, sawtooth), for random layouts
//! and payloads.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use wipcar_dbc::{CanFrame, Database};

/// Bit positions (byte * 8 + bit) of a signal, from the most significant to the least.
fn positions(start: u64, len: u64, motorola: bool) -> Vec<u64> {
    if motorola {
        let mut p = start;
        let mut v = Vec::new();
        for _ in 0..len {
            v.push(p);
            p = if p.is_multiple_of(8) { p + 15 } else { p - 1 };
        }
        v
    } else {
        (0..len).rev().map(|i| start + i).collect()
    }
}

fn reference_extract(data: &[u8; 8], pos: &[u64]) -> u64 {
    pos.iter().fold(0u64, |acc, &p| {
        (acc << 1) | u64::from((data[(p / 8) as usize] >> (p % 8)) & 1)
    })
}

fn layout() -> impl Strategy<Value = (u64, u64, bool)> {
    (any::<bool>(), 0u64..64, 1u64..=64).prop_filter_map("fits 8 bytes", |(m, start, len)| {
        let fits = if m {
            (start / 8) * 8 + 7 - (start % 8) + len <= 64
        } else {
            start + len <= 64
        };
        fits.then_some((start, len, m))
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn extraction_and_insertion_match_the_bitwise_reference(
        (start, len, motorola) in layout(),
        data in any::<[u8; 8]>(),
        raw in any::<u64>(),
    ) {
        let text = format!(
            "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 1 M: 8 A\n SG_ S : {start}|{len}@{}+ (1,0) [0|0] \"\" A\n",
            if motorola { 0 } else { 1 }
        );
        let db = Database::from_str(&text).unwrap();
        let m = db.message("M").unwrap();
        let pos = positions(start, len, motorola);
        let f = CanFrame::new(m.id(), &data).unwrap();
        prop_assert_eq!(m.decode_raw(&f, 0).unwrap(), reference_extract(&data, &pos));

        // Insert a raw value (kept exact in f64: at most 53 significant bits).
        let mask = if len == 64 { u64::MAX } else { (1u64 << len) - 1 };
        let raw = (raw & mask) >> len.saturating_sub(53);
        let g = m.encode(&[raw as f64]).unwrap();
        let bytes: [u8; 8] = g.data().try_into().unwrap();
        prop_assert_eq!(reference_extract(&bytes, &pos), raw);
        // No bit outside the signal is set.
        let mut outside = bytes;
        for &p in &pos {
            outside[(p / 8) as usize] &= !(1 << (p % 8));
        }
        prop_assert_eq!(outside, [0u8; 8]);
    }
}
