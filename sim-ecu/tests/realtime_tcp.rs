//! The binary in real time on the socketcand TCP bus, seen by a client: a 10 s run where every
//! frame decodes with the DBC and passes E2E with no frame lost, every message's mean period is
//! within 5 % of its GenMsgCycleTime (measured from the client's receive timestamps), commands
//! sent over TCP reach the motors, and SIGTERM ends the process cleanly.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use wipcar_dbc::{Database, E2eSender};
use wipcar_drivers::{CanBus, MonotonicClock, SocketcandClient};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_seconds_on_tcp_keep_the_dbc_cycle_times() {
    let db = Database::from_path(format!("{ROOT}/dbc/wipcar.dbc")).unwrap();
    let (mut child, mut stdout, client) =
        start(&["--duration", "60", "--scenario", "scenarios/paper.toml"]).await;

    let cmd_codecs: Vec<_> = ["WHEEL_L_CMD", "WHEEL_R_CMD"]
        .iter()
        .map(|n| {
            let c = db.message(n).unwrap().clone();
            (E2eSender::new(&c).unwrap(), c)
        })
        .collect();
    let mut cmds = cmd_codecs;
    let tilt_id = db.message("IMU_TILT").unwrap().id();
    let status = db.message("WHEEL_L_STATUS").unwrap();
    let st = status.signal_index("MOTOR_STATE").unwrap();
    let enabled = status.signal(st).unwrap().value_of("ENABLED").unwrap();

    let mut streams = common::Streams::new(&db);
    let mut first: Option<Duration> = None;
    let mut saw_enabled = false;
    let wall = Instant::now();
    loop {
        let f = tokio::time::timeout(Duration::from_secs(5), client.recv())
            .await
            .expect("frames keep coming")
            .unwrap();
        // The server holds frames for 100 ms after raw mode starts (python-can's handshake),
        // so the first ones arrive together: the 10 s window starts 0.5 s after connecting.
        if wall.elapsed() < Duration::from_millis(500) {
            continue;
        }
        let t0 = *first.get_or_insert(f.timestamp);
        if f.timestamp - t0 > Duration::from_secs(10) {
            break;
        }
        assert!(
            wall.elapsed() < Duration::from_secs(20),
            "real time, not slower"
        );
        streams.accept(&db, &f.frame, f.timestamp);
        if f.frame.id() == status.id() && streams.buf[st] == enabled {
            saw_enabled = true;
        }
        // Command both motors (0 N m, enabled) on every IMU_TILT, as a gateway would.
        if f.frame.id() == tilt_id {
            for (tx, c) in &mut cmds {
                let mode = c.signal_index("MODE").unwrap();
                let mut v = c.initial_values();
                v[mode] = c.signal(mode).unwrap().value_of("TORQUE").unwrap();
                let mut frame = c.encode(&v).unwrap();
                tx.protect(&mut frame).unwrap();
                client.send(frame).await.unwrap();
            }
        }
    }
    assert!(saw_enabled, "commands over TCP enabled the left motor");
    let rx = &streams.rx;
    assert_eq!(
        rx.len(),
        5,
        "IMU_TILT, IMU_YAW, both wheel statuses, PEDALS"
    );
    for (id, (_, times)) in rx {
        let codec = db.message_by_id(*id).unwrap();
        let cycle = codec.cycle_time().unwrap().as_secs_f64();
        let n = times.len();
        let span = (times[n - 1] - times[0]).as_secs_f64();
        let mean = span / (n - 1) as f64;
        let mut periods: Vec<f64> = times
            .windows(2)
            .map(|w| (w[1] - w[0]).as_secs_f64())
            .collect();
        periods.sort_by(f64::total_cmp);
        let p = |q: f64| periods[((periods.len() - 1) as f64 * q) as usize] * 1e3;
        eprintln!(
            "{}: {n} frames, mean period {:.4} ms (DBC {:.0} ms), p1 {:.3} p50 {:.3} p99 {:.3} ms",
            codec.name(),
            mean * 1e3,
            cycle * 1e3,
            p(0.01),
            p(0.5),
            p(0.99)
        );
        assert!(
            (mean - cycle).abs() <= 0.05 * cycle,
            "{}: mean {mean}",
            codec.name()
        );
        let expect = (10.0 / cycle) as usize;
        assert!(
            n.abs_diff(expect) <= 2,
            "{}: {n} frames in 10 s, {expect} due",
            codec.name()
        );
    }

    // Clean shutdown on SIGTERM: exit status 0 and the closing summary line.
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let mut rest = String::new();
    while stdout.read_line(&mut rest).unwrap() > 0 {}
    assert!(rest.contains("done t="), "{rest:?}");
}

