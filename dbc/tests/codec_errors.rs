//! Decode refuses wrong frames (and counts them); encode refuses out-of-range values naming the
//! message and the signal; value tables and multiplexing behave as cantools does.
#![allow(clippy::unwrap_used)]

mod common;

use wipcar_dbc::{CanFrame, CanId, DecodeError, EncodeError, Multiplex};

#[test]
fn short_and_long_frames_are_errors_and_counted() {
    let db = common::wipcar();
    let m = db.message("IMU_TILT").unwrap();
    let mut out = vec![7.0; m.signal_count()];
    for len in [0usize, 1, 7] {
        let f = CanFrame::new(m.id(), &[0u8; 8][..len]).unwrap();
        let e = m.decode(&f, &mut out).unwrap_err();
        assert_eq!(
            e,
            DecodeError::Length {
                message: "IMU_TILT".into(),
                expected: 8,
                actual: len
            }
        );
        assert_eq!(
            e.to_string(),
            format!("message IMU_TILT: frame has {len} data bytes, the DBC says 8")
        );
    }
    assert!(out.iter().all(|&v| v == 7.0), "output untouched on error");
    assert_eq!(m.decode_errors(), 3);
    // A too-long frame for a shorter message of a fixture.
    let (_, fx) = common::fixtures().remove(0);
    let short = fx.message("MOTO_SHORT").unwrap();
    let f = CanFrame::new(short.id(), &[1, 2, 3, 4]).unwrap();
    assert!(matches!(
        short.decode(&f, &mut out),
        Err(DecodeError::Length {
            expected: 3,
            actual: 4,
            ..
        })
    ));
    // Clones share the counter; the database sums all codecs and unknown ids.
    let clone = m.clone();
    let wrong = CanFrame::new(CanId::Standard(0x081), &[0; 8]).unwrap();
    assert!(matches!(
        clone.decode(&wrong, &mut out),
        Err(DecodeError::WrongId { .. })
    ));
    assert_eq!(m.decode_errors(), 4);
    let unknown = CanFrame::new(CanId::Standard(0x7FF), &[0; 8]).unwrap();
    assert_eq!(
        db.decode(&unknown, &mut out),
        Err(DecodeError::UnknownId(CanId::Standard(0x7FF)))
    );
    let ext = CanFrame::new(CanId::Extended(0x080), &[0; 8]).unwrap();
    assert!(
        db.decode(&ext, &mut out).is_err(),
        "extended 0x080 is not standard 0x080"
    );
    assert_eq!(db.unknown_id_frames(), 2);
    assert_eq!(db.decode_errors(), 6);
    let ok = m.encode(&m.initial_values()).unwrap();
    assert_eq!(
        db.decode(&ok, &mut out),
        Ok(db.message_index("IMU_TILT").unwrap())
    );
    let mut small = [0.0; 2];
    assert!(matches!(
        m.decode(&ok, &mut small),
        Err(DecodeError::BufferTooSmall {
            expected: 6,
            actual: 2,
            ..
        })
    ));
    assert!(matches!(
        m.decode_signal(&ok, 99),
        Err(DecodeError::NoSuchSignal {
            index: 99,
            count: 6,
            ..
        })
    ));
}

#[test]
fn out_of_range_values_are_refused_naming_the_signal() {
    let db = common::wipcar();
    let m = db.message("WHEEL_L_CMD").unwrap();
    let t = m.signal_index("TORQUE_REQ").unwrap();
    let mut v = m.initial_values();
    for ok in [-300.0, 300.0, 300.0 + 0.01 * 1e-7, 0.004, -299.995] {
        v[t] = ok;
        assert!(m.encode(&v).is_ok(), "{ok}");
    }
    v[t] = 300.01;
    let e = m.encode(&v).unwrap_err();
    assert_eq!(
        e.to_string(),
        "message WHEEL_L_CMD: signal TORQUE_REQ = 300.01 is out of range [-300, 300]"
    );
    v[t] = f64::NAN;
    assert!(matches!(m.encode(&v), Err(EncodeError::NotFinite { .. })));
    v[t] = 0.0;
    v[m.signal_index("MODE").unwrap()] = 2.0;
    let e = m.encode(&v).unwrap_err();
    assert!(e.to_string().contains("signal MODE = 2"), "{e}");
    assert!(matches!(
        m.encode(&v[..3]),
        Err(EncodeError::ValueCount {
            expected: 4,
            actual: 3,
            ..
        })
    ));

    // What the bits cannot carry: ACCEL_PEDAL is 10 bits of 0.001 but limited to [0, 1] by the
    // DBC; SPEED_REF is limited by its 16 signed bits.
    let g = db.message("GW_STATE").unwrap();
    let s = g.signal_index("SPEED_REF").unwrap();
    let mut v = g.initial_values();
    v[s] = 32.7675;
    let e = g.encode(&v).unwrap_err();
    assert!(
        e.to_string()
            .contains("SPEED_REF = 32.7675 is out of range [-32.768, 32.767]"),
        "{e}"
    );
}

