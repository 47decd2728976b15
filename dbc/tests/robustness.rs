//! Fuzzing by proptest (this workspace builds on the stable toolchain only, so no cargo-fuzz):
//! arbitrary and mutated DBC text never panics the loader, arbitrary frames never panic the
//! decoders or the E2E receiver, arbitrary values never panic the encoder.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::OnceLock;
use std::time::Duration;

use proptest::prelude::*;
use wipcar_dbc::{CanFrame, CanId, Database, DecodeError, E2eConfig, E2eReceiver, ValueKind};

fn sources() -> &'static [String] {
    static SOURCES: OnceLock<Vec<String>> = OnceLock::new();
    SOURCES.get_or_init(|| {
        [
            "wipcar.dbc",
            "fixtures/motorola.dbc",
            "fixtures/float_signed.dbc",
            "fixtures/extended_mux.dbc",
        ]
        .iter()
        .map(|p| std::fs::read_to_string(common::path(p)).unwrap())
        .collect()
    })
}

/// One edit of a DBC text.
#[derive(Debug, Clone)]
enum Edit {
    Delete { at: usize, len: usize },
    Insert { at: usize, text: String },
    ReplaceByte { at: usize, byte: u8 },
    DuplicateLine { line: usize },
    ChangeNumber { nth: usize, to: String },
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 1usize..40).prop_map(|(at, len)| Edit::Delete { at, len }),
        (any::<usize>(), "[ -~\n]{1,12}").prop_map(|(at, text)| Edit::Insert { at, text }),
        (any::<usize>(), 0x20u8..0x7F).prop_map(|(at, byte)| Edit::ReplaceByte { at, byte }),
        any::<usize>().prop_map(|line| Edit::DuplicateLine { line }),
        (
            any::<usize>(),
            prop_oneof![
                Just("0".to_owned()),
                Just("-1".to_owned()),
                Just("64".to_owned()),
                Just("65".to_owned()),
                Just("4294967295".to_owned()),
                Just("18446744073709551615".to_owned()),
                Just("99999999999999999999".to_owned()),
                Just("1e309".to_owned()),
                Just("2048".to_owned()),
                Just("9".to_owned()),
                "[0-9]{1,4}",
            ]
        )
            .prop_map(|(nth, to)| Edit::ChangeNumber { nth, to }),
    ]
}

fn apply(text: &str, e: &Edit) -> String {
    let mut s = text.to_owned();
    let clamp = |at: usize, s: &String| {
        let mut i = at % (s.len() + 1);
        while !s.is_char_boundary(i) {
            i -= 1;
        }
        i
    };
    match e {
        Edit::Delete { at, len } => {
            let a = clamp(*at, &s);
            let b = clamp(a + len, &s).max(a);
            s.replace_range(a..b, "");
        }
        Edit::Insert { at, text } => {
            let a = clamp(*at, &s);
            s.insert_str(a, text);
        }
        Edit::ReplaceByte { at, byte } => {
            let a = clamp(*at, &s);
            if a < s.len() && s.as_bytes()[a].is_ascii() {
                s.replace_range(a..a + 1, &char::from(*byte).to_string());
            }
        }
        Edit::DuplicateLine { line } => {
            let lines: Vec<&str> = s.lines().collect();
            let n = line % lines.len().max(1);
            let mut out: Vec<&str> = lines.clone();
            if let Some(l) = lines.get(n) {
                out.insert(n, l);
            }
            s = out.join("\n");
        }
        Edit::ChangeNumber { nth, to } => {
            let spans: Vec<(usize, usize)> = {
                let b = s.as_bytes();
                let mut v = vec![];
                let mut i = 0;
                while i < b.len() {
                    if b[i].is_ascii_digit() {
                        let st = i;
                        while i < b.len() && b[i].is_ascii_digit() {
                            i += 1;
                        }
                        v.push((st, i));
                    } else {
                        i += 1;
                    }
                }
                v
            };
            if !spans.is_empty() {
                let (a, b) = spans[nth % spans.len()];
                s.replace_range(a..b, to);
            }
        }
    }
    s
}

/// Exercises a database that loaded: encode initial values, decode some frames.
fn exercise(db: &Database, frames: &[(u32, bool, Vec<u8>)]) {
    let mut out = vec![0.0; db.max_signal_count()];
    for m in db.messages() {
        if let Ok(f) = m.encode(&m.initial_values()) {
            m.decode(&f, &mut out).unwrap();
        }
        for (id, ext, data) in frames {
            let f = frame(*id, *ext, data);
            let _ = m.decode(&f, &mut out);
            let _ = db.decode(&f, &mut out);
        }
    }
}

