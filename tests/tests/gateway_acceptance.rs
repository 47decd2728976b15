//! Acceptance of the gateway through the whole bus path, in virtual time (issue 4):
//! the paper's scenario with the neural-adaptive controller within the bounds and close to the
//! offline study; every fault scenario detected, torque zeroed and motors disabled within one
//! control period; two runs of one seed identical on the bus.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use wipcar_controller::ControllerKind;
use wipcar_gateway::lab::demo;
use wipcar_gateway::lab::lockstep_demo::{self, LockstepOptions};
use wipcar_gateway::lab::study;
use wipcar_sim_ecu::scenario::Scenario;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wipcar-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn fast(
    scenario: &Scenario,
    kind: ControllerKind,
    out: &Path,
    duration: Option<f64>,
) -> lockstep_demo::LockstepResult {
    let db = demo::load_dbc(Some(&root().join("dbc/wipcar.dbc"))).unwrap();
    let cfg = demo::demo_config(scenario, "inproc", kind);
    lockstep_demo::run_lockstep(
        scenario,
        &db,
        &cfg,
        &LockstepOptions {
            duration_s: duration,
            ..LockstepOptions::unpaced(out.to_path_buf())
        },
        None,
    )
    .unwrap()
}

#[test]
fn paper_scenario_neural_adaptive_within_bounds_and_close_to_offline() {
    let scenario = Scenario::from_path(root().join("scenarios/paper.toml")).unwrap();
    let out = out_dir("paper");
    let r = fast(&scenario, ControllerKind::NeuralAdaptive, &out, None);
    let m = r.summary.metrics;
    assert!(!r.summary.fell, "fell: {:?}", r.summary);
    assert_eq!(r.summary.final_state, "armed");
    assert_eq!(m.outside_bounds(), None);
    assert_eq!(
        r.summary.timing.cycles, 15001,
        "one cycle per IMU frame, 500 Hz for 30 s"
    );
    assert_eq!(r.summary.bus.e2e_errors, 0);
    assert_eq!(r.summary.bus.decode_errors, 0);
    assert!(r.summary.faults.is_empty(), "{:?}", r.summary.faults);
    // run.csv: a header and one row per cycle, the interface's columns.
    let csv = std::fs::read_to_string(out.join("run.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap().split(',').collect::<Vec<_>>(),
        wipcar_gateway::record::RUN_CSV_COLUMNS
    );
    assert_eq!(lines.count() as u64, r.summary.timing.cycles);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["clock"]["mode"], "lockstep");
    assert!(summary["clock"]["pace"].is_null(), "unpaced");
    assert_eq!(summary["controller"], "neural-adaptive");

    // The offline study (no bus, one period of delay) of the same scenario and controller.
    let mut ctrl = study::build_controller(
        ControllerKind::NeuralAdaptive,
        &scenario.vehicle,
        scenario.motors.rated_torque,
    )
    .unwrap();
    let offline = study::run(
        &scenario,
        ctrl.as_mut(),
        &study::LoopConfig::for_scenario(&scenario),
    )
    .unwrap();
    let o = offline.metrics;
    eprintln!(
        "gateway: heading RMS {:.4} max|tilt| {:.6}; offline: heading RMS {:.4} max|tilt| {:.6}",
        m.heading_rms_error_rad, m.tilt_max_abs_rad, o.heading_rms_error_rad, o.tilt_max_abs_rad
    );
    assert!(!offline.fell);
    // Close: the bus path quantises every signal to its DBC resolution, triggers on the IMU
    // frame and applies the command within the same 2 ms slot (the study delays one period),
    // and arms only once every node has been heard (20 ms after t = 0).
    assert!(
        (m.heading_rms_error_rad - o.heading_rms_error_rad).abs() < 0.02,
        "heading RMS gateway {} vs offline {}",
        m.heading_rms_error_rad,
        o.heading_rms_error_rad
    );
    assert!((m.tilt_max_abs_rad - o.tilt_max_abs_rad).abs() < 0.01);
    std::fs::remove_dir_all(&out).unwrap();
}

