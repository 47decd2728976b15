//! The paper preset in the paper's conditions (offline, no delay, no motor lag, no saturation):
//! with the nominal inversion its tilt pole is at -k2P = -6000 1/s, so a zero-order-hold step
//! needs k2P dt < 2. At 4 kHz (k2P dt = 1.5) it holds as tightly as `study reproduce` measures at
//! 10 kHz; at 2 kHz (k2P dt = 3) it does not.
#![allow(clippy::unwrap_used)]

use wipcar_controller::ControllerKind;
use wipcar_gateway::controllers::{Preset, build};
use wipcar_gateway::lab::model_params;
use wipcar_gateway::lab::study::{LoopConfig, RunResult, run};
use wipcar_sim_ecu::scenario::Scenario;

fn paper_conditions(rate: u32) -> RunResult {
    let mut s = Scenario::paper().unwrap();
    s.duration_s = 7.0;
    s.sim.plant_rate_hz = rate;
    let lc = LoopConfig {
        delay_periods: 0,
        motor_lag_s: 0.0,
        rated_torque: 1e6,
        time_steps: false,
        ..LoopConfig::with_rate(&s, f64::from(rate)).unwrap()
    };
    let mut c = build(
        ControllerKind::NeuralAdaptive,
        Preset::Paper,
        &toml::Table::new(),
        model_params(&s.vehicle),
        1e6,
    )
    .unwrap();
    run(&s, c.as_mut(), &lc).unwrap()
}

#[test]
fn the_paper_preset_holds_above_3_khz_without_delay_and_not_at_2_khz() {
    let fine = paper_conditions(4000);
    let m = fine.metrics;
    assert!(!fine.fell, "fell at {:?}", fine.fell_at);
    // Measured: max |tilt| 4.7e-7 rad after 5 s, heading RMS error 0.6 mrad.
    assert!(m.tilt_max_abs_rad < 1e-6, "{m:?}");
    assert!(m.heading_rms_error_rad < 0.002, "{m:?}");
    let coarse = paper_conditions(2000);
    let m = coarse.metrics;
    // Measured: max |tilt| 0.26 rad after 5 s, the command at the controller's 1e6 N m clamp.
    assert!(m.tilt_max_abs_rad > 0.1, "{m:?}");
    assert!(m.torque_max_abs_nm > 1e5, "{m:?}");
}
