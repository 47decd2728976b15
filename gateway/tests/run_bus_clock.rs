//! `wipcar-gateway run` with `[clock] source = "bus"` against `wipcar-sim-ecu --clock lockstep`
//! over TCP (socketcand on 127.0.0.1, port 0), through the binaries: the service arms and
//! balances on the simulator's clock, with the production timeouts, and ends at the
//! simulator's last step with torque off; with a simulator that sends no SIM_CLOCK (one on the
//! wall clock, as a vehicle would be) it never arms, says why, and on SIGINT leaves torque off.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use wipcar_dbc::{CanFrame, CanId, Database};

mod common;
use common::{dir, exe, root};

/// Starts the simulator serving socketcand on a free port; returns it and its address.
fn simulator(out: &Path, args: &[&str]) -> (Child, String) {
    let sim = Path::new(exe()).with_file_name("wipcar-sim-ecu");
    let mut child = Command::new(sim)
        .current_dir(root())
        .args(["--bus", "tcp://127.0.0.1:0", "--out"])
        .arg(out)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let addr = loop {
        let line = lines
            .next()
            .expect("the simulator ended before listening")
            .unwrap();
        if let Some(a) = line.strip_prefix("listening ") {
            break a.trim().to_string();
        }
    };
    // The rest of its output (the closing `done` line) to a file the test reads.
    let log = out.join("stdout.txt");
    std::thread::spawn(move || {
        let text: Vec<String> = lines.map_while(Result::ok).collect();
        std::fs::write(log, text.join("\n")).unwrap();
    });
    (child, addr)
}

fn config(d: &Path, bus: &str) -> PathBuf {
    let p = d.join("gateway.toml");
    std::fs::write(
        &p,
        format!(
            "[bus]\ninterface = \"{bus}\"\n[dbc]\npath = \"{}\"\n[clock]\nsource = \"bus\"\n\
             [arming]\nauto_arm = true\n[log]\ndir = \"{}\"\n[telemetry]\nmavlink = []\n",
            root().join("dbc/wipcar.dbc").display(),
            d.join("log").display()
        ),
    )
    .unwrap();
    p
}

/// The frames of a candump -l file.
fn frames(path: &Path) -> Vec<CanFrame> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let (id, data) = l
                .split_whitespace()
                .nth(2)
                .unwrap()
                .split_once('#')
                .unwrap();
            let data: Vec<u8> = (0..data.len() / 2)
                .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
                .collect();
            CanFrame::new(
                CanId::standard(u16::from_str_radix(id, 16).unwrap()).unwrap(),
                &data,
            )
            .unwrap()
        })
        .collect()
}

/// Every wheel command in `frames`: (its side, TORQUE_REQ, MODE).
fn wheel_commands(frames: &[CanFrame]) -> Vec<(&'static str, f64, f64)> {
    let db = Database::from_path(root().join("dbc/wipcar.dbc")).unwrap();
    let mut out = Vec::new();
    for (side, name) in [("left", "WHEEL_L_CMD"), ("right", "WHEEL_R_CMD")] {
        let m = db.message(name).unwrap();
        let (torque, mode) = (
            m.signal_index("TORQUE_REQ").unwrap(),
            m.signal_index("MODE").unwrap(),
        );
        for f in frames.iter().filter(|f| f.id() == m.id()) {
            out.push((
                side,
                m.decode_signal(f, torque).unwrap(),
                m.decode_signal(f, mode).unwrap(),
            ));
        }
    }
    out
}

#[test]
fn run_follows_the_simulators_clock_and_ends_with_torque_off() {
    let d = dir("run-bus-clock", "lockstep");
    let (mut sim, addr) = simulator(
        &d.join("sim"),
        &["--clock", "lockstep", "--fast", "--duration", "3"],
    );
    let out = Command::new(exe())
        .args(["run", "--config"])
        .arg(config(&d, &addr))
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "gateway: {err}");
    assert!(sim.wait().unwrap().success());
    assert!(err.contains("clock.source = bus"), "{err}");
    assert!(
        err.contains("simulated time 3.000 s), final state armed"),
        "{err}"
    );
    std::thread::sleep(Duration::from_millis(200));
    let done = std::fs::read_to_string(d.join("sim/stdout.txt")).unwrap();
    assert!(done.contains("fell=false"), "{done}");
    // One run.csv row per 2 ms cycle of the 3 s, and the vehicle upright at the end.
    let csv = std::fs::read_to_string(d.join("log/run.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 1501, "run.csv rows");
    let last = csv.lines().last().unwrap();
    assert!(last.starts_with("3.0000,armed,"), "{last}");
    // can.log on simulated time: commands with torque while armed, the last of each side off.
    let cmds = wheel_commands(&frames(&d.join("log/can.log")));
    assert!(cmds.len() > 2 * 1400, "{} wheel commands", cmds.len());
    assert!(cmds.iter().any(|c| c.1.abs() > 0.1 && c.2 == 1.0));
    for side in ["left", "right"] {
        let c = cmds.iter().rev().find(|c| c.0 == side).unwrap();
        assert_eq!((c.1, c.2), (0.0, 0.0), "last {side} command");
    }
}

#[test]
fn without_clock_frames_it_never_arms_and_says_why() {
    let d = dir("run-bus-clock", "no-clock");
    // A simulator on the wall clock: the vehicle's frames, but no SIM_CLOCK.
    let (mut sim, addr) = simulator(&d.join("sim"), &["--clock", "wall", "--duration", "0"]);
    let mut gw = Command::new(exe())
        .args(["run", "--config"])
        .arg(config(&d, &addr))
        .env_remove("RUST_LOG")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = gw.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    // The first warning comes after 5 s of waiting (WAITING_WARN_EVERY).
    let t0 = Instant::now();
    let mut seen = Vec::new();
    let warning = loop {
        let l = rx
            .recv_timeout(Duration::from_secs(10))
            .expect("no 'not arming' warning within 10 s");
        if l.contains("not arming") {
            break l;
        }
        seen.push(l);
    };
    assert!(
        t0.elapsed() >= Duration::from_secs(4),
        "warned after {:?}",
        t0.elapsed()
    );
    assert!(
        warning.contains("no SIM_CLOCK frame on tcp://127.0.0.1:"),
        "{warning}"
    );
    assert!(
        warning.contains("[clock] source = \"monotonic\""),
        "{warning}"
    );
    kill(Pid::from_raw(gw.id() as i32), Signal::SIGINT).unwrap();
    assert!(gw.wait().unwrap().success());
    let rest: Vec<String> = rx.try_iter().collect();
    assert!(
        rest.iter()
            .any(|l| l.contains("final state init") || l.contains("final state standby")),
        "{seen:?} {rest:?}"
    );
    kill(Pid::from_raw(sim.id() as i32), Signal::SIGINT).unwrap();
    let _ = sim.wait();
    // On the bus (the simulator's candump log): no wheel command but torque off.
    let cmds = wheel_commands(&frames(&d.join("sim/can.log")));
    assert!(
        !cmds.is_empty(),
        "the gateway's torque-off frames are on the bus"
    );
    for c in &cmds {
        assert_eq!((c.1, c.2), (0.0, 0.0), "{c:?}");
    }
}
