//! The robustness sweep: the controllers without retuning over payload, centre-of-mass height,
//! disturbance and noise.

use serde::Serialize;
use wipcar_controller::ControllerKind;
use wipcar_sim_ecu::scenario::Scenario;

use super::{LoopConfig, StudyError, build_controller, run};

/// One point of the robustness sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepCase {
    /// M, kg.
    pub payload_mass: f64,
    /// l, m.
    pub com_length: f64,
    /// Factor on the scenario's disturbance amplitudes (1 = the paper's 1.0).
    pub disturbance: f64,
    /// Noise-to-signal ratio.
    pub noise: f64,
}

/// The outcome of one controller on one sweep case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepOutcome {
    /// The case.
    pub case: SweepCase,
    /// Controller label.
    pub controller: &'static str,
    /// Fell.
    pub fell: bool,
    /// Within the acceptance bounds.
    pub within_bounds: bool,
    /// Heading RMS error after settling, rad.
    pub heading_rms_error_rad: f64,
    /// Max |tilt| after settling, rad.
    pub tilt_max_abs_rad: f64,
}

/// The sweep's controllers: the three, plus computed torque on the nominal (paper) model.
pub const SWEEP_CONTROLLERS: [&str; 4] = [
    "neural-adaptive",
    "pd",
    "computed-torque",
    "computed-torque (nominal model)",
];

/// The scenario for one sweep case (vehicle, disturbance amplitudes and noise changed).
pub fn sweep_scenario(base: &Scenario, case: &SweepCase) -> Scenario {
    let mut s = base.clone();
    s.vehicle.payload_mass = case.payload_mass;
    s.vehicle.com_length = case.com_length;
    for d in &mut s.disturbance {
        d.amplitude *= case.disturbance;
    }
    s.noise.ratio = case.noise;
    s
}

/// Runs every controller of [`SWEEP_CONTROLLERS`] on every case, without retuning (the
/// controllers keep their defaults; computed torque knows the true parameters, its nominal
/// variant the base scenario's).
pub fn sweep(
    base: &Scenario,
    lc: &LoopConfig,
    cases: &[SweepCase],
) -> Result<Vec<SweepOutcome>, StudyError> {
    let lc = LoopConfig {
        time_steps: false,
        ..*lc
    };
    let mut out = Vec::new();
    for case in cases {
        let s = sweep_scenario(base, case);
        for (i, label) in SWEEP_CONTROLLERS.iter().enumerate() {
            let (kind, model) = match i {
                0 => (ControllerKind::NeuralAdaptive, s.vehicle),
                1 => (ControllerKind::Pd, s.vehicle),
                2 => (ControllerKind::ComputedTorque, s.vehicle),
                _ => (ControllerKind::ComputedTorque, base.vehicle),
            };
            let mut c = build_controller(kind, &model, lc.rated_torque)?;
            let r = run(&s, c.as_mut(), &lc)?;
            out.push(SweepOutcome {
                case: *case,
                controller: label,
                fell: r.fell,
                within_bounds: r.within_bounds(s.duration_s),
                heading_rms_error_rad: r.metrics.heading_rms_error_rad,
                tilt_max_abs_rad: r.metrics.tilt_max_abs_rad,
            });
        }
    }
    Ok(out)
}

/// The sweep as a markdown table: one row per case, one column per controller, each cell `ok`
/// (up and within bounds), `out` (up, outside the bounds) or `FELL`, with the heading RMS error
/// and max |tilt| after settling in mrad.
pub fn sweep_table(outcomes: &[SweepOutcome]) -> String {
    let mut s = String::from("| payload kg | com m | dist x | noise % |");
    for c in SWEEP_CONTROLLERS {
        s += &format!(" {c} |");
    }
    s += "\n| --- | --- | --- | --- |";
    for _ in SWEEP_CONTROLLERS {
        s += " --- |";
    }
    s += "\n";
    for chunk in outcomes.chunks(SWEEP_CONTROLLERS.len()) {
        let c = chunk[0].case;
        s += &format!(
            "| {} | {} | {} | {} |",
            c.payload_mass,
            c.com_length,
            c.disturbance,
            c.noise * 100.0
        );
        for o in chunk {
            let verdict = if o.fell {
                "FELL"
            } else if o.within_bounds {
                "ok"
            } else {
                "out"
            };
            if o.fell {
                s += " FELL |";
            } else {
                s += &format!(
                    " {verdict} {:.1}/{:.2} |",
                    o.heading_rms_error_rad * 1e3,
                    o.tilt_max_abs_rad * 1e3
                );
            }
        }
        s += "\n";
    }
    s
}

/// The sweep's cases: one factor at a time around `base` (and the corners, and a few beyond the
/// ranges), or with `full` the whole grid.
pub fn sweep_cases(base: &Scenario, full: bool) -> Vec<SweepCase> {
    let payloads = [30.0, 60.0, 90.0, 120.0];
    let coms = [0.6, 1.0, 1.4];
    let dists = [0.0, 1.0, 3.0];
    let noises = [0.0, 0.05, 0.10];
    let nominal = SweepCase {
        payload_mass: base.vehicle.payload_mass,
        com_length: base.vehicle.com_length,
        disturbance: 1.0,
        noise: base.noise.ratio,
    };
    let mut cases = Vec::new();
    if full {
        for &payload_mass in &payloads {
            for &com_length in &coms {
                for &disturbance in &dists {
                    for &noise in &noises {
                        cases.push(SweepCase {
                            payload_mass,
                            com_length,
                            disturbance,
                            noise,
                        });
                    }
                }
            }
        }
        return cases;
    }
    cases.push(nominal);
    for &payload_mass in &payloads {
        cases.push(SweepCase {
            payload_mass,
            ..nominal
        });
    }
    for &com_length in &coms {
        cases.push(SweepCase {
            com_length,
            ..nominal
        });
    }
    for &disturbance in &dists {
        cases.push(SweepCase {
            disturbance,
            ..nominal
        });
    }
    for &noise in &noises {
        cases.push(SweepCase { noise, ..nominal });
    }
    // The corners of the payload x com square at the worst disturbance and noise, and the
    // paper's disturbance/noise.
    for &payload_mass in &[30.0, 120.0] {
        for &com_length in &[0.6, 1.4] {
            for (disturbance, noise) in [(1.0, 0.05), (3.0, 0.10)] {
                cases.push(SweepCase {
                    payload_mass,
                    com_length,
                    disturbance,
                    noise,
                });
            }
        }
    }
    // Beyond the brief's ranges, to show where each controller's margin ends.
    for disturbance in [10.0, 30.0, 100.0, 300.0] {
        cases.push(SweepCase {
            disturbance,
            ..nominal
        });
    }
    for noise in [0.2, 0.3, 0.5] {
        cases.push(SweepCase { noise, ..nominal });
    }
    for payload_mass in [200.0, 300.0] {
        cases.push(SweepCase {
            payload_mass,
            ..nominal
        });
    }
    for com_length in [0.3, 2.0, 3.0] {
        cases.push(SweepCase {
            com_length,
            ..nominal
        });
    }
    let mut unique: Vec<SweepCase> = Vec::new();
    for c in cases {
        if !unique.contains(&c) {
            unique.push(c);
        }
    }
    unique
}
