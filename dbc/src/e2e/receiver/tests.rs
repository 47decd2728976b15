//! Internals of the receiver: the sliding window, and the layout of a minimal message.

use super::*;
use crate::e2e::E2E_CRC;
use crate::frame::CanId;

fn receiver(window: u8) -> E2eReceiver {
    let db = crate::Database::from_str(
        "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 5 M: 2 A\n SG_ CHECKSUM : 0|8@1+ (1,0) [0|255] \"\" A\n SG_ COUNTER : 8|4@1+ (1,0) [0|14] \"\" A\nBA_DEF_ BO_ \"E2EDataID\" INT 0 65535;\nBA_ \"E2EDataID\" BO_ 5 4660;\n",
    )
    .expect("loads");
    let config = E2eConfig {
        window_size: window,
        timeout: Some(Duration::from_millis(10)),
        min_ok_init: 1,
        min_ok_valid: 1,
        min_ok_invalid: 1,
        ..E2eConfig::default()
    };
    E2eReceiver::new(&db.messages()[0], config).expect("E2E layout")
}

#[test]
fn window_counts_stay_consistent_when_it_wraps() {
    let mut rx = receiver(4);
    let entries = [
        W_OK, W_ERROR, W_NEUTRAL, W_OK, W_ERROR, W_ERROR, W_OK, W_NEUTRAL, W_OK,
    ];
    for (n, e) in entries.iter().enumerate() {
        rx.push(*e);
        let start = (n + 1).saturating_sub(4);
        let last = &entries[start..=n];
        let ok = last.iter().filter(|x| **x == W_OK).count() as u8;
        let err = last.iter().filter(|x| **x == W_ERROR).count() as u8;
        assert_eq!((rx.ok_count, rx.err_count), (ok, err), "after {n}");
    }
}

#[test]
fn layout_of_a_two_byte_message_with_a_16_bit_data_id() {
    let rx = receiver(1);
    let l = rx.layout().expect("an E2E message");
    assert_eq!((l.data_id(), l.checksum_byte()), (0x1234, 0));
    let mut f = CanFrame::new(CanId::Standard(5), &[0, 0]).expect("2 bytes");
    l.write_counter(&mut f, 3).expect("matches");
    l.write_crc(&mut f).expect("matches");
    // CRC over [0x34, 0x12, byte 1 = 0x03].
    assert_eq!(f.data()[0], E2E_CRC.checksum(&[0x34, 0x12, 0x03]));
    assert_eq!(l.counter(&f), 3);
}
