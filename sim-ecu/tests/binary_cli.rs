//! The binary's command line: bad input gives one line naming the problem and exit status 2
//! (nothing starts, no panic); `--fast --out` writes the candump and truth logs.
#![allow(clippy::unwrap_used)]

use std::process::Command;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn sim(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_wipcar-sim-ecu"))
        .current_dir(ROOT)
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

fn one_line_error(args: &[&str], needle: &str) {
    let (code, stdout, stderr) = sim(args);
    assert_eq!(code, 2, "{args:?}: {stderr}");
    assert!(stdout.is_empty(), "{args:?}: nothing started: {stdout}");
    assert_eq!(stderr.lines().count(), 1, "{args:?}: one line: {stderr}");
    assert!(stderr.starts_with("wipcar-sim-ecu: error: "), "{stderr}");
    assert!(stderr.contains(needle), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bad_input_is_one_line_and_status_2() {
    let dir = std::env::temp_dir().join(format!("wipcar-sim-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"x\"\nduration_s = 3.0\nsettle_s = 1.0\n[vehicle]\npayload_mass = -3.0\n",
    )
    .unwrap();
    let bad = bad.to_str().unwrap();
    one_line_error(
        &["--scenario", bad, "--fast"],
        "bad.toml: vehicle.payload_mass: must be > 0, got -3",
    );
    one_line_error(
        &["--scenario", "/nonexistent/s.toml"],
        "/nonexistent/s.toml: cannot read",
    );
    one_line_error(&["--dbc", "/nonexistent/w.dbc"], "/nonexistent/w.dbc");
    one_line_error(&["--bus", "udp://1.2.3.4:5"], "unknown scheme");
    one_line_error(&["--bus", "inproc"], "--fast");
    one_line_error(&["--duration=-1", "--fast"], "--duration");
    // Finite but beyond a year (and beyond what a Duration holds): an error, not a panic.
    one_line_error(&["--duration=1e300", "--fast"], "--duration");
    // A bad flag value, negative or not a number: clap's error, on one line, naming the flag.
    one_line_error(&["--seed", "-1", "--fast"], "--seed");
    one_line_error(&["--speed", "abc", "--clock", "lockstep"], "--speed");
    one_line_error(&["--bus", "tcp://256.1.1.1:0", "--no-wait"], "256.1.1.1");
    // E2E settings that do not parse or do not fit.
    one_line_error(&["--fast", "--e2e", "IMU_TILT"], "MESSAGE=PROFILE");
    one_line_error(&["--fast", "--e2e", "IMU_TILT=p05"], "16-bit");
    one_line_error(&["--fast", "--e2e", "IMU_TILT=p7"], "unknown E2E profile");
    one_line_error(&["--fast", "--e2e", "IMU_TILT=p01a:70000"], "0..=65535");
    one_line_error(
        &["--fast", "--e2e", "NOPE=none"],
        "no message named \"NOPE\"",
    );
    // A DBC without the vehicle's messages.
    let dbc = dir.join("empty.dbc");
    std::fs::write(&dbc, "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: GATEWAY\n").unwrap();
    one_line_error(
        &["--dbc", dbc.to_str().unwrap(), "--fast"],
        "WHEEL_L_STATUS",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fast_runs_write_the_logs() {
    let dir = std::env::temp_dir().join(format!("wipcar-sim-fast-{}", std::process::id()));
    let (code, stdout, stderr) = sim(&[
        "--fast",
        "--scenario",
        "scenarios/faults-imu-silence.toml",
        "--duration",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.starts_with("done t=1.000s frames_tx=2055 "),
        "{stdout}"
    );
    let log = std::fs::read_to_string(dir.join("can.log")).unwrap();
    assert_eq!(log.lines().count(), 2055, "501 x 4 + 51 PEDALS");
    assert!(
        log.lines()
            .all(|l| l.starts_with('(') && l.contains(" vcan0 "))
    );
    let truth = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    assert!(truth.starts_with("t,true_heading,true_distance,true_tilt,"));
    assert_eq!(truth.lines().count(), 1 + 501);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_parent_that_reads_only_the_listening_line_does_not_crash_the_vehicle() {
    // The gateway's demo reads the first line and drops the pipe: the final `done` line must
    // not turn into a panic (EPIPE) or a failing exit status.
    use std::io::{BufRead, BufReader};
    let mut child = Command::new(env!("CARGO_BIN_EXE_wipcar-sim-ecu"))
        .current_dir(ROOT)
        .args([
            "--bus",
            "tcp://127.0.0.1:0",
            "--no-wait",
            "--no-hold",
            "--duration",
            "0.3",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.starts_with("listening tcp://127.0.0.1:"), "{line}");
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
}
