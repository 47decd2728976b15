//! Tests of the neural-adaptive controller (in a file of their own: neural.rs stays under the
//! layout's 700 lines).
#![allow(clippy::unwrap_used)]
use super::*;
use crate::Controller;
use crate::regulator::test_support::step_tilted;

#[test]
fn network_sizes_are_the_papers() {
    let c = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap();
    assert_eq!(c.heading_weights().len(), 32);
    assert_eq!(c.tilt_weights().len(), 729);
    assert!(c.heading_weights().iter().all(|&w| w == 0.1));
}

#[test]
fn lyapunov_mix_matches_the_closed_form() {
    // For A = [[-k, -kc], [1, -a]], Q = I the 2x2 equation solves by hand; check P12/P11
    // against nalgebra's solution through the residual instead of a formula.
    let cfg = NeuralAdaptiveConfig::default();
    let c = NeuralAdaptive::new(cfg.clone()).unwrap();
    let (mix, _) = c.lyapunov_mix();
    let ch = &cfg.heading;
    let a = [-ch.kp, -ch.compensator_gain, 1.0, -ch.compensator_pole];
    let p = solve_lyapunov(&a, &[1.0, 0.0, 0.0, 1.0], 2).unwrap();
    assert!((mix - p[1] / p[0]).abs() < 1e-12);
    // P A + A^T P = -Q holds for that P.
    let r00 = 2.0 * (p[0] * a[0] + p[1] * a[2]);
    let r01 = p[0] * a[1] + p[1] * a[3] + a[0] * p[1] + a[2] * p[3];
    let r11 = 2.0 * (p[2] * a[1] + p[3] * a[3]);
    assert!((r00 + 1.0).abs() < 1e-9 && r01.abs() < 1e-9 && (r11 + 1.0).abs() < 1e-9);
}

#[test]
fn weights_stay_in_the_projection_ball_under_persistent_error() {
    let mut cfg = NeuralAdaptiveConfig::default();
    cfg.tilt.w_max = 5.0;
    cfg.heading.w_max = 2.0;
    let mut c = NeuralAdaptive::new(cfg).unwrap();
    let meas = Measurement {
        heading: 0.5,
        tilt: 0.05,
        ..Measurement::default()
    };
    let mut grew = false;
    for _ in 0..20_000 {
        c.step(&meas, &Reference::default(), 0.002);
        let i = c.internals();
        assert!(i.weight_norm_tilt <= 5.0 + 1e-9, "{}", i.weight_norm_tilt);
        assert!(
            i.weight_norm_heading <= 2.0 + 1e-9,
            "{}",
            i.weight_norm_heading
        );
        grew |= i.weight_norm_tilt > 4.5;
    }
    assert!(
        grew,
        "a persistent error must drive the weights to the bound"
    );
}

#[test]
fn reset_restores_the_initial_weights() {
    let mut c = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap();
    for _ in 0..100 {
        step_tilted(&mut c, 0.1);
    }
    assert!(c.tilt_weights().iter().any(|&w| w != 0.1));
    c.reset();
    assert!(c.tilt_weights().iter().all(|&w| w == 0.1));
    assert_eq!(c.internals(), Internals::default());
}

#[test]
fn forward_lean_is_corrected_by_a_forward_push() {
    // Leaning forward (alpha > 0) the wheels must drive forward to get under the body.
    let mut c = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap();
    let out = step_tilted(&mut c, 0.05);
    assert!(out.left > 0.0 && out.right > 0.0, "{out:?}");
    // Heading behind the reference (a left turn wanted): right wheel pushes harder.
    let mut c = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap();
    let out = c.step(
        &Measurement::default(),
        &Reference {
            heading: 0.1,
            ..Reference::default()
        },
        0.002,
    );
    assert!(out.right > out.left, "{out:?}");
}

