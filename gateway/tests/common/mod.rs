//! Helpers shared by the tests that run the `wipcar-gateway` binary.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

/// The binary under test.
pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_wipcar-gateway")
}

/// The workspace root (scenarios/, dbc/).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A fresh, empty temporary directory for one test (`suite` keeps test files apart).
pub fn dir(suite: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wipcar-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the gateway with `args` (in `cwd`, when given; RUST_LOG unset); returns (exit code,
/// stdout, stderr).
pub fn gateway(cwd: Option<&Path>, args: &[&str]) -> (i32, String, String) {
    let mut cmd = std::process::Command::new(exe());
    if let Some(d) = cwd {
        cmd.current_dir(d);
    }
    let out = cmd.args(args).env_remove("RUST_LOG").output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A demo's summary.json in `out`.
pub fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// Stops the process `pid` (SIGSTOP) for `ms`, then lets it go on (SIGCONT).
pub fn pause(pid: nix::unistd::Pid, ms: u64) {
    use nix::sys::signal::{Signal, kill};
    kill(pid, Signal::SIGSTOP).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(ms));
    kill(pid, Signal::SIGCONT).unwrap();
}

/// A 4 s demo paced at real time that a 500 ms stall of one of its processes paused: it ended
/// well, armed, without a fall or fault, the stall counted, and the world waited for it.
pub fn assert_paused_through_the_stall(
    out: &std::process::Output,
    s: &serde_json::Value,
    wall: std::time::Duration,
) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(s["fell"], false, "{s}");
    assert_eq!(s["faults"].as_array().unwrap().len(), 0, "{s}");
    assert_eq!(s["final_state"], "armed", "{s}");
    let c = &s["clock"];
    assert_eq!(c["mode"], "lockstep");
    assert_eq!(c["pace"], 1.0);
    assert!(c["stalls"].as_u64().unwrap() >= 1, "{c}");
    let longest = c["longest_stall_ms"].as_f64().unwrap();
    assert!((450.0..2000.0).contains(&longest), "{c}");
    // 4 s of simulated time plus the 500 ms pause (a stall that long pauses the world rather
    // than being caught up), at real time.
    assert!(wall >= std::time::Duration::from_millis(4400), "{wall:?}");
}
