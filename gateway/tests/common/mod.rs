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
