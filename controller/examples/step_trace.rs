//! Prints a deterministic trace of `NeuralAdaptive::step` (default configuration) for the NumPy
//! cross-check (`tests/python/numpy_step.py --check`): one CSV line per step,
//! `k,left,right,weight_norm_heading,weight_norm_tilt`.
//!
//! `cargo run --release -p wipcar-controller --example step_trace -- [STEPS]`

use wipcar_controller::{Controller, Measurement, NeuralAdaptive, NeuralAdaptiveConfig, Reference};

/// The inputs of step k (the same formulas are in numpy_step.py).
fn inputs(k: usize) -> (Measurement, Reference) {
    let t = k as f64 * 0.002;
    (
        Measurement {
            heading: -0.2 + 0.25 * t + 0.05 * (5.0 * t).sin(),
            heading_rate: 0.25 + 0.25 * (5.0 * t).cos(),
            tilt: 0.1 * (-t).exp() * (9.0 * t).cos(),
            tilt_rate: -0.9 * (-t).exp() * (9.0 * t).sin(),
            speed: 0.1 + 0.5 * (0.7 * t).sin(),
        },
        Reference {
            heading: 0.2 * t,
            heading_rate: 0.2,
            ..Reference::default()
        },
    )
}

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("STEPS must be a whole number"))
        .unwrap_or(2000);
    let mut c = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).expect("defaults are valid");
    println!("k,left,right,weight_norm_heading,weight_norm_tilt");
    for k in 0..steps {
        let (m, r) = inputs(k);
        let out = c.step(&m, &r, 0.002);
        let i = c.internals();
        println!(
            "{k},{:e},{:e},{:e},{:e}",
            out.left, out.right, i.weight_norm_heading, i.weight_norm_tilt
        );
    }
}
