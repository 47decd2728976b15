//! Runs `NeuralAdaptive::step` N times (default configuration, varying inputs) and prints the
//! CPU time per step, measured over the whole loop from the process's user + system time
//! (`/proc/self/stat`), which a loaded machine inflates far less than wall time.
//!
//! `cargo run --release -p wipcar-controller --example step_loop -- [N]`

use std::hint::black_box;
use wipcar_controller::{Controller, Measurement, NeuralAdaptive, NeuralAdaptiveConfig, Reference};

/// User + system CPU time of this process in seconds (Linux `/proc/self/stat`, clock ticks of
/// 1/100 s), or `None` where that file does not exist.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("N must be a whole number"))
        .unwrap_or(1_000_000);
    let mut c = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).expect("defaults are valid");
    let wall = std::time::Instant::now();
    let cpu0 = cpu_seconds();
    let mut acc = 0.0;
    for k in 0..n {
        let t = (k % 10_000) as f64 * 0.002;
        let m = Measurement {
            heading: 0.2 * t + 0.01 * t.sin(),
            heading_rate: 0.2,
            tilt: 0.02 * t.cos(),
            tilt_rate: -0.02 * t.sin(),
            speed: 0.3,
        };
        let r = Reference {
            heading: 0.2 * t,
            heading_rate: 0.2,
            ..Reference::default()
        };
        acc += c.step(black_box(&m), black_box(&r), 0.002).left;
    }
    let wall = wall.elapsed().as_secs_f64();
    black_box(acc);
    let cpu = cpu_seconds().zip(cpu0).map(|(a, b)| a - b);
    println!(
        "rust_step_us_cpu {:.3}",
        cpu.map_or(f64::NAN, |c| c / n as f64 * 1e6)
    );
    println!("rust_step_us_wall {:.3}", wall / n as f64 * 1e6);
}
