//! Virtual time: two lock-step runs of the same scenario and seed, with a balancing peer on the
//! in-process bus, give identical candump logs (and truth logs); another seed does not.
#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};
use std::time::Duration;

use wipcar_dbc::{Database, E2eSender, MessageCodec};
use wipcar_drivers::candump::Recorder;
use wipcar_drivers::{CanBus, InprocBus, VirtualClock};
use wipcar_sim_ecu::lockstep::LockstepSim;
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::{Vehicle, VehicleOptions};

fn db() -> Database {
    Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap()
}

/// A shared byte buffer the truth log writes into.
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);
impl std::io::Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A crude balancing peer: on every IMU_TILT, per-wheel torque = kp tilt + kd tilt_rate.
struct Peer {
    tilt: MessageCodec,
    cmds: Vec<(MessageCodec, E2eSender)>,
    buf: Vec<f64>,
}

impl Peer {
    fn new(db: &Database) -> Self {
        let cmds = ["WHEEL_L_CMD", "WHEEL_R_CMD"]
            .iter()
            .map(|n| {
                let c = db.message(n).unwrap().clone();
                let tx = E2eSender::new(&c).unwrap();
                (c, tx)
            })
            .collect();
        Peer {
            tilt: db.message("IMU_TILT").unwrap().clone(),
            cmds,
            buf: vec![0.0; 16],
        }
    }

    fn react(&mut self, bus: &impl CanBus) {
        while let Some(rx) = bus.try_recv().unwrap() {
            if rx.frame.id() != self.tilt.id() {
                continue;
            }
            self.tilt.decode(&rx.frame, &mut self.buf).unwrap();
            let (tilt, rate) = (self.buf[3], self.buf[4]);
            let torque = (600.0 * tilt + 120.0 * rate).clamp(-200.0, 200.0);
            for (c, tx) in &mut self.cmds {
                let mode = c.signal_index("MODE").unwrap();
                let mut v = c.initial_values();
                v[mode] = c.signal(mode).unwrap().value_of("TORQUE").unwrap();
                v[c.signal_index("TORQUE_REQ").unwrap()] = torque;
                let mut f = c.encode(&v).unwrap();
                tx.protect(&mut f).unwrap();
                bus.try_send(f).unwrap();
            }
        }
    }
}

/// One 3 s run: the candump log and the truth log.
fn run(seed: u64) -> (String, String, bool) {
    let db = db();
    let scenario = Scenario::paper().unwrap();
    let clock = VirtualClock::new();
    let bus = InprocBus::new(clock.shared());
    let vehicle = Vehicle::with_options(
        &db,
        &scenario,
        VehicleOptions {
            seed: Some(seed),
            ..Default::default()
        },
    )
    .unwrap();
    let truth = Shared::default();
    let mut sim = LockstepSim::new(vehicle, bus.handle(), clock.clone())
        .with_truth_log(Box::new(truth.clone()))
        .unwrap();
    let peer_bus = bus.handle();
    let mut peer = Peer::new(&db);
    let mut rec = Recorder::new(bus.handle(), Vec::new(), "vcan0");
    let end = Duration::from_secs(3);
    loop {
        let t = sim.next_due();
        if t > end {
            break;
        }
        sim.step_to(t).unwrap();
        peer.react(&peer_bus);
        rec.record_available().unwrap();
    }
    sim.flush().unwrap();
    assert!(
        sim.stats().frames_rx > 2000,
        "the peer's commands reached the vehicle"
    );
    assert_eq!(sim.stats().frames_lost, 0);
    let fell = sim.truth().fallen;
    let log = String::from_utf8(rec.into_inner()).unwrap();
    let truth = String::from_utf8(truth.0.lock().unwrap().clone()).unwrap();
    (log, truth, fell)
}

#[test]
fn same_scenario_and_seed_give_identical_candump_logs() {
    let (log_a, truth_a, fell) = run(1);
    let (log_b, truth_b, _) = run(1);
    // Sim frames (5 per 2 ms slot + PEDALS) and the peer's 2 commands per slot, over 3 s.
    let lines = log_a.lines().count();
    assert!(lines > 1500 * 6, "{lines} lines");
    assert!(
        log_a.starts_with("(0.000000) vcan0 120#"),
        "{}",
        &log_a[..40]
    );
    assert_eq!(log_a, log_b, "candump logs identical");
    assert_eq!(truth_a, truth_b, "truth logs identical");
    assert_eq!(
        truth_a.lines().count(),
        1 + 1501,
        "header + one row per slot"
    );
    assert!(!fell, "the crude peer holds the paper's vehicle up for 3 s");
    let (log_c, _, _) = run(2);
    assert_ne!(log_a, log_c, "another seed, other noise");
}
