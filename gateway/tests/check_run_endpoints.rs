//! `check` and `run` agree on MAVLink endpoints, through the binary (issue 13, item 10; the
//! restructuring issue): strings neither accepts (`tcpout:`, `udpbcast:`, MAVProxy's `udp:`) get
//! the same one-line error from both; endpoints that parse but cannot be opened (an address not
//! on this machine, a port in use, a missing serial device) fail `check` with the error `run`
//! stops with; endpoints that can be opened pass `check`, and `run` serves them.
#![allow(clippy::unwrap_used)]

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use wipcar_gateway::mavlink::FrameParser;

mod common;
use common::{exe, root};

/// A configuration on the socketcand bus at `bus` with these MAVLink endpoints.
fn config(d: &Path, bus: &str, endpoints: &[&str]) -> PathBuf {
    let list: Vec<String> = endpoints.iter().map(|e| format!("{e:?}")).collect();
    let p = d.join("gw.toml");
    std::fs::write(
        &p,
        format!(
            "[bus]\ninterface = \"tcp://{bus}/can0\"\n[dbc]\npath = \"{}\"\n[telemetry]\nmavlink = [{}]\n",
            root().join("dbc/wipcar.dbc").display(),
            list.join(", ")
        ),
    )
    .unwrap();
    p
}

/// The one error line of a failed `cmd`, without the program name; panics when it succeeds or
/// prints more than one error line.
fn one_line_failure(cmd: &str, config: &Path) -> String {
    let out = Command::new(exe())
        .args([cmd, "--config"])
        .arg(config)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "{cmd} accepted {}",
        std::fs::read_to_string(config).unwrap()
    );
    assert!(!err.contains("panicked"), "{cmd} panicked: {err}");
    // `run` may log warnings first (an endpoint reachable without signing); the error is one line.
    let errors: Vec<&str> = err
        .lines()
        .filter_map(|l| l.strip_prefix("wipcar-gateway: error: "))
        .collect();
    assert_eq!(errors.len(), 1, "{cmd}: one error line, got: {err}");
    errors[0].to_string()
}

#[test]
fn check_and_run_accept_and_refuse_the_same_endpoints() {
    let d = common::dir("check-run-endpoints", "agree");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt
        .block_on(wipcar_drivers::SocketcandServer::bind(
            "127.0.0.1:0",
            wipcar_drivers::InprocBus::new(wipcar_drivers::MonotonicClock::shared()),
            "can0",
        ))
        .unwrap();
    let bus = server.local_addr().to_string();
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let busy_ep = format!("tcpin:{}", busy.local_addr().unwrap());
    let cases: [(&str, &str); 6] = [
        ("tcpout:127.0.0.1:5760", "unknown link kind"),
        ("udpbcast:192.168.1.255:14550", "unknown link kind"),
        ("udp:127.0.0.1:14550", "unknown link kind"),
        ("tcpin:192.0.2.1:5760", "tcpin:192.0.2.1:5760"), // TEST-NET-1: on no machine
        (&busy_ep, &busy_ep),
        (
            "serial:/dev/wipcar-no-such-tty:57600",
            "/dev/wipcar-no-such-tty",
        ),
    ];
    for (ep, needle) in cases {
        let p = config(&d, &bus, &[ep]);
        let check = one_line_failure("check", &p);
        let run = one_line_failure("run", &p);
        assert!(check.contains(needle), "check on `{ep}`: {check}");
        assert_eq!(check, run, "`{ep}`: check and run say the same");
    }

    // Endpoints that can be opened: `check` passes and names them, `run` serves them.
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    let udpout = format!("udpout:{}", gcs.local_addr().unwrap());
    let p = config(&d, &bus, &["tcpin:127.0.0.1:0", &udpout]);
    let out = Command::new(exe())
        .args(["check", "--config"])
        .arg(&p)
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("mavlink tcpin:127.0.0.1:0: can be opened"),
        "{text}"
    );
    assert!(
        text.contains(&format!("mavlink {udpout}: can be opened")),
        "{text}"
    );
    let mut run = Command::new(exe())
        .args(["run", "--config"])
        .arg(&p)
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    gcs.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let t0 = Instant::now();
    let mut buf = vec![0u8; 65536];
    let mut heartbeat = false;
    while !heartbeat && t0.elapsed() < Duration::from_secs(10) {
        if let Ok(n) = gcs.recv(&mut buf) {
            let mut parser = FrameParser::default();
            parser.push(&buf[..n]);
            heartbeat = std::iter::from_fn(|| parser.next_frame()).any(|f| f.message_id() == 0);
        }
    }
    let still_running = run.try_wait().unwrap().is_none();
    let _ = run.kill();
    let _ = run.wait();
    assert!(
        heartbeat && still_running,
        "run serves what check passed (HEARTBEAT {heartbeat})"
    );
    std::fs::remove_dir_all(&d).unwrap();
}
