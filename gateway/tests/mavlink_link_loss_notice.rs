//! A lost ground link reaches the gateway even when the service's command queue to it is full
//! (issue 13, item 3): the real MAVLink service on tcpin; a ground station fills the queue with
//! arm requests nobody takes, then falls silent; once the gateway drains the queue, the link
//! loss is there behind the requests, not dropped.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use wipcar_gateway::mavlink::service::COMMAND_QUEUE;
use wipcar_gateway::mavlink::*;

fn frame(seq: u8, msg: &MavMessage) -> Vec<u8> {
    let mut c = FrameCodec::new(255, None);
    for _ in 0..seq {
        c.encode(msg); // the sequence number advances per frame
    }
    c.encode(msg)
}

#[test]
fn a_link_loss_behind_a_full_command_queue_is_not_dropped() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let (_tap, feed) = telemetry_channel();
        let (cmd_tx, mut cmd_rx) = ground_channel();
        let cfg = MavlinkConfig {
            endpoints: vec!["tcpin:127.0.0.1:0".into()],
            gcs_timeout_s: 0.5,
            ..MavlinkConfig::default()
        };
        let svc = MavlinkService::start(&cfg, ParamTable::default(), feed, cmd_tx)
            .await
            .unwrap();
        let addr = svc.local_addrs()[0].1.unwrap();
        let mut gcs = TcpStream::connect(addr).await.unwrap();
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        gcs.write_all(&frame(0, &heartbeat)).await.unwrap();
        // More arm requests than the queue holds: the gateway (this test) takes none yet.
        let arm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 1,
            target_component: 1,
            ..COMMAND_LONG_DATA::default()
        });
        for i in 0..(COMMAND_QUEUE + 8) {
            gcs.write_all(&frame(1 + (i % 200) as u8, &arm))
                .await
                .unwrap();
        }
        // Silent from here: the link is lost after gcs_timeout_s (0.5 s), with the queue full.
        tokio::time::sleep(Duration::from_millis(1500)).await;
        // The gateway drains: the requests, then the link loss.
        let start = Instant::now();
        let mut requests = 0;
        let lost = loop {
            let cmd = tokio::time::timeout(Duration::from_secs(3), cmd_rx.recv())
                .await
                .expect("the link loss never came")
                .unwrap();
            match cmd {
                GroundCommand::Request { .. } => requests += 1,
                GroundCommand::GcsLinkLost { action } => break action,
                other => panic!("unexpected {other:?}"),
            }
        };
        println!(
            "{requests} requests, then the link loss ({lost:?}), {:.1} ms after the drain began",
            start.elapsed().as_secs_f64() * 1e3
        );
        assert_eq!(
            requests, COMMAND_QUEUE,
            "the queue was full when the link was lost"
        );
        assert_eq!(lost, LinkLossAction::ZeroSpeed);
        assert_eq!(svc.stats().notices_dropped, 0, "no notice dropped");
        svc.shutdown().await;
    });
}
