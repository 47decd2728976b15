//! Scenario behaviour: references, disturbances, pedals, fault windows.
#![allow(clippy::unwrap_used)]

use super::*;

#[test]
fn reference_derivatives_agree_with_finite_differences() {
    let r = Reference {
        heading_rate: 0.2,
        heading_amplitude: 0.3,
        heading_frequency: 1.5,
        heading_offset: 0.1,
        tilt: 0.0,
        speed: None,
    };
    let h = 1e-5;
    for t in [0.0, 0.7, 3.3, 12.0] {
        let fd = (r.heading(t + h) - r.heading(t - h)) / (2.0 * h);
        assert!((fd - r.heading_dot(t)).abs() < 1e-8, "t={t}");
        let fd2 = (r.heading_dot(t + h) - r.heading_dot(t - h)) / (2.0 * h);
        assert!((fd2 - r.heading_ddot(t)).abs() < 1e-7, "t={t}");
    }
    assert!((r.heading(0.0) - 0.1).abs() < 1e-15);
}

#[test]
fn disturbances_sum_per_row() {
    let d = [
        Disturbance {
            row: Row::Heading,
            amplitude: 1.0,
            frequency: 1.0,
            phase: 0.0,
        },
        Disturbance {
            row: Row::Forward,
            amplitude: 2.0,
            frequency: 1.0,
            phase: std::f64::consts::FRAC_PI_2,
        },
        Disturbance {
            row: Row::Forward,
            amplitude: 1.0,
            frequency: 0.0,
            phase: std::f64::consts::FRAC_PI_2,
        },
    ];
    let f = disturbance_forces(&d, 0.5);
    assert!((f[0] - 0.5f64.sin()).abs() < 1e-15);
    assert!((f[1] - (2.0 * 0.5f64.cos() + 1.0)).abs() < 1e-12);
    assert_eq!(f[2], 0.0);
}

#[test]
fn pedals_hold_their_value_until_the_next_point() {
    let p = |t, accel| PedalPoint {
        t,
        accel,
        ..PedalPoint::IDLE
    };
    let profile = [p(1.0, 0.3), p(2.0, 0.0)];
    assert_eq!(pedals_at(&profile, 0.5), PedalPoint::IDLE);
    assert_eq!(pedals_at(&profile, 1.0).accel, 0.3);
    assert_eq!(pedals_at(&profile, 1.99).accel, 0.3);
    assert_eq!(pedals_at(&profile, 2.0).accel, 0.0);
    assert_eq!(pedals_at(&[], 5.0), PedalPoint::IDLE);
}

#[test]
fn fault_window_is_half_open() {
    let f = Fault {
        t: 1.0,
        kind: FaultKind::ImuSilence,
        duration: 0.5,
        node: None,
        delay_s: None,
        jump: None,
        bit: None,
    };
    assert!(!f.active(0.999));
    assert!(f.active(1.0));
    assert!(f.active(1.499));
    assert!(!f.active(1.5));
    assert_eq!(f.node(), Node::Imu);
}
