//! Every numeric flag of `wipcar-gateway` (demo, bench, study), given any number as text
//! (NaN, inf, -0, huge, negative, 1e300, subnormal, i64 and u64 extremes, not a number at all,
//! or an ordinary value), through the real binary: it exits with status 2 and one line on
//! stderr that names the flag, or it runs normally (ends with status 0, or is still running,
//! with no panic, when the test stops it). Never status 101, never "panicked". A table test of
//! the special values for every flag, then a property test of random ones.
//!
//! A run that the value lets start is stopped after a while (real-time bench runs last
//! seconds each, a demo draws its figures): what a value can break, the options' checks and
//! the set-up built from them, happens in the first second.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use proptest::prelude::*;

/// One numeric flag and a command line that reaches its use quickly. `OUT` in `base` is
/// replaced by a fresh output directory.
struct Flag {
    name: &'static str,
    base: &'static [&'static str],
    /// How long a run that started may go on before the test stops it.
    patience: Duration,
}

const MAV: [&str; 2] = ["--mavlink", "udpout:127.0.0.1:9"];

/// A short Monte-Carlo sweep (one controller, 6 s cases) without `--cases`, and with one case.
const SWEEP: [&str; 10] = [
    "study",
    "sweep",
    "--duration",
    "6",
    "--controllers",
    "pd",
    "--quiet",
    "--out",
    "OUT",
    "--check",
];
const SWEEP_ONE: [&str; 11] = [
    "study",
    "sweep",
    "--cases",
    "1",
    "--duration",
    "6",
    "--controllers",
    "pd",
    "--quiet",
    "--out",
    "OUT",
];
const SWEEP_ONE_NO_DURATION: [&str; 9] = [
    "study",
    "sweep",
    "--cases",
    "1",
    "--controllers",
    "pd",
    "--quiet",
    "--out",
    "OUT",
];

const SHORT: Duration = Duration::from_secs(2);
/// Long enough for a short demo or study to end, figures included (debug build).
const LONG: Duration = Duration::from_secs(12);

fn flags() -> Vec<Flag> {
    let f = |name, base, patience| Flag {
        name,
        base,
        patience,
    };
    vec![
        f(
            "--duration",
            &["demo", "--fast", "--out", "OUT", MAV[0], MAV[1]],
            LONG,
        ),
        f(
            "--speed",
            &["demo", "--duration", "0.01", "--out", "OUT", MAV[0], MAV[1]],
            LONG,
        ),
        f(
            "--sim-cpu",
            &[
                "demo",
                "--clock",
                "wall",
                "--duration",
                "0.05",
                "--out",
                "OUT",
                MAV[0],
                MAV[1],
            ],
            LONG,
        ),
        f("--seconds", &["bench", "--os-idle"], SHORT),
        f("--flood", &["bench", "--os-idle"], SHORT),
        f("--cpu", &["bench", "--os-idle"], SHORT),
        f("--sim-spin-us", &["bench", "--os-idle"], SHORT),
        f("--cpu-dma-latency-us", &["bench"], SHORT),
        f("--repeat", &["bench", "--os-idle"], SHORT),
        f("--rate", &["study", "paper", "--out", "OUT"], LONG),
        f("--rate", &["study", "time", "--repeat", "1"], LONG),
        f("--repeat", &["study", "time", "--rate", "1"], LONG),
        f("--repeat", &["study", "cost"], LONG),
        f("--cases", &SWEEP, LONG),
        f("--seed", &SWEEP_ONE, LONG),
        f("--jobs", &SWEEP_ONE, LONG),
        f("--fault-rate", &SWEEP_ONE, LONG),
        f("--duration", &SWEEP_ONE_NO_DURATION, LONG),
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

static SEQ: AtomicUsize = AtomicUsize::new(0);

/// How a run ended.
enum Ended {
    /// It exited with this status.
    Exited(i32),
    /// It was still running at the end of its patience (and was stopped).
    Running,
}

/// Runs `wipcar-gateway BASE.. FLAG VALUE --log-level error`; `Err` names a broken promise.
fn try_flag(flag: &Flag, value: &str) -> Result<(), String> {
    let n = SEQ.fetch_add(1, Ordering::Relaxed);
    let tmp = std::env::temp_dir().join(format!("wipcar-cli-numbers-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let out_dir: PathBuf = tmp.join("out");
    let args: Vec<String> = flag
        .base
        .iter()
        .map(|a| {
            if *a == "OUT" {
                out_dir.display().to_string()
            } else {
                (*a).to_string()
            }
        })
        .chain([flag.name.to_string(), value.to_string()])
        .chain(["--log-level".to_string(), "error".to_string()])
        .collect();
    let err_path = tmp.join("stderr");
    let mut child = Command::new(env!("CARGO_BIN_EXE_wipcar-gateway"))
        .current_dir(&tmp)
        .args(&args)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let ended = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Ended::Exited(status.code().unwrap_or(-1));
        }
        if started.elapsed() >= flag.patience {
            let _ = child.kill();
            let _ = child.wait();
            break Ended::Running;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
    let _ = std::fs::remove_dir_all(&tmp);
    let what = format!("{} {value:?} ({})", flag.name, flag.base.join(" "));
    if stderr.contains("panicked") {
        return Err(format!("{what}: panicked: {stderr}"));
    }
    match ended {
        Ended::Running | Ended::Exited(0) => Ok(()),
        Ended::Exited(2) => {
            let lines: Vec<&str> = stderr.lines().collect();
            if lines.len() != 1 {
                return Err(format!("{what}: not one line: {stderr}"));
            }
            if !lines[0].starts_with("wipcar-gateway: error: ") {
                return Err(format!("{what}: not the binary's error line: {stderr}"));
            }
            if !lines[0].contains(flag.name) {
                return Err(format!(
                    "{what}: the error does not name the flag: {stderr}"
                ));
            }
            Ok(())
        }
        Ended::Exited(code) => Err(format!("{what}: exit status {code}: {stderr}")),
    }
}

/// Runs `jobs` on a few threads (the runs mostly wait: real-time runs, process start-up);
/// returns every broken promise.
fn run_all(jobs: Vec<(usize, String)>, threads: usize) -> Vec<String> {
    let flags = flags();
    let next = AtomicUsize::new(0);
    let broken = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads {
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
    broken.into_inner().unwrap()
}

#[test]
fn every_flag_with_every_special_value_is_refused_or_runs() {
    let n = flags().len();
    let jobs: Vec<(usize, String)> = (0..n)
        .flat_map(|f| SPECIAL.iter().map(move |v| (f, (*v).to_string())))
        .collect();
    let broken = run_all(jobs, 3);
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
    // Each case is one flag, run once; the cases run sequentially (proptest), so few.
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn any_number_in_any_flag_is_refused_or_runs(
        flag in any::<prop::sample::Index>(),
        v in value(),
    ) {
        let flags = flags();
        let f = &flags[flag.index(flags.len())];
        // A random value that starts a run: stopped after SHORT, what it can break happens
        // before.
        let quick = Flag { name: f.name, base: f.base, patience: SHORT.min(f.patience) };
        if let Err(e) = try_flag(&quick, &v) {
            return Err(TestCaseError::fail(e));
        }
    }
}
