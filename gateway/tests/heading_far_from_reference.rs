//! Armed far from the heading reference (issue 13, item 1): the path of `demo --fast` (the
//! simulated vehicle and the gateway's core in lockstep on the in-process bus) with the paper's
//! scenario armed up to pi away from its heading reference, either side, on the paper's vehicle
//! (50 kg payload) and on a lighter (30 kg) and a heavier (120 kg) one (the study's payload
//! range), for every controller. Before the balance-first torque allocation the car fell from
//! 2.6 rad away (the heading's differential torque took the common mode the tilt needed).
//!
//! Two starts: the paper's initial state (10 degrees of tilt, 0.1 m/s: the balance needs every
//! N m while the heading asks for all of it too) and upright at rest (what the turn alone does
//! to the tilt). The bounds sit at about 3x the values measured on this code (in the comments),
//! so a regression fails them. Measured before the change (wheel-by-wheel clamp, the whole
//! heading error): from the paper's start every controller fell from 2.6 rad and from pi on the
//! 50 and 120 kg vehicles; upright, none fell but the turn tilted the car by up to 0.036 rad
//! and spun it at up to 11.7 rad/s.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;
use std::f64::consts::PI;

use wipcar_controller::ControllerKind;
use wipcar_gateway::lab::demo::{demo_config, load_dbc};
use wipcar_gateway::lab::lockstep_demo::{LockstepOptions, run_lockstep};
use wipcar_sim_ecu::scenario::Scenario;

mod common;

/// Initial heading errors (the reference is 0): up to pi either side, and pi itself.
const HEADINGS: [f64; 7] = [-PI + 1e-3, -2.6, -1.0, 1.0, 2.6, PI - 1e-3, PI];
/// Payloads, kg: the paper's, the lightest and the heaviest of the study's range.
const PAYLOADS: [f64; 3] = [50.0, 30.0, 120.0];
/// Run length, s: the longest turn (pi at about 1.5 rad/s) is over after about 2.5 s.
const DURATION_S: f64 = 8.0;

/// What one run did, from its run.csv (the true state against the reference).
#[derive(Debug)]
struct Outcome {
    fell: bool,
    /// max |tilt| over the whole run, rad.
    max_tilt: f64,
    /// max |tilt| from 1 s on (the paper's initial tilt recovered, the turn still going), rad.
    max_tilt_after_1s: f64,
    /// max |heading error| (shortest way round) over the last second, rad.
    final_heading_error: f64,
    /// max |heading rate|, rad/s.
    max_turn_rate: f64,
}

fn wrap(x: f64) -> f64 {
    let e = x.rem_euclid(2.0 * PI);
    if e > PI { e - 2.0 * PI } else { e }
}

fn run_case(kind: ControllerKind, payload: f64, heading: f64, upright: bool) -> Outcome {
    let mut s = Scenario::paper().unwrap();
    s.initial.heading = heading;
    s.reference.heading_rate = 0.0;
    s.vehicle.payload_mass = payload;
    s.duration_s = DURATION_S;
    if upright {
        s.initial.tilt = 0.0;
        s.initial.speed = 0.0;
    }
    let db = load_dbc(None).unwrap();
    let cfg = demo_config(&s, "inproc", kind);
    let name = format!("{kind}-{payload}-{heading}-{upright}");
    let out = common::dir("heading-far", &name);
    let opts = LockstepOptions {
        can_log: false,
        mcap: false,
        ..LockstepOptions::unpaced(out.clone())
    };
    let r = run_lockstep(&s, &db, &cfg, &opts, None).unwrap();
    let text = std::fs::read_to_string(out.join("run.csv")).unwrap();
    let mut lines = text.lines();
    let col: HashMap<&str, usize> = lines
        .next()
        .unwrap()
        .split(',')
        .enumerate()
        .map(|(i, c)| (c, i))
        .collect();
    let mut o = Outcome {
        fell: r.summary.fell,
        max_tilt: 0.0,
        max_tilt_after_1s: 0.0,
        final_heading_error: 0.0,
        max_turn_rate: 0.0,
    };
    let mut rows = 0;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let v = |c: &str| f[col[c]].parse::<f64>().unwrap();
        let (t, tilt) = (v("t"), v("true_tilt").abs());
        o.max_tilt = o.max_tilt.max(tilt);
        if t >= 1.0 {
            o.max_tilt_after_1s = o.max_tilt_after_1s.max(tilt);
        }
        if t >= DURATION_S - 1.0 {
            let e = wrap(v("true_heading") - v("ref_heading")).abs();
            o.final_heading_error = o.final_heading_error.max(e);
        }
        o.max_turn_rate = o.max_turn_rate.max(v("true_heading_rate").abs());
        rows += 1;
    }
    assert_eq!(rows, 4001, "{name}: ran the whole {DURATION_S} s at 500 Hz");
    std::fs::remove_dir_all(&out).unwrap();
    o
}