fn frame(id: u32, ext: bool, data: &[u8]) -> CanFrame {
    let id = if ext {
        CanId::Extended(id & 0x1FFF_FFFF)
    } else {
        CanId::Standard((id & 0x7FF) as u16)
    };
    CanFrame::new(id, data).unwrap()
}

fn frames() -> impl Strategy<Value = Vec<(u32, bool, Vec<u8>)>> {
    prop::collection::vec(
        (
            any::<u32>(),
            any::<bool>(),
            prop::collection::vec(any::<u8>(), 0..=8),
        ),
        0..4,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics_the_loader(text in "\\PC{0,300}") {
        if let Ok(db) = Database::from_str(&text) {
            exercise(&db, &[]);
        }
    }

    #[test]
    fn dbc_like_tokens_never_panic_the_loader(
        tokens in prop::collection::vec(prop_oneof![
            Just("BO_ "), Just("SG_ "), Just("VAL_ "), Just("CM_ "), Just("BA_ "), Just("BA_DEF_ "),
            Just("SIG_VALTYPE_ "), Just("SG_MUL_VAL_ "), Just("BU_: "), Just("VERSION "), Just("NS_ :"),
            Just("BS_:"), Just(" M "), Just(" m0 "), Just(" m1M "), Just("\n"), Just(" : "), Just("|"),
            Just("@1+"), Just("@0-"), Just("(1,0)"), Just("[0|0]"), Just("\"\""), Just(";"), Just("X "),
            Just("1 "), Just("0 "), Just("64 "), Just("2147483649 "), Just("-5 "), Just("1.5 "),
        ], 0..60),
    ) {
        let text: String = tokens.concat();
        if let Ok(db) = Database::from_str(&text) {
            exercise(&db, &[]);
        }
    }

    #[test]
    fn mutated_dbcs_never_panic(
        which in 0usize..4,
        edits in prop::collection::vec(edit(), 1..4),
        frames in frames(),
    ) {
        let src = &sources()[which];
        let text = edits.iter().fold(src.to_owned(), |t, e| apply(&t, e));
        match Database::from_str_with_origin(&text, "mutated.dbc") {
            Ok(db) => exercise(&db, &frames),
            Err(e) => {
                let s = e.to_string();
                prop_assert!(s.starts_with("mutated.dbc"), "error names the origin: {s}");
            }
        }
    }

    #[test]
    fn arbitrary_frames_never_panic_decode_or_e2e(frames in frames(), t in any::<u64>()) {
        for (_, db) in common::cached() {
            let mut out = vec![0.0; db.max_signal_count()];
            let mut receivers: Vec<Option<E2eReceiver>> = db
                .messages()
                .iter()
                .map(|m| E2eReceiver::new(m, E2eConfig::default()).ok())
                .collect();
            for (id, ext, data) in &frames {
                let f = frame(*id, *ext, data);
                // The same bytes offered under every message's id, too.
                for (i, m) in db.messages().iter().enumerate() {
                    let g = CanFrame::new(m.id(), data).unwrap();
                    for fr in [f, g] {
                        match m.decode(&fr, &mut out) {
                            Ok(()) => {
                                for (k, s) in m.signals().iter().enumerate() {
                                    let v = out[k];
                                    let int = matches!(s.kind(), ValueKind::Unsigned | ValueKind::Signed);
                                    prop_assert!(!int || v.is_finite() || !m.signal_is_active(k, &out));
                                }
                            }
                            Err(DecodeError::Length { .. } | DecodeError::WrongId { .. }) => {}
                            Err(e) => prop_assert!(false, "unexpected {e}"),
                        }
                        for k in 0..m.signal_count() + 1 {
                            let _ = m.decode_signal(&fr, k);
                            let _ = m.decode_raw(&fr, k);
                        }
                        if let Some(rx) = receivers[i].as_mut() {
                            let _ = rx.check(&fr, Duration::from_micros(t % (1 << 40)));
                            let _ = rx.poll(Duration::from_micros(t % (1 << 41)));
                        }
                    }
                }
                let _ = db.decode(&f, &mut out);
            }
        }
    }

    #[test]
    fn arbitrary_values_never_panic_encode(values in prop::collection::vec(any::<f64>(), 0..16)) {
        for (_, db) in common::cached() {
            for m in db.messages() {
                if let Ok(f) = m.encode(&values) {
                    prop_assert_eq!(f.len(), m.len());
                }
            }
        }
    }
}
