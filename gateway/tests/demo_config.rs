//! `wipcar-gateway demo --config FILE`: a gateway configuration laid over the demo's. A bad file
//! gives one line naming the file (and the key and line where known) and a non-zero exit; a good
//! one is honoured: the IMU timeout it sets is the one the supervisor detects an IMU silence with
//! (virtual time, so the detection delay is exact to the control period).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

mod common;
use common::root;

fn dir(name: &str) -> PathBuf {
    common::dir("democfg", name)
}

/// Runs the gateway in `cwd`; returns (exit code, stdout, stderr).
fn gw(cwd: &Path, args: &[&str]) -> (i32, String, String) {
    common::gateway(Some(cwd), args)
}

/// `demo --fast --config FILE` with FILE holding `text` must fail with one line containing
/// every needle (and the file's name).
fn assert_refused(name: &str, text: Option<&str>, needles: &[&str]) {
    let d = dir(name);
    let file = format!("{name}.toml");
    if let Some(t) = text {
        std::fs::write(d.join(&file), t).unwrap();
    }
    let (code, out, err) = gw(
        &d,
        &["demo", "--fast", "--duration", "0.5", "--config", &file],
    );
    assert_ne!(code, 0, "{name}: must fail; stdout: {out}");
    assert!(!err.contains("panicked"), "{name} panicked: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{name}: one line, got: {err}");
    assert!(lines[0].starts_with("wipcar-gateway: error: "), "{err}");
    for n in needles.iter().chain(&[file.as_str()]) {
        assert!(lines[0].contains(n), "{name}: `{n}` not in: {}", lines[0]);
    }
    assert!(
        !d.join("out").join("summary.json").exists(),
        "{name}: no run after a bad --config"
    );
}

#[test]
fn missing_file_is_named() {
    assert_refused("missing", None, &["cannot read"]);
}

#[test]
fn unknown_key_is_named_with_its_line() {
    assert_refused(
        "unknown",
        Some("# relaxed\n[timeouts]\nimu_mss = 50.0\n"),
        &["timeouts.imu_mss", "unknown field", "line 3"],
    );
}

#[test]
fn syntax_error_gives_the_line() {
    assert_refused("syntax", Some("[timeouts]\nimu_ms = = 5\n"), &["line 2"]);
}

#[test]
fn out_of_range_value_is_named() {
    assert_refused(
        "range",
        Some("[timeouts]\nimu_ms = 1.0\n"),
        &["timeouts.imu_ms", "shorter than one control period"],
    );
}

#[test]
fn keys_the_command_line_sets_are_refused() {
    assert_refused(
        "bus",
        Some("[bus]\ninterface = \"vcan0\"\n"),
        &["bus.interface", "--bus"],
    );
    assert_refused(
        "kind",
        Some("[controller]\nkind = \"pd\"\n"),
        &["controller.kind", "--controller"],
    );
    assert_refused(
        "vehicle",
        Some("[vehicle]\nwheel_radius = 0.4\n"),
        &["vehicle.wheel_radius", "--scenario"],
    );
}

