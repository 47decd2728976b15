//! The torque-off gate on a vehicle whose wheels share one command message (dbc/duo.dbc's
//! DRIVE_CMD): a trip sends one DRIVE_CMD, DISABLED with both torques 0, whose E2E counter
//! follows the loop's last frame (the drive's receiver accepts it), then the state frame; the
//! loop's later frames are refused.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::time::Duration;

use wipcar_controller::ControllerKind;
use wipcar_dbc::{Database, E2eCheck, E2eConfig, E2eReceiver};
use wipcar_drivers::{CanBus, InprocBus, VirtualClock};
use wipcar_gateway::lab::demo;
use wipcar_gateway::outputs::Outputs;
use wipcar_gateway::torque_off::{TorqueOffGate, Trip};
use wipcar_sim_ecu::scenario::Scenario;

#[test]
fn a_trip_disables_both_wheels_in_the_one_shared_command_frame() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let db = Database::from_path(root.join("dbc/duo.dbc")).unwrap();
    let scenario = Scenario::paper().unwrap();
    let mut cfg = demo::demo_config(&scenario, "inproc", ControllerKind::NeuralAdaptive);
    demo::overlay_config(&mut cfg, &root.join("config/duo.toml")).unwrap();
    let mut outputs = Outputs::new(&db, &cfg.dbc.mapping).unwrap();
    let ids = outputs.ids();
    assert_eq!(ids[0], ids[1], "one command message for both wheels");

    let clock: wipcar_drivers::SharedClock = std::sync::Arc::new(VirtualClock::new());
    let bus = InprocBus::new(clock);
    let (tx, rx) = (bus.handle(), bus.handle());
    let gate = TorqueOffGate::new(outputs.clone());
    // The loop: three cycles of torque through the gate.
    for _ in 0..3 {
        for f in outputs.wheel_commands(true, [10.0, -10.0]) {
            assert!(gate.send(&tx, f.unwrap()));
        }
    }
    assert_eq!(
        gate.trip(&tx, Trip::Watchdog),
        2,
        "one DRIVE_CMD and VCU_STATUS"
    );
    for f in outputs.wheel_commands(true, [10.0, -10.0]) {
        assert!(!gate.send(&tx, f.unwrap()), "refused after the trip");
    }

    let cmd = db.message("DRIVE_CMD").unwrap();
    let state = db.message("VCU_STATUS").unwrap();
    let mut e2e = E2eReceiver::new(cmd, E2eConfig::default()).unwrap();
    let mut v = vec![0.0; cmd.signal_count()];
    let [en, tl, tr] =
        ["DRIVE_ENABLE", "TORQUE_LEFT", "TORQUE_RIGHT"].map(|s| cmd.signal_index(s).unwrap());
    let mut cmds = Vec::new();
    let mut states = Vec::new();
    while let Some(r) = rx.try_recv().unwrap() {
        if r.frame.id() == cmd.id() {
            let k = cmds.len() as u64;
            assert_eq!(
                e2e.check(&r.frame, Duration::from_millis(2 * k)),
                E2eCheck::Ok,
                "DRIVE_CMD {k}: the trip's frame continues the counter"
            );
            cmd.decode(&r.frame, &mut v).unwrap();
            cmds.push((v[en], v[tl], v[tr]));
        } else {
            assert_eq!(r.frame.id(), state.id());
            let mut s = vec![0.0; state.signal_count()];
            state.decode(&r.frame, &mut s).unwrap();
            states.push(s);
        }
    }
    assert_eq!(cmds.len(), 4, "three cycles and the trip's one frame");
    assert!(
        cmds[..3].iter().all(|c| *c == (1.0, 10.0, -10.0)),
        "{cmds:?}"
    );
    assert_eq!(cmds[3], (0.0, 0.0, 0.0), "DISABLED, both torques 0");
    assert_eq!(states.len(), 1);
    let sup = states[0][state.signal_index("VCU_MODE").unwrap()];
    assert_eq!(
        state.signals()[state.signal_index("VCU_MODE").unwrap()].value_of("FAULT"),
        Some(sup)
    );
}
