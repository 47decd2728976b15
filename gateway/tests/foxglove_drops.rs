//! A `--foxglove` client that falls behind loses messages, and every one it loses is counted:
//! a WebSocket client (tungstenite, beside the foxglove crate's server) subscribes to a channel
//! with a small receive buffer and stops reading; the channel is sent far more messages than
//! its outbox and the sockets hold; then the client reads everything that reached it. What it
//! received plus what the server counted dropped is exactly what was sent, the newest message
//! is never the one lost, and what arrives is in order.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use foxglove::Context;
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;
use wipcar_gateway::run_mcap::live::{BACKLOG, FoxgloveServer};

/// Messages sent while the client does not read: four outboxes' worth, far beyond what the
/// outbox and two small socket buffers can hold.
const SENT: usize = 4 * BACKLOG;

/// A payload of about 1 KB carrying its sequence number.
fn payload(seq: usize) -> Vec<u8> {
    format!("{{\"seq\":{seq},\"pad\":\"{}\"}}", "x".repeat(1000)).into_bytes()
}

/// The sequence number in a MessageData frame (opcode 1, subscription id u32, log time u64,
/// then the payload).
fn seq_of(frame: &[u8]) -> usize {
    assert_eq!(frame[0], 1, "not a MessageData frame");
    let v: serde_json::Value = serde_json::from_slice(&frame[13..]).unwrap();
    v["seq"].as_u64().unwrap() as usize
}

#[test]
fn a_client_that_falls_behind_loses_the_oldest_messages_and_each_is_counted() {
    let ctx = Context::new();
    let ch = ctx
        .channel_builder("/flood")
        .message_encoding("json")
        .build_raw()
        .unwrap();
    let server = FoxgloveServer::start(&ctx, "127.0.0.1:0").unwrap();

    // A client whose socket buffers are small, so that its outbox on the server fills.
    let addr: SocketAddr = format!("127.0.0.1:{}", server.port()).parse().unwrap();
    let sock = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    sock.connect(&addr.into()).unwrap();
    let stream: TcpStream = sock.into();
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let mut req = server.url().into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::client(req, stream).unwrap();

    // The channel's advertisement, then the subscription.
    let channel_id = loop {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise"
                && let Some(c) = v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["topic"] == "/flood")
            {
                break c["id"].as_u64().unwrap();
            }
        }
    };
    ws.send(Message::Text(
        format!(r#"{{"op":"subscribe","subscriptions":[{{"id":1,"channelId":{channel_id}}}]}}"#)
            .into(),
    ))
    .unwrap();
    // The server has taken the subscription once the channel has a sink (the client).
    let t0 = Instant::now();
    while !ch.has_sinks() {
        assert!(t0.elapsed() < Duration::from_secs(30), "never subscribed");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(server.dropped(), 0);

    // The flood, while the client reads nothing; then the last message, which must arrive.
    for seq in 0..SENT {
        ch.log(&payload(seq));
    }
    ch.log(&payload(SENT));
    let dropped = server.dropped();
    assert!(
        dropped > 0,
        "nothing was dropped: the test did not fill the outbox"
    );

    // Everything that reached the client, up to the last message.
    let mut received = Vec::new();
    loop {
        match ws.read().unwrap() {
            Message::Binary(b) => {
                let seq = seq_of(&b);
                received.push(seq);
                if seq == SENT {
                    break;
                }
            }
            _ => continue,
        }
    }
    assert!(
        received.windows(2).all(|w| w[0] < w[1]),
        "out of order or repeated"
    );
    assert_eq!(
        received.len() as u64 + dropped,
        SENT as u64 + 1,
        "received {} + dropped {dropped} != sent {}",
        received.len(),
        SENT + 1
    );
    // Drop-oldest: the newest outbox's worth all arrived.
    assert!(received.len() >= BACKLOG, "{}", received.len());
    assert!(
        received[received.len() - BACKLOG..]
            .iter()
            .copied()
            .eq(SENT + 1 - BACKLOG..=SENT)
    );
    assert_eq!(server.dropped(), dropped, "counted after the flood ended");
    eprintln!(
        "sent {}, received {}, dropped {dropped}",
        SENT + 1,
        received.len()
    );
    server.stop();
}