#[test]
fn value_table_entries_encode_outside_the_range_like_cantools() {
    let (_, fx) = common::fixtures().remove(1);
    let m = fx.message("SIGNED").unwrap();
    let u7 = m.signal_index("U7").unwrap();
    let sig = m.signal(u7).unwrap();
    assert_eq!(sig.value_of("SNA"), Some(127.0));
    let mut v = m.initial_values();
    v[u7] = 127.0;
    let f = m.encode(&v).unwrap();
    assert_eq!(m.decode_signal(&f, u7).unwrap(), 127.0);
    v[u7] = 120.0;
    assert!(
        m.encode(&v).is_err(),
        "120 is neither in [0, 100] nor in the table"
    );
}

#[test]
fn multiplexed_signals_decode_only_when_selected() {
    let (_, fx) = common::fixtures().remove(2);
    let m = fx.message("MUX_MSG").unwrap();
    let mux = m.multiplexor().unwrap();
    assert_eq!(m.signal(mux).unwrap().multiplex(), Multiplex::Multiplexor);
    let i = |n: &str| m.signal_index(n).unwrap();
    let mut v = m.initial_values();
    v[mux] = 1.0;
    v[i("COMMON")] = 200.0;
    v[i("B0")] = -5.0;
    v[i("B1")] = 4660.0;
    v[i("A0")] = 1.0e9; // not selected: ignored, not range checked
    let f = m.encode(&v).unwrap();
    let mut out = vec![0.0; m.signal_count()];
    m.decode(&f, &mut out).unwrap();
    assert_eq!(out[mux], 1.0);
    assert_eq!(out[i("COMMON")], 200.0);
    assert_eq!(out[i("B0")], -5.0);
    assert_eq!(out[i("B1")], 4660.0);
    for n in ["A0", "A1", "C0"] {
        assert!(out[i(n)].is_nan(), "{n} inactive");
        assert!(!m.signal_is_active(i(n), &out));
    }
    assert!(m.signal_is_active(i("B0"), &out));
    // Byte 2 is B0 (signed 8), bytes 3..4 are B1 big endian.
    assert_eq!(&f.data()[..5], &[1, 200, 0xFB, 0x12, 0x34]);
    v[mux] = 3.0; // above the DBC range [0|2]
    assert!(m.encode(&v).is_err());

    let e = fx.message("EXT_MUX").unwrap();
    assert_eq!(e.id(), CanId::Extended(0x0CF0_0400));
    let mut v = e.initial_values();
    v[e.multiplexor().unwrap()] = 4.0; // in range [0|15] but no m4 group
    assert!(matches!(
        e.encode(&v),
        Err(EncodeError::UnknownMultiplex { value: 4, .. })
    ));
    // A frame selecting no group still decodes the plain signals.
    let f = CanFrame::new(e.id(), &[0x40, 1, 2, 3, 0, 0, 0, 0]).unwrap();
    let mut out = vec![0.0; e.signal_count()];
    e.decode(&f, &mut out).unwrap();
    assert_eq!(out[e.signal_index("SEL").unwrap()], 4.0);
    assert_eq!(out[e.signal_index("TAIL").unwrap()], 3.0);
    assert!(out[e.signal_index("V0").unwrap()].is_nan());
}

#[test]
fn standard_and_extended_ids_with_the_same_number_are_distinct() {
    let (_, fx) = common::fixtures().remove(2);
    let s = fx.message_by_id(CanId::Standard(1)).unwrap();
    let x = fx.message_by_id(CanId::Extended(1)).unwrap();
    assert_eq!((s.name(), x.name()), ("STD_ONE", "EXT_ONE"));
    assert_eq!(
        fx.message("EXT_MAX").unwrap().id(),
        CanId::Extended(0x1FFF_FFFF)
    );
    assert_eq!(
        fx.message("EXT_STATUS").unwrap().id(),
        CanId::Extended(0x18DA_F115)
    );
}

#[test]
fn a_range_the_bits_cannot_reach_loads_but_nothing_encodes() {
    // Found by the mutation fuzzer: initial_values used to panic here.
    let db = wipcar_dbc::Database::from_str(
        "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 1 M: 1 A\n SG_ S : 0|8@1+ (1,0) [-300|-100] \"\" A\n",
    )
    .unwrap();
    let m = db.message("M").unwrap();
    let v = m.initial_values();
    let e = m.encode(&v).unwrap_err();
    assert!(e.to_string().contains("signal S = -300"), "{e}");
    let f = CanFrame::new(m.id(), &[200]).unwrap();
    assert_eq!(
        m.decode_signal(&f, 0).unwrap(),
        200.0,
        "decoding still works"
    );
}
