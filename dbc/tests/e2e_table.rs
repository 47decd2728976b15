//! E2E receiver: a table of counter/CRC sequences (repeat, jump, wrap 14 -> 0, counter 15, bad
//! CRC, wrong length/id, Data ID masquerade, silence/timeout) with the expected check result
//! and state after each step, with the default configuration.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use wipcar_dbc::{
    CanFrame, CanId, E2eCheck, E2eConfig, E2eLayout, E2eReceiver, E2eSender, E2eState, LookupError,
    MessageCodec,
};

use E2eCheck::{Ok as OK, Repeated as REP, WrongCrc as CRC, WrongSequence as SEQ};
use E2eState::{Init, Invalid, NoData, Valid};

enum Step {
    /// A frame at t [us] with this counter; `good_crc` false flips a CRC bit.
    Frame { t: u64, counter: u8, good_crc: bool },
    /// A frame of the right id but 7 bytes.
    Short { t: u64 },
    /// Time passes: `poll` at t [us].
    Poll { t: u64 },
}
use Step::*;

fn f(t_ms: u64, counter: u8) -> Step {
    Frame {
        t: t_ms * 1000,
        counter,
        good_crc: true,
    }
}
fn bad(t_ms: u64, counter: u8) -> Step {
    Frame {
        t: t_ms * 1000,
        counter,
        good_crc: false,
    }
}

fn frame(codec: &MessageCodec, layout: &E2eLayout, counter: u8, good_crc: bool) -> CanFrame {
    let mut values = codec.initial_values();
    values[codec.signal_index("TILT").unwrap()] = f64::from(counter) * 0.01;
    let mut fr = codec.encode(&values).unwrap();
    layout.write_counter(&mut fr, counter).unwrap();
    layout.write_crc(&mut fr).unwrap();
    if !good_crc {
        fr.data_mut()[0] ^= 0x01;
    }
    fr
}

#[test]
fn e2e_state_machine_table() {
    let db = common::wipcar();
    let codec = db.message("IMU_TILT").unwrap().clone();
    let layout = E2eLayout::from_codec(&codec).unwrap();
    let mut rx = E2eReceiver::new(&codec, E2eConfig::default()).unwrap();
    assert_eq!(rx.timeout(), Duration::from_millis(10), "2 ms cycle x 5");
    assert_eq!(rx.state(), NoData);

    // (step, expected check (None for a poll), expected state, expected timed_out)
    let table: Vec<(Step, Option<E2eCheck>, E2eState, bool)> = vec![
        (bad(0, 0), Some(CRC), NoData, false), // garbage before any data: still NoData
        (f(0, 0), Some(OK), Init, false),      // first frame synchronises
        (f(2, 1), Some(OK), Valid, false),     // 2 OKs in Init -> Valid
        (f(4, 2), Some(OK), Valid, false),
        (f(6, 2), Some(REP), Valid, false), // repeat: neither OK nor error
        (f(8, 3), Some(OK), Valid, false),
        (f(10, 5), Some(SEQ), Valid, false), // jump (one lost): 1 error tolerated
        (f(12, 6), Some(OK), Valid, false),  // resynchronised on 5
        (bad(14, 7), Some(CRC), Invalid, false), // 2nd error in window of 3 -> Invalid
        (f(16, 7), Some(OK), Invalid, false), // needs 3 OKs and no error in the window
        (f(18, 8), Some(OK), Invalid, false),
        (f(20, 9), Some(OK), Valid, false),
        (f(22, 10), Some(OK), Valid, false),
        (f(24, 11), Some(OK), Valid, false),
        (f(26, 12), Some(OK), Valid, false),
        (f(28, 13), Some(OK), Valid, false),
        (f(30, 14), Some(OK), Valid, false),
        (f(32, 0), Some(OK), Valid, false), // wrap 14 -> 0 is a step of 1
        (f(34, 15), Some(SEQ), Valid, false), // 15 is never sent
        (f(36, 1), Some(OK), Valid, false), // 15 did not move the reference (0)
        (Short { t: 38_000 }, Some(CRC), Invalid, false), // 7 bytes: error; window [SEQ, OK, CRC]
        (f(38, 1), Some(REP), Invalid, false), // window [OK, CRC, REP]
        (f(40, 2), Some(OK), Invalid, false), // [CRC, REP, OK]
        (f(42, 3), Some(OK), Invalid, false), // [REP, OK, OK]: 2 OKs < 3
        (f(44, 4), Some(OK), Valid, false),
        (Poll { t: 54_000 }, None, Valid, false), // silence: 10 ms since last OK, not more
        (Poll { t: 54_001 }, None, Invalid, true), // > 10 ms: timed out
        (bad(60, 5), Some(CRC), Invalid, true),   // bad frames do not end the timeout
        (f(62, 9), Some(OK), Init, false),        // any counter after a timeout: resync, Init
        (f(64, 10), Some(OK), Valid, false),
        (f(66, 12), Some(SEQ), Valid, false),
        (f(68, 13), Some(OK), Valid, false),
        (f(70, 13), Some(REP), Valid, false),
        (f(72, 13), Some(REP), Valid, false), // window [OK, REP, REP]
        (f(74, 13), Some(REP), Invalid, false), // stuck sender: no OK in the window
    ];
    for (n, (step, check, state, timed_out)) in table.into_iter().enumerate() {
        let (got, t) = match step {
            Frame {
                t,
                counter,
                good_crc,
            } => {
                let fr = frame(&codec, &layout, counter, good_crc);
                (Some(rx.check(&fr, Duration::from_micros(t))), t)
            }
            Short { t } => {
                let full = frame(&codec, &layout, 0, true);
                let fr = CanFrame::new(codec.id(), &full.data()[..7]).unwrap();
                (Some(rx.check(&fr, Duration::from_micros(t))), t)
            }
            Poll { t } => {
                rx.poll(Duration::from_micros(t));
                (None, t)
            }
        };
        assert_eq!(got, check, "step {n}: check");
        assert_eq!(rx.state(), state, "step {n}: state");
        assert_eq!(rx.timed_out(), timed_out, "step {n}: timed_out");
        assert_eq!(
            rx.is_valid(Duration::from_micros(t)),
            state == Valid,
            "step {n}: is_valid"
        );
    }
    let s = rx.stats();
    assert_eq!(
        (s.ok, s.repeated, s.wrong_sequence, s.wrong_crc, s.timeouts),
        (21, 5, 3, 4, 1)
    );
}

