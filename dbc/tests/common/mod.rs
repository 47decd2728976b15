//! Helpers shared by the integration tests: load the DBCs of the repository, and the raw value
//! range of a signal as the DBC allows it.
#![allow(dead_code)]

use std::path::PathBuf;

use wipcar_dbc::{Database, SignalCodec, ValueKind};

/// Path of a file under dbc/.
pub fn path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The vehicle's DBC.
pub fn wipcar() -> Database {
    Database::from_path(path("wipcar.dbc")).expect("wipcar.dbc loads")
}

/// The fixture DBCs (name, database).
pub fn fixtures() -> Vec<(&'static str, Database)> {
    ["motorola", "float_signed", "extended_mux"]
        .into_iter()
        .map(|n| {
            let db = Database::from_path(path(&format!("fixtures/{n}.dbc")))
                .unwrap_or_else(|e| panic!("fixture {n}: {e}"));
            (n, db)
        })
        .collect()
}

/// Every database the tests cover.
pub fn all_databases() -> Vec<(&'static str, Database)> {
    let mut v = vec![("wipcar", wipcar())];
    v.extend(fixtures());
    v
}

/// Inclusive range of integer raw values (as signed i128) that the bits carry and whose
/// physical value lies in the DBC range.
pub fn raw_range(s: &SignalCodec) -> (i128, i128) {
    let n = u32::from(s.bit_len());
    let (mut lo, mut hi) = match s.kind() {
        ValueKind::Signed => (-(1i128 << (n - 1)), (1i128 << (n - 1)) - 1),
        _ => (0, (1i128 << n) - 1),
    };
    if let (Some(min), Some(max)) = (s.minimum(), s.maximum()) {
        let a = (min - s.offset()) / s.factor();
        let b = (max - s.offset()) / s.factor();
        let (a, b) = if a <= b { (a, b) } else { (b, a) };
        // Small slack for decimal factors like 0.001 (cantools' tolerance is factor * 1e-6).
        lo = lo.max((a - 1e-6).ceil() as i128);
        hi = hi.min((b + 1e-6).floor() as i128);
    }
    assert!(lo <= hi, "signal {} has an empty raw range", s.name());
    (lo, hi)
}

/// Maps an arbitrary u64 onto the raw range, with both ends reachable.
pub fn pick_raw(s: &SignalCodec, x: u64) -> i128 {
    let (lo, hi) = raw_range(s);
    let span = (hi - lo) as u128 + 1;
    match x {
        0 => lo,
        u64::MAX => hi,
        _ => lo + (u128::from(x) % span) as i128,
    }
}

/// Physical value of an integer raw value. Above 53 bits, f64 cannot hold every integer: the
/// raw value is rounded to the nearest double that still fits the bits.
pub fn physical(s: &SignalCodec, raw: i128) -> f64 {
    let (lo, hi) = raw_range(s);
    let mut r = raw as f64;
    while r as i128 > hi {
        r = r.next_down();
    }
    while (r as i128) < lo {
        r = r.next_up();
    }
    r * s.factor() + s.offset()
}

/// Tolerance for comparing physical values that went through f64 scaling.
pub fn tolerance(s: &SignalCodec, v: f64) -> f64 {
    s.factor().abs() * 1e-6 + v.abs() * 1e-12
}

/// [`all_databases`] loaded once per test binary (for property tests that run many cases;
/// the decode-error counters are shared, so do not assert on them).
pub fn cached() -> &'static [(&'static str, Database)] {
    static DBS: std::sync::OnceLock<Vec<(&'static str, Database)>> = std::sync::OnceLock::new();
    DBS.get_or_init(all_databases)
}
