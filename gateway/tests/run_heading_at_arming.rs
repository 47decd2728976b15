//! The service's heading reference is taken at arming (issue 13, item 1): the control core of
//! `wipcar-gateway run` (`commands::service_core`, the configuration's `[control]`
//! heading keys) against the simulated vehicle in lockstep on the in-process bus, the paper's
//! vehicle parked 2.9 rad from the heading origin.
//! Before, `heading_ref_rad` was an absolute heading: the car armed there swung 2.9 rad round
//! at arming (and, with the wheel-by-wheel clamp of then, fell).
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use wipcar_controller::ControllerKind;
use wipcar_gateway::commands::service_core;
use wipcar_gateway::lab::demo::{demo_config, load_dbc};
use wipcar_gateway::lab::lockstep_run::{LockstepRun, truth_of};
use wipcar_gateway::supervisor::{Request, SupState};
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::Vehicle;

/// Where the car is parked, rad (the heading the IMU reports is this, wrapped, with noise).
const PARKED: f64 = 2.9;

/// `x` taken the shortest way round, in (-pi, pi]: the gateway counts the heading from the
/// branch of the IMU's first (wrapped) heading nearest the configured offset, the simulator
/// from its own origin, so the two differ by whole turns.
fn wrap(x: f64) -> f64 {
    use std::f64::consts::PI;
    let e = x.rem_euclid(2.0 * PI);
    if e > PI { e - 2.0 * PI } else { e }
}

/// One cycle of the run.
#[derive(Debug, Clone, Copy)]
struct Row {
    t: f64,
    armed: bool,
    ref_heading: f64,
    meas_heading: f64,
    true_heading: f64,
    true_heading_rate: f64,
    true_tilt: f64,
}

/// How the car is armed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Start {
    /// The paper's initial state (10 degrees of tilt, 0.1 m/s), armed by the demo's auto-arm
    /// at the first cycle the supervisor allows (the second).
    PaperAutoArm,
    /// Upright at rest with no disturbance (it stays up without torque: a car on its stand),
    /// armed by a request after 1 s of standby, as a driver would.
    UprightArmedAfter1s,
    /// The same, then disarmed at 4 s and armed again at 4.1 s.
    UprightArmedTwice,
    /// Upright, the IMU silent for the first second (the gateway up before it), armed by
    /// auto-arm as soon as the IMU is there.
    UprightImuLate,
}

impl Start {
    /// The requests of the run: (simulated time, ms; request).
    fn requests(self) -> &'static [(u64, Request)] {
        match self {
            Start::PaperAutoArm | Start::UprightImuLate => &[],
            Start::UprightArmedAfter1s => &[(1000, Request::Arm)],
            Start::UprightArmedTwice => &[
                (1000, Request::Arm),
                (4000, Request::Disarm { force: true }),
                (4100, Request::Arm),
            ],
        }
    }
}

/// The service core with `heading_ref_rad` = `offset` for `seconds` of simulated time.
fn run_service(start: Start, offset: f64, seconds: f64) -> Vec<Row> {
    let mut s = Scenario::paper().unwrap();
    s.initial.heading = PARKED;
    let db = load_dbc(None).unwrap();
    let mut cfg = demo_config(&s, "inproc", ControllerKind::NeuralAdaptive);
    if start != Start::PaperAutoArm {
        s.initial.tilt = 0.0;
        s.initial.speed = 0.0;
        s.disturbance.clear();
        // The paper's noise is 5 % of each signal, none at all on a car standing still, and
        // 50 bit-identical IMU frames are a stuck IMU: a floor as a real IMU has one.
        s.noise.tilt_std = 1e-3;
        s.noise.tilt_rate_std = 5e-3;
        s.noise.yaw_rate_std = 5e-3;
        cfg.arming.auto_arm = start == Start::UprightImuLate;
    }
    if start == Start::UprightImuLate {
        s.fault = vec![wipcar_sim_ecu::scenario::Fault {
            t: 0.0,
            kind: wipcar_sim_ecu::scenario::FaultKind::ImuSilence,
            duration: 1.0,
            node: None,
            delay_s: None,
            jump: None,
            bit: None,
        }];
    }
    cfg.control.heading_ref_rad = offset;
    let mut core = service_core(&cfg, &db).unwrap();
    let mut run = LockstepRun::new(Vehicle::new(&db, &s).unwrap(), None).unwrap();
    let mut rows = Vec::new();
    run.run_until(
        &mut core,
        Duration::from_secs_f64(seconds),
        &mut |core, report, truth| {
            let tr = truth_of(truth);
            rows.push(Row {
                t: report.row.t,
                armed: report.decision.state == SupState::Armed,
                ref_heading: report.row.ref_heading,
                meas_heading: report.row.meas_heading,
                true_heading: tr.zeta[0],
                true_heading_rate: tr.zeta_dot[0],
                true_tilt: tr.zeta[2],
            });
            for (ms, req) in start.requests() {
                if report.now == Duration::from_millis(*ms) {
                    core.request(report.now, *req).unwrap();
                }
            }
        },
    )
    .unwrap();
    rows
}