#[test]
fn is_valid_sees_a_timeout_without_poll() {
    let db = common::wipcar();
    let codec = db.message("PEDALS").unwrap();
    let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
    assert_eq!(rx.timeout(), Duration::from_millis(100), "20 ms cycle x 5");
    let mut tx = E2eSender::new(codec).unwrap();
    for i in 0..3u64 {
        let mut fr = codec.encode(&codec.initial_values()).unwrap();
        tx.protect(&mut fr).unwrap();
        assert_eq!(rx.check(&fr, Duration::from_millis(20 * i)), OK);
    }
    assert!(rx.is_valid(Duration::from_millis(140)));
    assert!(!rx.is_valid(Duration::from_millis(141)));
    assert_eq!(rx.state(), Valid, "is_valid does not change the state");
    assert_eq!(
        rx.age(Duration::from_millis(141)),
        Some(Duration::from_millis(101))
    );
    assert_eq!(rx.poll(Duration::from_millis(141)), Invalid);
}

#[test]
fn data_id_stops_a_frame_of_another_message() {
    // IMU_YAW and IMU_TILT share the layout; a correctly protected IMU_YAW payload sent with
    // IMU_TILT's id fails because the Data ID is part of the CRC.
    let db = common::wipcar();
    let yaw = db.message("IMU_YAW").unwrap();
    let tilt = db.message("IMU_TILT").unwrap();
    let mut tx = E2eSender::new(yaw).unwrap();
    let mut rx = E2eReceiver::new(tilt, E2eConfig::default()).unwrap();
    let mut masquerade = 0;
    for i in 0..15u64 {
        let mut fr = yaw.encode(&yaw.initial_values()).unwrap();
        tx.protect(&mut fr).unwrap();
        let as_tilt = CanFrame::new(tilt.id(), fr.data()).unwrap();
        if rx.check(&as_tilt, Duration::from_millis(2 * i)) == CRC {
            masquerade += 1;
        }
        // And a frame of the wrong id is always refused.
        assert_eq!(rx.check(&fr, Duration::from_millis(2 * i)), CRC);
    }
    assert_eq!(masquerade, 15);
    assert_eq!(rx.state(), NoData);
}

