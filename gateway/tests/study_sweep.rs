//! `study sweep` and `study merge` through the binary: one process, two jobs and four merged
//! shards give the same cases.csv and summary.json byte for byte; the summary counts what
//! cases.csv holds; bad input gets a one-line error and no wrong merge.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};

use common::{dir, gateway};

/// Short runs (6 s, settling at 5 s) keep the debug-build test quick; the draws and the gateway
/// path are those of a full sweep.
const BASE: [&str; 8] = [
    "study",
    "sweep",
    "--cases",
    "6",
    "--seed",
    "11",
    "--duration",
    "6",
];

fn sweep(out: &Path, extra: &[&str]) {
    let mut args: Vec<&str> = BASE.to_vec();
    args.extend(["--quiet", "--out", out.to_str().unwrap()]);
    args.extend(extra);
    let (code, stdout, stderr) = gateway(None, &args);
    assert_eq!(code, 0, "{args:?}\nstdout:\n{stdout}\nstderr:\n{stderr}");
}

fn read(d: &Path, f: &str) -> String {
    std::fs::read_to_string(d.join(f)).unwrap()
}

#[test]
fn one_process_two_jobs_and_merged_shards_agree_byte_for_byte() {
    let root = dir("study-sweep", "agree");
    let one = root.join("one");
    let two = root.join("two");
    sweep(&one, &["--jobs", "1"]);
    sweep(&two, &["--jobs", "2"]);
    let mut shard_dirs = Vec::new();
    for i in 0..4 {
        let d = root.join(format!("shard{i}"));
        sweep(&d, &["--jobs", "1", "--shard", &format!("{i}/4")]);
        shard_dirs.push(d);
    }
    let merged = root.join("merged");
    // Shards in any order.
    let mut args = vec!["study", "merge"];
    for d in shard_dirs.iter().rev() {
        args.push(d.to_str().unwrap());
    }
    args.extend(["--out", merged.to_str().unwrap()]);
    let (code, stdout, stderr) = gateway(None, &args);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert!(
        stdout.contains("merged 4 shard(s): 6 cases x 3 controllers"),
        "{stdout}"
    );

    let csv = read(&one, "cases.csv");
    assert_eq!(
        csv,
        read(&two, "cases.csv"),
        "--jobs 2 differs from --jobs 1"
    );
    assert_eq!(csv, read(&merged, "cases.csv"), "merged shards differ");
    let summary = read(&one, "summary.json");
    assert_eq!(summary, read(&two, "summary.json"));
    assert_eq!(summary, read(&merged, "summary.json"));
    for f in [
        "failures_payload_disturbance.png",
        "failures_com_tilt.png",
        "failures_delay_lag.png",
    ] {
        assert!(
            std::fs::metadata(merged.join(f)).unwrap().len() > 1000,
            "{f}"
        );
    }

    // cases.csv: a header and one row per case and controller, cases in order, each case's
    // controllers in the sweep's order; the shards hold 2, 2, 1, 1 cases.
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 6 * 3);
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (n, line) in lines[1..].iter().enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), header.len());
        assert_eq!(f[col("case")], (n / 3).to_string());
        assert_eq!(
            f[col("controller")],
            ["neural-adaptive", "pd", "computed-torque"][n % 3]
        );
    }
    let shard_rows: Vec<usize> = shard_dirs
        .iter()
        .map(|d| read(d, "cases.csv").lines().count() - 1)
        .collect();
    assert_eq!(shard_rows, [6, 6, 3, 3]);

    // summary.json counts what cases.csv holds.
    let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert!(v["shard"].is_null());
    assert_eq!(v["cases_run"], 6);
    assert_eq!(v["sweep"]["seed"], 11);
    for c in v["controllers"].as_array().unwrap() {
        let name = c["controller"].as_str().unwrap();
        let mine: Vec<Vec<&str>> = lines[1..]
            .iter()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[col("controller")] == name)
            .collect();
        let fell = mine.iter().filter(|f| f[col("fell")] == "1").count();
        let out = mine
            .iter()
            .filter(|f| f[col("within_bounds")] == "0")
            .count();
        assert_eq!(c["runs"], 6);
        assert_eq!(c["fell"]["count"], fell, "{name}");
        assert_eq!(c["outside_bounds"]["count"], out, "{name}");
        let lo = c["fell"]["ci95_low"].as_f64().unwrap();
        let hi = c["fell"]["ci95_high"].as_f64().unwrap();
        let rate = fell as f64 / 6.0;
        assert!(
            lo <= rate && rate <= hi && hi - lo > 0.2,
            "{name}: {lo}..{hi}"
        );
        let p = &c["metrics_up"]["heading_rms_error_rad"];
        if fell < 6 {
            let (p50, p99) = (p["p50"].as_f64().unwrap(), p["p99"].as_f64().unwrap());
            assert!(p50 > 0.0 && p50 <= p99, "{name}: {p}");
        }
    }
}

