//! The repository's second vehicle, wipcar-duo (dbc/duo.dbc, config/duo.toml): the gateway and
//! the simulated vehicle follow its DBC and mapping, without recompiling, in lockstep with the
//! production timeouts. One command frame carries both wheels' torques, one CAN FD status frame
//! both wheels' status, the attitude comes as floats on CAN FD, E2E is Profiles 1A, 1C and 5.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use wipcar_controller::ControllerKind;
use wipcar_dbc::Database;
use wipcar_drivers::candump::{LogFrame, read_log_file};
use wipcar_gateway::config::GatewayConfig;
use wipcar_gateway::lab::demo;
use wipcar_gateway::lab::lockstep_demo::{self, LockstepOptions, LockstepResult};
use wipcar_sim_ecu::scenario::Scenario;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wipcar-duo-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The database and configuration `demo --dbc dbc/duo.dbc --config config/duo.toml` builds.
fn duo(scenario: &Scenario) -> (Database, GatewayConfig) {
    let mut db = demo::load_dbc(Some(&root().join("dbc/duo.dbc"))).unwrap();
    let mut cfg = demo::demo_config(scenario, "inproc", ControllerKind::NeuralAdaptive);
    demo::overlay_config(&mut cfg, &root().join("config/duo.toml")).unwrap();
    wipcar_gateway::inputs::apply_e2e(&mut db, &cfg.dbc.e2e).unwrap();
    (db, cfg)
}

fn run(scenario: &Scenario, out: &Path, duration: Option<f64>) -> LockstepResult {
    let (db, cfg) = duo(scenario);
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

/// Every DRIVE_CMD of a can.log: (t, enable, torque left, torque right).
fn drive_commands(log: &Path) -> Vec<(f64, f64, f64, f64)> {
    let db = Database::from_path(root().join("dbc/duo.dbc")).unwrap();
    let c = db.message("DRIVE_CMD").unwrap();
    let [en, l, r] =
        ["DRIVE_ENABLE", "TORQUE_LEFT", "TORQUE_RIGHT"].map(|s| c.signal_index(s).unwrap());
    let mut vals = vec![0.0; c.signal_count()];
    let mut out = Vec::new();
    for e in read_log_file(log).unwrap() {
        if let LogFrame::Data(f) = e.frame
            && f.id() == c.id()
        {
            c.decode(&f, &mut vals).unwrap();
            out.push((e.timestamp.as_secs_f64(), vals[en], vals[l], vals[r]));
        }
    }
    out
}

#[test]
fn duo_paper_scenario_within_the_papers_bounds_one_command_frame_per_cycle() {
    let scenario = Scenario::from_path(root().join("scenarios/paper.toml")).unwrap();
    let out = out_dir("paper");
    let r = run(&scenario, &out, None);
    let s = &r.summary;
    assert!(!s.fell, "fell: {s:?}");
    assert_eq!(s.final_state, "armed");
    assert_eq!(s.metrics.outside_bounds(), None, "{:?}", s.metrics);
    assert_eq!(s.timing.cycles, 15001, "one cycle per AHRS_ATTITUDE frame");
    assert_eq!(
        (s.bus.e2e_errors, s.bus.decode_errors, s.bus.timeouts),
        (0, 0, 0)
    );
    assert!(s.faults.is_empty(), "{:?}", s.faults);

    // One DRIVE_CMD per cycle (plus the shutdown's), each carrying both wheels' torques as
    // run.csv has them (to the DBC's 0.02 N m resolution).
    let cmds = drive_commands(&out.join("can.log"));
    assert_eq!(cmds.len() as u64, s.timing.cycles + 1);
    let csv = std::fs::read_to_string(out.join("run.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (cl, cr) = (col("cmd_torque_left"), col("cmd_torque_right"));
    let mut differ = 0;
    for (row, cmd) in lines.zip(&cmds) {
        let v: Vec<f64> = row
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        assert!((v[cl] - cmd.2).abs() <= 0.0101, "{row} vs {cmd:?}");
        assert!((v[cr] - cmd.3).abs() <= 0.0101, "{row} vs {cmd:?}");
        differ += usize::from((cmd.2 - cmd.3).abs() > 0.05);
    }
    // The paper's heading manoeuvre turns the car: the two torques differ in many frames.
    assert!(
        differ > 1000,
        "left and right torques differ in {differ} frames"
    );
    assert_eq!(cmds.last().unwrap().1, 0.0, "the run ends DISABLED");

    // The status and attitude frames are CAN FD of the DBC's lengths.
    let db = Database::from_path(root().join("dbc/duo.dbc")).unwrap();
    let (status, att) = (
        db.message("DRIVE_STATUS").unwrap(),
        db.message("AHRS_ATTITUDE").unwrap(),
    );
    let mut fd = [0u64; 2];
    for e in read_log_file(out.join("can.log")).unwrap() {
        if let LogFrame::Data(f) = e.frame {
            for (k, c) in [status, att].into_iter().enumerate() {
                if f.id() == c.id() {
                    assert!(f.is_fd() && f.len() == c.len(), "{f:?}");
                    fd[k] += 1;
                }
            }
        }
    }
    assert_eq!(
        fd,
        [7501, 15001],
        "DRIVE_STATUS every 4 ms, AHRS_ATTITUDE every 2 ms"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn duo_right_wheel_silence_silences_the_shared_status_and_turns_torque_off() {
    let mut scenario =
        Scenario::from_path(root().join("scenarios/faults-wheel-silence.toml")).unwrap();
    // The right motor goes silent: DRIVE_STATUS, which it shares with the left, stops.
    scenario.fault[0].node = Some(wipcar_sim_ecu::scenario::Node::WheelRight);
    let first = scenario.fault[0].t;
    let out = out_dir("wheel-silence");
    let r = run(&scenario, &out, Some(first + 1.5));
    let f = &r.summary.faults[0];
    assert_eq!(f.kind, "wheel_silence");
    let detected = f.detected_t.expect("detected");
    // Revealed by the 12 ms wheel timeout of config/duo.toml after the last good status
    // frame (every 4 ms), judged at the next 2 ms cycle.
    assert!(
        detected >= first && detected <= first + 0.012 + 0.004 + 0.002 + 1e-9,
        "{detected}"
    );
    assert_eq!(f.action, "torque_off");
    let cmds = drive_commands(&out.join("can.log"));
    let after: Vec<_> = cmds.iter().filter(|c| c.0 >= detected - 1e-7).collect();
    assert!(!after.is_empty());
    assert!(after.iter().all(|c| c.1 == 0.0 && c.2 == 0.0 && c.3 == 0.0));
    std::fs::remove_dir_all(&out).unwrap();
}