#[test]
fn sender_counts_0_to_14_and_receiver_accepts_every_frame() {
    let db = common::wipcar();
    for codec in db.messages() {
        let mut tx = E2eSender::new(codec).unwrap();
        let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
        let cycle = codec.cycle_time().unwrap();
        let layout = tx.layout().unwrap().clone();
        for i in 0..100u32 {
            let mut fr = codec.encode(&codec.initial_values()).unwrap();
            let c = tx.protect(&mut fr).unwrap().unwrap();
            assert_eq!(u32::from(c), i % 15, "{}", codec.name());
            assert_eq!(layout.counter(&fr), c);
            assert_eq!(layout.checksum(&fr), layout.compute_crc(&fr));
            assert_eq!(rx.check(&fr, cycle * i), OK, "{} frame {i}", codec.name());
            if i >= 1 {
                assert_eq!(rx.state(), Valid);
            }
        }
        // Decoding the protected frame gives the counter as a signal too.
        let mut fr = codec.encode(&codec.initial_values()).unwrap();
        tx.set_next_counter(9);
        tx.protect(&mut fr).unwrap();
        let mut out = vec![0.0; codec.signal_count()];
        codec.decode(&fr, &mut out).unwrap();
        assert_eq!(out[codec.signal_index("COUNTER").unwrap()], 9.0);
        assert_eq!(
            out[codec.signal_index("CHECKSUM").unwrap()],
            f64::from(fr.data()[0])
        );
    }
}

#[test]
fn configuration_is_checked() {
    let db = common::wipcar();
    let codec = db.message("IMU_TILT").unwrap();
    let lenient = E2eConfig {
        max_delta_counter: 2,
        ..E2eConfig::default()
    };
    let mut rx = E2eReceiver::new(codec, lenient).unwrap();
    let layout = E2eLayout::from_codec(codec).unwrap();
    assert_eq!(
        rx.check(&frame(codec, &layout, 3, true), Duration::ZERO),
        OK
    );
    assert_eq!(
        rx.check(&frame(codec, &layout, 5, true), Duration::from_millis(2)),
        OK
    );
    assert_eq!(
        rx.check(&frame(codec, &layout, 8, true), Duration::from_millis(4)),
        SEQ
    );

    let explicit = E2eConfig {
        timeout: Some(Duration::from_millis(50)),
        ..E2eConfig::default()
    };
    assert_eq!(
        E2eReceiver::new(codec, explicit).unwrap().timeout(),
        Duration::from_millis(50)
    );
    for bad in [
        E2eConfig {
            window_size: 0,
            ..E2eConfig::default()
        },
        E2eConfig {
            window_size: 17,
            ..E2eConfig::default()
        },
        E2eConfig {
            max_delta_counter: 0,
            ..E2eConfig::default()
        },
        E2eConfig {
            max_delta_counter: 15,
            ..E2eConfig::default()
        },
        E2eConfig {
            min_ok_invalid: 4,
            ..E2eConfig::default()
        },
        E2eConfig {
            timeout: Some(Duration::ZERO),
            ..E2eConfig::default()
        },
    ] {
        let e = E2eReceiver::new(codec, bad).unwrap_err();
        assert!(matches!(e, LookupError::InvalidE2eConfig { .. }), "{e}");
        assert!(e.to_string().contains("IMU_TILT"), "{e}");
    }
}

#[test]
fn messages_without_e2e_fields_are_refused_by_name() {
    let (_, db) = common::fixtures().remove(0);
    let codec = &db.messages()[0];
    let e = E2eSender::new(codec).unwrap_err();
    assert_eq!(
        e,
        LookupError::NotE2e {
            message: codec.name().into(),
            reason: "profile wipcar: no CHECKSUM signal".into()
        }
    );
    // A wrong frame handed to the sender is refused, not mis-protected.
    let db = common::wipcar();
    let mut tx = E2eSender::new(db.message("PEDALS").unwrap()).unwrap();
    let mut other = CanFrame::new(CanId::Standard(0x201), &[0; 8]).unwrap();
    assert!(tx.protect(&mut other).is_err());
    assert_eq!(
        tx.next_counter(),
        0,
        "a refused frame does not use a counter"
    );
}

