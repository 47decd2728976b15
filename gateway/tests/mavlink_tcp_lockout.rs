//! Idle or hostile TCP peers never lock a ground station out of a `tcpin` endpoint (issue 13,
//! item 9): 20 clients connect to the real MAVLink service and never read or write; a ground
//! station that connects afterwards gets a HEARTBEAT within 5 s, the oldest idle clients are the
//! ones closed, and a ground station that sends frames keeps its place while 20 more idle
//! clients come and go.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use wipcar_gateway::mavlink::link::MAX_CLIENTS;
use wipcar_gateway::mavlink::*;

const IDLE: usize = 20;

fn gcs_heartbeat() -> Vec<u8> {
    FrameCodec::new(255, None).encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    }))
}

/// Reads `link` until a HEARTBEAT of system 1 arrives or `limit` passes; sends a GCS heartbeat
/// every second meanwhile, as a ground station does. Returns the time it took.
async fn heartbeat_within(link: &mut TcpStream, limit: Duration) -> Option<Duration> {
    let start = Instant::now();
    let mut parser = FrameParser::default();
    let mut buf = vec![0u8; 8192];
    let mut next_beat = start;
    while start.elapsed() < limit {
        if Instant::now() >= next_beat {
            link.write_all(&gcs_heartbeat()).await.ok()?;
            next_beat += Duration::from_secs(1);
        }
        let wait = next_beat
            .min(start + limit)
            .saturating_duration_since(Instant::now());
        match tokio::time::timeout(wait, link.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return None, // closed: locked out
            Ok(Ok(n)) => parser.push(&buf[..n]),
            Err(_) => continue,
        }
        while let Some(f) = parser.next_frame() {
            if f.message_id() == 0 && f.system_id() == 1 {
                return Some(start.elapsed());
            }
        }
    }
    None
}

/// Waits (up to 5 s) until the service's counters satisfy `cond`.
async fn counters_reach(
    svc: &MavlinkService,
    cond: impl Fn(&MavlinkStats) -> bool,
) -> MavlinkStats {
    let end = Instant::now() + Duration::from_secs(5);
    loop {
        let st = svc.stats();
        if cond(&st) || Instant::now() > end {
            return st;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Whether the server closed `s`: EOF after whatever telemetry it had been sent.
async fn closed_by_server(s: &mut TcpStream) -> bool {
    let mut buf = vec![0u8; 65536];
    let end = tokio::time::Instant::now() + Duration::from_secs(5);
    loop {
        match tokio::time::timeout_at(end, s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return true,
            Ok(Ok(_)) => continue,
            Err(_) => return false,
        }
    }
}

#[test]
fn twenty_idle_clients_do_not_lock_out_a_ground_station() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let (_tap, feed) = telemetry_channel();
        let (cmd_tx, _cmd_rx) = ground_channel();
        let cfg = MavlinkConfig {
            endpoints: vec!["tcpin:127.0.0.1:0".into()],
            ..MavlinkConfig::default()
        };
        let svc = MavlinkService::start(&cfg, ParamTable::default(), feed, cmd_tx)
            .await
            .unwrap();
        let addr = svc.local_addrs()[0].1.unwrap();

        let mut idle = Vec::new();
        for _ in 0..IDLE {
            idle.push(TcpStream::connect(addr).await.unwrap());
        }
        let evicted = (IDLE - MAX_CLIENTS) as u64;
        let st = counters_reach(&svc, |s| {
            s.tcp_evicted == evicted && s.tcp_clients == MAX_CLIENTS as u64
        })
        .await;
        assert_eq!(
            (st.tcp_clients, st.tcp_evicted),
            (MAX_CLIENTS as u64, evicted),
            "{IDLE} idle clients: {MAX_CLIENTS} served, the rest made room"
        );

        let mut gcs = TcpStream::connect(addr).await.unwrap();
        let took = heartbeat_within(&mut gcs, Duration::from_secs(5)).await;
        println!("HEARTBEAT {took:?} after connecting behind {IDLE} idle clients");
        assert!(
            took.is_some(),
            "a ground station behind {IDLE} idle clients got no HEARTBEAT within 5 s"
        );
        let st = counters_reach(&svc, |s| s.tcp_evicted == evicted + 1).await;
        assert_eq!(
            st.tcp_evicted,
            evicted + 1,
            "the ground station took one idle slot"
        );
        assert_eq!(st.tcp_clients, MAX_CLIENTS as u64);
        // The idle clients closed are the oldest ones; the newer ones are still served.
        for (i, s) in idle.iter_mut().enumerate().take(evicted as usize + 1) {
            assert!(
                closed_by_server(s).await,
                "idle client {i} (among the oldest) closed"
            );
        }
        let mut last = idle.pop().unwrap();
        let mut buf = [0u8; 1];
        let r = tokio::time::timeout(Duration::from_secs(3), last.read(&mut buf)).await;
        assert!(
            matches!(r, Ok(Ok(1))),
            "the newest idle client still gets telemetry: {r:?}"
        );

        // 20 more idle clients come: the ground station, which sends heartbeats, keeps its slot.
        let mut more = Vec::new();
        for _ in 0..IDLE {
            more.push(TcpStream::connect(addr).await.unwrap());
        }
        let st = counters_reach(&svc, |s| s.tcp_evicted == evicted + 1 + IDLE as u64).await;
        assert_eq!(st.tcp_evicted, evicted + 1 + IDLE as u64, "{st:?}");
        assert!(
            heartbeat_within(&mut gcs, Duration::from_secs(5))
                .await
                .is_some(),
            "the active ground station was kept while {IDLE} more idle clients came"
        );
        svc.shutdown().await;
    });
}
