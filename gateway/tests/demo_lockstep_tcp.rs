//! Lockstep across processes over TCP (`demo --bus tcp://127.0.0.1:0`): the simulated vehicle as
//! a second process, the step master, and the gateway on the bus clock, through dbc/sim.dbc's
//! SIM_CLOCK/SIM_SYNC. With the production timeouts (10 ms IMU, 20 ms motor watchdog) and no
//! rerun: the bus traffic is byte for byte that of in-process `demo --fast`; the vehicle process
//! stopped for 500 ms pauses the world; the vehicle process killed ends the gateway within
//! seconds with a one-line error and torque off (on the bus, or, with the connection already
//! gone, said in that line).
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

mod common;
use common::{assert_paused_through_the_stall, dir, exe, pause, root, summary};

fn demo(out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(exe());
    c.args(["demo", "--log-level", "error"])
        .args(["--mavlink", "udpout:127.0.0.1:9"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

/// The pid of `parent`'s child process named `name` (waits up to 5 s for it).
fn child_named(parent: u32, name: &str) -> Pid {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(5) {
        for e in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
                continue;
            };
            // pid (comm) state ppid ...
            let Some((head, rest)) = stat.rsplit_once(") ") else {
                continue;
            };
            let comm = head.split_once(" (").map_or("", |(_, c)| c);
            let ppid: u32 = rest.split(' ').nth(1).unwrap_or("0").parse().unwrap_or(0);
            if ppid == parent && name.starts_with(comm) {
                let pid: i32 = e.file_name().to_string_lossy().parse().unwrap();
                return Pid::from_raw(pid);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("no child process {name} of {parent}");
}

fn identity(scenario: &str) {
    let d = dir("lockstep-tcp", scenario);
    let file = root().join(format!("scenarios/{scenario}.toml"));
    let file = file.to_str().unwrap();
    let inproc = d.join("inproc");
    let out = demo(&inproc, &["--fast", "--scenario", file])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tcp = d.join("tcp");
    let args = ["--fast", "--bus", "tcp://127.0.0.1:0", "--scenario", file];
    let out = demo(&tcp, &args).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let a = std::fs::read(inproc.join("can.log")).unwrap();
    let b = std::fs::read(tcp.join("can.log")).unwrap();
    assert!(a.len() > 10_000, "{} bytes", a.len());
    assert!(
        a == b,
        "{scenario}: TCP lockstep and in-process --fast differ on the bus"
    );
    let s = summary(&tcp);
    assert_eq!(s["clock"]["mode"], "lockstep", "{s}");
    assert_eq!(s["clock"]["pace"], serde_json::Value::Null, "{s}");
    assert_eq!(s["bus"]["transport"], "tcp", "{s}");
    let i = summary(&inproc);
    assert_eq!(s["final_state"], i["final_state"], "{s}");
    assert_eq!(s["fell"], i["fell"], "{s}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn tcp_lockstep_is_in_process_fast_on_the_bus_paper() {
    identity("paper");
}

#[test]
fn tcp_lockstep_is_in_process_fast_on_the_bus_imu_silence() {
    identity("faults-imu-silence");
}

#[test]
fn tcp_lockstep_is_in_process_fast_on_the_bus_frame_delay() {
    identity("faults-frame-delay");
}

#[test]
fn a_stopped_vehicle_process_pauses_the_world() {
    let d = dir("lockstep-tcp", "sigstop");
    let args = ["--duration", "4", "--bus", "tcp://127.0.0.1:0"];
    let started = Instant::now();
    let child = demo(&d, &args).spawn().unwrap();
    let sim = child_named(child.id(), "wipcar-sim-ecu");
    std::thread::sleep(Duration::from_millis(1500));
    pause(sim, 500);
    let out = child.wait_with_output().unwrap();
    let wall = started.elapsed();
    assert_paused_through_the_stall(&out, &summary(&d), wall);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_killed_vehicle_process_ends_the_run_with_torque_off() {
    let d = dir("lockstep-tcp", "sigkill");
    let args = ["--duration", "30", "--bus", "tcp://127.0.0.1:0"];
    let child = demo(&d, &args).spawn().unwrap();
    let sim = child_named(child.id(), "wipcar-sim-ecu");
    std::thread::sleep(Duration::from_millis(1500));
    kill(sim, Signal::SIGKILL).unwrap();
    let killed = Instant::now();
    let out = child.wait_with_output().unwrap();
    let took = killed.elapsed();
    assert!(
        took < Duration::from_secs(8),
        "the gateway took {took:?} to end"
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("simulator"), "{err}");
    // The torque-off frames: on the bus (the last frames of can.log: both wheels disabled at
    // zero torque, then GW_STATE), or, when the connection to the dead vehicle is already gone,
    // said in that one line (can.log holds only what went out).
    let log = std::fs::read_to_string(d.join("can.log")).unwrap();
    if lines[0].contains("the torque-off frames could not be sent") {
        assert!(lines[0].contains("socketcand"), "{err}");
    } else {
        let tail: Vec<&str> = log.lines().rev().take(3).collect();
        assert!(tail[0].contains(" 050#"), "{tail:?} {err}");
        for (line, id) in [(tail[2], "110#"), (tail[1], "111#")] {
            let data = line.split_once(id).unwrap_or_else(|| panic!("{tail:?}")).1;
            // Byte 0 CHECKSUM; byte 1: MODE (high nibble) = DISABLED, COUNTER (low nibble);
            // bytes 2-3 TORQUE_REQ = 0.
            assert_eq!(&data[2..3], "0", "{tail:?}");
            assert_eq!(&data[4..8], "0000", "{tail:?}");
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}