#[test]
fn the_paper_preset_inverts_with_the_nominal_gain_and_feeds_forward() {
    let m = ModelParams::default();
    let cfg = NeuralAdaptiveConfig::paper();
    // 1 / m11(0) = 1 / 2.775; c / det = 55 / (59.4 * 57.5 - 55^2) = 55 / 390.5.
    assert!((cfg.heading.input_gain - 1.0 / 2.775).abs() < 1e-12);
    assert!((cfg.tilt.input_gain - 55.0 / 390.5).abs() < 1e-12);
    assert_eq!(cfg.heading.input_gain, m.heading_input_gain());
    assert_eq!((cfg.heading.gamma, cfg.heading.gamma_eta), (3000.0, 3000.0));
    assert_eq!((cfg.tilt.gamma, cfg.tilt.gamma_eta), (3500.0, 3500.0));
    assert_eq!((cfg.heading.kp, cfg.tilt.kp), (200.0, 6000.0));
    // Only eq. (15)'s feed-forward acting (no weights, compensator, robust term): on a
    // reference acceleration of 1 rad/s^2 with no error, nu = y_d_ddot = 1 and the torque is
    // nu / b_hat = m11(0).
    let bare = |ff: bool| {
        let mut cfg = NeuralAdaptiveConfig::paper();
        for ch in [&mut cfg.heading, &mut cfg.tilt] {
            ch.w0 = 0.0;
            ch.compensator_gain = 0.0;
            ch.robust_gain = 0.0;
            ch.feedforward = ff;
        }
        cfg.torque_limit = 1e6;
        let mut c = NeuralAdaptive::new(cfg).unwrap();
        c.step(
            &Measurement::default(),
            &Reference {
                heading_accel: 1.0,
                tilt_accel: 0.5,
                ..Reference::default()
            },
            1e-4,
        );
        c.internals()
    };
    let on = bare(true);
    assert!((on.tau_heading - 2.775).abs() < 1e-9, "{}", on.tau_heading);
    // Tilt: nu = 0.5 rad/s^2 in the channel's direction u = -tau2.
    assert!(
        (on.tau_forward + 0.5 / m.tilt_input_gain()).abs() < 1e-9,
        "{}",
        on.tau_forward
    );
    let off = bare(false);
    assert_eq!((off.tau_heading, off.tau_forward), (0.0, 0.0));
}

#[test]
fn the_second_adaptation_gain_weighs_the_compensator_state() {
    let run = |gamma_eta: f64| {
        let mut cfg = NeuralAdaptiveConfig::default();
        cfg.tilt.gamma_eta = gamma_eta;
        let mut c = NeuralAdaptive::new(cfg).unwrap();
        // The first step trains on r alone (eta starts at 0), later ones on r and eta.
        step_tilted(&mut c, 0.05);
        let first = c.tilt_weights().to_vec();
        for _ in 0..50 {
            step_tilted(&mut c, 0.05);
        }
        (first, c.tilt_weights().to_vec())
    };
    let (a1, a) = run(350.0);
    let (b1, b) = run(0.0);
    assert_eq!(
        a1, b1,
        "eta = 0 at the first step: the second gain has nothing to weigh"
    );
    assert_ne!(a, b, "later the compensator state's part differs");
}

#[test]
fn bad_gains_are_named() {
    let mut cfg = NeuralAdaptiveConfig::default();
    cfg.tilt.lambda = -1.0;
    let e = NeuralAdaptive::new(cfg).unwrap_err();
    assert!(e.to_string().contains("tilt.lambda"), "{e}");
}

/// `||W||` is tracked from `||W||^2`, `W . S` and `||S||^2` instead of summed each step: after
/// 15,000 steps of adaptation under a moving error (and the projection's pull-backs), it still
/// equals the norm of the weights themselves to rounding.
#[test]
fn the_tracked_weight_norm_is_the_norm_of_the_weights() {
    let mut cfg = NeuralAdaptiveConfig::default();
    cfg.tilt.w_max = 5.0;
    let mut c = NeuralAdaptive::new(cfg).unwrap();
    let norm = |w: &[f64]| w.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut hit_bound = false;
    for k in 0..15_000 {
        let t = k as f64 * 0.002;
        let meas = Measurement {
            heading: 0.4 * (0.7 * t).sin(),
            heading_rate: 0.3 * (1.3 * t).cos(),
            tilt: 0.04 * (2.1 * t).sin(),
            tilt_rate: 0.2 * (0.9 * t).cos(),
            speed: 0.5 * (0.2 * t).sin(),
        };
        c.step(&meas, &Reference::default(), 0.002);
        let i = c.internals();
        hit_bound |= i.weight_norm_tilt > 4.99;
        if k % 1000 == 999 {
            for (tracked, w) in [
                (i.weight_norm_tilt, c.tilt_weights()),
                (i.weight_norm_heading, c.heading_weights()),
            ] {
                let direct = norm(w);
                assert!(
                    (tracked - direct).abs() <= 1e-12 * direct.max(1.0),
                    "step {k}: {tracked} vs {direct}"
                );
            }
        }
    }
    assert!(hit_bound, "the run must reach the projection's bound");
}
