//! Bad input on every endpoint of the MAVLink service (udpin, tcpin, udpout, serial over a pty): garbage bytes, truncated frames,
//! frames of unknown ids, CRC-valid frames with random payloads (invalid enum values, short
//! payloads, random commands). Afterwards every endpoint still answers a fresh PARAM_SET, the service counted
//! what it refused, and the loop-like thread never waited on the telemetry tap.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use mavlink::Message;
use mavlink::dialects::common::{MavMessage, MavParamType, PARAM_SET_DATA};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{Config, TestRunner};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use wipcar_gateway::mavlink::frame;
use wipcar_gateway::mavlink::*;

/// Message ids of the dialect the service looks at, and a few it ignores.
const KNOWN: [u32; 18] = [
    0, 1, 2, 11, 20, 21, 23, 30, 32, 66, 69, 74, 75, 76, 77, 148, 251, 375,
];

/// A CRC-valid MAVLink 2 frame of `id` with an arbitrary payload (from a GCS: system 255).
fn frame(id: u32, payload: &[u8], seq: u8) -> Vec<u8> {
    let len = payload.len().min(255);
    let mut f = vec![0xFD, len as u8, 0, 0, seq, 255, 190];
    f.extend_from_slice(&id.to_le_bytes()[..3]);
    f.extend_from_slice(&payload[..len]);
    let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(id));
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

fn chunk() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        // garbage, with framing markers sprinkled in
        prop::collection::vec(prop_oneof![Just(0xFDu8), Just(0xFEu8), any::<u8>()], 0..300),
        // truncated valid frame
        (
            prop::sample::select(&KNOWN[..]),
            prop::collection::vec(any::<u8>(), 0..60),
            any::<u8>(),
            any::<prop::sample::Index>()
        )
            .prop_map(|(id, p, s, cut)| {
                let f = frame(id, &p, s);
                let n = cut.index(f.len());
                f[..n].to_vec()
            }),
        // unknown id, random CRC
        (
            20_000u32..0xFF_FFFF,
            prop::collection::vec(any::<u8>(), 0..40),
            any::<u16>()
        )
            .prop_map(|(id, p, crc)| {
                let mut f = frame(id, &p, 0);
                let n = f.len();
                f[n - 2..].copy_from_slice(&crc.to_le_bytes());
                f
            }),
        // unknown id with a "valid" CRC (extra 0): the parser may pass it, the dialect not
        (
            20_000u32..0xFF_FFFF,
            prop::collection::vec(any::<u8>(), 0..40)
        )
            .prop_map(|(id, p)| frame(id, &p, 1)),
        // CRC-valid known id, random payload (bad enums, short payloads, random commands)
        (
            prop::sample::select(&KNOWN[..]),
            prop::collection::vec(any::<u8>(), 0..80),
            any::<u8>()
        )
            .prop_map(|(id, p, s)| frame(id, &p, s)),
    ]
}

/// A PARAM_SET of LIM_SPEED to `value`: the PARAM_VALUE echoing exactly this value cannot come
/// from anything the fuzz sent (random payloads never spell a known parameter name).
fn param_set(value: f32) -> Vec<u8> {
    let mut codec = FrameCodec::new(255, None);
    codec.encode(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: "LIM_SPEED".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }))
}

fn has_value(bytes: &[u8], value: f32) -> bool {
    let mut p = FrameParser::default();
    p.push(bytes);
    std::iter::from_fn(|| p.next_frame()).any(
        |f| matches!(frame::decode(&f), Ok(MavMessage::PARAM_VALUE(v)) if v.param_value == value),
    )
}

async fn udp_answers(sock: &UdpSocket, to: std::net::SocketAddr, value: f32) -> bool {
    let mut buf = vec![0u8; 65536];
    for _ in 0..5 {
        sock.send_to(&param_set(value), to).await.unwrap();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(1);
        while let Ok(Ok((n, _))) = tokio::time::timeout_at(deadline, sock.recv_from(&mut buf)).await
        {
            if has_value(&buf[..n], value) {
                return true;
            }
        }
    }
    false
}

/// A stream link answers a PARAM_SET of `value` with its PARAM_VALUE by `deadline` (after
/// zeros that end any fake long header the fuzz left half-read).
async fn answers<S>(link: &mut S, value: f32, deadline: tokio::time::Instant, failure: &str)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    link.write_all(&[0u8; 300]).await.unwrap();
    link.write_all(&param_set(value)).await.unwrap();
    let mut got = Vec::new();
    let mut buf = vec![0u8; 8192];
    while !has_value(&got, value) {
        match tokio::time::timeout_at(deadline, link.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 => {
                got.extend_from_slice(&buf[..n]);
                if got.len() > 1 << 20 {
                    got.drain(..got.len() - 4096);
                }
            }
            other => panic!("{failure}: {other:?}"),
        }
    }
}

/// `cases` runs of 1 to 11 random chunks each.
fn garbage(cases: u32) -> Vec<Vec<Vec<u8>>> {
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = prop::collection::vec(chunk(), 1..12);
    (0..cases)
        .map(|_| strategy.new_tree(&mut runner).unwrap().current())
        .collect()
}