#[test]
fn monitor_is_can_valid_only_while_every_message_is() {
    let db = common::wipcar();
    let names = ["IMU_TILT", "IMU_YAW", "WHEEL_L_STATUS"];
    let mut mon = wipcar_dbc::E2eMonitor::new(&db, &names, E2eConfig::default()).unwrap();
    let mut txs: Vec<(MessageCodec, E2eSender)> = names
        .iter()
        .map(|n| {
            let c = db.message(n).unwrap().clone();
            let s = E2eSender::new(&c).unwrap();
            (c, s)
        })
        .collect();
    let mut send = |mon: &mut wipcar_dbc::E2eMonitor, which: &[usize], t: Duration| {
        for &i in which {
            let (c, tx) = &mut txs[i];
            let mut f = c.encode(&c.initial_values()).unwrap();
            tx.protect(&mut f).unwrap();
            assert_eq!(mon.check(&f, t), Some((i, OK)));
        }
    };
    assert!(!mon.can_valid(Duration::ZERO), "nothing received yet");
    send(&mut mon, &[0, 1, 2], Duration::from_millis(0));
    send(&mut mon, &[0, 1, 2], Duration::from_millis(2));
    assert!(mon.can_valid(Duration::from_millis(2)));
    // WHEEL_L_STATUS falls silent: after 10 ms the whole set is no longer valid.
    for k in 2..10u64 {
        send(&mut mon, &[0, 1], Duration::from_millis(2 * k));
    }
    assert!(mon.can_valid(Duration::from_millis(12)));
    assert!(!mon.can_valid(Duration::from_millis(13)));
    mon.poll(Duration::from_millis(13));
    assert!(mon.receiver(2).unwrap().timed_out());
    assert_eq!(mon.receiver(0).unwrap().state(), Valid);
    let other = CanFrame::new(CanId::Standard(0x200), &[0; 8]).unwrap();
    assert_eq!(mon.check(&other, Duration::from_millis(14)), None);
    assert!(wipcar_dbc::E2eMonitor::new(&db, &["NOPE"], E2eConfig::default()).is_err());
}

