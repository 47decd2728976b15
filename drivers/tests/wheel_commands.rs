//! Both wheels' commands: one frame per wheel on dbc/wipcar.dbc, one frame for both on
//! dbc/duo.dbc (DRIVE_CMD, Motorola torques, Profile 1C), and the shared status frame read by
//! both wheels' drivers.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use wipcar_dbc::{CanFrame, Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender};
use wipcar_drivers::RxFrame;
use wipcar_drivers::nodes::{
    MotorState, SignalMap, WheelCommands, WheelMode, WheelNames, WheelNode,
};

fn dbc(name: &str) -> Database {
    Database::from_path(format!("{}/../dbc/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// The wheels' names of config/duo.toml.
fn duo_wheel(side: &str) -> WheelNames {
    WheelNames {
        status_message: "DRIVE_STATUS".into(),
        command_message: "DRIVE_CMD".into(),
        motor_state: format!("STATE_{side}"),
        wheel_speed: format!("SPEED_{side}"),
        wheel_pos: format!("ANGLE_{side}"),
        meas_torque: format!("TORQUE_{side}"),
        temperature: format!("TEMP_{side}"),
        fault_overcurrent: format!("OVERCURRENT_{side}"),
        fault_overtemp: format!("OVERTEMP_{side}"),
        fault_encoder: format!("ENCODER_{side}"),
        fault_watchdog: format!("WATCHDOG_{side}"),
        mode: "DRIVE_ENABLE".into(),
        torque_req: format!("TORQUE_{side}"),
    }
}

/// The frames of one cycle, every one built.
fn built(cmds: &mut WheelCommands, mode: WheelMode, torques: [f64; 2]) -> Vec<CanFrame> {
    cmds.frames_saturating([mode; 2], torques)
        .into_results()
        .collect::<Result<_, _>>()
        .unwrap()
}

#[test]
fn separate_command_messages_give_one_frame_per_wheel() {
    let db = dbc("wipcar.dbc");
    let map = SignalMap::default();
    let mut cmds = WheelCommands::new(&db, &map.wheel_left, &map.wheel_right).unwrap();
    assert!(!cmds.shared());
    let frames = built(&mut cmds, WheelMode::Torque, [1.5, -2.5]);
    let ids: Vec<_> = frames.iter().map(|f| f.id()).collect();
    let (l, r) = (
        db.message("WHEEL_L_CMD").unwrap(),
        db.message("WHEEL_R_CMD").unwrap(),
    );
    assert_eq!(ids, [l.id(), r.id()]);
    let mut v = vec![0.0; l.signal_count()];
    for (f, (c, want)) in frames.iter().zip([(l, 1.5), (r, -2.5)]) {
        c.decode(f, &mut v).unwrap();
        assert_eq!(v[c.signal_index("TORQUE_REQ").unwrap()], want);
        assert_eq!(v[c.signal_index("MODE").unwrap()], 1.0);
    }
}

#[test]
fn a_shared_command_message_carries_both_torques_in_one_protected_frame() {
    let db = dbc("duo.dbc");
    let (left, right) = (duo_wheel("LEFT"), duo_wheel("RIGHT"));
    let mut cmds = WheelCommands::new(&db, &left, &right).unwrap();
    assert!(cmds.shared());
    assert_eq!(cmds.ids().count(), 1);
    let c = db.message("DRIVE_CMD").unwrap();
    let [en, tl, tr] =
        ["DRIVE_ENABLE", "TORQUE_LEFT", "TORQUE_RIGHT"].map(|s| c.signal_index(s).unwrap());
    let mut rx = E2eReceiver::new(c, E2eConfig::default()).unwrap();
    let mut v = vec![0.0; c.signal_count()];
    for (k, (mode, tq, want)) in [
        (WheelMode::Torque, [12.34, -56.78], [12.34, -56.78, 1.0]),
        // Clamped into the DBC's [-300, 300]; a NaN becomes 0.
        (WheelMode::Torque, [400.0, f64::NAN], [300.0, 0.0, 1.0]),
        (WheelMode::Disabled, [0.0, 0.0], [0.0, 0.0, 0.0]),
    ]
    .into_iter()
    .enumerate()
    {
        let frames = built(&mut cmds, mode, tq);
        let [f] = frames.as_slice() else {
            panic!("one frame, got {}", frames.len())
        };
        assert_eq!(
            rx.check(f, Duration::from_millis(2 * k as u64)),
            E2eCheck::Ok
        );
        c.decode(f, &mut v).unwrap();
        assert!((v[tl] - want[0]).abs() < 0.011, "{k}: {}", v[tl]);
        assert!((v[tr] - want[1]).abs() < 0.011, "{k}: {}", v[tr]);
        assert_eq!(v[en], want[2]);
    }
}

#[test]
fn one_torque_signal_for_both_wheels_is_refused_by_name() {
    let db = dbc("duo.dbc");
    let left = duo_wheel("LEFT");
    let mut right = duo_wheel("RIGHT");
    right.torque_req = "TORQUE_LEFT".into();
    let e = WheelCommands::new(&db, &left, &right).expect_err("one signal, two torques");
    let msg = e.to_string();
    assert!(
        msg.contains("DRIVE_CMD") && msg.contains("TORQUE_LEFT"),
        "{msg}"
    );
}

#[test]
fn both_wheel_drivers_read_a_shared_status_frame() {
    let db = dbc("duo.dbc");
    let (ln, rn) = (duo_wheel("LEFT"), duo_wheel("RIGHT"));
    let mut wheels = [
        WheelNode::new(&db, &ln, E2eConfig::default()).unwrap(),
        WheelNode::new(&db, &rn, E2eConfig::default()).unwrap(),
    ];
    let c = db.message("DRIVE_STATUS").unwrap().clone();
    let mut tx = E2eSender::new(&c).unwrap();
    let mut v = c.initial_values();
    let set = |v: &mut Vec<f64>, s: &str, x: f64| v[c.signal_index(s).unwrap()] = x;
    set(&mut v, "STATE_LEFT", 2.0);
    set(&mut v, "STATE_RIGHT", 3.0);
    set(&mut v, "SPEED_LEFT", 1.25);
    set(&mut v, "SPEED_RIGHT", -2.5);
    set(&mut v, "OVERTEMP_RIGHT", 1.0);
    let mut frame = c.encode(&v).unwrap();
    tx.protect(&mut frame).unwrap();
    assert!(frame.is_fd() && frame.len() == 20);
    let rx = RxFrame::new(frame, Duration::from_millis(4));
    for w in &mut wheels {
        w.handle(&rx);
    }
    let now = Duration::from_millis(4);
    let (l, r) = (
        wheels[0].status(now).unwrap().value,
        wheels[1].status(now).unwrap().value,
    );
    assert_eq!(
        (l.state, l.speed, l.faults.any()),
        (MotorState::Enabled, 1.25, false)
    );
    assert_eq!((r.state, r.speed), (MotorState::Fault, -2.5));
    assert!(r.faults.overtemp && !r.faults.overcurrent);
}
