//! Regression of the bus traffic: `demo --fast` on every scenario in `scenarios/` writes a can.log
//! whose SHA-256 equals the one in `tests/golden/canlog.sha256` (the `sha256sum` format, so
//! `sha256sum DIR/can.log` checks a run by hand).
//!
//! The can.log of a lockstep run is a pure function of the scenario, the seed, the DBC and the
//! gateway's code: any change of a frame's content, order or timestamp changes the hash. A change
//! that is meant to alter the traffic (a new frame, a different control law) updates the file in
//! the same commit, with the reason in the commit message; the failure message prints the new line.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::process::Command;

use sha2::{Digest, Sha256};

mod common;
use common::{exe, root};

/// The golden hashes, by scenario name.
fn golden() -> BTreeMap<String, String> {
    let text = std::fs::read_to_string(root().join("gateway/tests/golden/canlog.sha256")).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (hash, name) = l.split_once("  ").unwrap();
            (name.trim().to_string(), hash.to_string())
        })
        .collect()
}

fn check(name: &str) {
    let golden = golden();
    let want = golden
        .get(name)
        .unwrap_or_else(|| panic!("no golden hash for scenario {name}"));
    let out = common::dir("golden", name);
    let scenario = root().join(format!("scenarios/{name}.toml"));
    let status = Command::new(exe())
        .args(["demo", "--fast", "--log-level", "error", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(
        status.success(),
        "demo --fast --scenario {name} failed: {status}"
    );
    let log = std::fs::read(out.join("can.log")).unwrap();
    assert!(
        log.len() > 1000,
        "{name}: can.log has only {} bytes",
        log.len()
    );
    let got: String = Sha256::digest(&log)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(
        &got, want,
        "{name}: can.log changed; if the change of traffic is intended, the new line is:\n{got}  {name}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// Every scenario file has a golden hash and every golden hash a scenario file.
#[test]
fn golden_file_covers_every_scenario() {
    let mut files: Vec<String> = std::fs::read_dir(root().join("scenarios"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let golden: Vec<String> = golden().into_keys().collect();
    assert_eq!(files, golden);
}

macro_rules! scenarios {
    ($($test:ident => $name:literal),+ $(,)?) => {
        $(
            #[test]
            fn $test() {
                check($name);
            }
        )+
    };
}

scenarios! {
    armed_facing_away => "armed-facing-away",
    faults_bad_crc => "faults-bad-crc",
    faults_counter_jump => "faults-counter-jump",
    faults_frame_delay => "faults-frame-delay",
    faults_imu_silence => "faults-imu-silence",
    faults_motor_fault => "faults-motor-fault",
    faults_stuck_imu => "faults-stuck-imu",
    faults_wheel_silence => "faults-wheel-silence",
    heavy_driver => "heavy-driver",
    noisy_imu => "noisy-imu",
    paper => "paper",
    pedal_drive => "pedal-drive",
}
