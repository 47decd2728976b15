//! The vocabulary of `wipcar_dbc::vocab` against wipcar.dbc: every message and signal name,
//! every value table (raw values and labels), and every value table of the DBC covered by an
//! enum.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeSet;

use wipcar_dbc::Database;
use wipcar_dbc::vocab::{
    self, ArmSwitch, EstopFlag, EstopSwitch, FaultBit, FaultCode, ImuStatus, MotorState,
    PedalStatus, SeatSwitch, Side, SupState, ValueTable, WheelMode,
};

fn db() -> Database {
    vocab::wipcar_database().unwrap()
}

#[test]
fn the_built_in_text_is_the_file() {
    let file = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/wipcar.dbc")).unwrap();
    assert_eq!(file, vocab::WIPCAR_DBC);
    assert_eq!(db().origin(), "wipcar.dbc");
}

#[test]
fn messages_and_signals_are_the_dbcs_in_order() {
    let db = db();
    let names: Vec<&str> = db.messages().iter().map(|m| m.name()).collect();
    let expected: Vec<&str> = vocab::MESSAGES.iter().map(|(m, _)| *m).collect();
    assert_eq!(names, expected);
    for (message, signals) in vocab::MESSAGES {
        let codec = db.message(message).unwrap();
        let got: Vec<&str> = codec.signals().iter().map(|s| s.name()).collect();
        assert_eq!(got, signals, "{message}");
    }
}

#[test]
fn sides_name_their_messages() {
    assert_eq!(Side::Left.status_message(), vocab::message::WHEEL_L_STATUS);
    assert_eq!(Side::Right.status_message(), vocab::message::WHEEL_R_STATUS);
    assert_eq!(Side::Left.command_message(), vocab::message::WHEEL_L_CMD);
    assert_eq!(Side::Right.command_message(), vocab::message::WHEEL_R_CMD);
    for side in Side::BOTH {
        db().message(side.status_message()).unwrap();
        db().message(side.command_message()).unwrap();
    }
}

/// The (raw, label) pairs of `E`.
fn table<E: ValueTable>() -> Vec<(i64, String)> {
    E::ALL
        .iter()
        .map(|v| (i64::from(v.raw()), v.label().to_string()))
        .collect()
}

/// Checks `E` against every signal named `signal` in the DBC (at least one); returns how many.
fn check_signal<E: ValueTable>(db: &Database, signal: &str) -> usize {
    let mut n = 0;
    for m in db.messages() {
        for s in m.signals().iter().filter(|s| s.name() == signal) {
            assert_eq!(s.value_table(), table::<E>(), "{}.{}", m.name(), signal);
            n += 1;
        }
    }
    assert!(n > 0, "no signal {signal}");
    n
}

fn check_enum<E: ValueTable + std::fmt::Display>(db: &Database, signals: &[&str]) -> usize {
    for (i, v) in E::ALL.iter().enumerate() {
        assert_eq!(usize::from(v.raw()), i, "{v:?}: raw values are 0, 1, ...");
        assert_eq!(E::from_raw(v.raw()), Some(*v));
        assert_eq!(E::from_label(v.label()), Some(*v));
        assert_eq!(v.name(), v.label().to_ascii_lowercase());
        assert_eq!(v.to_string(), v.name());
    }
    assert_eq!(E::from_raw(u8::try_from(E::ALL.len()).unwrap()), None);
    assert_eq!(E::from_label("NO_SUCH_LABEL"), None);
    assert_eq!(signals[0], E::SIGNAL);
    signals.iter().map(|s| check_signal::<E>(db, s)).sum()
}

#[test]
fn every_enum_is_its_value_table_and_every_value_table_has_an_enum() {
    let db = db();
    let covered = check_enum::<SupState>(&db, &[SupState::SIGNAL])
        + check_enum::<FaultCode>(&db, &[FaultCode::SIGNAL])
        + check_enum::<EstopFlag>(&db, &[EstopFlag::SIGNAL])
        + check_enum::<ImuStatus>(&db, &[ImuStatus::SIGNAL])
        + check_enum::<WheelMode>(&db, &[WheelMode::SIGNAL])
        + check_enum::<MotorState>(&db, &[MotorState::SIGNAL])
        + check_enum::<FaultBit>(&db, &vocab::FAULT_BIT_SIGNALS)
        + check_enum::<PedalStatus>(&db, &[PedalStatus::SIGNAL])
        + check_enum::<SeatSwitch>(&db, &[SeatSwitch::SIGNAL])
        + check_enum::<EstopSwitch>(&db, &[EstopSwitch::SIGNAL])
        + check_enum::<ArmSwitch>(&db, &[ArmSwitch::SIGNAL]);
    let with_table: usize = db
        .messages()
        .iter()
        .map(|m| {
            m.signals()
                .iter()
                .filter(|s| !s.value_table().is_empty())
                .count()
        })
        .sum();
    assert_eq!(covered, with_table, "a VAL_ table of the DBC has no enum");
}

#[test]
fn the_names_the_outputs_use() {
    // summary.json, run.csv and logs print these; GW_STATE and MAVLink carry the raw values.
    let states: Vec<&str> = SupState::ALL.iter().map(|s| s.name()).collect();
    assert_eq!(states, ["init", "standby", "armed", "fault", "estop"]);
    assert_eq!(SupState::default(), SupState::Init);
    assert_eq!(FaultCode::default(), FaultCode::None);
    assert_eq!(FaultCode::ALL.len(), 16);
    assert_eq!(FaultCode::Internal.raw(), 15);
    assert_eq!(FaultCode::WheelLTimeout.label(), "WHEEL_L_TIMEOUT");
    assert_eq!(MotorState::Watchdog.name(), "watchdog");
}

#[test]
fn signal_constants_are_unique() {
    let all: Vec<&str> = vocab::MESSAGES
        .iter()
        .flat_map(|(_, s)| s.iter().copied())
        .collect();
    let unique: BTreeSet<&str> = all.iter().copied().collect();
    // Shared names: CHECKSUM, COUNTER in 8 messages, IMU_STATUS twice, the wheel signals twice.
    assert_eq!(unique.len(), 31);
}
