//! A `--foxglove` client that falls behind loses messages, and every one it loses is counted:
//! a WebSocket client (tungstenite, beside the foxglove crate's server) subscribes to a channel
//! with a small receive buffer and stops reading; the channel is sent far more messages than
//! its outbox and the sockets hold; then the client reads everything that reached it. What it
//! received plus what the server counted dropped is exactly what was sent, the newest message
//! is never the one lost, and what arrives is in order. Then the server stops with messages
//! queued for the client, and those count as dropped too.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use foxglove::{Context, RawChannel};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;
use wipcar_gateway::run_mcap::live::{BACKLOG, FoxgloveServer};

/// Outboxes' worth of messages at most before the server must have dropped some (about 64 MB
/// in all, beyond any host's TCP buffers).
const MAX_BATCHES: usize = 64;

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

/// A client with a 4 KiB receive buffer (so that its outbox on the server fills), subscribed
/// to `/flood`.
fn slow_subscriber(server: &FoxgloveServer) -> Ws {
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
    ws
}

type Ws = tungstenite::WebSocket<TcpStream>;

/// The server stops while `2 * BACKLOG` messages are queued for the client (numbered from
/// `first`, after everything it has read): what was still in its outbox is counted too, and
/// the client reads what reached it before the connection closed. `before`: the count so far.
fn stop_with_a_queue(
    server: FoxgloveServer,
    ch: &RawChannel,
    mut ws: Ws,
    first: usize,
    before: u64,
) {
    for seq in first..first + 2 * BACKLOG {
        ch.log(&payload(seq));
    }
    let total = server.stop();
    let mut late = 0u64;
    while let Ok(m) = ws.read() {
        if let Message::Binary(b) = m {
            assert!(seq_of(&b) >= first, "a message from before");
            late += 1;
        }
    }
    let flood = 2 * BACKLOG as u64;
    // At most one is neither received nor counted: the one being written when the server
    // stopped (cut off mid-frame).
    let counted = late + (total - before);
    assert!(
        counted == flood || counted + 1 == flood,
        "at the stop: received {late} + dropped {} of {flood}",
        total - before
    );
    assert!(
        total > before,
        "the queued messages at the stop were not counted"
    );
    eprintln!(
        "at the stop: {flood} sent, {late} received, {} dropped",
        total - before
    );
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
    let mut ws = slow_subscriber(&server);
    // The server has taken the subscription once the channel has a sink (the client).
    let t0 = Instant::now();
    while !ch.has_sinks() {
        assert!(t0.elapsed() < Duration::from_secs(30), "never subscribed");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(server.dropped(), 0);

    // The flood, while the client reads nothing: outboxes' worth until the server has dropped
    // some (how much the sockets hold depends on the host's TCP buffer limits), then one more;
    // then the last message, which must arrive.
    let mut sent = 0;
    let mut batches = 0;
    loop {
        for _ in 0..BACKLOG {
            ch.log(&payload(sent));
            sent += 1;
        }
        batches += 1;
        if server.dropped() > 0 {
            break;
        }
        assert!(
            batches < MAX_BATCHES,
            "{sent} messages and nothing dropped: the server must have waited for the client"
        );
    }
    for _ in 0..BACKLOG {
        ch.log(&payload(sent));
        sent += 1;
    }
    let last = sent;
    ch.log(&payload(last));
    sent += 1;
    let dropped = server.dropped();

    // Everything that reached the client, up to the last message.
    let mut received = Vec::new();
    loop {
        if let Message::Binary(b) = ws.read().unwrap() {
            let seq = seq_of(&b);
            received.push(seq);
            if seq == last {
                break;
            }
        }
    }
    assert!(
        received.windows(2).all(|w| w[0] < w[1]),
        "out of order or repeated"
    );
    assert_eq!(
        received.len() as u64 + dropped,
        sent as u64,
        "received {} + dropped {dropped} != sent {sent}",
        received.len(),
    );
    // Drop-oldest: the newest outbox's worth all arrived.
    assert!(received.len() >= BACKLOG, "{}", received.len());
    assert!(
        received[received.len() - BACKLOG..]
            .iter()
            .copied()
            .eq(last + 1 - BACKLOG..=last)
    );
    assert_eq!(server.dropped(), dropped, "counted after the flood ended");
    eprintln!(
        "sent {sent}, received {}, dropped {dropped}",
        received.len()
    );

    stop_with_a_queue(server, &ch, ws, sent, dropped);
}