/// Starts the binary serving on port 0 and joins it; returns the child, the rest of its
/// standard output, and the client.
async fn start(
    args: &[&str],
) -> (
    std::process::Child,
    BufReader<std::process::ChildStdout>,
    SocketcandClient,
) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_wipcar-sim-ecu"))
        .current_dir(ROOT)
        .args(["--bus", "tcp://127.0.0.1:0"])
        .args(args)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening tcp://")
        .unwrap_or_else(|| panic!("first line: {line:?}"))
        .to_string();
    let (host, port) = addr.rsplit_once(':').unwrap();
    let client = SocketcandClient::connect(
        host,
        port.parse().unwrap(),
        "can0",
        MonotonicClock::shared(),
    )
    .await
    .unwrap();
    (child, stdout, client)
}

fn wait_exit(child: &mut std::process::Child, within: Duration) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        assert!(t.elapsed() < within, "still running after {within:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_run_ends_when_the_client_leaves_or_never_enables_a_motor() {
    // Nobody enables a motor: held on the stand for the whole --duration, then done.
    let (mut child, _stdout, client) = start(&["--duration", "1"]).await;
    let first = tokio::time::timeout(Duration::from_secs(5), client.recv()).await;
    assert!(first.unwrap().is_ok(), "frames flow while held");
    let status = wait_exit(&mut child, Duration::from_secs(10));
    assert!(status.success(), "{status:?}");
    drop(client);
    // The client leaves: done, long before the scenario's 30 s.
    let (mut child, _stdout, client) = start(&[]).await;
    tokio::time::timeout(Duration::from_secs(5), client.recv())
        .await
        .unwrap()
        .unwrap();
    drop(client);
    let status = wait_exit(&mut child, Duration::from_secs(10));
    assert!(status.success(), "{status:?}");
}

/// Runs the binary with `args` until it ends by itself, joined by a client that reads its
/// first frame; returns its closing `done` line.
async fn done_line(args: &[&str]) -> String {
    let (mut child, mut stdout, client) = start(args).await;
    tokio::time::timeout(Duration::from_secs(5), client.recv())
        .await
        .unwrap()
        .unwrap();
    let status = wait_exit(&mut child, Duration::from_secs(10));
    assert!(status.success(), "{status:?}");
    let mut rest = String::new();
    while stdout.read_line(&mut rest).unwrap() > 0 {}
    rest.lines()
        .find(|l| l.starts_with("done t="))
        .unwrap_or_else(|| panic!("no done line: {rest:?}"))
        .to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cpu_pins_the_timing_thread_and_a_missing_cpu_is_only_a_warning() {
    // --cpu N (the first CPU this test may use): the closing line says the timing thread ran
    // pinned to it.
    let cpu = wipcar_drivers::rt::allowed_cpus().unwrap()[0].to_string();
    let done = done_line(&["--duration", "0.3", "--cpu", &cpu]).await;
    assert!(done.contains(&format!(" cpu={cpu} ")), "{done}");
    // A CPU this machine does not have: refused (a warning), the run goes on unpinned.
    let done = done_line(&["--duration", "0.3", "--cpu", "1000"]).await;
    assert!(done.contains(" cpu=- "), "{done}");
}
