//! Property tests: no scenario text panics the parser (every error is one line naming the file),
//! and no sequence of received frames panics the vehicle or spoils its own frames.
#![allow(clippy::unwrap_used)]

use std::sync::OnceLock;
use std::time::Duration;

use proptest::prelude::*;
use wipcar_dbc::{CanFrame, CanId, Database, E2eCheck, E2eConfig, E2eReceiver};
use wipcar_sim_ecu::scenario::{PAPER_TOML, Scenario};
use wipcar_sim_ecu::vehicle::Vehicle;

fn db() -> &'static Database {
    static DB: OnceLock<Database> = OnceLock::new();
    DB.get_or_init(|| {
        Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap()
    })
}

fn check_error_shape(text: &str) {
    if let Err(e) = Scenario::from_toml(text, "p.toml") {
        let s = e.to_string();
        assert!(s.starts_with("p.toml: "), "{s}");
        assert!(!s.contains('\n'), "one line: {s:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        check_error_shape(&text);
    }

    #[test]
    fn mutated_paper_files_never_panic(line in 0usize..60, value in prop_oneof![
        any::<f64>().prop_map(|x| format!("{x:?}")),
        Just("\"text\"".to_string()),
        Just("[1, 2]".to_string()),
        Just("true".to_string()),
        Just("-1e400".to_string()),
        Just("".to_string()),
    ]) {
        let mut lines: Vec<String> = PAPER_TOML.lines().map(str::to_string).collect();
        let n = line % lines.len();
        if let Some((key, _)) = lines[n].split_once('=') {
            lines[n] = format!("{key}= {value}");
        } else {
            lines.remove(n);
        }
        check_error_shape(&lines.join("\n"));
    }

    #[test]
    fn arbitrary_received_frames_never_disturb_the_vehicle_frames(
        frames in proptest::collection::vec(
            (prop_oneof![Just(0x110u16), Just(0x111u16), 0u16..0x800], proptest::collection::vec(any::<u8>(), 0..=8), 0u64..200),
            0..200,
        )
    ) {
        let db = db();
        let mut v = Vehicle::new(db, &Scenario::paper().unwrap()).unwrap();
        let mut sorted = frames.clone();
        sorted.sort_by_key(|f| f.2);
        let mut out = Vec::new();
        for (id, data, ms) in sorted {
            let f = CanFrame::new(CanId::Standard(id), &data).unwrap();
            let t = Duration::from_millis(ms);
            v.receive(&f, t);
            v.advance_to(t, &mut out).unwrap();
        }
        v.advance_to(Duration::from_millis(200), &mut out).unwrap();
        prop_assert_eq!(out.len(), 101 * 4 + 11);
        let mut buf = vec![0.0; 16];
        let mut rx = std::collections::HashMap::new();
        for f in &out {
            let codec = db.message_by_id(f.frame.id()).unwrap();
            codec.decode(&f.frame, &mut buf).unwrap();
            let r = rx
                .entry(f.frame.id())
                .or_insert_with(|| E2eReceiver::new(codec, E2eConfig::default()).unwrap());
            prop_assert_eq!(r.check(&f.frame, f.at), E2eCheck::Ok);
        }
        prop_assert!(v.truth().state.is_finite());
    }
}
