//! Tests of the WIP-car dynamics: consistency of the Lagrangian model, the integrator, the input map.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

use proptest::prelude::*;
use wipcar_sim_ecu::dynamics::{
    GeneralisedInput, Integrator, State, VehicleParams, WheelTorques, derivatives, rk4_step,
};

fn paper_initial() -> State {
    State {
        heading: -0.2,
        distance: 0.0,
        tilt: std::f64::consts::PI / 18.0,
        heading_rate: 0.0,
        speed: 0.1,
        tilt_rate: 0.0,
    }
}

#[test]
fn energy_is_conserved_without_input_disturbance_or_friction() {
    let p = VehicleParams::default();
    // Start spinning and tilted: the unforced pendulum falls and swings through large angles,
    // exercising every term of M1, V1 and G1.
    let mut s = State {
        heading_rate: 0.7,
        ..paper_initial()
    };
    let e0 = p.energy(&s);
    let h = 1e-3;
    let mut max_rel = 0.0_f64;
    let mut max_tilt = 0.0_f64;
    for _ in 0..5000 {
        s = rk4_step(&p, &s, WheelTorques::default(), [0.0; 3], h);
        max_rel = max_rel.max(((p.energy(&s) - e0) / e0).abs());
        max_tilt = max_tilt.max(s.tilt.abs());
    }
    assert!(
        max_tilt > 1.0,
        "the unforced pendulum must fall (max tilt {max_tilt})"
    );
    assert!(max_rel < 1e-6, "relative energy drift {max_rel}");
}

#[test]
fn energy_error_shrinks_as_fourth_order() {
    let p = VehicleParams::default();
    let s0 = State {
        heading_rate: 0.5,
        ..paper_initial()
    };
    let drift = |rate: f64, seconds: f64| {
        let it = Integrator::new(p, rate);
        let n = (seconds * rate).round() as usize;
        let s = it.advance(&s0, WheelTorques::default(), [0.0; 3], n);
        (p.energy(&s) - p.energy(&s0)).abs()
    };
    let coarse = drift(100.0, 2.0);
    let fine = drift(200.0, 2.0);
    // RK4: halving the step divides the error by about 2^4 = 16 (allow 8..40 for the
    // non-asymptotic regime).
    let ratio = coarse / fine;
    assert!(
        ratio > 8.0 && ratio < 40.0,
        "error ratio {ratio} (coarse {coarse}, fine {fine})"
    );
}

#[test]
fn power_balance_with_input_and_disturbance() {
    // dE/dt = tau1 omega + tau2 v - D1 . zeta_dot.
    let p = VehicleParams::default();
    let s = State {
        heading_rate: 0.3,
        speed: 0.8,
        tilt_rate: -0.2,
        ..paper_initial()
    };
    let w = WheelTorques {
        left: 12.0,
        right: -3.0,
    };
    let dist = [0.4, -0.7, 0.2];
    let u = p.generalised_input(w);
    let h = 1e-5;
    let e1 = p.energy(&rk4_step(&p, &s, w, dist, h));
    let e0 = p.energy(&rk4_step(&p, &s, w, dist, -h));
    let de = (e1 - e0) / (2.0 * h);
    let power = u.heading * s.heading_rate + u.forward * s.speed
        - (dist[0] * s.heading_rate + dist[1] * s.speed + dist[2] * s.tilt_rate);
    assert!(
        (de - power).abs() < 1e-6 * power.abs().max(1.0),
        "dE/dt {de} vs power {power}"
    );
}

#[test]
fn forward_torque_tilts_the_body_backward_and_gravity_destabilises() {
    let p = VehicleParams::default();
    let upright = State::default();
    let push = derivatives(
        &p,
        &upright,
        WheelTorques {
            left: 10.0,
            right: 10.0,
        },
        [0.0; 3],
    );
    assert!(push.accel > 0.0 && push.tilt_accel < 0.0, "{push:?}");
    let leaning = State {
        tilt: 0.01,
        ..State::default()
    };
    let fall = derivatives(&p, &leaning, WheelTorques::default(), [0.0; 3]);
    // Linearised: alpha_ddot = m22 (m+M) g l / det * alpha, about 82 s^-2 for the paper's values.
    let gain = fall.tilt_accel / 0.01;
    assert!((gain - 82.0).abs() < 1.0, "gravity gain {gain}");
}

#[test]
fn paper_values_of_the_inertias() {
    let p = VehicleParams::default();
    assert!((p.m22() - 59.4).abs() < 1e-12);
    assert!((p.m33() - 57.5).abs() < 1e-12);
    assert!((p.coupling() - 55.0).abs() < 1e-12);
    // d^2/(4 r^2) (2 M_w r^2 + 2 I_w) + I_m = 0.25 * (0.1 + 1.0) + 2.5 at alpha = 0.
    assert!((p.m11(0.0) - 2.775).abs() < 1e-12);
}

