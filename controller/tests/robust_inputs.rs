//! Every controller's output is finite and within its torque limit for any finite input, and a
//! non-finite input gives zero torque without touching the adapted state.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use wipcar_controller::{
    ComputedTorque, ComputedTorqueConfig, Controller, Measurement, NeuralAdaptive,
    NeuralAdaptiveConfig, Pd, PdConfig, Reference,
};

fn all() -> Vec<Box<dyn Controller>> {
    vec![
        Box::new(NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap()),
        Box::new(Pd::new(PdConfig::default()).unwrap()),
        Box::new(ComputedTorque::new(ComputedTorqueConfig::default()).unwrap()),
    ]
}

fn meas() -> impl Strategy<Value = Measurement> {
    (
        -1e3..1e3f64,
        -1e2..1e2f64,
        -3.2..3.2f64,
        -1e2..1e2f64,
        -50.0..50.0f64,
    )
        .prop_map(|(h, hr, t, tr, v)| Measurement {
            heading: h,
            heading_rate: hr,
            tilt: t,
            tilt_rate: tr,
            speed: v,
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn outputs_are_finite_and_limited(ms in prop::collection::vec(meas(), 1..40),
                                      href in -10.0..10.0f64) {
        for mut c in all() {
            for m in &ms {
                let r = Reference { heading: href, heading_rate: 0.2, ..Reference::default() };
                let out = c.step(m, &r, 0.002);
                prop_assert!(out.left.is_finite() && out.right.is_finite(), "{}: {:?}", c.name(), out);
                prop_assert!(out.max_abs() <= 200.0, "{}: {:?}", c.name(), out);
                let i = c.internals();
                prop_assert!(i.weight_norm_heading <= 100.0 + 1e-9 && i.weight_norm_tilt <= 400.0 + 1e-9);
            }
        }
    }
}

#[test]
fn non_finite_input_gives_zero_torque_and_keeps_the_weights() {
    let mut na = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap();
    let good = Measurement {
        tilt: 0.05,
        ..Measurement::default()
    };
    for _ in 0..50 {
        na.step(&good, &Reference::default(), 0.002);
    }
    let before = na.tilt_weights().to_vec();
    let bad = [
        Measurement {
            tilt: f64::NAN,
            ..good
        },
        Measurement {
            speed: f64::INFINITY,
            ..good
        },
    ];
    for m in bad {
        let out = na.step(&m, &Reference::default(), 0.002);
        assert_eq!(out.max_abs(), 0.0);
        assert_eq!(na.tilt_weights(), &before[..]);
    }
    let out = na.step(
        &good,
        &Reference {
            heading: f64::NAN,
            ..Reference::default()
        },
        0.002,
    );
    assert_eq!(out.max_abs(), 0.0);
    let out = na.step(&good, &Reference::default(), 0.0);
    assert_eq!(out.max_abs(), 0.0);
    for mut c in all() {
        let out = c.step(
            &Measurement {
                heading_rate: f64::NAN,
                ..good
            },
            &Reference::default(),
            0.002,
        );
        assert_eq!(out.max_abs(), 0.0, "{}", c.name());
        // And it still works afterwards.
        let out = c.step(&good, &Reference::default(), 0.002);
        assert!(out.left > 0.0, "{}: {out:?}", c.name());
    }
}