/// Decodes MODE and TORQUE_REQ of every wheel command in a candump log: (t, side, mode, torque).
fn wheel_commands(log: &Path) -> Vec<(f64, usize, f64, f64)> {
    let db = wipcar_dbc::Database::from_path(root().join("dbc/wipcar.dbc")).unwrap();
    let l = db.message("WHEEL_L_CMD").unwrap().clone();
    let r = db.message("WHEEL_R_CMD").unwrap().clone();
    let (mode, tq) = (
        l.signal_index("MODE").unwrap(),
        l.signal_index("TORQUE_REQ").unwrap(),
    );
    let mut vals = vec![0.0; l.signal_count()];
    let mut out = Vec::new();
    for e in wipcar_drivers::candump::read_log_file(log).unwrap() {
        let wipcar_drivers::candump::LogFrame::Data(frame) = e.frame else {
            continue;
        };
        for (side, c) in [(0, &l), (1, &r)] {
            if frame.id() == c.id() {
                c.decode(&frame, &mut vals).unwrap();
                out.push((e.timestamp.as_secs_f64(), side, vals[mode], vals[tq]));
            }
        }
    }
    out
}

#[test]
fn every_fault_scenario_is_detected_and_torque_is_off_within_one_period() {
    let period = 0.002;
    let mut seen = Vec::new();
    for entry in std::fs::read_dir(root().join("scenarios")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if !name.starts_with("faults-") {
            continue;
        }
        let scenario = Scenario::from_path(&path).unwrap();
        let first = scenario
            .fault
            .iter()
            .map(|f| f.t)
            .fold(f64::INFINITY, f64::min);
        let out = out_dir(&name);
        // Run to a little after the first fault: that is what is judged.
        let r = fast(
            &scenario,
            ControllerKind::NeuralAdaptive,
            &out,
            Some(first + 1.5),
        );
        let f = &r.summary.faults[0];
        assert_eq!(f.kind, scenario.fault[0].kind.name(), "{name}");
        let detected = f
            .detected_t
            .unwrap_or_else(|| panic!("{name}: not detected: {:?}", r.summary.faults));
        assert_eq!(f.action, "torque_off", "{name}");
        assert!(
            detected >= f.t - 1e-9,
            "{name}: detected before the injection"
        );
        // When the fault is revealed: a timeout is revealed `timeout` after the last good
        // frame, a bad frame by itself, a stuck sensor by the 50th identical sample.
        let limit = match f.kind.as_str() {
            "imu_silence" | "wheel_silence" | "frame_delay" => f.t + 0.010 + period,
            "stuck_imu" => f.t + 50.0 * period + period,
            _ => f.t + 2.0 * period + period,
        };
        assert!(
            detected <= limit + 1e-9,
            "{name}: detected at {detected}, limit {limit}"
        );
        // From the detection on, both wheel commands are DISABLED with zero torque, and the
        // first of them went out in the detecting cycle.
        let cmds = wheel_commands(&out.join("can.log"));
        let after: Vec<_> = cmds.iter().filter(|c| c.0 >= detected - 1e-7).collect();
        assert!(after.len() >= 2, "{name}");
        assert!(
            (after[0].0 - detected).abs() < 1e-6,
            "{name}: first disable at {}",
            after[0].0
        );
        assert!(
            after.iter().all(|c| c.2 == 0.0 && c.3 == 0.0),
            "{name}: torque after the fault"
        );
        let before: Vec<_> = cmds
            .iter()
            .filter(|c| c.0 < detected - 1e-7 && c.0 > 1.0)
            .collect();
        assert!(
            before.iter().all(|c| c.2 == 1.0),
            "{name}: armed (TORQUE mode) before the fault"
        );
        seen.push(f.kind.clone());
        std::fs::remove_dir_all(&out).unwrap();
    }
    seen.sort();
    assert_eq!(
        seen,
        [
            "bad_crc",
            "counter_jump",
            "frame_delay",
            "imu_silence",
            "motor_fault",
            "stuck_imu",
            "wheel_silence"
        ],
        "one scenario per fault kind"
    );
}

#[test]
fn same_seed_same_frames_bit_for_bit() {
    let scenario = Scenario::from_path(root().join("scenarios/paper.toml")).unwrap();
    let a = out_dir("det-a");
    let b = out_dir("det-b");
    fast(&scenario, ControllerKind::Pd, &a, Some(3.0));
    fast(&scenario, ControllerKind::Pd, &b, Some(3.0));
    let la = std::fs::read(a.join("can.log")).unwrap();
    let lb = std::fs::read(b.join("can.log")).unwrap();
    assert!(la.len() > 100_000, "a real log: {} bytes", la.len());
    assert!(
        la == lb,
        "two virtual-time runs of one seed differ on the bus"
    );
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}
