//! The `wipcar-dbc` binary: `check`'s exit status and listing, `decode` end to end on a file.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Command;

fn tool() -> Command {
    Command::new(env!("CARGO_BIN_EXE_wipcar-dbc"))
}

#[test]
fn check_lists_messages_signals_and_warnings_with_lines() {
    let file = common::path("fixtures/opendbc/gwm_haval_h6_phev_2024.dbc");
    let out = tool().arg("check").arg(&file).output().unwrap();
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    let f = file.display().to_string();
    assert!(
        text.starts_with(&format!(
            "{f}: loads: 27 messages, 135 signals, 3 warnings\n"
        )),
        "{text}"
    );
    assert!(
        text.contains("message CAR_OVERALL_SIGNALS2 id 0x60 (96): 64 bytes, CAN FD, 14 signals\n"),
        "{text}"
    );
    assert!(
        text.contains("\n  signal CRC1 : 7|8@0+ (1,0) [0|255] \"\"\n"),
        "{text}"
    );
    let warnings: Vec<&str> = text.lines().filter(|l| l.contains(": warning: ")).collect();
    assert_eq!(warnings.len(), 3);
    // Each names FILE:LINE, the message, and a line that really defines that message's signal.
    let dbc = std::fs::read_to_string(&file).unwrap();
    let dbc_lines: Vec<&str> = dbc.lines().collect();
    for w in warnings {
        let rest = w.strip_prefix(&format!("{f}:")).unwrap();
        let (line, rest) = rest.split_once(": warning: message ").unwrap();
        let line: usize = line.parse().unwrap();
        let src = dbc_lines[line - 1].trim_start();
        match rest.split_once(", signal ") {
            Some((_, sig)) => {
                let sig = sig.split(':').next().unwrap();
                assert!(src.starts_with(&format!("SG_ {sig} ")), "{w}\n{src}");
            }
            None => assert!(src.starts_with("BO_ "), "{w}\n{src}"),
        }
    }
}

#[test]
fn check_refuses_with_one_line() {
    let dir = std::env::temp_dir().join(format!("wipcar-dbc-tool-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.dbc");
    std::fs::write(&bad, "VERSION \"\"\n\nBO_ 2048 A: 8 TX\n").unwrap();
    let out = tool().arg("check").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with(&format!("wipcar-dbc: {}:3: message A", bad.display())),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn decode_reads_a_log_file_and_stdin_alike() {
    let dbc = common::path("wipcar.dbc");
    let dir = std::env::temp_dir().join(format!("wipcar-dbc-decode-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("can.log");
    std::fs::write(
        &log,
        "(1.000000) can0 110#DEADBEEF00000000\n(1.000100) can0 7FF#00\n(1.000200) can0 110#00\n",
    )
    .unwrap();
    let from_file = tool()
        .args(["decode", "--dbc"])
        .arg(&dbc)
        .arg(&log)
        .output()
        .unwrap();
    assert!(from_file.status.success(), "{from_file:?}");
    let from_stdin = tool()
        .args(["decode", "--dbc"])
        .arg(&dbc)
        .stdin(std::fs::File::open(&log).unwrap())
        .output()
        .unwrap();
    assert_eq!(from_file.stdout, from_stdin.stdout);
    let text = String::from_utf8(from_file.stdout).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["message"], "WHEEL_L_CMD");
    assert_eq!(lines[0]["signals"]["TORQUE_REQ"], -41.62);
    assert_eq!(lines[1]["message"], serde_json::Value::Null);
    assert!(lines[2]["error"].as_str().unwrap().contains("1 data bytes"));
    std::fs::remove_dir_all(&dir).unwrap();
}
