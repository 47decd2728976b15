//! Bad DBC input gives a clear error naming the origin, the line and the problem.
#![allow(clippy::unwrap_used)]

mod common;

use wipcar_dbc::{CanFrame, Database, DecodeError, LoadError, LoadWarning, WarningKind};

const HEAD: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: TX RX\n\n";

/// Loads HEAD + body (body starts on line 9) and returns the error text.
fn err(body: &str) -> (LoadError, String) {
    let text = format!("{HEAD}{body}");
    let e = Database::from_str_with_origin(&text, "t.dbc").unwrap_err();
    let s = e.to_string();
    (e, s)
}

fn line_of(e: &LoadError) -> Option<usize> {
    match e {
        LoadError::Syntax { line, .. } => Some(*line),
        LoadError::Invalid { line, .. } => *line,
        LoadError::Io { .. } => None,
    }
}

#[test]
fn syntax_errors_name_line_and_column() {
    let text = std::fs::read_to_string(common::path("wipcar.dbc")).unwrap();
    let (n, _) = text
        .lines()
        .enumerate()
        .find(|(_, l)| l.contains("SG_ TILT :"))
        .unwrap();
    let broken = text.replace("SG_ TILT : 16|16@1-", "SG_ TILT : 16|16@1x");
    let e = Database::from_str_with_origin(&broken, "wipcar.dbc").unwrap_err();
    match &e {
        LoadError::Syntax {
            origin,
            line,
            column,
            ..
        } => {
            assert_eq!(origin, "wipcar.dbc");
            assert_eq!(*line, n + 1, "{e}");
            assert!(*column > 1, "{e}");
        }
        other => panic!("expected a syntax error, got {other}"),
    }
    assert!(
        e.to_string().starts_with(&format!("wipcar.dbc:{}:", n + 1)),
        "{e}"
    );
    assert!(e.to_string().contains("SG_ TILT"), "quotes the line: {e}");

    let e = Database::from_str("BO_ twelve X: 8 TX\n").unwrap_err();
    assert!(e.to_string().starts_with("<string>:"), "{e}");
}