/// Golden vectors of the AUTOSAR profiles, computed with autosar-e2e 1.0.0 (the Python binding
/// of an implementation of AUTOSAR's E2E library, MIT; `e2e_p01_protect` with DataIDMode BOTH /
/// ALT / NIBBLE and `e2e_p05_protect`, each at the header offset of the message) on
/// dbc/fixtures/e2e_profiles.dbc's messages and their E2EDataID: (message, profile, counter,
/// the frame before, the frame protected). CI cross-checks random frames against autosar-e2e
/// and cantools as well (tests/python/e2e_profiles_crosscheck.py).
const GOLDEN: &[(&str, &str, u8, &str, &str)] = &[
    (
        "P01_HEAD",
        "p01a",
        0,
        "0040CA182530BB1D",
        "8640CA182530BB1D",
    ),
    (
        "P01_HEAD",
        "p01a",
        1,
        "00112CDED6237B2E",
        "9E112CDED6237B2E",
    ),
    (
        "P01_HEAD",
        "p01a",
        7,
        "00173F721FCB1971",
        "ED173F721FCB1971",
    ),
    (
        "P01_HEAD",
        "p01a",
        14,
        "004E94D6493C9D5C",
        "224E94D6493C9D5C",
    ),
    ("P01_MID", "p01a", 0, "3460BE00201E69FE", "3460BEB0201E69FE"),
    ("P01_MID", "p01a", 1, "DAA0EE00B1997F5C", "DAA0EE7DB1997F5C"),
    ("P01_MID", "p01a", 7, "7C299900A7E59325", "7C2999B4A7E59325"),
    (
        "P01_MID",
        "p01a",
        14,
        "3CD654004EFAD714",
        "3CD654934EFAD714",
    ),
    (
        "P01_HEAD",
        "p01b",
        0,
        "00A0AEB3FEE9232F",
        "0CA0AEB3FEE9232F",
    ),
    (
        "P01_HEAD",
        "p01b",
        1,
        "00F1211F9EE491C5",
        "49F1211F9EE491C5",
    ),
    (
        "P01_HEAD",
        "p01b",
        7,
        "0007ECB5563BFC1E",
        "5B07ECB5563BFC1E",
    ),
    (
        "P01_HEAD",
        "p01b",
        14,
        "009E427ECBC8FE29",
        "F99E427ECBC8FE29",
    ),
    ("P01_MID", "p01b", 0, "55E5CD0040DC8ED4", "55E5CD4540DC8ED4"),
    ("P01_MID", "p01b", 1, "B7C27600215A4D76", "B7C276F0215A4D76"),
    ("P01_MID", "p01b", 7, "7706F8008790024A", "7706F8698790024A"),
    (
        "P01_MID",
        "p01b",
        14,
        "D6BDA3001EE9C8CB",
        "D6BDA3C91EE9C8CB",
    ),
    (
        "P01_HEAD",
        "p01c",
        0,
        "000035F6CD1F6122",
        "B91035F6CD1F6122",
    ),
    (
        "P01_HEAD",
        "p01c",
        1,
        "00015338AE1A3400",
        "D0115338AE1A3400",
    ),
    (
        "P01_HEAD",
        "p01c",
        7,
        "0007BA0D246AC04C",
        "E117BA0D246AC04C",
    ),
    (
        "P01_HEAD",
        "p01c",
        14,
        "000EBAF23E3BF9EE",
        "A41EBAF23E3BF9EE",
    ),
    ("P01_MID", "p01c", 0, "F5F79F000034AF87", "F5F79FFA8034AF87"),
    ("P01_MID", "p01c", 1, "F5520B00014B0D98", "F5520B48814B0D98"),
    ("P01_MID", "p01c", 7, "2E85BB000772A872", "2E85BBE38772A872"),
    (
        "P01_MID",
        "p01c",
        14,
        "637ACD000EFCB60E",
        "637ACD558EFCB60E",
    ),
    ("P05_HEAD", "p05", 0, "0000008463B0E4B2", "61C1008463B0E4B2"),
    ("P05_HEAD", "p05", 1, "0000013474F064AC", "3132013474F064AC"),
    (
        "P05_HEAD",
        "p05",
        200,
        "0000C8F5B02B3DC6",
        "7717C8F5B02B3DC6",
    ),
    (
        "P05_HEAD",
        "p05",
        255,
        "0000FFDEAA2CCAED",
        "6FF0FFDEAA2CCAED",
    ),
    ("P05_MID", "p05", 0, "CD2B0000000E4DEE", "CD2BD90E000E4DEE"),
    ("P05_MID", "p05", 1, "4AF20000010A0734", "4AF22636010A0734"),
    (
        "P05_MID",
        "p05",
        200,
        "47DE0000C8806C95",
        "47DE1203C8806C95",
    ),
    (
        "P05_MID",
        "p05",
        255,
        "7BA60000FF1FB5EA",
        "7BA64648FF1FB5EA",
    ),
];

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn profiles_db() -> wipcar_dbc::Database {
    wipcar_dbc::Database::from_path(common::path("fixtures/e2e_profiles.dbc")).unwrap()
}

#[test]
fn autosar_profiles_match_their_golden_vectors_both_ways() {
    let db = profiles_db();
    for &(message, profile, counter, before, after) in GOLDEN {
        let codec = db.message(message).unwrap();
        let profile: wipcar_dbc::E2eProfile = profile.parse().unwrap();
        let layout = E2eLayout::with_profile(codec, profile, None).unwrap();
        let mut tx = E2eSender::with_layout(layout.clone());
        tx.set_next_counter(counter);
        let mut frame = CanFrame::new(codec.id(), &unhex(before)).unwrap();
        assert_eq!(tx.protect(&mut frame).unwrap(), Some(counter));
        assert_eq!(
            frame.data(),
            unhex(after).as_slice(),
            "{message} {profile} counter {counter}"
        );
        // The receiver accepts the vector, and refuses it with any one bit flipped.
        assert!(layout.verify(&frame), "{message} {profile} {counter}");
        for bit in 0..64 {
            let mut d = unhex(after);
            d[bit / 8] ^= 1 << (bit % 8);
            let flipped = CanFrame::new(codec.id(), &d).unwrap();
            assert!(
                !layout.verify(&flipped),
                "{message} {profile} {counter}: bit {bit} flipped and still verified"
            );
        }
    }
}

