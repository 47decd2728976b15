//! `vcan_log_check` (the guest's check of candump's log) on logs written here: a clean log
//! passes; a log where two cycles' wheel commands swapped places (what vcan does when a sender's
//! frames are queued on two CPUs) fails, and says the jump came with an out-of-order timestamp;
//! a lost frame fails as a plain jump; `--allow-sequence-gaps` lets a gap through.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use wipcar_dbc::{CanFrame, Database, E2eSender};
use wipcar_drivers::candump::format_line;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `cycles` 2 ms cycles of WHEEL_L_CMD + WHEEL_R_CMD, E2E-protected, with their send times.
fn commands(cycles: usize) -> Vec<(Duration, CanFrame)> {
    let db = Database::from_path(root().join("dbc/wipcar.dbc")).unwrap();
    let mut out = Vec::new();
    let mut senders: Vec<(usize, E2eSender)> = ["WHEEL_L_CMD", "WHEEL_R_CMD"]
        .iter()
        .map(|name| {
            let i = db
                .messages()
                .iter()
                .position(|m| m.name() == *name)
                .unwrap();
            (i, E2eSender::new(&db.messages()[i]).unwrap())
        })
        .collect();
    for k in 0..cycles {
        let t = Duration::from_micros(2_000 * k as u64 + 1_000);
        for (j, (i, sender)) in senders.iter_mut().enumerate() {
            let codec = &db.messages()[*i];
            let values = vec![0.0; codec.signal_count()];
            let mut f = codec.encode(&values).unwrap();
            sender.protect(&mut f).unwrap();
            out.push((t + Duration::from_micros(j as u64 * 20), f));
        }
    }
    out
}

fn write_log(name: &str, frames: &[(Duration, CanFrame)]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wipcar-log-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let mut text = String::new();
    for (t, f) in frames {
        format_line(&mut text, *t, "vcan0", f);
    }
    std::fs::write(&path, text).unwrap();
    path
}

fn check(log: &Path, extra: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vcan_log_check"))
        .arg("--dbc")
        .arg(root().join("dbc/wipcar.dbc"))
        .arg(log)
        .args(extra)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

#[test]
fn a_clean_log_passes() {
    let log = write_log("clean.log", &commands(40));
    let (ok, text) = check(&log, &[]);
    assert!(ok, "{text}");
    assert!(
        text.contains("WHEEL_L_CMD") && text.contains("40 frames"),
        "{text}"
    );
    assert!(
        text.contains("every line's kernel timestamp is at or after"),
        "{text}"
    );
}

#[test]
fn two_swapped_cycles_fail_and_are_named_out_of_order() {
    let mut frames = commands(40);
    // Cycle 11's pair delivered after cycle 12's, each keeping its own (kernel) timestamp.
    frames.swap(22, 24);
    frames.swap(23, 25);
    let log = write_log("swapped.log", &frames);
    let (ok, text) = check(&log, &[]);
    assert!(!ok, "a reordered log must fail: {text}");
    // k, k+2, k+1, k+3: three jumps per message.
    assert_eq!(
        text.matches("WHEEL_L_CMD: E2E counter jump").count(),
        3,
        "{text}"
    );
    assert!(text.contains("jump 10 -> 12"), "{text}");
    assert!(
        text.contains("stamped 2020 us before the latest line above it: delivered out of order"),
        "{text}"
    );
    assert!(
        text.contains("2 line(s) stamped earlier than the line above them"),
        "{text}"
    );
}

#[test]
fn a_lost_frame_is_a_plain_jump_and_gaps_can_be_allowed() {
    let mut frames = commands(40);
    frames.remove(30); // cycle 15's WHEEL_L_CMD
    let log = write_log("lost.log", &frames);
    let (ok, text) = check(&log, &[]);
    assert!(!ok, "{text}");
    assert!(
        text.contains("WHEEL_L_CMD: E2E counter jump 14 -> 1"),
        "{text}"
    );
    assert!(!text.contains("out of order by the kernel"), "{text}");
    let (ok, text) = check(&log, &["--allow-sequence-gaps"]);
    assert!(ok, "{text}");
}