/// The IMU silence of scenarios/faults-imu-silence.toml (at 12 s) in virtual time: the delay
/// from the silence to the supervisor's detection, and the demo's stdout.
fn imu_silence_detection(name: &str, config: Option<&str>) -> (f64, String) {
    let d = dir(name);
    let scenario = root().join("scenarios/faults-imu-silence.toml");
    let out_dir = d.join("out");
    let mut args = vec![
        "demo".to_string(),
        "--fast".into(),
        "--scenario".into(),
        scenario.display().to_string(),
        "--duration".into(),
        "12.4".into(),
        "--out".into(),
        out_dir.display().to_string(),
    ];
    if let Some(text) = config {
        std::fs::write(d.join("gw.toml"), text).unwrap();
        args.push("--config".into());
        args.push("gw.toml".into());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, out, err) = gw(&d, &args);
    assert_eq!(code, 0, "{name}: {err}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let f = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == "imu_silence")
        .unwrap_or_else(|| panic!("{name}: no imu_silence fault in {s}"));
    assert_eq!(f["action"], "torque_off", "{name}: {f}");
    assert_eq!(f["detected_as"], "imu_timeout", "{name}: {f}");
    let delay = f["detected_t"].as_f64().unwrap() - f["t"].as_f64().unwrap();
    (delay, out)
}

#[test]
fn relaxed_imu_timeout_is_honoured() {
    // The demo's own IMU timeout is 10 ms; a 45 ms one from --config must move the detection of
    // the same silence (same seed, virtual time) to 45 ms after the last IMU frame, within one
    // 2 ms control period (the last frame comes up to one IMU period before the silence).
    let (default_delay, out) = imu_silence_detection("default", None);
    assert!(!out.contains("--config"), "{out}");
    let relaxed = "# an emulated guest\n[timeouts]\nimu_ms = 45.0\nwheel_ms = 45.0\n";
    let (relaxed_delay, out) = imu_silence_detection("relaxed", Some(relaxed));
    assert!(
        out.contains("--config gw.toml sets timeouts.imu_ms = 45.0, timeouts.wheel_ms = 45.0"),
        "the demo says what the file set: {out}"
    );
    assert!(
        (0.008..=0.012).contains(&default_delay),
        "10 ms timeout: detected {default_delay} s after the silence"
    );
    assert!(
        (0.043..=0.047).contains(&relaxed_delay),
        "45 ms timeout: detected {relaxed_delay} s after the silence"
    );
}

#[test]
fn other_keys_keep_the_demo_values() {
    // The overlay replaces only the keys it names: a [limits] table with just the fall limit
    // keeps the demo's torque limit (the scenario motors' rating, not the gateway default), and
    // auto-arm and the real-time priority the demo sets stay.
    use wipcar_gateway::lab::demo;
    let scenario = demo::load_scenario(None).unwrap();
    let base = demo::demo_config(
        &scenario,
        "inproc",
        wipcar_gateway::config::ControllerKind::NeuralAdaptive,
    );
    let d = dir("limits");
    let file = d.join("gw.toml");
    std::fs::write(
        &file,
        "[limits]\nfall_tilt_rad = 0.5\n[control]\noverrun_fault_count = 3\n",
    )
    .unwrap();
    let mut cfg = base.clone();
    let set = demo::overlay_config(&mut cfg, &file).unwrap();
    assert_eq!(
        set,
        [
            "control.overrun_fault_count = 3",
            "limits.fall_tilt_rad = 0.5"
        ]
    );
    assert_eq!(cfg.limits.fall_tilt_rad, 0.5);
    assert_eq!(cfg.control.overrun_fault_count, 3);
    let mut expected = base.clone();
    expected.limits.fall_tilt_rad = 0.5;
    expected.control.overrun_fault_count = 3;
    assert_eq!(cfg, expected, "nothing else changed");
    assert!(cfg.arming.auto_arm);
    assert_eq!(cfg.realtime.fifo_priority, Some(10));
    assert_eq!(cfg.limits.torque_nm, base.limits.torque_nm);
}

/// `[controller] preset` from --config and `--preset` (which wins) reach the controller and
/// summary.json; a computed-torque paper preset and an unknown preset are one-line errors.
#[test]
fn the_preset_comes_from_the_config_or_the_flag_and_summary_json_names_it() {
    let d = dir("preset");
    std::fs::write(d.join("paper.toml"), "[controller]\npreset = \"paper\"\n").unwrap();
    let preset_of = |args: &[&str]| {
        let mut a = vec!["demo", "--fast", "--duration", "0.5", "--out", "o"];
        a.extend_from_slice(args);
        let (code, out, err) = gw(&d, &a);
        assert_eq!(code, 0, "{out}{err}");
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("o/summary.json")).unwrap())
                .unwrap();
        s["preset"].as_str().unwrap().to_string()
    };
    assert_eq!(preset_of(&[]), "default");
    assert_eq!(preset_of(&["--config", "paper.toml"]), "paper");
    assert_eq!(
        preset_of(&["--config", "paper.toml", "--preset", "default"]),
        "default"
    );
    assert_eq!(preset_of(&["--preset", "paper"]), "paper");
    for (args, needle) in [
        (&["--preset", "papr"][..], "--preset papr"),
        (
            &["--preset", "paper", "--controller", "computed-torque"][..],
            "preset paper",
        ),
    ] {
        let mut a = vec!["demo", "--fast", "--duration", "0.5", "--out", "o"];
        a.extend_from_slice(args);
        let (code, _, err) = gw(&d, &a);
        assert_ne!(code, 0);
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(lines[0].contains(needle), "{err}");
    }
}
