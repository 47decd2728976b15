//! One `NeuralAdaptive::step` (both networks, 32 + 729 nodes, and both weight updates), and the
//! two baselines for scale.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use wipcar_controller::{
    ComputedTorque, ComputedTorqueConfig, Controller, Measurement, NeuralAdaptive,
    NeuralAdaptiveConfig, Pd, PdConfig, Reference,
};

fn inputs(k: u64) -> (Measurement, Reference) {
    let t = (k % 10_000) as f64 * 0.002;
    (
        Measurement {
            heading: 0.2 * t + 0.01 * (5.0 * t).sin(),
            heading_rate: 0.2 + 0.05 * (5.0 * t).cos(),
            tilt: 0.02 * (3.0 * t).sin(),
            tilt_rate: 0.06 * (3.0 * t).cos(),
            speed: 0.3,
        },
        Reference {
            heading: 0.2 * t,
            heading_rate: 0.2,
            ..Reference::default()
        },
    )
}

fn bench(c: &mut Criterion, name: &str, ctl: &mut dyn Controller) {
    let mut k = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            let (m, r) = inputs(k);
            black_box(ctl.step(black_box(&m), black_box(&r), 0.002))
        })
    });
}

fn steps(c: &mut Criterion) {
    let mut na = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).expect("defaults are valid");
    bench(c, "neural_adaptive_step", &mut na);
    let mut pd = Pd::new(PdConfig::default()).expect("defaults are valid");
    bench(c, "pd_step", &mut pd);
    let mut ct = ComputedTorque::new(ComputedTorqueConfig::default()).expect("defaults are valid");
    bench(c, "computed_torque_step", &mut ct);
}

criterion_group!(benches, steps);
criterion_main!(benches);
