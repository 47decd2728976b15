//! Every numeric key of a scenario file, given any number (huge, tiny, subnormal, negative,
//! zero, -0, NaN, infinite, integer extremes, or an ordinary one): the loader refuses the file
//! with a one-line error that names the key, or everything that runs a scenario runs it without
//! a panic: the simulated vehicle with the gateway's core in lockstep (the demo's path, also
//! `wipcar-sim-ecu`'s vehicle), the offline study's closed loop, and the scenario's functions of
//! time over its whole length. A table test of the special values for every key, then a
//! property test of random ones (the configuration's counterpart is `config_numbers.rs`).
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use wipcar_controller::ControllerKind;
use wipcar_gateway::lab::demo;
use wipcar_gateway::lab::lockstep_demo::{LockstepOptions, run_lockstep};
use wipcar_gateway::lab::study;
use wipcar_sim_ecu::scenario::Scenario;

/// A scenario that sets every numeric key the format has (the paper's, plus a speed reference,
/// a pedal point, and one fault of each kind that takes a number of its own), short enough to
/// be run whole for every value: every time in it (faults, pedals) is reached.
const FULL: &str = r#"
name = "numbers"
duration_s = 0.2
seed = 1
settle_s = 0.1

[vehicle]
wheel_inertia = 0.5
wheel_mass = 0.2
body_inertia = 2.5
payload_mass = 50.0
pendulum_mass = 5.0
com_length = 1.0
track_width = 0.5
wheel_radius = 0.5
gravity = 9.81

[initial]
heading = -0.2
distance = 0.0
tilt = 0.17
heading_rate = 0.0
speed = 0.1
tilt_rate = 0.0

[reference]
heading_rate = 0.2
heading_amplitude = 0.1
heading_frequency = 1.0
heading_offset = 0.0
tilt = 0.0
speed = 0.5

[[disturbance]]
row = "heading"
amplitude = 1.0
frequency = 1.0
phase = 0.0

[noise]
ratio = 0.05
tilt_std = 0.001
tilt_rate_std = 0.001
heading_std = 0.001
yaw_rate_std = 0.001
wheel_speed_std = 0.001

[[pedals]]
t = 0.05
accel = 0.3
decel = 0.1
seat = 0.05

[[fault]]
t = 0.05
kind = "frame_delay"
duration = 0.02
node = "imu"
delay_s = 0.004

[[fault]]
t = 0.06
kind = "counter_jump"
duration = 0.0
node = "wheel_left"
jump = 3

[[fault]]
t = 0.07
kind = "imu_silence"
duration = 0.03

[motors]
rated_torque = 200.0
lag_s = 0.005
watchdog_s = 0.02
ambient_c = 25.0
thermal_gain = 0.0005
thermal_time_s = 60.0

[sim]
plant_rate_hz = 1000
"#;

/// One step of a path into the TOML document: a table key or an array index.
#[derive(Debug, Clone)]
enum Step {
    Key(String),
    Index(usize),
}

/// Every number in [`FULL`], by path, with whether it is an integer.
fn numeric_keys() -> Vec<(Vec<Step>, bool)> {
    fn walk(v: &toml::Value, path: &mut Vec<Step>, out: &mut Vec<(Vec<Step>, bool)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    path.push(Step::Key(k.clone()));
                    walk(v, path, out);
                    path.pop();
                }
            }
            toml::Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    path.push(Step::Index(i));
                    walk(v, path, out);
                    path.pop();
                }
            }
            toml::Value::Float(_) => out.push((path.clone(), false)),
            toml::Value::Integer(_) => out.push((path.clone(), true)),
            _ => {}
        }
    }
    let v: toml::Value = toml::from_str(FULL).unwrap();
    let mut out = Vec::new();
    walk(&v, &mut Vec::new(), &mut out);
    out
}

/// The key as the loader names it: `fault[1].jump`, `vehicle.payload_mass`.
fn dotted(path: &[Step]) -> String {
    let mut s = String::new();
    for p in path {
        match p {
            Step::Key(k) if s.is_empty() => s += k,
            Step::Key(k) => {
                s.push('.');
                s += k;
            }
            Step::Index(i) => s += &format!("[{i}]"),
        }
    }
    s
}

fn leaf(path: &[Step]) -> &str {
    match path.last() {
        Some(Step::Key(k)) => k,
        _ => "",
    }
}

const SPECIAL_FLOATS: [f64; 14] = [
    0.0,
    -0.0,
    -1.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    1e300,
    -1e300,
    1e20,
    1e-300,
    5e-324, // the smallest subnormal
    f64::MAX,
    f64::MIN_POSITIVE,
    0.5,
];

const SPECIAL_INTS: [i64; 9] = [
    0,
    -1,
    1,
    255,
    256,
    4_294_967_296,
    i64::MAX,
    i64::MIN,
    1_000_000_000,
];

/// The longest run of a scenario here, s ([`FULL`]'s length).
const RUN_S: f64 = 0.2;

/// How many values the loader accepted (so the test shows it ran scenarios, not only errors).
static RAN: AtomicUsize = AtomicUsize::new(0);

/// The built-in DBC, parsed once.
fn dbc() -> &'static wipcar_dbc::Database {
    static DB: OnceLock<wipcar_dbc::Database> = OnceLock::new();
    DB.get_or_init(|| demo::load_dbc(None).unwrap())
}