/// Bounds of one controller's sweep, each about 3x its worst value measured over the 21 cases
/// (payload x heading) of a start.
struct Bounds {
    /// Paper's start: how far |tilt| may rise above its initial 10 degrees, rad.
    tilt_excess: f64,
    /// Paper's start: max |tilt| from 1 s on, rad.
    tilt_after_1s: f64,
    /// Upright start: max |tilt| over the run, rad.
    upright_tilt: f64,
    /// max |heading rate|, rad/s (the bounded turn of about Lambda1 x 0.3 rad = 1.5 rad/s; the
    /// motors' limit gave 11.6 rad/s).
    turn_rate: f64,
}

/// The heading error in the last second, rad, every case: the acceptance's 0.05. Measured:
/// 1.7e-4 (neural-adaptive) and 1.0e-3 (PD, computed torque) where the car turned back to the
/// reference's own branch; 0.026-0.027 from just below and at +pi, where the first heading
/// the IMU sends (wrapped to (-pi, pi], with noise) is already past pi, so the car turns the
/// other way round to the reference plus a whole turn, and there the simulator's heading noise
/// (5 % of the true heading, now 2 pi) is twice as large as at the start.
const FINAL_HEADING_ERROR: f64 = 0.05;

/// Every heading and payload for `kind` from the paper's initial state and from upright: no
/// fall, within `b` and [`FINAL_HEADING_ERROR`].
fn sweep(kind: ControllerKind, b: Bounds) {
    let initial_tilt = Scenario::paper().unwrap().initial.tilt;
    for upright in [false, true] {
        let mut worst = [0.0f64; 4];
        for payload in PAYLOADS {
            for h in HEADINGS {
                let o = run_case(kind, payload, h, upright);
                let case = format!("{kind} payload {payload} heading {h:+.4} upright {upright}");
                eprintln!("{case}: {o:?}");
                assert!(!o.fell, "{case}: fell");
                assert!(
                    o.final_heading_error < FINAL_HEADING_ERROR,
                    "{case}: final heading error {}",
                    o.final_heading_error
                );
                let tilt = if upright {
                    o.max_tilt
                } else {
                    o.max_tilt - initial_tilt
                };
                worst[0] = worst[0].max(tilt);
                worst[1] = worst[1].max(o.max_tilt_after_1s);
                worst[2] = worst[2].max(o.final_heading_error);
                worst[3] = worst[3].max(o.max_turn_rate);
            }
        }
        eprintln!(
            "{kind} upright {upright} worst: tilt {:.2e} (paper's start: above the initial), \
             tilt after 1 s {:.2e}, final heading error {:.2e}, turn rate {:.3}",
            worst[0], worst[1], worst[2], worst[3]
        );
        if upright {
            assert!(worst[0] < b.upright_tilt, "{kind} upright: {worst:?}");
        } else {
            assert!(
                worst[0] < b.tilt_excess,
                "{kind}: tilt above initial {worst:?}"
            );
            assert!(
                worst[1] < b.tilt_after_1s,
                "{kind}: tilt after 1 s {worst:?}"
            );
        }
        assert!(worst[3] < b.turn_rate, "{kind}: turn rate {worst:?}");
    }
}

/// Measured: tilt above the initial 3.9e-4 rad, after 1 s 2.3e-3 (the tilt network's slower
/// recovery from the initial 10 degrees, the same at every heading), upright 1.5e-4, turn rate
/// 1.93 rad/s.
#[test]
fn neural_adaptive_armed_up_to_pi_away_stays_up_and_turns() {
    sweep(
        ControllerKind::NeuralAdaptive,
        Bounds {
            tilt_excess: 1.2e-3,
            tilt_after_1s: 7e-3,
            upright_tilt: 4.5e-4,
            turn_rate: 3.0,
        },
    );
}

/// Measured: tilt above the initial 3.9e-4 rad, after 1 s 1.5e-4, upright 1.5e-4, turn rate
/// 1.66 rad/s.
#[test]
fn pd_armed_up_to_pi_away_stays_up_and_turns() {
    sweep(
        ControllerKind::Pd,
        Bounds {
            tilt_excess: 1.2e-3,
            tilt_after_1s: 4.5e-4,
            upright_tilt: 4.5e-4,
            turn_rate: 3.0,
        },
    );
}

/// Measured: tilt above the initial 3.9e-4 rad, after 1 s 8.7e-5, upright 6.5e-5, turn rate
/// 1.47 rad/s.
#[test]
fn computed_torque_armed_up_to_pi_away_stays_up_and_turns() {
    sweep(
        ControllerKind::ComputedTorque,
        Bounds {
            tilt_excess: 1.2e-3,
            tilt_after_1s: 2.6e-4,
            upright_tilt: 2e-4,
            turn_rate: 3.0,
        },
    );
}
