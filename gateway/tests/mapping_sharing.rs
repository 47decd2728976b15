//! Which parts of `[dbc.mapping]` may name one message (the IMU's two, the two wheels' status,
//! the two wheels' commands) and with which signals: `check_mapping`, run by
//! `wipcar-gateway check` and at start-up, refuses the rest by key.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use wipcar_controller::ControllerKind;
use wipcar_dbc::Database;
use wipcar_drivers::nodes::SignalMap;
use wipcar_gateway::inputs::check_mapping;
use wipcar_gateway::lab::demo;
use wipcar_sim_ecu::scenario::Scenario;

fn duo() -> (Database, SignalMap) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut db = Database::from_path(root.join("dbc/duo.dbc")).unwrap();
    let mut cfg = demo::demo_config(&Scenario::paper().unwrap(), "inproc", ControllerKind::Pd);
    demo::overlay_config(&mut cfg, &root.join("config/duo.toml")).unwrap();
    wipcar_gateway::inputs::apply_e2e(&mut db, &cfg.dbc.e2e).unwrap();
    (db, cfg.dbc.mapping)
}

fn refused(db: &Database, map: &SignalMap, needles: &[&str]) {
    let e = check_mapping(db, map)
        .expect_err("must be refused")
        .to_string();
    for n in needles {
        assert!(e.contains(n), "`{n}` not in: {e}");
    }
}

#[test]
fn the_second_vehicles_shared_messages_pass() {
    let (db, map) = duo();
    check_mapping(&db, &map).unwrap();
}

#[test]
fn one_torque_signal_for_both_wheels_is_refused() {
    let (db, mut map) = duo();
    map.wheel_right.torque_req = "TORQUE_LEFT".into();
    refused(
        &db,
        &map,
        &[
            "dbc.mapping.wheel_left_cmd",
            "dbc.mapping.wheel_right_cmd",
            "DRIVE_CMD",
            "signals.torque",
            "TORQUE_LEFT",
        ],
    );
}

#[test]
fn one_status_signal_for_both_wheels_is_refused() {
    let (db, mut map) = duo();
    map.wheel_right.motor_state = "STATE_LEFT".into();
    refused(
        &db,
        &map,
        &[
            "wheel_right_status",
            "STATE_LEFT",
            "signals.state",
            "each wheel",
        ],
    );
}

#[test]
fn a_message_shared_by_parts_that_cannot_share_is_refused() {
    let (db, mut map) = duo();
    // The pedals read from the wheels' status frame (every signal exists there).
    let p = &mut map.pedals;
    p.message = "DRIVE_STATUS".into();
    for (field, signal) in [
        (&mut p.status, "STATE_LEFT"),
        (&mut p.accel_pedal, "SPEED_LEFT"),
        (&mut p.decel_pedal, "SPEED_RIGHT"),
        (&mut p.seat_pos, "TORQUE_LEFT"),
        (&mut p.seat_occupied, "OVERCURRENT_LEFT"),
        (&mut p.estop, "OVERTEMP_LEFT"),
        (&mut p.arm, "ENCODER_LEFT"),
    ] {
        *field = signal.into();
    }
    refused(
        &db,
        &map,
        &[
            "dbc.mapping.wheel_left_status",
            "dbc.mapping.pedals",
            "DRIVE_STATUS",
            "only the IMU",
        ],
    );
}
