//! E2E on CAN FD messages: the CRC covers every byte of a long frame (not only the first 8),
//! the fields must lie in the first 8 bytes, and the frames of dbc/duo.dbc (the repository's
//! second vehicle, which protects its FD frames with Profile 5) pass their receivers' checks;
//! E2E fields under the names a configuration gives them.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use wipcar_dbc::{CanId, Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender};

const HEAD: &str = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A B\n";
const ATTRS: &str = "BA_DEF_ BO_ \"E2EDataID\" INT 0 65535;\nBA_DEF_ BO_ \"E2EProfile\" STRING ;\nBA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\n";

/// A 20-byte Profile 5 message: CRC at bytes 0..2, counter at byte 2, a value at bytes 16..20.
fn p05_fd() -> Database {
    let text = format!(
        "{HEAD}BO_ 100 LONG: 20 A\n SG_ CHECKSUM : 0|16@1+ (1,0) [0|65535] \"\" B\n SG_ COUNTER : 16|8@1+ (1,0) [0|255] \"\" B\n SG_ TAIL : 128|32@1+ (1,0) [0|4294967295] \"\" B\n{ATTRS}BA_ \"E2EDataID\" BO_ 100 4660;\nBA_ \"E2EProfile\" BO_ 100 \"p05\";\nBA_ \"GenMsgCycleTime\" BO_ 100 4;\n"
    );
    Database::from_str(&text).expect("loads")
}

#[test]
fn profile_5_crc_covers_every_byte_of_a_20_byte_frame() {
    let db = p05_fd();
    let codec = db.message("LONG").unwrap();
    let mut values = codec.initial_values();
    values[codec.signal_index("TAIL").unwrap()] = f64::from(0xA1B2_C3D4u32);
    let mut frame = codec.encode(&values).unwrap();
    assert!(frame.is_fd());
    assert_eq!(frame.len(), 20);
    let mut tx = E2eSender::new(codec).unwrap();
    for _ in 0..3 {
        tx.protect(&mut frame).unwrap();
    }
    let d = frame.data();
    assert_eq!(d[2], 2, "the third frame's counter");
    // Profile 5 (AUTOSAR E2E_P05): CRC-16/CCITT-FALSE over the bytes after the CRC, then the
    // Data ID low byte first; stored little-endian.
    let crc = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);
    let mut want = crc.digest();
    want.update(&d[2..]);
    want.update(&4660u16.to_le_bytes());
    let want = want.finalize();
    assert_eq!(u16::from_le_bytes([d[0], d[1]]), want);
    assert_eq!(&d[16..20], &0xA1B2_C3D4u32.to_le_bytes());

    // A change in a byte past the eighth is a CRC error at the receiver.
    let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
    assert_eq!(rx.check(&frame, Duration::ZERO), E2eCheck::Ok);
    let mut bad = frame;
    tx.protect(&mut bad).unwrap();
    bad.data_mut()[17] ^= 0x01;
    assert_eq!(rx.check(&bad, Duration::from_millis(4)), E2eCheck::WrongCrc);
}

#[test]
fn an_e2e_field_past_the_first_8_bytes_is_refused_by_name() {
    let text = format!(
        "{HEAD}BO_ 101 LATE: 16 A\n SG_ VALUE : 0|16@1+ (1,0) [0|65535] \"\" B\n SG_ COUNTER : 16|8@1+ (1,0) [0|255] \"\" B\n SG_ CHECKSUM : 64|16@1+ (1,0) [0|65535] \"\" B\n{ATTRS}BA_ \"E2EDataID\" BO_ 101 1;\nBA_ \"E2EProfile\" BO_ 101 \"p05\";\n"
    );
    let db = Database::from_str(&text).expect("loads");
    let e = E2eSender::new(db.message("LATE").unwrap()).expect_err("CRC at byte 8");
    let msg = e.to_string();
    assert!(msg.contains("CHECKSUM"), "{msg}");
    assert!(msg.contains("first 8 bytes"), "{msg}");
}

