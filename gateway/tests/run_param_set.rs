//! A PARAM_SET to `wipcar-gateway run` (through the binary, its bus a socketcand server with no
//! vehicle on it, a MAVLink ground station on udpout, all on 127.0.0.1): the gateway reads its parameters only at start, so the change is saved
//! to the parameter file and reported as pending: the PARAM_VALUE answer and later reads carry
//! the value still in force, a STATUSTEXT says the new one applies at the next start, and the
//! next start has it in force (issue 13, item 10).
#![allow(clippy::unwrap_used)]

use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use wipcar_gateway::mavlink::frame::decode;
use wipcar_gateway::mavlink::{FrameCodec, FrameParser};

mod common;
use common::{exe, root};

/// A gateway process, killed if the test fails before it ends.
struct Gateway(Child);

impl Drop for Gateway {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Gateway {
    fn start(config: &Path) -> Gateway {
        let child = Command::new(exe())
            .args(["run", "--config"])
            .arg(config)
            .env_remove("RUST_LOG")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        Gateway(child)
    }

    /// SIGTERM, then its exit within 10 s.
    fn stop(mut self) {
        kill(Pid::from_raw(self.0.id() as i32), Signal::SIGTERM).unwrap();
        let t0 = Instant::now();
        while self.0.try_wait().unwrap().is_none() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "run ignored SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// The ground station: a UDP socket the gateway's udpout link sends to.
struct Gcs {
    sock: UdpSocket,
    vehicle: Option<SocketAddr>,
    codec: FrameCodec,
}

impl Gcs {
    /// The next message from the vehicle that `want` takes, within `limit`; the STATUSTEXTs
    /// seen meanwhile go to `texts`.
    fn until<T>(
        &mut self,
        limit: Duration,
        texts: &mut Vec<String>,
        mut want: impl FnMut(&MavMessage) -> Option<T>,
    ) -> Option<T> {
        let end = Instant::now() + limit;
        let mut buf = vec![0u8; 65536];
        while Instant::now() < end {
            self.sock
                .set_read_timeout(Some(
                    end.saturating_duration_since(Instant::now())
                        .max(Duration::from_millis(1)),
                ))
                .unwrap();
            let Ok((n, from)) = self.sock.recv_from(&mut buf) else {
                continue;
            };
            self.vehicle = Some(from);
            let mut p = FrameParser::default();
            p.push(&buf[..n]);
            while let Some(f) = p.next_frame() {
                let Ok(m) = decode(&f) else { continue };
                if let MavMessage::STATUSTEXT(t) = &m {
                    texts.push(t.text.to_str().unwrap_or("").to_string());
                }
                if let Some(x) = want(&m) {
                    return Some(x);
                }
            }
        }
        None
    }

    fn send(&mut self, m: &MavMessage) {
        let to = self.vehicle.expect("the vehicle has sent something");
        self.sock.send_to(&self.codec.encode(m), to).unwrap();
    }

    /// LIM_SPEED as the vehicle reports it (PARAM_REQUEST_READ by name).
    fn read_lim_speed(&mut self) -> f32 {
        self.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: "LIM_SPEED".into(),
        }));
        self.until(Duration::from_secs(5), &mut Vec::new(), lim_speed)
            .expect("PARAM_VALUE LIM_SPEED answers the read")
    }
}

fn lim_speed(m: &MavMessage) -> Option<f32> {
    match m {
        MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap_or("") == "LIM_SPEED" => {
            Some(v.param_value)
        }
        _ => None,
    }
}

#[test]
fn a_param_set_to_run_is_pending_until_the_next_start() {
    let d = common::dir("run-param-set", "pending");
    // The bus: a socketcand server on an in-process bus (no vehicle: the gateway stays unarmed).
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt
        .block_on(wipcar_drivers::SocketcandServer::bind(
            "127.0.0.1:0",
            wipcar_drivers::InprocBus::new(wipcar_drivers::MonotonicClock::shared()),
            "can0",
        ))
        .unwrap();
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let params = d.join("params.txt");
    let config = d.join("gw.toml");
    std::fs::write(
        &config,
        format!(
            "[bus]\ninterface = \"tcp://{}/can0\"\n[dbc]\npath = \"{}\"\n[telemetry]\nmavlink = [\"udpout:{}\"]\nparams_file = \"{}\"\n",
            server.local_addr(),
            root().join("dbc/wipcar.dbc").display(),
            sock.local_addr().unwrap(),
            params.display()
        ),
    )
    .unwrap();
    let mut gcs = Gcs {
        sock,
        vehicle: None,
        codec: FrameCodec::new(255, None),
    };
    let gw = Gateway::start(&config);
    let heartbeat = |m: &MavMessage| matches!(m, MavMessage::HEARTBEAT(_)).then_some(());
    gcs.until(Duration::from_secs(10), &mut Vec::new(), heartbeat)
        .expect("run sends HEARTBEAT to the ground station");
    let before = gcs.read_lim_speed();
    let wanted = if before == 2.5 { 2.0 } else { 2.5 };

    gcs.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: wanted,
        target_system: 1,
        target_component: 1,
        param_id: "LIM_SPEED".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let mut texts = Vec::new();
    let echoed = gcs
        .until(Duration::from_secs(5), &mut texts, lim_speed)
        .expect("PARAM_VALUE answers the PARAM_SET");
    assert_eq!(
        echoed, before,
        "the answer carries the value in force, not the pending one"
    );
    // The STATUSTEXT may come in the same datagram or just after.
    gcs.until(Duration::from_millis(500), &mut texts, |_| None::<()>);
    assert!(
        texts
            .iter()
            .any(|t| t.contains("LIM_SPEED") && t.contains("pending") && t.contains("next start")),
        "a STATUSTEXT says the change is pending: {texts:?}"
    );
    assert_eq!(
        gcs.read_lim_speed(),
        before,
        "a read still gives the value in force"
    );
    let saved = std::fs::read_to_string(&params).unwrap();
    assert!(
        saved
            .lines()
            .any(|l| l.split_whitespace().collect::<Vec<_>>() == ["LIM_SPEED", &wanted.to_string()]),
        "the file holds the new value for the next start: {saved}"
    );
    gw.stop();

    let gw = Gateway::start(&config);
    gcs.vehicle = None;
    gcs.until(Duration::from_secs(10), &mut Vec::new(), heartbeat)
        .expect("the restarted run sends HEARTBEAT");
    assert_eq!(gcs.read_lim_speed(), wanted, "in force after the restart");
    gw.stop();
    std::fs::remove_dir_all(&d).unwrap();
}
