//! wipcar.dbc is exactly the brief's table: ids, lengths, cycle times, E2E Data IDs, every
//! signal's bit layout, scaling, range, unit and value table; comments everywhere. Plus golden
//! frames computed by hand.
#![allow(clippy::unwrap_used)]
// 6.2832 is the DBC's literal range bound, not an approximation of TAU.
#![allow(clippy::approx_constant)]

mod common;

use std::time::Duration;

use wipcar_dbc::{ByteOrder, CanFrame, CanId, E2eLayout, E2eSender, ValueKind};

/// (name, start, len, signed, factor, offset, min, max, unit); min = max = 0 means no limit.
type Sig = (
    &'static str,
    u16,
    u8,
    bool,
    f64,
    f64,
    f64,
    f64,
    &'static str,
);

const E2E: [Sig; 2] = [
    ("CHECKSUM", 0, 8, false, 1.0, 0.0, 0.0, 255.0, ""),
    ("COUNTER", 8, 4, false, 1.0, 0.0, 0.0, 14.0, ""),
];

#[rustfmt::skip]
fn wheel_status() -> Vec<Sig> {
    vec![
        ("MOTOR_STATE", 12, 4, false, 1.0, 0.0, 0.0, 4.0, ""),
        ("WHEEL_SPEED", 16, 16, true, 0.005, 0.0, -160.0, 160.0, "rad/s"),
        ("WHEEL_POS", 32, 12, false, std::f64::consts::TAU / 4096.0, 0.0, 0.0, 6.2817, "rad"),
        ("MEAS_TORQUE", 44, 10, true, 0.5, 0.0, -256.0, 255.5, "N.m"),
        ("TEMPERATURE", 54, 6, false, 2.0, -20.0, -20.0, 106.0, "degC"),
        ("FAULT_OVERCURRENT", 60, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
        ("FAULT_OVERTEMP", 61, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
        ("FAULT_ENCODER", 62, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
        ("FAULT_WATCHDOG", 63, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
    ]
}

fn wheel_cmd() -> Vec<Sig> {
    vec![
        ("MODE", 12, 4, false, 1.0, 0.0, 0.0, 1.0, ""),
        ("TORQUE_REQ", 16, 16, true, 0.01, 0.0, -300.0, 300.0, "N.m"),
    ]
}

/// (id, name, sender, cycle ms, signals after CHECKSUM and COUNTER).
#[rustfmt::skip]
fn table() -> Vec<(u16, &'static str, &'static str, u64, Vec<Sig>)> {
    vec![
        (0x050, "GW_STATE", "GATEWAY", 10, vec![
            ("SUP_STATE", 12, 4, false, 1.0, 0.0, 0.0, 4.0, ""),
            ("FAULT_CODE", 16, 8, false, 1.0, 0.0, 0.0, 15.0, ""),
            ("ESTOP", 24, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
            ("SPEED_REF", 32, 16, true, 0.001, 0.0, -32.768, 32.767, "m/s"),
            ("HEADING_REF", 48, 16, false, 0.0001, 0.0, 0.0, 6.2832, "rad"),
        ]),
        (0x080, "IMU_TILT", "IMU", 2, vec![
            ("IMU_STATUS", 12, 4, false, 1.0, 0.0, 0.0, 3.0, ""),
            ("TILT", 16, 16, true, 0.0001, 0.0, -3.2, 3.2, "rad"),
            ("TILT_RATE", 32, 16, true, 0.0005, 0.0, -16.0, 16.0, "rad/s"),
            ("LONG_ACCEL", 48, 16, true, 0.001, 0.0, -32.0, 32.0, "m/s^2"),
        ]),
        (0x081, "IMU_YAW", "IMU", 2, vec![
            ("IMU_STATUS", 12, 4, false, 1.0, 0.0, 0.0, 3.0, ""),
            ("HEADING", 16, 16, false, 0.0001, 0.0, 0.0, 6.2832, "rad"),
            ("YAW_RATE", 32, 16, true, 0.0005, 0.0, -16.0, 16.0, "rad/s"),
        ]),
        (0x110, "WHEEL_L_CMD", "GATEWAY", 2, wheel_cmd()),
        (0x111, "WHEEL_R_CMD", "GATEWAY", 2, wheel_cmd()),
        (0x120, "WHEEL_L_STATUS", "WHEEL_LEFT", 2, wheel_status()),
        (0x121, "WHEEL_R_STATUS", "WHEEL_RIGHT", 2, wheel_status()),
        (0x200, "PEDALS", "PEDALS", 20, vec![
            ("PEDAL_STATUS", 12, 4, false, 1.0, 0.0, 0.0, 1.0, ""),
            ("ACCEL_PEDAL", 16, 10, false, 0.001, 0.0, 0.0, 1.0, ""),
            ("DECEL_PEDAL", 26, 10, false, 0.001, 0.0, 0.0, 1.0, ""),
            ("SEAT_POS", 36, 12, true, 0.0001, 0.0, -0.2, 0.2, "m"),
            ("SW_SEAT_OCCUPIED", 48, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
            ("SW_ESTOP", 49, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
            ("SW_ARM", 50, 1, false, 1.0, 0.0, 0.0, 1.0, ""),
        ]),
    ]
}

#[test]
fn messages_and_signals_match_the_brief() {
    let db = common::wipcar();
    assert_eq!(
        db.nodes(),
        ["GATEWAY", "WHEEL_LEFT", "WHEEL_RIGHT", "IMU", "PEDALS"]
    );
    let table = table();
    assert_eq!(db.messages().len(), table.len());
    for (id, name, sender, cycle, sigs) in table {
        let m = db.message(name).unwrap();
        assert_eq!(m.id(), CanId::Standard(id), "{name}");
        assert_eq!(m.len(), 8, "{name}");
        assert_eq!(m.transmitter(), Some(sender), "{name}");
        assert_eq!(m.cycle_time(), Some(Duration::from_millis(cycle)), "{name}");
        assert_eq!(m.e2e_data_id(), Some(id), "{name}: E2EDataID = frame id");
        assert!(
            m.comment().is_some_and(|c| !c.is_empty()),
            "{name} has a comment"
        );
        let expected: Vec<Sig> = E2E.iter().copied().chain(sigs).collect();
        assert_eq!(m.signal_count(), expected.len(), "{name}");
        for (s, e) in m.signals().iter().zip(&expected) {
            let (sname, start, len, signed, factor, offset, min, max, unit) = *e;
            let ctx = format!("{name}.{sname}");
            assert_eq!(s.name(), sname, "{ctx}");
            assert_eq!((s.start_bit(), s.bit_len()), (start, len), "{ctx}");
            assert_eq!(s.byte_order(), ByteOrder::Intel, "{ctx}");
            let kind = if signed {
                ValueKind::Signed
            } else {
                ValueKind::Unsigned
            };
            assert_eq!(s.kind(), kind, "{ctx}");
            assert!(
                (s.factor() - factor).abs() < 1e-15,
                "{ctx} factor {}",
                s.factor()
            );
            assert_eq!(s.offset(), offset, "{ctx}");
            assert_eq!(s.minimum(), Some(min), "{ctx}");
            assert_eq!(s.maximum(), Some(max), "{ctx}");
            assert_eq!(s.unit(), unit, "{ctx}");
            assert!(
                s.comment().is_some_and(|c| !c.is_empty()),
                "{ctx} has a comment"
            );
        }
    }
}

#[test]
fn value_tables_name_enums_and_fault_bits() {
    let db = common::wipcar();
    let names = |m: &str, s: &str| -> Vec<(i64, String)> {
        let c = db.message(m).unwrap();
        c.signal(c.signal_index(s).unwrap())
            .unwrap()
            .value_table()
            .to_vec()
    };
    let t = |v: &[&str]| -> Vec<(i64, String)> {
        v.iter()
            .enumerate()
            .map(|(i, n)| (i as i64, n.to_string()))
            .collect()
    };
    assert_eq!(
        names("GW_STATE", "SUP_STATE"),
        t(&["INIT", "STANDBY", "ARMED", "FAULT", "ESTOP"])
    );
    assert_eq!(
        names("GW_STATE", "FAULT_CODE"),
        t(&[
            "NONE",
            "IMU_TIMEOUT",
            "IMU_E2E",
            "WHEEL_L_TIMEOUT",
            "WHEEL_R_TIMEOUT",
            "WHEEL_L_E2E",
            "WHEEL_R_E2E",
            "MOTOR_FAULT_L",
            "MOTOR_FAULT_R",
            "BUS_OFF",
            "TILT_LIMIT",
            "PEDALS_TIMEOUT",
            "ESTOP_REQUEST",
            "OVERRUN",
            "GCS_LINK_LOSS",
            "INTERNAL"
        ])
    );
    for m in ["IMU_TILT", "IMU_YAW"] {
        assert_eq!(
            names(m, "IMU_STATUS"),
            t(&["OK", "INITIALISING", "DEGRADED", "FAULT"])
        );
    }
    for m in ["WHEEL_L_CMD", "WHEEL_R_CMD"] {
        assert_eq!(names(m, "MODE"), t(&["DISABLED", "TORQUE"]));
    }
    for m in ["WHEEL_L_STATUS", "WHEEL_R_STATUS"] {
        assert_eq!(
            names(m, "MOTOR_STATE"),
            t(&["OFF", "READY", "ENABLED", "FAULT", "WATCHDOG"])
        );
        for f in [
            "FAULT_OVERCURRENT",
            "FAULT_OVERTEMP",
            "FAULT_ENCODER",
            "FAULT_WATCHDOG",
        ] {
            assert_eq!(names(m, f), t(&["OK", "FAULT"]), "{m}.{f}");
        }
    }
    assert_eq!(names("PEDALS", "PEDAL_STATUS"), t(&["OK", "FAULT"]));
    let c = db.message("GW_STATE").unwrap();
    let sup = c.signal(c.signal_index("SUP_STATE").unwrap()).unwrap();
    assert_eq!(sup.value_of("ARMED"), Some(2.0));
    assert_eq!(sup.value_name(4), Some("ESTOP"));
    assert!(
        db.comment()
            .is_some_and(|c| c.contains("CRC-8/SAE-J1850") && c.contains("E2EDataID"))
    );
}

#[test]
fn golden_frames_by_hand() {
    let db = common::wipcar();
    // IMU_TILT: TILT = 0.05 rad -> raw 500 = 0x01F4 in bytes 2..3; TILT_RATE = -1 rad/s ->
    // raw -2000 = 0xF830 in bytes 4..5; LONG_ACCEL = 9.81 -> 9810 = 0x2652; IMU_STATUS = 2 ->
    // high nibble of byte 1.
    let m = db.message("IMU_TILT").unwrap();
    let mut v = m.initial_values();
    v[m.signal_index("IMU_STATUS").unwrap()] = 2.0;
    v[m.signal_index("TILT").unwrap()] = 0.05;
    v[m.signal_index("TILT_RATE").unwrap()] = -1.0;
    v[m.signal_index("LONG_ACCEL").unwrap()] = 9.81;
    let f = m.encode(&v).unwrap();
    assert_eq!(f.data(), [0x00, 0x20, 0xF4, 0x01, 0x30, 0xF8, 0x52, 0x26]);

    // WHEEL_L_STATUS: MEAS_TORQUE = -0.5 -> raw -1 = 0x3FF over bits 44..53; TEMPERATURE =
    // 40 degC -> raw 30 over bits 54..59; FAULT_WATCHDOG bit 63.
    let m = db.message("WHEEL_L_STATUS").unwrap();
    let mut v = m.initial_values();
    v[m.signal_index("MEAS_TORQUE").unwrap()] = -0.5;
    v[m.signal_index("TEMPERATURE").unwrap()] = 40.0;
    v[m.signal_index("FAULT_WATCHDOG").unwrap()] = 1.0;
    let f = m.encode(&v).unwrap();
    let word = u64::from_le_bytes(f.data().try_into().unwrap());
    assert_eq!(word, (0x3FF << 44) | (30 << 54) | (1 << 63));

    // E2E of that IMU_TILT frame, counter 0: CRC over [0x80, 0x00, 0x20, 0xF4, 0x01, 0x30,
    // 0xF8, 0x52, 0x26] computed with a bitwise CRC-8 (poly 0x1D, init 0xFF, xorout 0xFF).
    let m = db.message("IMU_TILT").unwrap();
    let mut f = CanFrame::new(m.id(), &[0x00, 0x20, 0xF4, 0x01, 0x30, 0xF8, 0x52, 0x26]).unwrap();
    let mut tx = E2eSender::new(m).unwrap();
    assert_eq!(tx.protect(&mut f).unwrap(), Some(0));
    let expect = bitwise_crc8(&[0x80, 0x00, 0x20, 0xF4, 0x01, 0x30, 0xF8, 0x52, 0x26]);
    assert_eq!(f.data()[0], expect);
    assert_eq!(f.data()[1] & 0x0F, 0);
    let layout = E2eLayout::from_codec(m).unwrap();
    assert_eq!(layout.data_id(), 0x080);
    assert_eq!(layout.checksum_byte(), 0);
}

/// Reference CRC-8/SAE-J1850, bit by bit from the definition.
fn bitwise_crc8(bytes: &[u8]) -> u8 {
    let mut crc: u8 = 0xFF;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
        }
    }
    crc ^ 0xFF
}

#[test]
fn crc_matches_the_catalogue_and_a_bitwise_reference() {
    assert_eq!(wipcar_dbc::e2e::E2E_CRC.checksum(b"123456789"), 0x4B);
    assert_eq!(bitwise_crc8(b"123456789"), 0x4B);
    let db = common::wipcar();
    for m in db.messages() {
        let layout = E2eLayout::from_codec(m).unwrap();
        for seed in 0u64..64 {
            let bytes = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).to_le_bytes();
            let f = CanFrame::new(m.id(), &bytes).unwrap();
            let id = m.e2e_data_id().unwrap().to_le_bytes();
            let mut input = vec![id[0], id[1]];
            input.extend_from_slice(&bytes[1..]);
            assert_eq!(
                layout.compute_crc(&f),
                u16::from(bitwise_crc8(&input)),
                "{}",
                m.name()
            );
        }
    }
}

/// (message, signal values, counter, expected frame bytes).
type Golden = (&'static str, &'static [(&'static str, f64)], u8, [u8; 8]);

/// The golden frames of docs/e2e.md, for firmware teams to test their implementation against.
#[test]
fn golden_e2e_vectors() {
    let db = common::wipcar();
    let cases: [Golden; 4] = [
        (
            "IMU_TILT",
            &[("TILT", 0.05), ("TILT_RATE", -1.0), ("LONG_ACCEL", 9.81)],
            0,
            [0xCB, 0x00, 0xF4, 0x01, 0x30, 0xF8, 0x52, 0x26],
        ),
        (
            "IMU_TILT",
            &[("TILT", 0.05), ("TILT_RATE", -1.0), ("LONG_ACCEL", 9.81)],
            1,
            [0x96, 0x01, 0xF4, 0x01, 0x30, 0xF8, 0x52, 0x26],
        ),
        (
            "WHEEL_L_CMD",
            &[("MODE", 1.0), ("TORQUE_REQ", 12.5)],
            7,
            [0xEB, 0x17, 0xE2, 0x04, 0, 0, 0, 0],
        ),
        ("GW_STATE", &[], 0, [0x1A, 0, 0, 0, 0, 0, 0, 0]),
    ];
    for (name, values, counter, bytes) in cases {
        let m = db.message(name).unwrap();
        let mut v = m.initial_values();
        for (s, x) in values {
            v[m.signal_index(s).unwrap()] = *x;
        }
        let mut f = m.encode(&v).unwrap();
        let mut tx = E2eSender::new(m).unwrap();
        tx.set_next_counter(counter);
        tx.protect(&mut f).unwrap();
        assert_eq!(f.data(), bytes, "{name} counter {counter}");
    }
}