#[test]
fn a_case_does_not_depend_on_the_sweep_around_it() {
    // Case 3 of a 4-case sweep is case 3 of a 6-case sweep: same draws, same outcome.
    let root = dir("study-sweep", "stable");
    let four = root.join("four");
    let mut args: Vec<&str> = BASE.to_vec();
    args[3] = "4";
    args.extend([
        "--quiet",
        "--controllers",
        "pd",
        "--out",
        four.to_str().unwrap(),
    ]);
    let (code, _, stderr) = gateway(None, &args);
    assert_eq!(code, 0, "{stderr}");
    let six = root.join("six");
    sweep(&six, &["--controllers", "pd"]);
    let row = |d: &Path, case: &str| {
        read(d, "cases.csv")
            .lines()
            .find(|l| l.starts_with(&format!("{case},")))
            .unwrap()
            .to_string()
    };
    assert_eq!(row(&four, "3"), row(&six, "3"));
}

#[test]
fn cases_csv_records_the_pedals_and_faults_the_run_applied() {
    // Every case draws a fault (--fault-rate 1) at 6..24 s and half draw pedals pressed at
    // 5..15 s; a 9 s run applies only those that start before its end, and cases.csv says so.
    let root = dir("study-sweep", "applied");
    let out = root.join("out");
    let mut args: Vec<&str> = BASE.to_vec();
    args[3] = "10";
    args[7] = "9";
    args.extend([
        "--fault-rate",
        "1",
        "--controllers",
        "pd",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (code, _, stderr) = gateway(None, &args);
    assert_eq!(code, 0, "{stderr}");
    let csv = read(&out, "cases.csv");
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (pedals, accel_t, kind, fault_t) = (
        col("pedals"),
        col("pedal_accel_t"),
        col("fault_kind"),
        col("fault_t"),
    );
    let mut faults = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let t: f64 = f[fault_t].parse().unwrap();
        assert_eq!(f[kind].is_empty(), t >= 9.0, "{line}");
        faults += usize::from(!f[kind].is_empty());
        if f[pedals] == "1" {
            assert!(f[accel_t].parse::<f64>().unwrap() < 9.0, "{line}");
        }
    }
    // Seed 11's cases 0..9: some faults start before 9 s (applied, recorded), some after.
    assert!(faults > 0 && faults < 10, "{faults} faults applied");
}

/// Runs the gateway, expects failure with a one-line error containing `needle`.
fn refused(args: &[&str], needle: &str) {
    let (code, stdout, stderr) = gateway(None, args);
    assert_ne!(code, 0, "{args:?} was accepted:\n{stdout}");
    let text = stderr.trim();
    assert_eq!(text.lines().count(), 1, "{args:?}: not one line:\n{text}");
    assert!(text.contains(needle), "{args:?}: {text}");
    assert!(!text.contains("panicked"), "{text}");
}

#[test]
fn bad_input_gets_a_one_line_error() {
    let root = dir("study-sweep", "bad");
    let out = root.join("x");
    let o = out.to_str().unwrap();
    refused(
        &["study", "sweep", "--cases", "0", "--out", o],
        "--cases 0: must be from 1",
    );
    refused(
        &[
            "study", "sweep", "--cases", "4", "--shard", "4/4", "--out", o,
        ],
        "--shard 4/4: shard 4 is out of range",
    );
    refused(
        &[
            "study", "sweep", "--cases", "4", "--shard", "1/0", "--out", o,
        ],
        "--shard 1/0: K must be at least 1",
    );
    refused(
        &[
            "study", "sweep", "--cases", "4", "--shard", "one", "--out", o,
        ],
        "--shard one: expected I/K",
    );
    refused(
        &[
            "study", "sweep", "--cases", "2", "--shard", "0/3", "--out", o,
        ],
        "more shards than the 2 cases",
    );
    refused(
        &["study", "sweep", "--cases", "4", "--jobs", "0", "--out", o],
        "--jobs 0",
    );
    refused(
        &[
            "study",
            "sweep",
            "--cases",
            "4",
            "--controllers",
            "lqr",
            "--out",
            o,
        ],
        "--controllers lqr",
    );
    refused(
        &[
            "study",
            "sweep",
            "--cases",
            "4",
            "--controllers",
            "pd,pd",
            "--out",
            o,
        ],
        "pd is named twice",
    );
    refused(
        &[
            "study",
            "sweep",
            "--cases",
            "4",
            "--fault-rate",
            "1.5",
            "--out",
            o,
        ],
        "--fault-rate 1.5",
    );
    refused(
        &[
            "study",
            "sweep",
            "--cases",
            "4",
            "--duration",
            "2",
            "--out",
            o,
        ],
        "--duration 2",
    );
    // A Monte-Carlo option without --cases is a forgotten --cases, not the grid.
    refused(
        &["study", "sweep", "--shard", "0/4", "--check", "--out", o],
        "--shard needs --cases N",
    );
    refused(
        &["study", "sweep", "--cases", "4", "--jobs", "0", "--check"],
        "--jobs 0",
    );
}

/// Shard `shard` of a 2-case PD sweep with `seed` and runs of `duration` s, in `root/name`.
fn shard_dir(root: &Path, name: &str, seed: &str, shard: &str, duration: &str) -> PathBuf {
    let d = root.join(name);
    let args = [
        "study",
        "sweep",
        "--cases",
        "2",
        "--seed",
        seed,
        "--duration",
        duration,
        "--controllers",
        "pd",
        "--quiet",
        "--shard",
        shard,
        "--out",
        d.to_str().unwrap(),
    ];
    let (code, _, stderr) = gateway(None, &args);
    assert_eq!(code, 0, "{stderr}");
    d
}

#[test]
fn a_merge_refuses_what_would_be_wrong() {
    let root = dir("study-sweep", "merge");
    let s = |name: &str, seed: &str, shard: &str| shard_dir(&root, name, seed, shard, "6");
    let a0 = s("a0", "1", "0/2");
    let a1 = s("a1", "1", "1/2");
    let b1 = s("b1", "2", "1/2");
    let out = root.join("out");
    let p = |d: &Path| d.to_str().unwrap().to_string();
    let (a0s, a1s, b1s, outs) = (p(&a0), p(&a1), p(&b1), p(&out));
    refused(
        &["study", "merge", &a0s, &b1s, "--out", &outs],
        "shards of different sweeps (seed 1 vs 2)",
    );
    refused(
        &["study", "merge", &a0s, "--out", &outs],
        "shard 1/2 is missing",
    );
    refused(
        &["study", "merge", &a0s, &a0s, &a1s, "--out", &outs],
        "are both shard 0/2",
    );
    // A truncated shard (an interrupted copy) is refused, naming the file.
    let cut = root.join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    std::fs::copy(a1.join("summary.json"), cut.join("summary.json")).unwrap();
    let csv = read(&a1, "cases.csv");
    std::fs::write(
        cut.join("cases.csv"),
        format!("{}\n", csv.lines().next().unwrap()),
    )
    .unwrap();
    refused(
        &["study", "merge", &a0s, &p(&cut), "--out", &outs],
        "cases.csv has 0 rows",
    );
    // Cut inside its last value (every row still has its columns): refused, not merged.
    std::fs::write(cut.join("cases.csv"), &csv[..csv.len() - 2]).unwrap();
    refused(
        &["study", "merge", &a0s, &p(&cut), "--out", &outs],
        "does not end with a newline",
    );
    // A drawn parameter edited: the merge redraws each case from the seed and refuses it.
    let mut lines: Vec<String> = csv.lines().map(str::to_string).collect();
    let mut cols: Vec<String> = lines[1].split(',').map(str::to_string).collect();
    cols[3] = format!("{}1", cols[3]);
    lines[1] = cols.join(",");
    std::fs::write(cut.join("cases.csv"), lines.join("\n") + "\n").unwrap();
    refused(
        &["study", "merge", &a0s, &p(&cut), "--out", &outs],
        "drawn parameters of case 1 are not what seed 1 draws",
    );
    // The same seed and cases, another run length: another sweep.
    let d1 = shard_dir(&root, "d1", "1", "1/2", "7");
    refused(
        &["study", "merge", &a0s, &p(&d1), "--out", &outs],
        "duration 6 s vs 7 s",
    );
    // A merged sweep is not a shard.
    let (code, _, stderr) = gateway(None, &["study", "merge", &a0s, &a1s, "--out", &outs]);
    assert_eq!(code, 0, "{stderr}");
    refused(
        &["study", "merge", &outs, "--out", &p(&root.join("again"))],
        "holds a whole sweep, not a shard",
    );
    refused(
        &["study", "merge", &p(&root.join("nowhere")), "--out", &outs],
        "summary.json",
    );
    // Nothing was written by the refused merges into a fresh directory.
    assert!(!root.join("again").join("cases.csv").exists());
}