#[test]
fn autosar_profiles_count_over_their_own_range() {
    let db = profiles_db();
    let run = |message: &str, profile: &str, n: usize| {
        let codec = db.message(message).unwrap();
        let layout = E2eLayout::with_profile(codec, profile.parse().unwrap(), None).unwrap();
        let mut tx = E2eSender::with_layout(layout.clone());
        let mut rx = E2eReceiver::with_layout(codec, layout, E2eConfig::default()).unwrap();
        let mut counters = Vec::new();
        for k in 0..n {
            let mut frame = codec.encode(&codec.initial_values()).unwrap();
            counters.push(tx.protect(&mut frame).unwrap().unwrap());
            let t = Duration::from_millis(10 * k as u64);
            assert_eq!(rx.check(&frame, t), OK, "{message} {profile} frame {k}");
        }
        counters
    };
    let p01 = run("P01_HEAD", "p01b", 32);
    assert_eq!(p01[14..17], [14, 0, 1], "Profile 1 wraps 14 -> 0");
    let p05 = run("P05_HEAD", "p05", 600);
    assert_eq!(p05[254..258], [254, 255, 0, 1], "Profile 5 wraps 255 -> 0");
    assert_eq!(*p05.iter().max().unwrap(), 255);
}

/// The error of E2eLayout::from_codec on a 2-byte message with COUNTER (4 bits) and CHECKSUM
/// (8 bits) at these start bits.
fn past_the_frame_reason(counter_bit: u32, checksum_bit: u32) -> String {
    let dbc = format!(
        "VERSION \"\"\nBU_: A\nBO_ 7 SHORT: 2 A\n SG_ COUNTER : {counter_bit}|4@1+ (1,0) [0|15] \"\" A\n SG_ CHECKSUM : {checksum_bit}|8@1+ (1,0) [0|255] \"\" A\nBA_DEF_ BO_ \"E2EDataID\" INT 0 65535;\nBA_ \"E2EDataID\" BO_ 7 7;\n"
    );
    let db = wipcar_dbc::Database::from_str_with_origin(&dbc, "past.dbc").unwrap();
    E2eLayout::from_codec(db.message("SHORT").unwrap())
        .unwrap_err()
        .to_string()
}

#[test]
fn a_layout_that_does_not_fit_the_profile_is_refused_with_the_reason() {
    let db = profiles_db();
    let reason = |message: &str, profile: &str, data_id: Option<u16>| {
        let codec = db.message(message).unwrap();
        E2eLayout::with_profile(codec, profile.parse().unwrap(), data_id)
            .unwrap_err()
            .to_string()
    };
    let r = reason("P01_HEAD", "p05", None);
    assert!(r.contains("profile p05") && r.contains("16-bit"), "{r}");
    let r = reason("P05_HEAD", "p01a", None);
    assert!(r.contains("8-bit"), "{r}");
    let r = reason("P05_MOTOROLA_CRC", "p05", None);
    assert!(r.contains("little-endian"), "{r}");
    let r = reason("P05_HEAD", "p01c", None);
    assert!(r.contains("8-bit") || r.contains("DATA_ID_NIBBLE"), "{r}");
    let r = reason("P01_HEAD", "p01c", Some(0x1234));
    assert!(r.contains("0x1234") && r.contains("1C"), "{r}");
    let e = "p06"
        .parse::<wipcar_dbc::E2eProfile>()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"p06\"") && e.contains("p01a") && e.contains("p05"),
        "{e}"
    );
    assert!(!e.contains("none"), "none is not a profile here: {e}");
    let e = wipcar_dbc::E2eProfile::parse_or_none("p06")
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"p06\"") && e.contains("or none"), "{e}");
    assert_eq!(wipcar_dbc::E2eProfile::parse_or_none("NONE"), Ok(None));
    // A CHECKSUM or a COUNTER past the frame (a load warning, not an error) is no E2E layout.
    for (counter, checksum, signal) in [(8, 16, "CHECKSUM"), (16, 0, "COUNTER")] {
        let e = past_the_frame_reason(counter, checksum);
        assert!(
            e.contains(&format!("{signal} lies past the frame's 2 bytes")),
            "{e}"
        );
    }
    // A Data ID from the configuration overrides the DBC's.
    let codec = db.message("P01_HEAD").unwrap();
    let l = E2eLayout::with_profile(codec, "p01a".parse().unwrap(), Some(0x0BCD)).unwrap();
    assert_eq!(l.data_id(), 0x0BCD);
}

