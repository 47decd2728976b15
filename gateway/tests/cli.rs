//! The command line: bad input gives one line naming the problem and a non-zero exit, never a
//! panic; `check` passes on a good configuration without sending anything.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

mod common;
use common::root;

fn dir(name: &str) -> PathBuf {
    common::dir("cli", name)
}

/// Runs the gateway; returns (exit code, stdout, stderr).
fn gw(args: &[&str]) -> (i32, String, String) {
    common::gateway(None, args)
}

fn assert_one_line_error(args: &[&str], needles: &[&str]) {
    let (code, _out, err) = gw(args);
    assert_ne!(code, 0, "{args:?} must fail");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: one line, got: {err}");
    assert!(lines[0].starts_with("wipcar-gateway: error: "), "{err}");
    for n in needles {
        assert!(lines[0].contains(n), "{args:?}: `{n}` not in: {}", lines[0]);
    }
}

fn config(d: &Path, bus: &str, dbc: &Path, extra: &str) -> PathBuf {
    let p = d.join("gw.toml");
    std::fs::write(
        &p,
        format!(
            "[bus]\ninterface = \"{bus}\"\n[dbc]\npath = \"{}\"\n{extra}",
            dbc.display()
        ),
    )
    .unwrap();
    p
}

#[test]
fn check_passes_on_a_good_config_and_the_example() {
    let d = dir("good");
    let dbc = root().join("dbc/wipcar.dbc");
    let cfg = config(&d, "inproc", &dbc, "");
    let (code, out, err) = gw(&["check", "--config", cfg.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("mapping complete"), "{out}");
    assert!(out.contains("bus inproc"), "{out}");
    // A message without E2E and one under another profile, by configuration.
    let e2e = "[dbc.e2e.IMU_TILT]\nprofile = \"none\"\n[dbc.e2e.PEDALS]\nprofile = \"p01b\"\n";
    let cfg = config(&d, "inproc", &dbc, e2e);
    let (code, out, err) = gw(&["check", "--config", cfg.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("e2e IMU_TILT: none (no CRC or counter)"),
        "{out}"
    );
    assert!(out.contains("e2e PEDALS: p01b (Data ID 0x0200)"), "{out}");
    assert!(
        out.contains("e2e WHEEL_L_CMD: wipcar (Data ID 0x0110)"),
        "{out}"
    );
    // The shipped example names can0, which this machine does not have: check says so.
    let example = root().join("config/gateway.example.toml");
    assert_one_line_error(&["check", "--config", example.to_str().unwrap()], &["can0"]);
}

#[test]
fn bad_input_is_one_line_and_non_zero() {
    let d = dir("bad");
    let dbc = root().join("dbc/wipcar.dbc");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // Missing config.
    let missing = d.join("nope.toml");
    assert_one_line_error(
        &["run", "--config", &s(&missing)],
        &["nope.toml", "cannot read"],
    );
    assert_one_line_error(&["check", "--config", &s(&missing)], &["nope.toml"]);
    // Malformed config: syntax, unknown key, out of range.
    let p = d.join("syntax.toml");
    std::fs::write(&p, "[bus\ninterface=").unwrap();
    assert_one_line_error(&["check", "--config", &s(&p)], &["syntax.toml", "line 1"]);
    let p = config(&d, "inproc", &dbc, "[limits]\ntorque_nmm = 5.0\n");
    assert_one_line_error(
        &["check", "--config", &s(&p)],
        &["limits.torque_nmm", "unknown field"],
    );
    let p = config(&d, "inproc", &dbc, "[limits]\nfall_tilt_rad = -1.0\n");
    assert_one_line_error(&["run", "--config", &s(&p)], &["limits.fall_tilt_rad"]);
    // Missing DBC.
    let p = config(&d, "inproc", &d.join("missing.dbc"), "");
    assert_one_line_error(&["check", "--config", &s(&p)], &["missing.dbc"]);
    // Malformed DBC.
    let bad_dbc = d.join("bad.dbc");
    std::fs::write(&bad_dbc, "VERSION \"x\"\nBO_ 12 oops\n").unwrap();
    let p = config(&d, "inproc", &bad_dbc, "");
    assert_one_line_error(&["check", "--config", &s(&p)], &["bad.dbc"]);
    // A DBC that lacks a mapped signal.
    let text = std::fs::read_to_string(&dbc)
        .unwrap()
        .replace(" TILT_RATE ", " PITCH_RATE ");
    let lacking = d.join("lacking.dbc");
    std::fs::write(&lacking, text).unwrap();
    let p = config(&d, "inproc", &lacking, "");
    assert_one_line_error(
        &["check", "--config", &s(&p)],
        &[
            "TILT_RATE",
            "IMU_TILT",
            "dbc.mapping.imu_tilt.signals.tilt_rate",
        ],
    );
    // An E2E profile the message's signals do not fit, and one that does not exist.
    let p = config(
        &d,
        "inproc",
        &dbc,
        "[dbc.e2e.IMU_TILT]\nprofile = \"p05\"\n",
    );
    assert_one_line_error(
        &["check", "--config", &s(&p)],
        &["dbc.e2e.IMU_TILT", "CHECKSUM", "16-bit"],
    );
    let p = config(&d, "inproc", &dbc, "[dbc.e2e.IMU_TILT]\nprofile = \"p6\"\n");
    assert_one_line_error(
        &["run", "--config", &s(&p)],
        &["dbc.e2e.IMU_TILT.profile", "\"p6\""],
    );
    // A bus that does not exist.
    let p = config(&d, "can9", &dbc, "");
    assert_one_line_error(&["check", "--config", &s(&p)], &["can9"]);
    assert_one_line_error(&["run", "--config", &s(&p)], &["can9"]);
    let p = config(&d, "tcp://127.0.0.1:1", &dbc, "");
    assert_one_line_error(&["check", "--config", &s(&p)], &["127.0.0.1:1"]);
    // The demo: missing and malformed scenario, unknown controller, bad duration.
    let out = d.join("out");
    let so = s(&out);
    assert_one_line_error(
        &[
            "demo",
            "--fast",
            "--out",
            &so,
            "--scenario",
            &s(&d.join("none.toml")),
        ],
        &["none.toml"],
    );
    let sc = d.join("bad-scenario.toml");
    std::fs::write(
        &sc,
        "name = \"x\"\nduration_s = 10.0\n[vehicle]\nwheel_mass = -3.0\n",
    )
    .unwrap();
    assert_one_line_error(
        &["demo", "--fast", "--out", &so, "--scenario", &s(&sc)],
        &["bad-scenario.toml", "wheel_mass"],
    );
    assert_one_line_error(
        &["demo", "--fast", "--out", &so, "--controller", "lqr"],
        &["lqr"],
    );
    assert_one_line_error(
        &["demo", "--fast", "--out", &so, "--duration=-2"],
        &["--duration"],
    );
    assert_one_line_error(
        &["demo", "--fast", "--out", &so, "--nonsense"],
        &["--nonsense"],
    );
    assert_one_line_error(
        &["demo", "--fast", "--out", &so, "--dbc", &s(&lacking)],
        &["TILT_RATE"],
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn demo_fast_writes_every_output() {
    let d = dir("fast");
    let out = d.join("out");
    let (code, stdout, err) = gw(&[
        "demo",
        "--fast",
        "--duration",
        "6",
        "--controller",
        "pd",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{err}");
    for f in [
        "summary.json",
        "run.csv",
        "can.log",
        "heading.png",
        "tilt.png",
        "velocity.png",
        "torques.png",
    ] {
        let p = out.join(f);
        assert!(
            p.metadata().map(|m| m.len() > 0).unwrap_or(false),
            "{f} missing or empty"
        );
        assert!(stdout.contains(f), "{f} not listed: {stdout}");
    }
    assert!(stdout.contains("heading RMS error"), "{stdout}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["controller"], "pd");
    assert_eq!(s["fell"], false);
    assert_eq!(s["duration_s"], 6.0);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn run_loads_the_parameter_file_and_the_signing_key_file_at_start() {
    let d = dir("params");
    let dbc = root().join("dbc/wipcar.dbc");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let params = d.join("params.txt");
    let tele = format!("[telemetry]\nparams_file = \"{}\"\n", params.display());
    let p = config(&d, "inproc", &dbc, &tele);
    // A malformed parameter file stops the start, naming file and line.
    std::fs::write(&params, "# saved by MAVProxy\nLIM_TORQUE abc\n").unwrap();
    assert_one_line_error(
        &["run", "--config", &s(&p)],
        &["params.txt", "2", "LIM_TORQUE"],
    );
    // A valid stored value wins over the configuration, and the result is validated again:
    // ARM_TILT 0.6 (inside the parameter's own range) is not inside the default fall limit.
    std::fs::write(&params, "ARM_TILT 0.6\n").unwrap();
    assert_one_line_error(
        &["run", "--config", &s(&p)],
        &["arming.tilt_window_rad", "0.6", "inside"],
    );
    // The signing key comes from the file named in [telemetry]; a bad key file stops the start
    // without showing its content.
    std::fs::write(&params, "").unwrap();
    let key = d.join("mav.key");
    std::fs::write(&key, "notasecretatallzz\n").unwrap();
    let tele = format!(
        "[telemetry]\nparams_file = \"{}\"\nkey_file = \"{}\"\nlink_loss_action = \"zero-speed\"\ngcs_timeout_s = 2.0\n",
        params.display(),
        key.display()
    );
    let p = config(&d, "inproc", &dbc, &tele);
    for cmd in ["run", "check"] {
        assert_one_line_error(
            &[cmd, "--config", &s(&p)],
            &["telemetry.key_file", "mav.key"],
        );
        let (_, out, err) = gw(&[cmd, "--config", &s(&p)]);
        assert!(
            !format!("{out}{err}").contains("notasecret"),
            "the key file's content is never shown: {err}"
        );
    }
    // A good key passes `check`, and the key is not printed.
    let secret = "a1".repeat(32);
    std::fs::write(&key, format!("{secret}\n")).unwrap();
    let (code, out, err) = gw(&["check", "--config", &s(&p)]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(!format!("{out}{err}").contains(&secret), "{out}{err}");
    std::fs::remove_dir_all(&d).unwrap();
}

/// `key_file = "$CREDENTIALS_DIRECTORY/NAME"` (the systemd unit's `LoadCredential=`): read from
/// the directory systemd names, by `check` and `run` alike; without that directory, one line
/// saying what is missing.
#[test]
fn the_signing_key_can_come_from_systemd_credentials() {
    let d = dir("credentials");
    let dbc = root().join("dbc/wipcar.dbc");
    let creds = d.join("creds");
    std::fs::create_dir_all(&creds).unwrap();
    let tele = "[telemetry]\nkey_file = \"$CREDENTIALS_DIRECTORY/mavlink.key\"\n";
    let p = config(&d, "inproc", &dbc, tele);
    let p = p.to_str().unwrap();
    let with_creds = |cmd: &str, dir: Option<&Path>| {
        let mut c = std::process::Command::new(common::exe());
        c.args([cmd, "--config", p]).env_remove("RUST_LOG");
        match dir {
            Some(d) => c.env("CREDENTIALS_DIRECTORY", d),
            None => c.env_remove("CREDENTIALS_DIRECTORY"),
        };
        let out = c.output().unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // No credentials directory: one line naming the key and the variable.
    for cmd in ["check", "run"] {
        let (code, _, err) = with_creds(cmd, None);
        assert_ne!(code, 0);
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{cmd}: {err}");
        assert!(
            lines[0].contains("telemetry.key_file") && lines[0].contains("CREDENTIALS_DIRECTORY"),
            "{cmd}: {err}"
        );
    }
    // The directory, without the credential: the missing file is named.
    let (code, _, err) = with_creds("check", Some(&creds));
    assert_ne!(code, 0);
    assert!(err.contains("creds/mavlink.key"), "{err}");
    // With the credential, `check` passes and never prints the key.
    let secret = "b2".repeat(32);
    std::fs::write(creds.join("mavlink.key"), format!("{secret}\n")).unwrap();
    let (code, out, err) = with_creds("check", Some(&creds));
    assert_eq!(code, 0, "{out}{err}");
    assert!(!format!("{out}{err}").contains(&secret));
    std::fs::remove_dir_all(&d).unwrap();
}