/// The service on `endpoints` with one parameter (LIM_SPEED) and remote driving allowed.
async fn start_service(
    endpoints: Vec<String>,
    feed: TelemetryFeed,
    cmd_tx: tokio::sync::mpsc::Sender<GroundCommand>,
) -> MavlinkService {
    let table = ParamTable::new(vec![ParamSpec::new(
        "LIM_SPEED",
        3.0,
        0.0,
        5.0,
        ArmedRule::Anytime,
    )])
    .unwrap();
    let cfg = MavlinkConfig {
        endpoints,
        allow_remote_driving: true,
        command_timeout_s: 0.2,
        ..MavlinkConfig::default()
    };
    MavlinkService::start(&cfg, table, feed, cmd_tx)
        .await
        .unwrap()
}

/// A loop-like thread: publishes a snapshot every 1 ms and answers every request (parameter
/// sets accepted, the rest denied) until `stop`; counts its publishes in `calls`.
fn spawn_loop(
    mut tap: TelemetryTap,
    mut cmd_rx: tokio::sync::mpsc::Receiver<GroundCommand>,
    stop: Arc<AtomicBool>,
    calls: Arc<AtomicU64>,
) -> std::thread::JoinHandle<TapStats> {
    std::thread::spawn(move || {
        let mut snap = TelemetrySnapshot::default();
        while !stop.load(Ordering::Relaxed) {
            while let Ok(cmd) = cmd_rx.try_recv() {
                if let GroundCommand::Request { request, reply } = cmd {
                    let v = match request {
                        Request::SetParam { .. } => Verdict::accepted(),
                        _ => Verdict::denied("fuzz"),
                    };
                    let _ = reply.send(v);
                }
            }
            snap.time += Duration::from_millis(1);
            tap.publish(&snap);
            calls.fetch_add(1, Ordering::Relaxed);
            std::thread::sleep(Duration::from_millis(1));
        }
        tap.stats()
    })
}

#[test]
fn garbage_on_every_endpoint_never_stops_the_service() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let gcs_out = UdpSocket::bind("127.0.0.1:0").await.unwrap(); // where udpout sends
        // A pty pair stands for the serial radio: the service opens the slave by its path.
        let (mut serial, slave) = tokio_serial::SerialStream::pair().unwrap();
        let serial_path = tokio_serial::SerialPort::name(&slave).unwrap();
        drop(slave);
        let (tap, feed) = telemetry_channel();
        let (cmd_tx, cmd_rx) = ground_channel();
        let endpoints = vec![
            "udpin:127.0.0.1:0".into(),
            "tcpin:127.0.0.1:0".into(),
            format!("udpout:{}", gcs_out.local_addr().unwrap()),
            format!("serial:{serial_path}:57600"),
        ];
        let svc = start_service(endpoints, feed, cmd_tx).await;
        let udpin = svc.local_addrs()[0].1.unwrap();
        let tcpin = svc.local_addrs()[1].1.unwrap();

        let stop = Arc::new(AtomicBool::new(false));
        let calls = Arc::new(AtomicU64::new(0));
        let looper = spawn_loop(tap, cmd_rx, stop.clone(), calls.clone());

        let udp = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mut tcp = TcpStream::connect(tcpin).await.unwrap();
        let mut sent = 0usize;
        for chunks in garbage(256) {
            for c in &chunks {
                udp.send_to(c, udpin).await.unwrap();
                gcs_out
                    .send_to(c, svc.local_addrs()[2].1.unwrap())
                    .await
                    .unwrap();
                tcp.write_all(c).await.unwrap();
                serial.write_all(c).await.unwrap();
                sent += c.len();
            }
        }
        assert!(sent > 1000, "the fuzz sent {sent} bytes");

        // Every endpoint still answers a valid request.
        assert!(
            udp_answers(&udp, udpin, 1.25).await,
            "udpin answers after the fuzz"
        );
        assert!(
            udp_answers(&gcs_out, svc.local_addrs()[2].1.unwrap(), 1.5).await,
            "udpout answers after the fuzz"
        );
        let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
        answers(
            &mut tcp,
            1.75,
            deadline,
            "tcpin stopped answering after the fuzz",
        )
        .await;
        let mut fresh = TcpStream::connect(tcpin).await.unwrap();
        let later = deadline + Duration::from_secs(2);
        answers(
            &mut fresh,
            2.0,
            later,
            "a new tcpin client is not served after the fuzz",
        )
        .await;
        // The serial link, never read during the fuzz (a stalled radio), still answers.
        let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
        answers(
            &mut serial,
            2.25,
            deadline,
            "serial stopped answering after the fuzz",
        )
        .await;

        let st = svc.stats();
        assert!(st.core.rx_frames > 0, "{st:?}");
        assert!(
            st.core.rx_undecodable > 0,
            "random payloads were refused and counted: {st:?}"
        );
        stop.store(true, Ordering::Relaxed);
        let tap_stats = looper.join().unwrap();
        assert_eq!(
            tap_stats.published + tap_stats.skipped,
            calls.load(Ordering::Relaxed),
            "every publish returned (stored or skipped): the loop never waited"
        );
        svc.shutdown().await;
    });
}
