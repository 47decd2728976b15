//! The demo over the socketcand TCP bus with the vehicle as a second process
//! (`wipcar-sim-ecu`), in real time for 20 s: it completes, loses no frame (every E2E counter
//! in sequence, no node ever stale) and stays within the paper's bounds.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::Command;

fn sim_binary() -> PathBuf {
    let gw = PathBuf::from(env!("CARGO_BIN_EXE_wipcar-gateway"));
    let sim = gw.with_file_name("wipcar-sim-ecu");
    if !sim.exists() {
        // Not built by this test run: build it (same profile and target dir), or fail loudly.
        let status = Command::new(env!("CARGO"))
            .args(["build", "-p", "wipcar-sim-ecu", "--bin", "wipcar-sim-ecu"])
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building wipcar-sim-ecu failed");
    }
    assert!(sim.exists(), "{} missing", sim.display());
    sim
}

#[test]
fn demo_over_tcp_two_processes_real_time_20_s() {
    sim_binary();
    let out = std::env::temp_dir().join(format!("wipcar-tcp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let res = Command::new(env!("CARGO_BIN_EXE_wipcar-gateway"))
        .args([
            "demo",
            "--bus",
            "tcp://127.0.0.1:0",
            "--duration",
            "20",
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--out",
        ])
        .arg(&out)
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&res.stdout);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(res.status.success(), "demo failed:\n{stdout}\n{stderr}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert_eq!(s["timing"]["clock"], "real");
    assert_eq!(s["fell"], false, "{stdout}");
    let m = &s["metrics"];
    assert!(m["heading_rms_error_rad"].as_f64().unwrap() < 0.05, "{m}");
    assert!(m["tilt_max_abs_rad"].as_f64().unwrap() < 0.05, "{m}");
    // No lost frames: a lost frame breaks its message's E2E counter sequence (an E2E error).
    // A node late past its timeout while armed would be a fault (none allowed); `timeouts` may
    // count a node going stale before arming, while the TCP stream starts.
    assert_eq!(s["bus"]["e2e_errors"], 0, "{}", s["bus"]);
    assert_eq!(s["bus"]["decode_errors"], 0);
    assert!(
        s["faults"].as_array().unwrap().is_empty(),
        "{}",
        s["faults"]
    );
    // One cycle per IMU frame at 500 Hz for the 20 s (plus the wait before arming).
    let cycles = s["timing"]["cycles"].as_u64().unwrap();
    assert!(cycles >= 9_900, "{cycles} cycles");
    for f in [
        "run.csv",
        "can.log",
        "telemetry.tlog",
        "heading.png",
        "tilt.png",
        "velocity.png",
        "torques.png",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&out).unwrap();
}