/// The first armed cycle; the reference stays where it was taken while the car stays armed
/// (no `heading_ref_rate`), and before arming it is the heading estimate plus the offset: within
/// `noise` of the measurement plus the offset.
fn assert_reference_taken_at_arming(rows: &[Row], offset: f64, noise: f64) -> usize {
    let first = rows.iter().position(|r| r.armed).expect("never armed");
    assert!(first > 0, "armed in the first cycle: no standby to look at");
    let arm = rows[first];
    assert!(
        rows[first..]
            .iter()
            .take_while(|r| r.armed)
            .all(|r| r.ref_heading == arm.ref_heading),
        "the reference moved while armed"
    );
    let worst = max_from(&rows[..first], 0.0, |r| {
        r.ref_heading - (r.meas_heading + offset)
    });
    eprintln!("standby: reference - (measured heading + offset) up to {worst:.3e} rad");
    assert!(
        worst < noise,
        "standby: the reference is not the heading plus the offset ({worst} rad)"
    );
    first
}

/// max |f(row)| over the rows from `t0` on.
fn max_from(rows: &[Row], t0: f64, f: impl Fn(&Row) -> f64) -> f64 {
    rows.iter()
        .filter(|r| r.t >= t0)
        .map(|r| f(r).abs())
        .fold(0.0, f64::max)
}

/// Armed by auto-arm at the second cycle with `heading_ref_rad = 0`: the car holds the
/// heading it was armed at (it used to turn to the absolute 0, 2.9 rad away). After one
/// cycle the estimate is the first IMU sample, with the simulator's noise (5 % of the heading:
/// 0.145 rad standard deviation at 2.9 rad), and the car holds about that. Measured: at most
/// 6.3e-2 rad from where it was parked, 9.9e-3 rad from the reference in the last second; max
/// |tilt| after 1 s 1.35e-2 rad (the 10 degrees recovered while it turns).
#[test]
fn armed_at_once_the_car_holds_the_heading_it_was_armed_at() {
    let rows = run_service(Start::PaperAutoArm, 0.0, 6.0);
    // One standby cycle: the estimate is that cycle's sample, exactly.
    let first = assert_reference_taken_at_arming(&rows, 0.0, 1e-12);
    assert!(rows[first..].iter().all(|r| r.armed), "fell or faulted");
    let reference = rows[first].ref_heading;
    let drift = max_from(&rows, 0.0, |r| wrap(r.true_heading - PARKED));
    let end = max_from(&rows, 5.0, |r| wrap(r.true_heading - reference));
    let tilt = max_from(&rows, 1.0, |r| r.true_tilt);
    eprintln!(
        "heading drift {drift:.3e} rad, error over the last second {end:.3e} rad, max |tilt| \
         after 1 s {tilt:.3e} rad"
    );
    assert!(drift < 0.19, "the car turned away by {drift} rad");
    assert!(end < 3e-2, "heading error at the end {end} rad");
    assert!(tilt < 4e-2, "max |tilt| after 1 s {tilt}");
}

/// Armed after 1 s of standby with `heading_ref_rad = 0`: the estimate has averaged the IMU's
/// noise, and the reference is where the car stood. Measured: the reference 9.2e-4 rad from the
/// true heading, the car back within 9.3e-3 rad of it in the last second; in standby the
/// reference (the estimate) was up to 0.43 rad from the single samples it averages. On the way
/// the car swung by up to 0.15 rad: the controller's own heading filter starts again at arming,
/// from one noisy sample (0.145 rad standard deviation here), and needs its 0.5 s to settle.
#[test]
fn armed_after_standby_the_car_holds_where_it_stood() {
    let rows = run_service(Start::UprightArmedAfter1s, 0.0, 5.0);
    let first = assert_reference_taken_at_arming(&rows, 0.0, 0.6);
    assert!(
        (rows[first].t - 1.0).abs() < 0.01,
        "armed at {}",
        rows[first].t
    );
    assert!(rows[first..].iter().all(|r| r.armed), "fell or faulted");
    let off = wrap(rows[first].ref_heading - PARKED).abs();
    let drift = max_from(&rows, 0.0, |r| wrap(r.true_heading - PARKED));
    let end = max_from(&rows, 4.0, |r| wrap(r.true_heading - PARKED));
    eprintln!(
        "reference {off:.3e} rad from the true heading, heading drift {drift:.3e} rad, in the \
         last second {end:.3e} rad"
    );
    assert!(off < 3e-3, "reference {off} rad from the true heading");
    assert!(end < 1.3e-2, "the car ended {end} rad away");
    assert!(drift < 0.45, "the car swung by {drift} rad");
}