#[test]
fn profile_1c_tells_data_ids_apart_by_the_nibble_alone() {
    // 0x0123 and 0x0223 have the same low byte, so the same 1C CRC: only the Data ID nibble
    // sent in the frame tells them apart.
    let db = profiles_db();
    let codec = db.message("P01_HEAD").unwrap();
    let p01c: wipcar_dbc::E2eProfile = "p01c".parse().unwrap();
    let ours = E2eLayout::with_profile(codec, p01c, Some(0x0123)).unwrap();
    let theirs = E2eLayout::with_profile(codec, p01c, Some(0x0223)).unwrap();
    let mut tx = E2eSender::with_layout(theirs);
    let mut frame = codec.encode(&codec.initial_values()).unwrap();
    tx.protect(&mut frame).unwrap();
    assert_eq!(ours.compute_crc(&frame), ours.checksum(&frame), "same CRC");
    assert!(!ours.verify(&frame), "another Data ID's nibble");
    let mut rx = E2eReceiver::with_layout(codec, ours, E2eConfig::default()).unwrap();
    assert_eq!(rx.check(&frame, Duration::ZERO), CRC);
}

#[test]
fn profile_5_counts_deltas_over_its_8_bit_range() {
    let db = profiles_db();
    let codec = db.message("P05_HEAD").unwrap();
    let layout = || E2eLayout::with_profile(codec, "p05".parse().unwrap(), None).unwrap();
    let cfg = |max| E2eConfig {
        max_delta_counter: max,
        ..E2eConfig::default()
    };
    // A delta of up to 255 is a valid setting for an 8-bit counter, not for a 4-bit one.
    assert!(E2eReceiver::with_layout(codec, layout(), cfg(200)).is_ok());
    let p01 = db.message("P01_HEAD").unwrap();
    let l01 = E2eLayout::with_profile(p01, "p01a".parse().unwrap(), None).unwrap();
    let e = E2eReceiver::with_layout(p01, l01, cfg(15))
        .unwrap_err()
        .to_string();
    assert!(e.contains("1..=14"), "{e}");
    // Across the wrap, 250 -> 3 is a delta of 9 (Ok with 10), 250 -> 5 of 11 (a jump).
    for (next, want) in [(3u8, OK), (5, SEQ)] {
        let mut tx = E2eSender::with_layout(layout());
        let mut rx = E2eReceiver::with_layout(codec, layout(), cfg(10)).unwrap();
        for (k, c) in [250u8, next].into_iter().enumerate() {
            tx.set_next_counter(c);
            let mut f = codec.encode(&codec.initial_values()).unwrap();
            tx.protect(&mut f).unwrap();
            let got = rx.check(&f, Duration::from_millis(10 * k as u64));
            assert_eq!(got, if k == 0 { OK } else { want }, "250 -> {next}");
        }
    }
}

#[test]
fn the_dbc_names_each_messages_profile() {
    // The E2EProfile attribute is what the gateway's and the simulated vehicle's senders and
    // receivers use (E2eLayout::from_codec): one database, both ends.
    let db = profiles_db();
    let profile = |m: &str| E2eLayout::from_codec(db.message(m).unwrap()).map(|l| l.profile());
    assert_eq!(
        profile("P01_HEAD").unwrap(),
        wipcar_dbc::E2eProfile::P01(wipcar_dbc::P01DataIdMode::Nibble)
    );
    assert_eq!(profile("P05_HEAD").unwrap(), wipcar_dbc::E2eProfile::P05);
    assert_eq!(profile("P01_MID").unwrap(), wipcar_dbc::E2eProfile::Wipcar);
    let e = profile("P05_MID").unwrap_err().to_string();
    assert!(
        e.contains("P05_MID") && e.contains("E2EProfile") && e.contains("\"p5\""),
        "{e}"
    );
    // A sender and a receiver built from the codec alone agree, 8-bit counter included.
    let codec = db.message("P05_HEAD").unwrap();
    let mut tx = E2eSender::new(codec).unwrap();
    let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
    for k in 0..300u64 {
        let mut f = codec.encode(&codec.initial_values()).unwrap();
        tx.protect(&mut f).unwrap();
        assert_eq!(rx.check(&f, Duration::from_millis(10 * k)), OK, "frame {k}");
    }
    assert_eq!(
        tx.next_counter(),
        44,
        "300 frames: the counter wrapped 255 -> 0 once"
    );
    // wipcar.dbc names no profile: every message stays wipcar's.
    for m in common::wipcar().messages() {
        assert_eq!(
            E2eLayout::from_codec(m).unwrap().profile(),
            wipcar_dbc::E2eProfile::Wipcar
        );
    }
}

