//! Cost of the emulated vehicle: one second of the paper's scenario (500 slots of 2 ms: 1000
//! RK4 plant steps at 1 kHz, 2,050 frames built, encoded and E2E protected, with 5 % noise),
//! and one slot, with the motors commanded every slot as a gateway would.
#![allow(clippy::unwrap_used, missing_docs)]

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use wipcar_dbc::{CanFrame, Database, E2eSender};
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::{EmittedFrame, Vehicle, VehicleOptions};

fn commands(db: &Database) -> Vec<CanFrame> {
    // 15 frames per motor: one full counter cycle, replayed.
    let mut out = Vec::new();
    for name in ["WHEEL_L_CMD", "WHEEL_R_CMD"] {
        let c = db.message(name).unwrap();
        let mut tx = E2eSender::new(c).unwrap();
        let mode = c.signal_index("MODE").unwrap();
        let mut v = c.initial_values();
        v[mode] = c.signal(mode).unwrap().value_of("TORQUE").unwrap();
        for _ in 0..15 {
            let mut f = c.encode(&v).unwrap();
            tx.protect(&mut f).unwrap();
            out.push(f);
        }
    }
    out
}

/// One 2 ms slot `k`: both motors' commands of the slot in, the frames due out.
fn slot(v: &mut Vehicle, cmds: &[CanFrame], k: u64, out: &mut Vec<EmittedFrame>) {
    let t = Duration::from_millis(2 * k);
    let i = (k % 15) as usize;
    v.receive(&cmds[i], t);
    v.receive(&cmds[15 + i], t);
    out.clear();
    v.advance_to(t, out).unwrap();
}

fn bench(c: &mut Criterion) {
    let db =
        Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap();
    let scenario = Scenario::paper().unwrap();
    let cmds = commands(&db);
    let fresh = || {
        let opts = VehicleOptions::default();
        Vehicle::with_options(&db, &scenario, opts).unwrap()
    };
    let mut out: Vec<EmittedFrame> = Vec::with_capacity(4096);
    c.bench_function(
        "vehicle: 1 s of the paper scenario (500 slots, commanded)",
        |b| {
            b.iter_batched(
                fresh,
                |mut v| {
                    for k in 0..500u64 {
                        slot(&mut v, &cmds, k, &mut out);
                    }
                    v
                },
                criterion::BatchSize::SmallInput,
            )
        },
    );
    let mut v = fresh();
    let mut k = 0u64;
    c.bench_function(
        "vehicle: one 2 ms slot (2 commands in, 4-5 frames out)",
        |b| {
            b.iter(|| {
                slot(&mut v, &cmds, k, &mut out);
                k += 1;
                out.len()
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
