//! Property tests: encode -> decode returns the physical values for every signal of
//! wipcar.dbc and of the fixture DBCs (Motorola, signed, float, extended ids, multiplexing).
#![allow(clippy::unwrap_used)]

mod common;

use common::{physical, pick_raw, tolerance};
use proptest::prelude::*;
use wipcar_dbc::{MessageCodec, Multiplex, ValueKind};

/// Builds values for `codec` from arbitrary numbers; returns (values, mux selection).
fn values_for(codec: &MessageCodec, xs: &[u64], floats: &[f64], mux_pick: usize) -> Vec<f64> {
    let mux_values: Vec<u64> = {
        let mut v: Vec<u64> = codec
            .signals()
            .iter()
            .filter_map(|s| match s.multiplex() {
                Multiplex::Multiplexed(k) => Some(k),
                _ => None,
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    codec
        .signals()
        .iter()
        .enumerate()
        .map(|(i, s)| match s.kind() {
            _ if s.multiplex() == Multiplex::Multiplexor && !mux_values.is_empty() => {
                physical(s, i128::from(mux_values[mux_pick % mux_values.len()]))
            }
            ValueKind::Float32 => {
                // An f32 raw value, kept inside the DBC range.
                let raw = floats[i] as f32;
                let raw = if raw.is_finite() { raw } else { 0.0 };
                let v = f64::from(raw) * s.factor() + s.offset();
                match (s.minimum(), s.maximum()) {
                    (Some(lo), Some(hi)) if !(lo..=hi).contains(&v) => s.offset(),
                    _ => v,
                }
            }
            ValueKind::Float64 => {
                let v = floats[i] * s.factor() + s.offset();
                match (s.minimum(), s.maximum()) {
                    (Some(lo), Some(hi)) if !(lo..=hi).contains(&v) => s.offset(),
                    _ => v,
                }
            }
            _ => physical(s, pick_raw(s, xs[i])),
        })
        .collect()
}

fn check_roundtrip(codec: &MessageCodec, values: &[f64]) -> Result<(), TestCaseError> {
    let frame = codec
        .encode(values)
        .map_err(|e| TestCaseError::fail(format!("encode: {e}")))?;
    prop_assert_eq!(frame.len(), codec.len());
    prop_assert_eq!(frame.id(), codec.id());
    let mut out = vec![0.0; codec.signal_count()];
    codec.decode(&frame, &mut out).unwrap();
    for (i, s) in codec.signals().iter().enumerate() {
        if !codec.signal_is_active(i, &out) {
            prop_assert!(
                out[i].is_nan(),
                "{}.{} inactive but decoded",
                codec.name(),
                s.name()
            );
            continue;
        }
        let want = values[i];
        prop_assert!(
            (out[i] - want).abs() <= tolerance(s, want),
            "{}.{}: encoded {want}, decoded {}",
            codec.name(),
            s.name(),
            out[i]
        );
        // Integer signals up to 53 bits: the raw bits are exactly the scaled value.
        if matches!(s.kind(), ValueKind::Unsigned | ValueKind::Signed) && s.bit_len() <= 53 {
            let raw = codec.decode_raw(&frame, i).unwrap();
            let expect = ((want - s.offset()) / s.factor()).round() as i64;
            let mask = if s.bit_len() == 64 {
                u64::MAX
            } else {
                (1u64 << s.bit_len()) - 1
            };
            prop_assert_eq!(
                raw,
                expect as u64 & mask,
                "{}.{} raw bits",
                codec.name(),
                s.name()
            );
        }
        prop_assert_eq!(
            codec.decode_signal(&frame, i).unwrap().to_bits(),
            out[i].to_bits()
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Every message of every DBC: arbitrary in-range values survive encode -> decode.
    #[test]
    fn every_signal_roundtrips(
        xs in prop::collection::vec(prop_oneof![Just(0u64), Just(u64::MAX), any::<u64>()], 16),
        floats in prop::collection::vec(
            prop_oneof![Just(0.0f64), Just(-1.5f64), -1.0e6f64..1.0e6, any::<f64>().prop_filter("finite", |f| f.is_finite())], 16),
        mux_pick in 0usize..8,
    ) {
        for (name, db) in common::cached() {
            for codec in db.messages() {
                prop_assert!(codec.signal_count() <= 16, "{name}: raise the vector sizes");
                let values = values_for(codec, &xs, &floats, mux_pick);
                check_roundtrip(codec, &values)?;
            }
        }
    }

    /// Every signal alone at an arbitrary in-range value, all others at their initial value:
    /// no signal disturbs another's bits.
    #[test]
    fn signals_do_not_disturb_each_other(x in any::<u64>()) {
        for (_, db) in common::cached() {
            for codec in db.messages() {
                for (i, s) in codec.signals().iter().enumerate() {
                    if matches!(s.kind(), ValueKind::Float32 | ValueKind::Float64) { continue; }
                    let mut values = codec.initial_values();
                    values[i] = physical(s, pick_raw(s, x));
                    if codec.encode(&values).is_err() {
                        // A multiplexor value that selects no group: refused, checked elsewhere.
                        prop_assert_eq!(s.multiplex(), Multiplex::Multiplexor);
                        continue;
                    }
                    check_roundtrip(codec, &values)?;
                }
            }
        }
    }
}