/// DBC bodies with one semantic error each: the body, the line the error must name, and words the
/// message must contain.
const SEMANTIC_ERRORS: &[(&str, usize, &[&str])] = &[
    (
        "BO_ 2048 A: 8 TX\n",
        9,
        &["message A", "2048", "out of range"],
    ),
    (
        "BO_ 70000 A: 8 TX\n",
        9,
        &["message A", "70000", "out of range"],
    ),
    (
        "BO_ 1 A: 8 TX\nBO_ 1 B: 8 TX\n",
        10,
        &["message B has id 001, already used by message A"],
    ),
    (
        "BO_ 1 A: 8 TX\nBO_ 2 A: 8 TX\n",
        10,
        &["message name A defined twice"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\n SG_ S : 8|8@1+ (1,0) [0|0] \"\" RX\n",
        10,
        &["signal S", "defined twice"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\n\nVAL_ 1 NOPE 0 \"X\" ;\n",
        12,
        &["VAL_", "NOPE", "does not define"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\n\nSIG_VALTYPE_ 1 S : 1;\n",
        10,
        &["signal S", "32 bits, not 8"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|16@1+ (1,0) [0|0] \"\" RX\n\nSIG_VALTYPE_ 1 Q : 1;\n",
        12,
        &["SIG_VALTYPE_", "Q", "does not define"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (0,0) [0|0] \"\" RX\n",
        10,
        &["signal S", "factor 0"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [5|1] \"\" RX\n",
        10,
        &["signal S", "minimum above maximum"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|0@1+ (1,0) [0|0] \"\" RX\n",
        10,
        &["signal S", "0 bits"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 18446744073709551615|8@1+ (1,0) [0|0] \"\" RX\n",
        10,
        &[
            "signal S",
            "start bit 18446744073709551615",
            "beyond any CAN FD frame",
        ],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 18446744073709551615|8@0+ (1,0) [0|0] \"\" RX\n",
        10,
        &[
            "signal S",
            "start bit 18446744073709551615",
            "beyond any CAN FD frame",
        ],
    ),
    (
        "BO_ 1 A: 18446744073709551615 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\n",
        9,
        &[
            "message A",
            "length 18446744073709551615 bytes",
            "at most 64",
        ],
    ),
    (
        "BO_ 1 A: 65 TX\n",
        9,
        &["message A", "length 65 bytes", "at most 64"],
    ),
    (
        "BO_ 1 A: 8 TX\n\nBA_DEF_ BO_ \"E2EDataID\" INT 0 100000;\nBA_ \"E2EDataID\" BO_ 1 70000;\n",
        9,
        &["message A", "E2EDataID", "0..=65535"],
    ),
    (
        "BO_ 1 A: 8 TX\n\nBA_DEF_ BO_ \"GenMsgCycleTime\" STRING ;\nBA_ \"GenMsgCycleTime\" BO_ 1 \"fast\";\n",
        9,
        &["message A", "GenMsgCycleTime", "milliseconds"],
    ),
];

#[test]
fn semantic_errors_name_line_message_and_signal() {
    for (body, line, words) in SEMANTIC_ERRORS {
        let (e, s) = err(body);
        assert_eq!(line_of(&e), Some(*line), "{s}\n--- for ---\n{body}");
        assert!(s.starts_with(&format!("t.dbc:{line}: ")), "{s}");
        for w in *words {
            assert!(
                s.contains(w),
                "{s:?} should mention {w:?}\n--- for ---\n{body}"
            );
        }
    }
}

/// DBC bodies cantools loads non-strictly: they load, with one warning naming the line, the
/// message and the signal: (body, line, kind, signal, words of the reason).
/// (body, line, kind, signal, words of the reason).
type WarningCase = (
    &'static str,
    usize,
    WarningKind,
    Option<&'static str>,
    &'static [&'static str],
);

const LOAD_WARNINGS: &[WarningCase] = &[
    (
        "BO_ 1 A: 2 TX\n SG_ S : 10|8@1+ (1,0) [0|0] \"\" RX\n",
        10,
        WarningKind::OutOfFrame,
        Some("S"),
        &["runs past the 2-byte frame"],
    ),
    (
        "BO_ 1 A: 2 TX\n SG_ S : 3|16@0+ (1,0) [0|0] \"\" RX\n",
        10,
        WarningKind::OutOfFrame,
        Some("S"),
        &["Motorola", "runs past"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\n SG_ T : 4|8@1+ (1,0) [0|0] \"\" RX\n",
        11,
        WarningKind::Overlap,
        Some("T"),
        &["overlaps signal S", "same byte order"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\n SG_ T : 7|8@0+ (1,0) [0|0] \"\" RX\n",
        11,
        WarningKind::Overlap,
        Some("T"),
        &["overlaps signal S", "Motorola vs Intel"],
    ),
    (
        "BO_ 1 A: 64 TX\n SG_ S : 510|8@1+ (1,0) [0|0] \"\" RX\n",
        10,
        WarningKind::OutOfFrame,
        Some("S"),
        &["runs past the 64-byte frame"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ S m0 : 0|8@1+ (1,0) [0|0] \"\" RX\n",
        9,
        WarningKind::Multiplexing,
        None,
        &["without a multiplexor"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ M1 M : 0|8@1+ (1,0) [0|0] \"\" RX\n SG_ M2 M : 8|8@1+ (1,0) [0|0] \"\" RX\n",
        9,
        WarningKind::Multiplexing,
        None,
        &["2 multiplexors"],
    ),
    (
        "BO_ 1 A: 8 TX\n SG_ M1 M : 0|8@1+ (1,0) [0|0] \"\" RX\n SG_ S m0 : 8|8@1+ (1,0) [0|0] \"\" RX\n\nSG_MUL_VAL_ 1 S M1 0-0;\n",
        9,
        WarningKind::Multiplexing,
        None,
        &["1 SG_MUL_VAL_ entries"],
    ),
];

#[test]
fn what_cantools_loads_loads_with_a_warning() {
    for (body, line, kind, signal, words) in LOAD_WARNINGS {
        let text = format!("{HEAD}{body}");
        let db = Database::from_str_with_origin(&text, "t.dbc")
            .unwrap_or_else(|e| panic!("{e}\n--- for ---\n{body}"));
        let ws: Vec<&LoadWarning> = db.warnings().collect();
        assert_eq!(ws.len(), 1, "{ws:?}\n--- for ---\n{body}");
        let w = ws[0];
        assert_eq!(db.messages()[0].warnings(), std::slice::from_ref(w));
        assert_eq!(
            (w.kind, w.line, w.message.as_str(), w.signal.as_deref()),
            (*kind, Some(*line), "A", *signal),
            "{w}"
        );
        let s = w.to_string();
        assert!(s.starts_with(&format!("line {line}: message A")), "{s}");
        for word in *words {
            assert!(s.contains(word), "{s:?} should mention {word:?}");
        }
    }
}

/// A 64-byte CAN FD message is no problem: it loads without a warning, decodes from an FD
/// frame and from its bytes alike, and encodes into an FD frame (bit rate switch on).
#[test]
fn fd_messages_load_decode_and_encode_without_a_warning() {
    let body = "BO_ 1 A: 64 TX\n SG_ S : 500|8@1+ (1,0) [0|0] \"\" RX\n SG_ M : 7|16@0+ (1,0) [0|0] \"\" RX\n SG_ L : 440|20@0- (0.5,0) [0|0] \"\" RX\n";
    let db = Database::from_str(&format!("{HEAD}{body}")).unwrap();
    assert_eq!(db.warnings().count(), 0);
    let m = &db.messages()[0];
    assert!(m.is_fd());
    let mut fd = [0u8; 64];
    fd[62] = 0xA0;
    fd[63] = 0x0B;
    fd[0] = 0x12;
    fd[1] = 0x34;
    let mut out = vec![0.0; 3];
    m.decode_bytes(&fd, &mut out).unwrap();
    assert_eq!(out[..2], [f64::from(0xBAu8), f64::from(0x1234u16)]);
    let frame = CanFrame::new_fd(m.id(), &fd, wipcar_dbc::FdFlags::default()).unwrap();
    let mut from_frame = vec![0.0; 3];
    m.decode(&frame, &mut from_frame).unwrap();
    assert_eq!(from_frame, out);
    let values = [186.0, 4660.0, -1234.5];
    let encoded = m.encode(&values).unwrap();
    assert_eq!(encoded.len(), 64);
    assert_eq!(
        encoded.fd_flags(),
        Some(wipcar_dbc::FdFlags {
            brs: true,
            esi: false
        })
    );
    m.decode(&encoded, &mut out).unwrap();
    assert_eq!(out, values);
    assert_eq!(encoded.data()[..2], [0x12, 0x34]);
    assert_eq!(encoded.data()[62..], [0xA0, 0x0B]);
}

#[test]
fn warned_layouts_decode_as_cantools() {
    let data = [0x12u8, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0xDE, 0xF0];
    let load = |body: &str| Database::from_str(&format!("{HEAD}{body}")).unwrap();
    // Overlap in one byte order: cantools' unpack fails, on every frame.
    let db = load(LOAD_WARNINGS[2].0);
    let m = &db.messages()[0];
    let mut out = vec![0.0; 2];
    let e = m.decode_bytes(&data, &mut out).unwrap_err();
    assert!(matches!(e, DecodeError::Unpack { .. }), "{e}");
    let frame = CanFrame::new(m.id(), &data).unwrap();
    assert_eq!(m.decode(&frame, &mut out).unwrap_err(), e);
    // Across byte orders: both decode from the shared bits (cantools gives S = T = 0x12).
    let db = load(LOAD_WARNINGS[3].0);
    db.messages()[0].decode_bytes(&data, &mut out).unwrap();
    assert_eq!(out, [18.0, 18.0]);
    // Past the frame: every frame is an error.
    let db = load(LOAD_WARNINGS[0].0);
    let e = db.messages()[0]
        .decode_bytes(&data[..2], &mut out)
        .unwrap_err();
    assert!(matches!(e, DecodeError::Unpack { .. }), "{e}");
    // A signal past a 64-byte FD frame: every frame is an error.
    let db = load(LOAD_WARNINGS[4].0);
    let e = db.messages()[0]
        .decode_bytes(&[0u8; 64], &mut out)
        .unwrap_err();
    assert!(matches!(e, DecodeError::Unpack { .. }), "{e}");
    // mN without M: a plain signal, as in cantools.
    let db = load(LOAD_WARNINGS[5].0);
    db.messages()[0].decode_bytes(&data, &mut out).unwrap();
    assert_eq!(out[0], 18.0);
}

#[test]
fn extended_multiplexing_decodes_as_cantools() {
    // M1 selects S for values 0 and 3..=5 (SG_MUL_VAL_ ranges); N (m1M) is present for M1 = 1
    // and selects T for N = 7.
    let db = Database::from_str(&format!(
        "{HEAD}BO_ 1 A: 8 TX\n SG_ M1 M : 0|8@1+ (1,0) [0|0] \"\" RX\n SG_ S m0 : 8|8@1+ (1,0) [0|0] \"\" RX\n SG_ N m1M : 16|8@1+ (1,0) [0|0] \"\" RX\n SG_ T m7 : 24|8@1+ (1,0) [0|0] \"\" RX\n\nSG_MUL_VAL_ 1 S M1 0-0, 3-5;\nSG_MUL_VAL_ 1 N M1 1-1;\nSG_MUL_VAL_ 1 T N 7-7;\n"
    ))
    .unwrap();
    let m = &db.messages()[0];
    let decode = |d: [u8; 8]| {
        let mut out = vec![0.0; 4];
        let mut active = vec![false; 4];
        m.decode_bytes_active(&d, &mut out, &mut active).map(|()| {
            (0..4)
                .filter(|&i| active[i])
                .map(|i| (m.signals()[i].name().to_owned(), out[i]))
                .collect::<Vec<_>>()
        })
    };
    let pairs = |v: &[(&str, f64)]| {
        v.iter()
            .map(|(n, x)| (n.to_string(), *x))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        decode([4, 9, 0, 0, 0, 0, 0, 0]).unwrap(),
        pairs(&[("M1", 4.0), ("S", 9.0)])
    );
    assert_eq!(
        decode([1, 9, 7, 5, 0, 0, 0, 0]).unwrap(),
        pairs(&[("M1", 1.0), ("N", 7.0), ("T", 5.0)])
    );
    let e = decode([2, 0, 0, 0, 0, 0, 0, 0]).unwrap_err();
    assert!(
        matches!(&e, DecodeError::UnknownMultiplexor { signal, value: 2, .. } if &**signal == "M1"),
        "{e}"
    );
    let e = decode([1, 0, 8, 0, 0, 0, 0, 0]).unwrap_err();
    assert!(
        matches!(&e, DecodeError::UnknownMultiplexor { signal, value: 8, .. } if &**signal == "N"),
        "{e}"
    );
}

#[test]
fn files_are_named_and_latin1_is_read() {
    let e = Database::from_path("/nonexistent/x.dbc").unwrap_err();
    assert!(matches!(e, LoadError::Io { .. }));
    assert!(
        e.to_string()
            .starts_with("/nonexistent/x.dbc: cannot read DBC file"),
        "{e}"
    );

    let dir = std::env::temp_dir().join(format!("wipcar-dbc-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("latin1.dbc");
    let mut bytes = format!("{HEAD}BO_ 1 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"").into_bytes();
    bytes.push(0xB0); // degree sign in Latin-1 / CP1252: not UTF-8
    bytes.extend_from_slice(b"C\" RX\n");
    std::fs::write(&p, &bytes).unwrap();
    let db = Database::from_path(&p).unwrap();
    assert_eq!(db.message("A").unwrap().signals()[0].unit(), "\u{b0}C");
    let bad = dir.join("bad.dbc");
    std::fs::write(&bad, format!("{HEAD}BO_ 2048 A: 8 TX\n")).unwrap();
    let e = Database::from_path(&bad).unwrap_err();
    assert!(
        e.to_string().starts_with(&format!("{}:9: ", bad.display())),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn harmless_oddities_load() {
    // Vector's pseudo-message for unattached signals is skipped; [0|0] means no limit.
    let db = Database::from_str(&format!(
        "{HEAD}BO_ 3221225472 VECTOR__INDEPENDENT_SIG_MSG: 0 Vector__XXX\n SG_ Orphan : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\nBO_ 5 B: 0 TX\n"
    ))
    .unwrap();
    assert_eq!(db.messages().len(), 1);
    assert!(db.message("VECTOR__INDEPENDENT_SIG_MSG").is_err());
    assert_eq!(db.message("B").unwrap().len(), 0);
}

#[test]
fn a_multiplexor_that_selects_nothing_takes_any_value() {
    // As cantools: no mN signals and no value table, so no branches and no unknown value.
    let db = Database::from_str(&format!(
        "{HEAD}BO_ 1 A: 2 TX\n SG_ M1 M : 0|1@1+ (1,0) [0|0] \"\" RX\n SG_ S : 8|8@1+ (1,0) [0|0] \"\" RX\n"
    ))
    .unwrap();
    let mut out = vec![0.0; 2];
    db.messages()[0].decode_bytes(&[1, 7], &mut out).unwrap();
    assert_eq!(out, [1.0, 7.0]);
}
