//! `wipcar-gateway run` with `[clock] source = "bus"` against `wipcar-sim-ecu --clock lockstep`
//! over TCP (socketcand on 127.0.0.1, port 0), through the binaries: the service arms and
//! balances on the simulator's clock, with the production timeouts, and ends at the
//! simulator's last step with torque off; with a simulator that sends no SIM_CLOCK (one on the
//! wall clock, as a vehicle would be) it never arms, says why, and on SIGINT leaves torque off.
//! On the monotonic clock (a vehicle's `run`) against the simulator in real time, SIGTERM ends
//! the service with the torque-off frames on the bus.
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

/// A simulator process serving socketcand, with the thread that keeps its output.
struct Sim {
    child: Child,
    addr: String,
    output: Option<std::thread::JoinHandle<String>>,
}

impl Sim {
    /// Waits (at most `limit`) for it to end; its exit success and its output after `listening`
    /// (stdout, then stderr).
    fn finish(mut self, limit: Duration) -> (bool, String) {
        let ok = wait_at_most(&mut self.child, limit);
        (ok, self.output.take().unwrap().join().unwrap())
    }
}

impl Drop for Sim {
    /// A failed test leaves no simulator running.
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A gateway process, killed if the test fails before it ends.
struct Gateway(Child);

impl Drop for Gateway {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Waits for `child` at most `limit` (then kills it and fails the test); its exit success.
fn wait_at_most(child: &mut Child, limit: Duration) -> bool {
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status.success();
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("process {} still running after {limit:?}", child.id());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Starts the simulator serving socketcand on a free port.
fn simulator(out: &Path, args: &[&str]) -> Sim {
    let sim = Path::new(exe()).with_file_name("wipcar-sim-ecu");
    let mut child = Command::new(sim)
        .current_dir(root())
        .args(["--bus", "tcp://127.0.0.1:0", "--out"])
        .arg(out)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let errors = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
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
    // The rest of its output (the closing `done` line), for the test.
    let output = std::thread::spawn(move || {
        let text: Vec<String> = lines.map_while(Result::ok).collect();
        text.join("\n") + "\n" + &errors.join().unwrap()
    });
    Sim {
        child,
        addr,
        output: Some(output),
    }
}

/// Starts the gateway's `run` with `config`, its stderr read line by line into the channel.
fn gateway_run(config: &Path) -> (Gateway, std::sync::mpsc::Receiver<String>) {
    let mut gw = Command::new(exe())
        .args(["run", "--config"])
        .arg(config)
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
    (Gateway(gw), rx)
}

fn config(d: &Path, bus: &str) -> PathBuf {
    config_on(d, bus, "bus")
}

/// [`config`] with `[clock] source = source`.
fn config_on(d: &Path, bus: &str, source: &str) -> PathBuf {
    let p = d.join("gateway.toml");
    std::fs::write(
        &p,
        format!(
            "[bus]\ninterface = \"{bus}\"\n[dbc]\npath = \"{}\"\n[clock]\nsource = \"{source}\"\n\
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
    let sim = simulator(
        &d.join("sim"),
        &["--clock", "lockstep", "--fast", "--duration", "3"],
    );
    let (mut gw, rx) = gateway_run(&config(&d, &sim.addr));
    assert!(
        wait_at_most(&mut gw.0, Duration::from_secs(60)),
        "gateway failed"
    );
    let err: Vec<String> = rx.iter().collect();
    let err = err.join("\n");
    let (sim_ok, done) = sim.finish(Duration::from_secs(10));
    assert!(sim_ok, "{done}");
    assert!(err.contains("clock.source = bus"), "{err}");
    assert!(
        err.contains("simulated time 3.000 s), final state armed"),
        "{err}"
    );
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
    let sim = simulator(&d.join("sim"), &["--clock", "wall", "--duration", "0"]);
    let (mut gw, rx) = gateway_run(&config(&d, &sim.addr));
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
        warning.contains("on a vehicle use \"monotonic\""),
        "{warning}"
    );
    kill(Pid::from_raw(gw.0.id() as i32), Signal::SIGINT).unwrap();
    assert!(wait_at_most(&mut gw.0, Duration::from_secs(10)));
    // (The reader thread ends with the gateway's stderr.)
    let rest: Vec<String> = rx.iter().collect();
    assert!(
        rest.iter()
            .any(|l| l.contains("final state init") || l.contains("final state standby")),
        "{seen:?} {rest:?}"
    );
    kill(Pid::from_raw(sim.child.id() as i32), Signal::SIGINT).unwrap();
    let _ = sim.finish(Duration::from_secs(10));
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

#[test]
fn sigint_mid_run_ends_both_with_torque_off() {
    let d = dir("run-bus-clock", "sigint");
    // Paced at real time, 30 s: the gateway is stopped long before the end.
    let sim = simulator(
        &d.join("sim"),
        &["--clock", "lockstep", "--speed", "1", "--duration", "30"],
    );
    let (mut gw, rx) = gateway_run(&config(&d, &sim.addr));
    // Armed and balancing first (the status line says so once a second).
    let t0 = Instant::now();
    while !rx
        .recv_timeout(Duration::from_secs(10))
        .expect("no status line")
        .contains("state armed")
    {
        assert!(t0.elapsed() < Duration::from_secs(10), "never armed");
    }
    kill(Pid::from_raw(gw.0.id() as i32), Signal::SIGINT).unwrap();
    assert!(
        wait_at_most(&mut gw.0, Duration::from_secs(10)),
        "gateway failed on SIGINT"
    );
    let err: Vec<String> = rx.iter().collect();
    let last = err.last().unwrap();
    assert!(last.contains(", by signal), final state armed"), "{err:?}");
    // The simulator ends at once with the gateway's reason, not a lost step or a silence.
    let (sim_ok, done) = sim.finish(Duration::from_secs(10));
    assert!(
        !sim_ok,
        "the simulator must fail: its run did not reach its end"
    );
    assert!(done.contains("the gateway ended at step"), "{done}");
    // The last commands on the bus (the gateway's can.log, simulated time): torque off.
    let cmds = wheel_commands(&frames(&d.join("log/can.log")));
    assert!(
        cmds.iter().any(|c| c.1.abs() > 0.1 && c.2 == 1.0),
        "it drove before the signal"
    );
    for side in ["left", "right"] {
        let c = cmds.iter().rev().find(|c| c.0 == side).unwrap();
        assert_eq!((c.1, c.2), (0.0, 0.0), "last {side} command");
    }
}

#[test]
fn sigterm_on_the_monotonic_clock_puts_torque_off_on_the_bus() {
    let d = dir("run-bus-clock", "sigterm-monotonic");
    // The simulated vehicle in real time (as a vehicle's ECUs), 30 s: stopped long before.
    let sim = simulator(&d.join("sim"), &["--clock", "wall", "--duration", "30"]);
    let (mut gw, rx) = gateway_run(&config_on(&d, &sim.addr, "monotonic"));
    // Running: its first status line (after 1 s; it armed at once, auto_arm). Whatever state
    // the loop is in when the signal comes (a loaded host can make the live IMU late, a fault),
    // SIGTERM must end it with the torque-off frames.
    // (Warnings may come first: a live IMU frame late on a loaded host is a fault, logged.)
    let t0 = Instant::now();
    let mut seen = Vec::new();
    while !seen.last().is_some_and(|l: &String| l.contains("state ")) {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no status line: {seen:?}"
        );
        seen.push(
            rx.recv_timeout(Duration::from_secs(10))
                .expect("no line from the gateway"),
        );
    }
    kill(Pid::from_raw(gw.0.id() as i32), Signal::SIGTERM).unwrap();
    assert!(
        wait_at_most(&mut gw.0, Duration::from_secs(10)),
        "gateway failed on SIGTERM"
    );
    let err: Vec<String> = rx.iter().collect();
    assert!(
        err.iter()
            .any(|l| l.contains("SIGTERM: stopping (torque off)")),
        "{err:?}"
    );
    kill(Pid::from_raw(sim.child.id() as i32), Signal::SIGINT).unwrap();
    let _ = sim.finish(Duration::from_secs(10));
    // What was on the bus (the simulator's candump log): driving commands, then the last of
    // each side zero torque, DISABLED.
    let cmds = wheel_commands(&frames(&d.join("sim/can.log")));
    assert!(
        cmds.iter().any(|c| c.2 == 1.0),
        "the gateway enabled the motors before the signal"
    );
    for side in ["left", "right"] {
        let c = cmds.iter().rev().find(|c| c.0 == side).unwrap();
        assert_eq!((c.1, c.2), (0.0, 0.0), "last {side} command on the bus");
    }
    // The shutdown's own frames reached the bus: the last GW_STATE says ESTOP (the loop never
    // sends it otherwise here: no e-stop was pressed or commanded).
    let db = Database::from_path(root().join("dbc/wipcar.dbc")).unwrap();
    let gw_state = db.message("GW_STATE").unwrap();
    let sup = gw_state.signal_index("SUP_STATE").unwrap();
    let states: Vec<f64> = frames(&d.join("sim/can.log"))
        .iter()
        .filter(|f| f.id() == gw_state.id())
        .map(|f| gw_state.decode_signal(f, sup).unwrap())
        .collect();
    let estop = f64::from(wipcar_gateway::supervisor::SupState::EStop.raw());
    assert_eq!(states.last(), Some(&estop), "the last GW_STATE");
    assert_eq!(
        states.iter().filter(|s| **s == estop).count(),
        1,
        "ESTOP only in the shutdown's frame"
    );
}
