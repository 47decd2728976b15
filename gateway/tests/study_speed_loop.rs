//! The outer speed loop drives the balanced vehicle to a speed reference (what the pedals do).
#![allow(clippy::unwrap_used)]

use wipcar_controller::ControllerKind;
use wipcar_gateway::lab::study::{LoopConfig, build_controller, run};
use wipcar_sim_ecu::scenario::Scenario;

#[test]
fn every_controller_drives_to_the_speed_reference_with_a_bounded_tilt() {
    let mut s = Scenario::paper().unwrap();
    s.reference.speed = Some(1.5);
    s.duration_s = 25.0;
    s.settle_s = 15.0;
    let lc = LoopConfig {
        time_steps: false,
        ..LoopConfig::for_scenario(&s)
    };
    for kind in ControllerKind::ALL {
        let mut c = build_controller(kind, &s.vehicle, lc.rated_torque).unwrap();
        let r = run(&s, c.as_mut(), &lc).unwrap();
        assert!(!r.fell, "{kind} fell at {:?}", r.fell_at);
        let m = r.metrics;
        assert!(
            m.speed_rms_error_mps < 0.1,
            "{kind}: speed RMS error {}",
            m.speed_rms_error_mps
        );
        // The tilt reference is bounded by the loop's max_tilt (0.1 rad) and the tilt follows it.
        let max_tilt = r
            .rows
            .iter()
            .skip(500)
            .map(|x| x.truth.tilt.abs())
            .fold(0.0, f64::max);
        assert!(max_tilt < 0.12, "{kind}: max tilt {max_tilt}");
        let max_ref = r.rows.iter().map(|x| x.ref_tilt.abs()).fold(0.0, f64::max);
        assert!(
            max_ref <= 0.1 + 1e-12 && max_ref > 0.01,
            "{kind}: tilt reference {max_ref}"
        );
    }
}
