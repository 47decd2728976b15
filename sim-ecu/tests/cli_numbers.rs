//! Every numeric flag of `wipcar-sim-ecu`, given any number as text (NaN, inf, -0, huge,
//! negative, 1e300, subnormal, i64 and u64 extremes, not a number at all, or an ordinary value),
//! through the real binary: it exits with status 2 and one line on stderr that names the flag,
//! or it runs normally (ends with status 0, or is still running, with no panic, when the test
//! stops it). Never status 101, never "panicked". A table test of the special values for every
//! flag, then a property test of random ones (the gateway's flags: gateway/tests/cli_numbers.rs).
#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use proptest::prelude::*;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// One numeric flag and a command line that reaches its use quickly.
struct Flag {
    name: &'static str,
    base: &'static [&'static str],
    /// The error the base command ends with by design when it ran normally (a lockstep run
    /// without a gateway), not about the flag.
    normal_error: Option<&'static str>,
}

/// How long a run that started may go on before the test stops it.
const PATIENCE: Duration = Duration::from_secs(2);

/// The real-time vehicle serving socketcand on a free port, not waiting for a client nor for
/// the gateway's first command.
const REALTIME: &[&str] = &[
    "--bus",
    "tcp://127.0.0.1:0",
    "--no-wait",
    "--no-hold",
    "--duration",
    "0.05",
];

fn flags() -> Vec<Flag> {
    let f = |name, base, normal_error| Flag {
        name,
        base,
        normal_error,
    };
    // No gateway joins the lockstep runs: they end when the wait for one ends.
    let no_gateway = Some("the gateway sent no SIM_SYNC");
    vec![
        f("--duration", &["--fast"], None),
        f("--seed", &["--fast", "--duration", "0.05"], None),
        f("--rt-priority", REALTIME, None),
        f("--cpu", REALTIME, None),
        f(
            "--speed",
            &[
                "--clock",
                "lockstep",
                "--duration",
                "0.05",
                "--wait-gateway",
                "0.2",
            ],
            no_gateway,
        ),
        f(
            "--wait-gateway",
            &["--clock", "lockstep", "--fast", "--duration", "0.05"],
            no_gateway,
        ),
    ]
}

/// The special values, as a user would type them.
const SPECIAL: [&str; 22] = [
    "nan",
    "NaN",
    "inf",
    "-inf",
    "-0",
    "0",
    "1",
    "-1",
    "0.5",
    "1e300",
    "-1e300",
    "1e20",
    "5e-324",
    "1e-300",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "4294967296",
    "1e9",
    "abc",
    "",
];

/// Runs `wipcar-sim-ecu BASE.. FLAG VALUE`; `Err` names a broken promise.
fn try_flag(flag: &Flag, value: &str) -> Result<(), String> {
    let err_file = tempfile_in_target();
    let mut child = Command::new(env!("CARGO_BIN_EXE_wipcar-sim-ecu"))
        .current_dir(ROOT)
        .args(flag.base)
        .args([flag.name, value])
        .env("RUST_LOG", "error")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err_file).unwrap())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let code = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status.code().unwrap_or(-1));
        }
        if started.elapsed() >= PATIENCE {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let stderr = std::fs::read_to_string(&err_file).unwrap_or_default();
    let _ = std::fs::remove_file(&err_file);
    let what = format!("{} {value:?} ({})", flag.name, flag.base.join(" "));
    if stderr.contains("panicked") {
        return Err(format!("{what}: panicked: {stderr}"));
    }
    match code {
        None | Some(0) => Ok(()),
        Some(2) => {
            let lines: Vec<&str> = stderr.lines().collect();
            if lines.len() != 1 {
                return Err(format!("{what}: not one line: {stderr}"));
            }
            if !lines[0].starts_with("wipcar-sim-ecu: error: ") {
                return Err(format!("{what}: not the binary's error line: {stderr}"));
            }
            let normal = flag.normal_error.is_some_and(|e| lines[0].contains(e));
            if !normal && !lines[0].contains(flag.name) {
                return Err(format!(
                    "{what}: the error does not name the flag: {stderr}"
                ));
            }
            Ok(())
        }
        Some(code) => Err(format!("{what}: exit status {code}: {stderr}")),
    }
}

/// A fresh file name for one run's stderr.
fn tempfile_in_target() -> std::path::PathBuf {
    static SEQ: AtomicUsize = AtomicUsize::new(0);
    let n = SEQ.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!(
        "wipcar-sim-cli-numbers-{}-{n}.stderr",
        std::process::id()
    ))
}

#[test]
fn every_flag_with_every_special_value_is_refused_or_runs() {
    let flags = flags();
    let jobs: Vec<(usize, &str)> = (0..flags.len())
        .flat_map(|f| SPECIAL.iter().map(move |v| (f, *v)))
        .collect();
    let next = AtomicUsize::new(0);
    let broken = Mutex::new(Vec::new());
    // A few at a time: most runs wait (process start-up, a real-time run, a wait for a gateway).
    std::thread::scope(|s| {
        for _ in 0..3 {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some((flag, value)) = jobs.get(i) else {
                        break;
                    };
                    if let Err(e) = try_flag(&flags[*flag], value) {
                        broken.lock().unwrap().push(e);
                    }
                }
            });
        }
    });
    let broken = broken.into_inner().unwrap();
    assert!(
        broken.is_empty(),
        "{} broken:\n{}",
        broken.len(),
        broken.join("\n")
    );
}

/// A random number as text: a float in either notation, or an integer.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|x| format!("{x}")),
        any::<f64>().prop_map(|x| format!("{x:e}")),
        (-1e3..1e3f64).prop_map(|x| format!("{x}")),
        any::<i64>().prop_map(|x| x.to_string()),
        any::<u64>().prop_map(|x| x.to_string()),
        (-10..200i64).prop_map(|x| x.to_string()),
    ]
}

proptest! {
    // Each case is one run of the binary, in sequence: few cases.
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn any_number_in_any_flag_is_refused_or_runs(
        flag in any::<prop::sample::Index>(),
        v in value(),
    ) {
        let flags = flags();
        if let Err(e) = try_flag(&flags[flag.index(flags.len())], &v) {
            return Err(TestCaseError::fail(e));
        }
    }
}
