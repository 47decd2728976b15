//! Cost of the node drivers' per-frame work: E2E check + decode + typed value (ImuNode on
//! IMU_TILT), and building a protected command frame (WheelNode::command).
#![allow(missing_docs, clippy::unwrap_used)]

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use wipcar_dbc::{Database, E2eConfig, E2eSender};
use wipcar_drivers::RxFrame;
use wipcar_drivers::nodes::{ImuNode, SignalMap, WheelMode, WheelNode};

fn bench(c: &mut Criterion) {
    let db =
        Database::from_str_with_origin(include_str!("../../dbc/wipcar.dbc"), "wipcar.dbc").unwrap();
    let map = SignalMap::default();
    let codec = db.message("IMU_TILT").unwrap();
    let mut tx = E2eSender::new(codec).unwrap();
    let values = codec.initial_values();
    // 15 frames: one full counter cycle, so every check is Ok
    let frames: Vec<_> = (0..15)
        .map(|_| {
            let mut f = codec.encode(&values).unwrap();
            tx.protect(&mut f).unwrap();
            f
        })
        .collect();
    let mut imu = ImuNode::new(&db, &map.imu, E2eConfig::default()).unwrap();
    let mut t = Duration::ZERO;
    let mut k = 0;
    c.bench_function("node/imu_tilt_handle", |b| {
        b.iter(|| {
            t += Duration::from_millis(2);
            let rx = RxFrame::new(frames[k], t);
            k = (k + 1) % frames.len();
            black_box(imu.handle(black_box(&rx)));
            black_box(imu.tilt(t))
        })
    });
    let mut wheel = WheelNode::new(&db, &map.wheel_left, E2eConfig::default()).unwrap();
    c.bench_function("node/wheel_command", |b| {
        b.iter(|| black_box(wheel.command(WheelMode::Torque, black_box(12.5)).unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
