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

/// The demo's own configuration of the built-in scenario on `bus` (what `--config` is laid
/// over).
fn demo_base(bus: &str) -> wipcar_gateway::config::GatewayConfig {
    use wipcar_gateway::lab::demo;
    let scenario = demo::load_scenario(None).unwrap();
    demo::demo_config(
        &scenario,
        bus,
        wipcar_gateway::config::ControllerKind::NeuralAdaptive,
    )
}

#[test]
fn other_keys_keep_the_demo_values() {
    // The overlay replaces only the keys it names: a [limits] table with just the fall limit
    // keeps the demo's torque limit (the scenario motors' rating, not the gateway default), and
    // auto-arm and the real-time priority the demo sets stay.
    use wipcar_gateway::lab::demo;
    let base = demo_base("inproc");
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

/// `[dbc.e2e]` from `--config` reaches both ends of the demo: the simulated vehicle sends, and
/// the gateway checks, IMU_TILT without E2E, WHEEL_L_STATUS under AUTOSAR Profile 1B, and the
/// gateway sends, and the vehicle checks, WHEEL_L_CMD under Profile 1A with another Data ID.
/// The run balances with no E2E error, and can.log shows each message protected as configured
/// and as the DBC's own profile would not have it: in process, and with the vehicle as a second
/// process (wipcar-sim-ecu, given the settings as `--e2e`).
#[test]
fn e2e_profiles_by_configuration_reach_both_ends() {
    e2e_profiles_reach_both_ends("e2e", &[]);
    e2e_profiles_reach_both_ends("e2e-xproc", &["--bus", "tcp://127.0.0.1:0"]);
}

fn e2e_profiles_reach_both_ends(name: &str, bus: &[&str]) {
    use wipcar_dbc::{CanFrame, CanId, Database, E2eLayout, E2eProfile, P01DataIdMode};
    let d = dir(name);
    std::fs::write(
        d.join("e2e.toml"),
        "[dbc.e2e.IMU_TILT]\nprofile = \"none\"\n\
         [dbc.e2e.WHEEL_L_CMD]\nprofile = \"p01a\"\ndata_id = 0x0155\n\
         [dbc.e2e.WHEEL_L_STATUS]\nprofile = \"p01b\"\n",
    )
    .unwrap();
    let mut args = vec![
        "demo",
        "--fast",
        "--duration",
        "5",
        "--no-mcap",
        "--out",
        "o",
        "--config",
        "e2e.toml",
    ];
    args.extend_from_slice(bus);
    let (code, out, err) = gw(&d, &args);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("dbc.e2e.IMU_TILT.profile = \"none\""), "{out}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("o/summary.json")).unwrap()).unwrap();
    assert_eq!(s["fell"], false, "{s}");
    assert_eq!(s["bus"]["e2e_errors"], 0, "{s}");
    assert_eq!(s["bus"]["timeouts"], 0, "{s}");

    let db = Database::from_path(root().join("dbc/wipcar.dbc")).unwrap();
    let layout = |m: &str, p: E2eProfile, id: Option<u16>| {
        E2eLayout::with_profile(db.message(m).unwrap(), p, id).unwrap()
    };
    let wipcar = |m: &str| E2eLayout::from_codec(db.message(m).unwrap()).unwrap();
    let cmd = layout(
        "WHEEL_L_CMD",
        E2eProfile::P01(P01DataIdMode::Both),
        Some(0x0155),
    );
    let status = layout("WHEEL_L_STATUS", E2eProfile::P01(P01DataIdMode::Alt), None);
    let tilt = db.message("IMU_TILT").unwrap();
    let (i_crc, i_ctr) = (
        tilt.signal_index("CHECKSUM").unwrap(),
        tilt.signal_index("COUNTER").unwrap(),
    );
    let mut counts = [0usize; 3];
    let log = std::fs::read_to_string(d.join("o/can.log")).unwrap();
    for line in log.lines() {
        // (t) iface ID#DATA
        let frame = line.split_whitespace().nth(2).unwrap();
        let (id, data) = frame.split_once('#').unwrap();
        let id = CanId::Standard(u16::from_str_radix(id, 16).unwrap());
        let bytes: Vec<u8> = (0..data.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
            .collect();
        let f = CanFrame::new(id, &bytes).unwrap();
        if id == tilt.id() {
            let mut v = vec![0.0; tilt.signal_count()];
            tilt.decode(&f, &mut v).unwrap();
            assert_eq!(
                (v[i_crc], v[i_ctr]),
                (0.0, 0.0),
                "IMU_TILT unprotected: {line}"
            );
            counts[0] += 1;
        } else if cmd.matches(&f) {
            assert!(
                cmd.verify(&f),
                "WHEEL_L_CMD under p01a, Data ID 0x155: {line}"
            );
            assert!(
                !wipcar("WHEEL_L_CMD").verify(&f),
                "not the DBC's profile: {line}"
            );
            counts[1] += 1;
        } else if status.matches(&f) {
            assert!(status.verify(&f), "WHEEL_L_STATUS under p01b: {line}");
            assert!(
                !wipcar("WHEEL_L_STATUS").verify(&f),
                "not the DBC's: {line}"
            );
            counts[2] += 1;
        }
    }
    // 5 s of a 2 ms IMU_TILT and 2 ms wheel frames (commands from arming on).
    assert!(counts.iter().all(|&n| n > 1000), "{name}: {counts:?}");
}

/// `[dbc.e2e]` written with a `[dbc]` header or as dotted keys is read as the same settings
/// (the placeholder DBC path of the file's check goes into the parsed document, not after its
/// text), with the file's own line in an error.
#[test]
fn e2e_settings_in_every_toml_form() {
    use wipcar_gateway::lab::demo;
    // A bus other than the check's placeholder (inproc), so a leaked placeholder would show.
    let base = demo_base("vcan0");
    let d = dir("e2e-forms");
    for (name, text) in [
        ("header", "[dbc]\n[dbc.e2e.IMU_TILT]\nprofile = \"none\"\n"),
        ("dotted", "dbc.e2e.IMU_TILT.profile = \"none\"\n"),
        (
            "inline",
            "[dbc]\ne2e = { IMU_TILT = { profile = \"none\" } }\n",
        ),
    ] {
        let file = d.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let mut cfg = base.clone();
        let set = demo::overlay_config(&mut cfg, &file).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(set, ["dbc.e2e.IMU_TILT.profile = \"none\""], "{name}");
        assert_eq!(cfg.dbc.e2e["IMU_TILT"].profile, "none", "{name}");
        assert_eq!(cfg.dbc.path, base.dbc.path, "{name}");
        assert_eq!(cfg.bus, base.bus, "{name}");
    }
    assert_refused(
        "e2e_line",
        Some("[dbc]\n\n[dbc.e2e.IMU_TILT]\nprofile = \"none\"\ndata_id = 70000\n"),
        &["dbc.e2e.IMU_TILT.data_id", "line 5"],
    );
}

/// `[dbc.e2e]` settings that do not fit are one line naming the file, the key and the reason.
#[test]
fn e2e_settings_that_do_not_fit_are_refused_by_name() {
    assert_refused(
        "e2e_unknown",
        Some("[dbc.e2e.IMU_TILT]\nprofile = \"crc32\"\n"),
        &[
            "dbc.e2e.IMU_TILT.profile",
            "unknown E2E profile",
            "p05",
            "none",
        ],
    );
    assert_refused(
        "e2e_message",
        Some("[dbc.e2e.IMU_TILTT]\nprofile = \"none\"\n"),
        &["dbc.e2e.IMU_TILTT", "no message named"],
    );
    assert_refused(
        "e2e_fit",
        Some("[dbc.e2e.IMU_TILT]\nprofile = \"p05\"\n"),
        &["dbc.e2e.IMU_TILT", "16-bit"],
    );
    assert_refused(
        "e2e_field",
        Some("[dbc.e2e.IMU_TILT]\nprofile = \"p01a\"\ncounter = \"ALIVE\"\n"),
        &["dbc.e2e.IMU_TILT", "no ALIVE signal"],
    );
    assert_refused(
        "e2e_key",
        Some("[dbc.e2e.IMU_TILT]\nprofile = \"none\"\ndataid = 3\n"),
        &["dataid", "unknown field"],
    );
    assert_refused(
        "e2e_path",
        Some("[dbc]\npath = \"other.dbc\"\n"),
        &["dbc.path", "--dbc"],
    );
    // A mapping is followed by both ends; one that names what the DBC lacks is refused.
    assert_refused(
        "e2e_mapping",
        Some("[dbc.mapping.imu_tilt]\nmessage = \"IMU1\"\n"),
        &["dbc.mapping.imu_tilt.message", "no message IMU1"],
    );
}

#[test]
fn a_mapping_with_the_vehicle_as_a_second_process_is_refused_in_one_line() {
    let d = dir("mapping_xproc");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let (dbc, cfg) = (root.join("dbc/duo.dbc"), root.join("config/duo.toml"));
    let (code, out, err) = gw(
        &d,
        &[
            "demo",
            "--fast",
            "--bus",
            "tcp://127.0.0.1:0",
            "--dbc",
            dbc.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    assert_ne!(code, 0, "must fail; stdout: {out}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    for n in ["duo.toml", "[dbc.mapping]", "--bus inproc"] {
        assert!(lines[0].contains(n), "`{n}` not in {}", lines[0]);
    }
    assert!(!d.join("out").join("summary.json").exists());
}