#[test]
fn duo_dbc_fd_frames_pass_their_receivers() {
    let db = Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/duo.dbc")).unwrap();
    for name in [
        "AHRS_ATTITUDE",
        "DRIVE_STATUS",
        "DRIVE_CMD",
        "PEDAL_BOX",
        "VCU_STATUS",
    ] {
        let codec = db.message(name).unwrap();
        let mut tx = E2eSender::new(codec).unwrap();
        let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
        let mut frame = codec.encode(&codec.initial_values()).unwrap();
        for k in 0..20u64 {
            tx.protect(&mut frame).unwrap();
            assert_eq!(
                rx.check(&frame, Duration::from_millis(2 * k)),
                E2eCheck::Ok,
                "{name} frame {k}"
            );
        }
    }
    let status = db.message("DRIVE_STATUS").unwrap();
    assert!(status.is_fd());
    assert_eq!(status.id(), CanId::extended(0x0B0_2000).unwrap());
}

/// A message whose E2E fields have a vendor's names, at the end of the frame: CRC in byte 7,
/// counter in byte 6's low nibble, Profile 1C's Data ID nibble in its high nibble.
fn vendor_names() -> Database {
    let text = format!(
        "{HEAD}BO_ 290 MOTOR: 8 A\n SG_ TORQUE : 0|16@1- (0.1,0) [-3000|3000] \"N.m\" B\n SG_ ALIVE : 48|4@1+ (1,0) [0|14] \"\" B\n SG_ DID_NIB : 52|4@1+ (1,0) [0|15] \"\" B\n SG_ CRC_MOTOR : 56|8@1+ (1,0) [0|255] \"\" B\n{ATTRS}BA_ \"E2EDataID\" BO_ 290 1827;\nBA_ \"GenMsgCycleTime\" BO_ 290 10;\n"
    );
    Database::from_str(&text).expect("loads")
}

#[test]
fn e2e_fields_named_by_the_configuration_place_crc_counter_and_nibble() {
    let mut db = vendor_names();
    // Under the default names the message has no E2E fields.
    let e = db
        .set_e2e("MOTOR", "p01c", None)
        .expect_err("no CHECKSUM signal");
    assert!(e.to_string().contains("no CHECKSUM signal"), "{e}");
    let fields = wipcar_dbc::E2eFields {
        checksum: "CRC_MOTOR".into(),
        counter: "ALIVE".into(),
        data_id_nibble: "DID_NIB".into(),
    };
    db.set_e2e_with("MOTOR", "p01c", None, Some(fields.clone()))
        .unwrap();
    let codec = db.message("MOTOR").unwrap();
    assert_eq!(*codec.e2e_fields(), fields);
    let mut values = codec.initial_values();
    values[codec.signal_index("TORQUE").unwrap()] = -12.5;
    let mut frame = codec.encode(&values).unwrap();
    let mut tx = E2eSender::new(codec).unwrap();
    tx.protect(&mut frame).unwrap();
    tx.protect(&mut frame).unwrap();
    let d = frame.data();
    assert_eq!(d[6] & 0x0F, 1, "counter 1 in ALIVE");
    assert_eq!(
        d[6] >> 4,
        0x7,
        "Data ID 0x723's high byte's nibble in DID_NIB"
    );
    // AUTOSAR Profile 1C: CRC-8 (poly 0x1D, start 0x00, no final XOR) over the Data ID's low
    // byte, 0x00, then every byte but the CRC's.
    let crc8 = crc::Crc::<u8>::new(&crc::CRC_8_GSM_A);
    let mut want = crc8.digest();
    want.update(&[0x23, 0x00]);
    want.update(&d[..7]);
    assert_eq!(d[7], want.finalize());
    let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
    assert_eq!(rx.check(&frame, Duration::ZERO), E2eCheck::Ok);

    // A name the message lacks is refused by name, and the message keeps what it had.
    let bad = wipcar_dbc::E2eFields {
        counter: "ALIVE_CNT".into(),
        ..fields.clone()
    };
    let e = db
        .set_e2e_with("MOTOR", "p01a", None, Some(bad))
        .expect_err("no ALIVE_CNT");
    assert!(e.to_string().contains("no ALIVE_CNT signal"), "{e}");
    assert_eq!(
        db.message("MOTOR").unwrap().e2e_profile_name(),
        Some("p01c")
    );
}