fn out_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("wipcar-scenario-numbers-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// [`FULL`] with `path` set to `value`, through the loader and, when it accepts it, through
/// everything that runs a scenario: `Err` names a broken promise (an error of more than one
/// line or without the key, a run that panicked or failed).
fn try_value(path: &[Step], value: toml::Value) -> Result<(), String> {
    let mut v: toml::Value = toml::from_str(FULL).unwrap();
    let mut t = &mut v;
    for p in path {
        t = match p {
            Step::Key(k) => t.get_mut(k).unwrap(),
            Step::Index(i) => t.get_mut(*i).unwrap(),
        };
    }
    let shown = value.to_string();
    *t = value;
    let text = toml::to_string(&v).unwrap();
    let key = dotted(path);
    let what = format!("{key} = {shown}");
    let scenario = match Scenario::from_toml(&text, "prop.toml") {
        Err(e) => {
            let msg = e.to_string();
            if msg.contains('\n') {
                return Err(format!("{what}: not one line: {msg}"));
            }
            if !msg.contains(leaf(path)) {
                return Err(format!("{what}: the error does not name the key: {msg}"));
            }
            return Ok(());
        }
        Ok(s) => s,
    };
    RAN.fetch_add(1, Ordering::Relaxed);
    // The scenario's functions of time, over its whole length: nothing may panic.
    let n = 64;
    for k in 0..=n {
        let t = scenario.duration_s * f64::from(k) / f64::from(n);
        let _ = scenario.reference_at(t);
        let _ = scenario.disturbance_at(t);
        let _ = scenario.pedals_at(t);
    }
    // The demo's lockstep run (the simulated vehicle and the gateway's core), the whole
    // scenario (at most RUN_S, for a `duration_s` under test).
    let db = dbc();
    let cfg = demo::demo_config(&scenario, "inproc", ControllerKind::NeuralAdaptive);
    let opts = LockstepOptions {
        duration_s: Some(scenario.duration_s.min(RUN_S)),
        can_log: false,
        mcap: false,
        ..LockstepOptions::unpaced(out_dir())
    };
    // The run may end in an error the scenario's value explains (a decoded value out of a
    // signal's range, say); that error must be one line. A panic inside the run comes back as
    // "the lockstep run panicked".
    if let Err(e) = run_lockstep(&scenario, db, &cfg, &opts, None) {
        let msg = e.to_string();
        if msg.contains("panicked") || msg.contains('\n') {
            return Err(format!("{what}: the lockstep run: {msg}"));
        }
    }
    // The offline study's closed loop, on the same length.
    let mut short = scenario.clone();
    short.duration_s = short.duration_s.min(RUN_S);
    short.settle_s = short.settle_s.min(short.duration_s / 2.0);
    let lc = study::LoopConfig::for_scenario(&short);
    match study::build_controller(
        ControllerKind::NeuralAdaptive,
        &short.vehicle,
        lc.rated_torque,
    ) {
        Ok(mut c) => {
            if let Err(e) = study::run(&short, c.as_mut(), &lc) {
                let msg = e.to_string();
                if msg.contains('\n') {
                    return Err(format!("{what}: the study: {msg}"));
                }
            }
        }
        Err(e) => {
            let msg = e.to_string();
            if msg.contains('\n') {
                return Err(format!("{what}: the study's controller: {msg}"));
            }
        }
    }
    Ok(())
}

/// `try_value` with a panic turned into a broken promise.
fn check(path: &[Step], value: toml::Value) -> Result<(), String> {
    let what = format!("{} = {value}", dotted(path));
    match std::panic::catch_unwind(|| try_value(path, value)) {
        Ok(r) => r,
        Err(_) => Err(format!("{what}: panicked")),
    }
}

#[test]
fn every_key_with_every_special_number_is_refused_or_runs() {
    let mut broken = Vec::new();
    let keys = numeric_keys();
    assert!(keys.len() > 50, "{} keys found", keys.len());
    for (path, is_int) in &keys {
        let mut values: Vec<toml::Value> = SPECIAL_FLOATS
            .iter()
            .map(|&f| toml::Value::Float(f))
            .collect();
        // Integers for every key (TOML lets an integer stand for a float), floats for integer
        // keys too (a type error must name the key as well).
        values.extend(SPECIAL_INTS.iter().map(|&i| toml::Value::Integer(i)));
        if !is_int {
            values.truncate(SPECIAL_FLOATS.len() + 4);
        }
        for value in values {
            if let Err(e) = check(path, value) {
                broken.push(e);
            }
        }
    }
    assert!(
        broken.is_empty(),
        "{} broken:\n{}",
        broken.len(),
        broken.join("\n")
    );
    assert!(
        RAN.load(Ordering::Relaxed) > keys.len(),
        "only {} values were accepted and run",
        RAN.load(Ordering::Relaxed)
    );
}

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e3..1e3f64,
        -1.0..1.0f64,
        0.0..0.1f64,
        any::<f64>(),
        prop::num::f64::SUBNORMAL | prop::num::f64::NEGATIVE | prop::num::f64::POSITIVE,
    ]
}

fn integer() -> impl Strategy<Value = i64> {
    prop_oneof![-1000..100_000i64, any::<i64>()]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn any_number_in_any_key_is_refused_or_runs(
        key in any::<prop::sample::Index>(),
        f in number(),
        i in integer(),
    ) {
        let keys = numeric_keys();
        let (path, is_int) = &keys[key.index(keys.len())];
        let value = if *is_int { toml::Value::Integer(i) } else { toml::Value::Float(f) };
        if let Err(e) = check(path, value) {
            return Err(TestCaseError::fail(e));
        }
    }
}
