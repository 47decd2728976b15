//! The default demo: lockstep paced to the wall clock. Stopping the whole process for 500 ms
//! (SIGSTOP, then SIGCONT) pauses the simulated world: the run ends without a fall or a fault,
//! summary.json counts the stall, and the bus traffic is bit for bit that of the unpaced run.
//! These run with the production timeouts (10 ms IMU, 20 ms motor watchdog): the point is that
//! wall-clock stalls cannot reach them.
#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nix::unistd::Pid;

mod common;
use common::{assert_paused_through_the_stall, dir, exe, pause, summary};

fn demo(out: &std::path::Path, extra: &[&str]) -> Command {
    let mut c = Command::new(exe());
    c.args(["demo", "--duration", "4", "--log-level", "error"])
        .args(["--mavlink", "udpout:127.0.0.1:9"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

#[test]
fn a_stopped_process_pauses_the_world() {
    let d = dir("paced", "sigstop");
    let paced = d.join("paced");
    let started = Instant::now();
    let mut child = demo(&paced, &[]).spawn().unwrap();
    // run.csv is created when the lockstep run starts: stop the process a little after that,
    // wherever the run then is (any instant of the run must survive it).
    let csv = paced.join("run.csv");
    let deadline = Instant::now() + Duration::from_secs(60);
    while !csv.exists() {
        assert!(Instant::now() < deadline, "the paced run did not start");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the demo ended before its run"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the 4 s paced run ended early"
    );
    pause(Pid::from_raw(i32::try_from(child.id()).unwrap()), 500);
    let out = child.wait_with_output().unwrap();
    let wall = started.elapsed();
    assert_paused_through_the_stall(&out, &summary(&paced), wall);

    let fast = d.join("fast");
    let status = demo(&fast, &["--fast"]).status().unwrap();
    assert!(status.success());
    let a = std::fs::read(paced.join("can.log")).unwrap();
    let b = std::fs::read(fast.join("can.log")).unwrap();
    assert!(a.len() > 10_000, "{} bytes", a.len());
    assert!(a == b, "paced and unpaced runs differ on the bus");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_faster_pace_gives_the_same_frames_in_less_time() {
    let d = dir("paced", "speed");
    let started = Instant::now();
    let status = demo(&d.join("x8"), &["--speed", "8"]).status().unwrap();
    let wall = started.elapsed();
    assert!(status.success());
    // 4 s at 8x: 0.5 s of pacing, plus start-up and the figures.
    assert!(wall >= Duration::from_millis(500), "{wall:?}");
    let s = summary(&d.join("x8"));
    assert_eq!(s["clock"]["pace"], 8.0);
    assert_eq!(s["bus"]["transport"], "inproc");
    let status = demo(&d.join("fast"), &["--fast"]).status().unwrap();
    assert!(status.success());
    let a = std::fs::read(d.join("x8/can.log")).unwrap();
    let b = std::fs::read(d.join("fast/can.log")).unwrap();
    assert!(a == b, "--speed 8 and --fast differ on the bus");
    std::fs::remove_dir_all(&d).unwrap();
}