/// `heading_ref_rad = -1.5`: a turn by 1.5 rad from the heading at arming, at the controllers'
/// bounded rate, armed after 1 s of standby. Measured: over the last second within 4.6e-3 rad
/// of the reference (the estimate at arming minus 1.5), turning at most 1.63 rad/s.
#[test]
fn an_offset_is_a_turn_from_the_heading_at_arming() {
    let rows = run_service(Start::UprightArmedAfter1s, -1.5, 6.0);
    let first = assert_reference_taken_at_arming(&rows, -1.5, 0.6);
    assert!(rows[first..].iter().all(|r| r.armed), "fell or faulted");
    let reference = rows[first].ref_heading;
    let end = max_from(&rows, 5.0, |r| wrap(r.true_heading - reference));
    let rate = max_from(&rows, 0.0, |r| r.true_heading_rate);
    eprintln!("heading error over the last second {end:.3e} rad, max turn rate {rate:.3} rad/s");
    assert!(end < 1.4e-2, "heading error at the end {end} rad");
    assert!(rate < 3.0, "turned at {rate} rad/s");
}

/// Every arming takes the reference anew: armed with `heading_ref_rad = -1.5`, turned, disarmed
/// at 4 s and armed again at 4.1 s, the car takes the heading it has turned to and turns by 1.5
/// rad once more. Measured: the second reference 1.4983 rad past the first (the heading
/// estimate at the second arming was 1.7e-3 rad off the first reference), the car within 4.2e-4
/// rad of the second in the last second.
#[test]
fn every_arming_takes_the_reference_anew() {
    let rows = run_service(Start::UprightArmedTwice, -1.5, 8.0);
    let first = assert_reference_taken_at_arming(&rows, -1.5, 0.6);
    let disarmed = first + rows[first..].iter().position(|r| !r.armed).unwrap();
    let second = disarmed + rows[disarmed..].iter().position(|r| r.armed).unwrap();
    assert!((rows[disarmed].t - 4.0).abs() < 0.01 && (rows[second].t - 4.1).abs() < 0.01);
    assert!(rows[second..].iter().all(|r| r.armed), "fell or faulted");
    let (r1, r2) = (rows[first].ref_heading, rows[second].ref_heading);
    let step = r2 - r1;
    let end = max_from(&rows, 7.0, |r| wrap(r.true_heading - r2));
    eprintln!("second reference - first {step:.4} rad, last second {end:.3e} rad");
    assert!(
        (step + 1.5).abs() < 5e-3,
        "second reference {step} rad from the first"
    );
    assert!(rows[second..].iter().all(|r| r.ref_heading == r2));
    assert!(end < 1.3e-3, "heading error at the end {end} rad");
}

/// The gateway up before the IMU: its heading estimate must not start from the 0.0 it reads
/// before the first IMU_YAW (it used to, and crept towards the real heading for a filter time
/// constant, so an arming right after the IMU came took a reference up to 2.9 rad off). Armed
/// by auto-arm a few cycles after the IMU speaks, the reference is the heading the IMU reports,
/// within its noise (5 % of 2.9 rad: 0.145 rad standard deviation).
#[test]
fn an_imu_that_comes_late_does_not_start_the_estimate_from_zero() {
    let rows = run_service(Start::UprightImuLate, 0.0, 3.0);
    let first = rows.iter().position(|r| r.armed).expect("never armed");
    let arm = rows[first];
    let off = wrap(arm.ref_heading - arm.true_heading);
    eprintln!(
        "armed at {:.3} s, reference {:.3} rad from the true heading",
        arm.t, off
    );
    assert!(arm.t >= 1.0, "armed before the IMU spoke ({} s)", arm.t);
    assert!(
        off.abs() < 0.45,
        "reference {off} rad from the heading at arming"
    );
}
