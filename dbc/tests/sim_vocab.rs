//! The vocabulary of `wipcar_dbc::vocab::sim` against sim.dbc, and sim.dbc's ids kept apart
//! from wipcar.dbc's.
#![allow(clippy::unwrap_used)]

use wipcar_dbc::vocab::{self, sim};

#[test]
fn the_built_in_text_is_the_file() {
    let file = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sim.dbc")).unwrap();
    assert_eq!(file, sim::SIM_DBC);
    assert_eq!(sim::sim_database().unwrap().origin(), "sim.dbc");
}

#[test]
fn messages_and_signals_are_the_dbcs_in_order() {
    let db = sim::sim_database().unwrap();
    let names: Vec<&str> = db.messages().iter().map(|m| m.name()).collect();
    let expected: Vec<&str> = sim::MESSAGES.iter().map(|(m, _)| *m).collect();
    assert_eq!(names, expected);
    for (message, signals) in sim::MESSAGES {
        let codec = db.message(message).unwrap();
        let got: Vec<&str> = codec.signals().iter().map(|s| s.name()).collect();
        assert_eq!(got, signals, "{message}");
    }
    let sync = db.message(sim::message::SIM_SYNC).unwrap();
    let deadline = sync
        .signal(sync.signal_index(sim::signal::SYNC_DEADLINE_US).unwrap())
        .unwrap();
    assert_eq!(
        deadline.value_of(sim::DEADLINE_NONE),
        Some(281_474_976_710_655.0)
    );
}

#[test]
fn no_id_is_shared_with_the_vehicles_dbc() {
    let sim_db = sim::sim_database().unwrap();
    let car = vocab::wipcar_database().unwrap();
    for m in sim_db.messages() {
        assert!(car.message_by_id(m.id()).is_none(), "{}", m.name());
    }
}