#[test]
fn right_wheel_faster_turns_left() {
    let p = VehicleParams::default();
    let u = p.generalised_input(WheelTorques {
        left: -1.0,
        right: 1.0,
    });
    assert!(u.heading > 0.0 && u.forward.abs() < 1e-12);
    let s = State {
        speed: 1.0,
        heading_rate: 0.4,
        ..State::default()
    };
    let (wl, wr) = p.wheel_speeds(&s);
    let r = p.wheel_radius;
    assert!((r * (wl + wr) / 2.0 - 1.0).abs() < 1e-12);
    assert!((r * (wr - wl) / p.track_width - 0.4).abs() < 1e-12);
}

#[test]
fn validate_names_the_bad_field() {
    let p = VehicleParams {
        com_length: -1.0,
        ..VehicleParams::default()
    };
    assert_eq!(p.validate(), Err("com_length"));
    assert_eq!(VehicleParams::default().validate(), Ok(()));
}

fn params_strategy() -> impl Strategy<Value = VehicleParams> {
    (
        0.05..2.0f64,
        0.05..5.0f64,
        0.1..10.0f64,
        10.0..150.0f64,
        1.0..20.0f64,
        0.3..2.0f64,
        0.3..1.0f64,
        0.1..0.6f64,
    )
        .prop_map(|(iw, mw, im, pm, m, l, d, r)| VehicleParams {
            wheel_inertia: iw,
            wheel_mass: mw,
            body_inertia: im,
            payload_mass: pm,
            pendulum_mass: m,
            com_length: l,
            track_width: d,
            wheel_radius: r,
            gravity: 9.81,
        })
}

proptest! {
    #[test]
    fn mass_matrix_is_symmetric_positive_definite(p in params_strategy(), tilt in -3.2..3.2f64) {
        let m = p.mass_matrix(tilt);
        for i in 0..3 {
            for j in 0..3 {
                prop_assert_eq!(m[i][j], m[j][i]);
            }
        }
        // Sylvester's criterion: leading principal minors positive.
        let d1 = m[0][0];
        let d2 = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let d3 = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        prop_assert!(d1 > 0.0 && d2 > 0.0 && d3 > 0.0, "minors {} {} {}", d1, d2, d3);
    }

    #[test]
    fn mdot_minus_two_v_is_skew(p in params_strategy(), tilt in -1.5..1.5f64,
                                w in -2.0..2.0f64, v in -3.0..3.0f64, ad in -2.0..2.0f64) {
        let s = State { tilt, heading_rate: w, speed: v, tilt_rate: ad, ..State::default() };
        let h = 1e-6;
        let mp = p.mass_matrix(tilt + h * ad);
        let mm = p.mass_matrix(tilt - h * ad);
        let vm = p.coriolis_matrix(&s);
        for i in 0..3 {
            for j in 0..3 {
                let nij = (mp[i][j] - mm[i][j]) / (2.0 * h) - 2.0 * vm[i][j];
                let nji = (mp[j][i] - mm[j][i]) / (2.0 * h) - 2.0 * vm[j][i];
                prop_assert!((nij + nji).abs() < 1e-5 * (1.0 + nij.abs()), "N[{}][{}]", i, j);
            }
        }
    }

    #[test]
    fn derivatives_satisfy_the_matrix_equation(p in params_strategy(), tilt in -1.5..1.5f64,
            w in -2.0..2.0f64, v in -3.0..3.0f64, ad in -2.0..2.0f64,
            tl in -100.0..100.0f64, tr in -100.0..100.0f64, d in prop::array::uniform3(-5.0..5.0f64)) {
        let s = State { tilt, heading_rate: w, speed: v, tilt_rate: ad, ..State::default() };
        let wheels = WheelTorques { left: tl, right: tr };
        let k = derivatives(&p, &s, wheels, d);
        let m = p.mass_matrix(tilt);
        let vm = p.coriolis_matrix(&s);
        let g = p.gravity_vector(tilt);
        let u = p.generalised_input(wheels);
        let acc = [k.heading_accel, k.accel, k.tilt_accel];
        let rate = [w, v, ad];
        let b = [u.heading, u.forward, 0.0];
        for i in 0..3 {
            let lhs: f64 = (0..3).map(|j| m[i][j] * acc[j] + vm[i][j] * rate[j]).sum::<f64>() + g[i] + d[i];
            prop_assert!((lhs - b[i]).abs() < 1e-8 * (1.0 + b[i].abs() + lhs.abs()), "row {}: {} vs {}", i, lhs, b[i]);
        }
    }

    #[test]
    fn wheel_map_round_trips(p in params_strategy(), h in -100.0..100.0f64, f in -500.0..500.0f64) {
        let u = GeneralisedInput { heading: h, forward: f };
        let back = p.generalised_input(p.wheel_torques(u));
        prop_assert!((back.heading - h).abs() < 1e-9 && (back.forward - f).abs() < 1e-9);
    }
}