#[test]
fn a_message_without_e2e_is_checked_by_id_length_and_timeout() {
    let mut db = common::wipcar();
    db.set_e2e("IMU_TILT", wipcar_dbc::NO_E2E, None).unwrap();
    let codec = db.message("IMU_TILT").unwrap().clone();
    assert_eq!(codec.e2e_profile_name(), Some("none"));
    assert!(E2eLayout::protection(&codec).unwrap().is_none());
    let e = E2eLayout::from_codec(&codec).unwrap_err().to_string();
    assert!(e.contains("IMU_TILT") && e.contains("\"none\""), "{e}");

    // The sender leaves the encoded frame as it is and refuses another message's frame.
    let mut tx = E2eSender::new(&codec).unwrap();
    assert!(tx.layout().is_none());
    let mut values = codec.initial_values();
    values[codec.signal_index("TILT").unwrap()] = 0.05;
    let encoded = codec.encode(&values).unwrap();
    let mut sent = encoded;
    assert_eq!(tx.protect(&mut sent).unwrap(), None);
    assert_eq!(sent, encoded);
    let mut other = CanFrame::new(CanId::Standard(0x7FF), &[0; 8]).unwrap();
    assert!(tx.protect(&mut other).is_err());

    // The receiver: every frame of the id and length is Ok (the same frame again too: there
    // is no counter), others are WrongCrc, and the timeout still applies.
    let mut rx = E2eReceiver::new(&codec, E2eConfig::default()).unwrap();
    assert!(rx.layout().is_none());
    let ms = Duration::from_millis;
    assert_eq!(rx.check(&sent, ms(0)), OK);
    assert_eq!(rx.state(), Init);
    assert_eq!(rx.check(&sent, ms(2)), OK);
    assert_eq!(rx.state(), Valid);
    let short = CanFrame::new(codec.id(), &sent.data()[..7]).unwrap();
    assert_eq!(rx.check(&short, ms(4)), CRC);
    assert!(rx.is_valid(ms(4)), "one error in the window is tolerated");
    assert!(rx.is_valid(ms(12)) && !rx.is_valid(ms(13)), "10 ms timeout");
    assert_eq!(rx.poll(ms(13)), Invalid);
    assert!(rx.timed_out());
    assert_eq!(rx.check(&sent, ms(14)), OK);
    assert_eq!(rx.state(), Init, "the next frame restarts it");
    assert_eq!(rx.stats().wrong_crc, 1);
    assert_eq!(rx.stats().timeouts, 1);
}

#[test]
fn set_e2e_replaces_a_messages_profile_or_refuses_with_the_reason() {
    let mut db = common::wipcar();
    let before = db.message("IMU_TILT").unwrap().clone();
    db.set_e2e("IMU_TILT", "p01a", Some(0x0456)).unwrap();
    let l = E2eLayout::from_codec(db.message("IMU_TILT").unwrap()).unwrap();
    assert_eq!((l.profile().name(), l.data_id()), ("p01a", 0x0456));
    // A clone taken before keeps its profile.
    assert_eq!(
        E2eLayout::from_codec(&before).unwrap().profile().name(),
        "wipcar"
    );
    // Sender and receiver built from the database agree on the new profile.
    let codec = db.message("IMU_TILT").unwrap();
    let mut tx = E2eSender::new(codec).unwrap();
    let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
    for k in 0..20u32 {
        let mut f = codec.encode(&codec.initial_values()).unwrap();
        tx.protect(&mut f).unwrap();
        assert_eq!(rx.check(&f, Duration::from_millis(2) * k), OK);
    }

    // Refusals leave the message as it was.
    let e = db.set_e2e("IMU_TILT", "p05", None).unwrap_err().to_string();
    assert!(e.contains("IMU_TILT") && e.contains("16-bit"), "{e}");
    let e = db
        .set_e2e("IMU_TILT", "crc32", None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"crc32\"") && e.contains("p05") && e.contains("none"),
        "{e}"
    );
    let l = E2eLayout::from_codec(db.message("IMU_TILT").unwrap()).unwrap();
    assert_eq!((l.profile().name(), l.data_id()), ("p01a", 0x0456));
    let e = db.set_e2e("NO_SUCH", "none", None).unwrap_err().to_string();
    assert!(e.contains("NO_SUCH"), "{e}");
}
