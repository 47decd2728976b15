//! The in-process and socketcand TCP transports end to end: 100,000 frames between two
//! handles with none lost or reordered, several clients, handshake and garbage handling.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use wipcar_drivers::{
    Bus, BusState, CanBus, CanFrame, CanId, Error, IdFilter, InprocBus, MonotonicClock,
    OpenOptions, SocketcandClient, SocketcandServer, VirtualClock,
};

const N: u32 = 100_000;
/// Frames in flight before the sender waits for the receiver to catch up (below every queue
/// capacity, so a loss can only be a bug, never a slow scheduler).
const WINDOW: u32 = 1000;

/// Frame number `i`: id and payload both carry the sequence number, ids of both formats.
fn numbered(i: u32) -> CanFrame {
    let id = if i.is_multiple_of(7) {
        CanId::Extended(i & 0x1FFF_FFFF)
    } else {
        CanId::Standard((i % 0x800) as u16)
    };
    let b = i.to_le_bytes();
    let len = (i % 9) as usize;
    let data = [b[0], b[1], b[2], b[3], !b[0], !b[1], 0x5A, 0xA5];
    CanFrame::new(id, &data[..len.max(4)]).unwrap()
}

fn sequence_of(f: &CanFrame) -> u32 {
    let d = f.data();
    u32::from_le_bytes([d[0], d[1], d[2], d[3]])
}

/// Send N numbered frames from `tx` to `rx` in windows, check order and content, and that no
/// loss was counted anywhere.
async fn carry_100k<A: CanBus + 'static, B: CanBus + 'static>(tx: Arc<A>, rx: Arc<B>) {
    let (ack_tx, mut ack_rx) = tokio::sync::mpsc::unbounded_channel::<u32>();
    let receiver = {
        let rx = rx.clone();
        tokio::spawn(async move {
            for i in 0..N {
                let got = rx.recv().await.unwrap_or_else(|e| panic!("frame {i}: {e}"));
                assert_eq!(got.frame, numbered(i), "frame {i} lost or reordered");
                assert_eq!(sequence_of(&got.frame), i);
                if (i + 1).is_multiple_of(WINDOW) {
                    ack_tx.send(i + 1).unwrap();
                }
            }
            assert_eq!(rx.try_recv().unwrap(), None, "no extra frame");
        })
    };
    for i in 0..N {
        tx.send(numbered(i)).await.unwrap();
        if (i + 1).is_multiple_of(WINDOW) {
            assert_eq!(ack_rx.recv().await, Some(i + 1));
        }
    }
    receiver.await.unwrap();
    let s = rx.status();
    assert_eq!(s.rx_overflows, 0);
    assert_eq!(s.rx_frames, u64::from(N));
    assert_eq!(tx.status().tx_frames, u64::from(N));
    assert_eq!(s.state, BusState::ErrorActive);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn inproc_carries_100k_frames_in_order() {
    let bus = InprocBus::new(MonotonicClock::shared());
    let a = Arc::new(bus.handle());
    let b = Arc::new(bus.handle());
    carry_100k(a.clone(), b.clone()).await;
    assert_eq!(
        a.try_recv().unwrap(),
        None,
        "the sender never sees its own frames"
    );
}

#[test]
fn inproc_lock_step_100k_is_deterministic() {
    // One thread, virtual time, no runtime: the lock-step way the simulation runs.
    let run = || {
        let clock = VirtualClock::new();
        let bus = InprocBus::new(clock.shared());
        let a = bus.handle();
        let b = bus.handle();
        let mut stamps = Vec::with_capacity(N as usize);
        for i in 0..N {
            clock.advance(Duration::from_micros(250));
            a.try_send(numbered(i)).unwrap();
            if i % 3 == 2 {
                while let Some(rx) = b.try_recv().unwrap() {
                    stamps.push((sequence_of(&rx.frame), rx.timestamp));
                }
            }
        }
        while let Some(rx) = b.try_recv().unwrap() {
            stamps.push((sequence_of(&rx.frame), rx.timestamp));
        }
        stamps
    };
    let first = run();
    assert_eq!(first.len(), N as usize);
    for (i, (seq, t)) in first.iter().enumerate() {
        assert_eq!(*seq, i as u32);
        assert_eq!(*t, Duration::from_micros(250) * (i as u32 + 1));
    }
    assert_eq!(first, run(), "same inputs, same frames and timestamps");
}

async fn server() -> (InprocBus, SocketcandServer, u16) {
    let bus = InprocBus::new(MonotonicClock::shared());
    let server = SocketcandServer::bind("127.0.0.1:0", bus.clone(), "can0")
        .await
        .unwrap();
    let port = server.local_addr().port();
    assert_ne!(port, 0);
    (bus, server, port)
}

/// A socketcand client of the server on `port`, bus can0, on a real clock.
async fn client(port: u16) -> SocketcandClient {
    SocketcandClient::connect("127.0.0.1", port, "can0", MonotonicClock::shared())
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_carries_100k_frames_between_two_clients() {
    let (_bus, server, port) = server().await;
    let clock = MonotonicClock::shared();
    let a = Arc::new(
        SocketcandClient::connect("127.0.0.1", port, "can0", clock.clone())
            .await
            .unwrap(),
    );
    let b = Arc::new(
        SocketcandClient::connect("127.0.0.1", port, "can0", clock)
            .await
            .unwrap(),
    );
    assert_eq!(server.connected_clients(), 2);
    carry_100k(a.clone(), b.clone()).await;
    assert_eq!(a.try_recv().unwrap(), None, "no echo of own frames");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_client_and_inproc_handle_share_the_bus() {
    let (bus, _server, port) = server().await;
    let local = bus.handle();
    let opts = OpenOptions::default();
    let remote = Bus::open(&format!("tcp://127.0.0.1:{port}/can0"), &opts)
        .await
        .unwrap();
    let third = Bus::open(&format!("tcp://127.0.0.1:{port}"), &opts)
        .await
        .unwrap();
    third
        .set_filters(&[IdFilter::exact(CanId::Extended(0x1ABC_DEF0))])
        .unwrap();

    let f = CanFrame::new(CanId::Standard(0x120), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    local.send(f).await.unwrap();
    assert_eq!(remote.recv().await.unwrap().frame, f);

    let g = CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[]).unwrap();
    remote.send(g).await.unwrap();
    assert_eq!(local.recv().await.unwrap().frame, g);
    // the filtered client skipped `f` and got `g`
    assert_eq!(third.recv().await.unwrap().frame, g);
    assert_eq!(third.try_recv().unwrap(), None);
    assert_eq!(remote.try_recv().unwrap(), None);
}

#[tokio::test]
async fn addresses_open_the_right_transport() {
    let opts = OpenOptions::default();
    assert!(matches!(
        Bus::open("inproc", &opts).await,
        Err(Error::NoInprocBus)
    ));
    let bus = InprocBus::new(MonotonicClock::shared());
    let with_bus = OpenOptions {
        inproc: Some(bus.clone()),
        ..OpenOptions::default()
    };
    let a = Bus::open("inproc", &with_bus).await.unwrap();
    assert!(matches!(a, Bus::Inproc(_)));
    assert_eq!(bus.handle_count(), 1);
    let e = Bus::open("tcp://127.0.0.1:1", &opts)
        .await
        .expect_err("nothing listens on port 1");
    assert!(e.to_string().contains("connect 127.0.0.1:1"), "{e}");
}

async fn raw_session(port: u16) -> (TcpStream, Vec<u8>) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    let mut buf = vec![0u8; 256];
    let n = s.read(&mut buf).await.unwrap();
    assert_eq!(&buf[..n], b"< hi >");
    (s, buf)
}

async fn read_until(s: &mut TcpStream, want: &str) -> String {
    let mut got = String::new();
    let mut buf = [0u8; 512];
    while !got.contains(want) {
        let n = tokio::time::timeout(Duration::from_secs(10), s.read(&mut buf))
            .await
            .unwrap()
            .unwrap();
        assert!(n > 0, "connection closed; got {got:?}, wanted {want:?}");
        got.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    got
}

#[tokio::test]
async fn server_speaks_the_protocol_and_survives_garbage() {
    let (bus, server, port) = server().await;
    let local = bus.handle();

    // wrong bus name: error, connection closed
    let (mut s, mut buf) = raw_session(port).await;
    s.write_all(b"< open vcan9 >").await.unwrap();
    let n = s.read(&mut buf).await.unwrap();
    assert!(
        String::from_utf8_lossy(&buf[..n]).starts_with("< error"),
        "{:?}",
        &buf[..n]
    );
    assert_eq!(
        s.read(&mut buf).await.unwrap(),
        0,
        "closed after refusing the bus"
    );

    // a good session with garbage in between
    let (mut s, _) = raw_session(port).await;
    s.write_all(b"< open can0 >").await.unwrap();
    read_until(&mut s, "< ok >").await;
    s.write_all(b"< echo >").await.unwrap();
    read_until(&mut s, "< echo >").await;
    s.write_all(b"< rawmode >").await.unwrap();
    read_until(&mut s, "< ok >").await;
    s.write_all(b"\x00\xffjunk< send 12 >< send 800 1 00 >< subscribe 0 0 123 >")
        .await
        .unwrap();
    let replies = read_until(&mut s, "< error unsupported command >").await;
    assert!(replies.matches("< error").count() >= 3, "{replies}");
    s.write_all(b"< send 1AAAAAAA 2 1 F1 >").await.unwrap();
    let rx = local.recv().await.unwrap();
    assert_eq!(
        rx.frame,
        CanFrame::new(CanId::Extended(0x1AAA_AAAA), &[1, 0xF1]).unwrap()
    );
    local
        .send(CanFrame::new(CanId::Standard(0x123), &[0x11, 0x22, 0x33, 0x44]).unwrap())
        .await
        .unwrap();
    let got = read_until(&mut s, " >").await;
    let frame_msg = &got[got.find("< frame").unwrap()..];
    assert!(frame_msg.starts_with("< frame 123 "), "{frame_msg}");
    assert!(frame_msg.contains(" 11223344 >"), "{frame_msg}");
    drop(s);

    // the server still serves
    let c = client(port).await;
    local
        .send(CanFrame::new(CanId::Standard(1), &[9]).unwrap())
        .await
        .unwrap();
    assert_eq!(c.recv().await.unwrap().frame.data(), &[9]);
    let _ = server.connected_clients();
}

#[tokio::test]
async fn client_reports_a_lost_server_as_closed_and_bus_off() {
    let (bus, server, port) = server().await;
    let c = client(port).await;
    let local = bus.handle();
    local
        .send(CanFrame::new(CanId::Standard(5), &[5]).unwrap())
        .await
        .unwrap();
    assert_eq!(c.recv().await.unwrap().frame.data(), &[5]);
    drop(server);
    let e = c.recv().await.expect_err("server gone");
    assert!(matches!(e, Error::Closed(_)), "{e}");
    assert_eq!(c.state(), BusState::BusOff);
    assert!(matches!(
        c.try_send(CanFrame::new(CanId::Standard(5), &[]).unwrap()),
        Err(Error::Closed(_))
    ));
}

#[tokio::test]
async fn client_rejects_a_server_that_is_not_socketcand() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    tokio::spawn(async move {
        let (mut s, _) = listener.accept().await.unwrap();
        s.write_all(b"HTTP/1.1 400 Bad Request\r\n\r\n")
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_secs(2)).await;
    });
    let e = SocketcandClient::connect("127.0.0.1", port, "can0", MonotonicClock::shared())
        .await
        .expect_err("not socketcand");
    assert!(e.to_string().contains("socketcand"), "{e}");
}

#[test]
fn every_handle_sees_one_order_even_with_concurrent_senders() {
    let bus = InprocBus::with_capacity(MonotonicClock::shared(), 50_000);
    let r1 = bus.handle();
    let r2 = bus.handle();
    let senders: Vec<_> = (0..2u16)
        .map(|k| {
            let h = bus.handle();
            std::thread::spawn(move || {
                for i in 0..10_000u16 {
                    h.try_send(CanFrame::new(CanId::Standard(k), &i.to_le_bytes()).unwrap())
                        .unwrap();
                }
            })
        })
        .collect();
    for s in senders {
        s.join().unwrap();
    }
    let drain = |h: &wipcar_drivers::InprocHandle| {
        std::iter::from_fn(|| h.try_recv().unwrap()).collect::<Vec<_>>()
    };
    let (a, b) = (drain(&r1), drain(&r2));
    assert_eq!(a.len(), 20_000);
    assert_eq!(
        a, b,
        "same frames, same order, same timestamps on both handles"
    );
    assert!(a.windows(2).all(|w| w[0].timestamp <= w[1].timestamp));
    for k in 0..2u16 {
        let seq: Vec<u16> = a
            .iter()
            .filter(|r| r.frame.id() == CanId::Standard(k))
            .map(|r| u16::from_le_bytes([r.frame.data()[0], r.frame.data()[1]]))
            .collect();
        assert_eq!(seq, (0..10_000).collect::<Vec<_>>(), "sender {k} in order");
    }
}

#[tokio::test]
async fn receive_own_is_an_open_option() {
    let bus = InprocBus::new(MonotonicClock::shared());
    let opts = OpenOptions {
        inproc: Some(bus.clone()),
        receive_own: true,
        ..OpenOptions::default()
    };
    let me = Bus::open("inproc", &opts).await.unwrap();
    let f = CanFrame::new(CanId::Standard(0x42), &[4, 2]).unwrap();
    me.send(f).await.unwrap();
    assert_eq!(me.recv().await.unwrap().frame, f);
    assert_eq!(me.status().tx_frames, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_tcp_reader_is_told_about_lost_frames() {
    let (bus, _server, port) = server().await;
    let c = SocketcandClient::connect_with("127.0.0.1", port, "can0", MonotonicClock::shared(), 16)
        .await
        .unwrap();
    let h = bus.handle();
    for i in 0..100u8 {
        h.send(CanFrame::new(CanId::Standard(0x77), &[i]).unwrap())
            .await
            .unwrap();
    }
    // wait for the client's reader to have handled all 100 (16 kept, 84 counted as lost)
    tokio::time::timeout(Duration::from_secs(10), async {
        while c.status().rx_overflows < 84 {
            tokio::task::yield_now().await;
        }
    })
    .await
    .expect("the reader processes the frames");
    match c.try_recv() {
        Err(Error::RxOverflow { dropped }) => assert_eq!(dropped, 84),
        other => panic!("loss must be reported first, got {other:?}"),
    }
    for i in 0..16u8 {
        assert_eq!(
            c.try_recv().unwrap().unwrap().frame.data(),
            &[i],
            "the oldest frames are kept"
        );
    }
    assert_eq!(c.try_recv().unwrap(), None);
    assert_eq!(c.status().rx_overflows, 84);
}

#[tokio::test(flavor = "current_thread")]
async fn the_server_reports_its_own_overflow_to_the_client() {
    // current_thread: the burst below runs without yielding, so the server's per-client queue
    // (capacity 8) must overflow, deterministically.
    let bus = InprocBus::with_capacity(MonotonicClock::shared(), 8);
    let _server = SocketcandServer::bind("127.0.0.1:0", bus.clone(), "can0")
        .await
        .unwrap();
    let port = _server.local_addr().port();
    let (mut s, _) = raw_session(port).await;
    s.write_all(b"< open can0 >< rawmode >").await.unwrap();
    read_until(&mut s, "< ok >< ok >").await;
    let h = bus.handle();
    for i in 0..100u8 {
        h.try_send(CanFrame::new(CanId::Standard(0x55), &[i]).unwrap())
            .unwrap();
    }
    // the 8 frames that fit (0..=7) arrive, and the loss of the other 92 is reported as a
    // controller-problem error frame (before them: the loss is reported at the next read)
    let got = read_until(&mut s, " 07 >").await;
    assert_eq!(got.matches("< frame 055 ").count(), 8, "{got}");
    assert!(got.starts_with("< error 004 "), "{got}");
    assert!(
        !got.contains(" 08 >"),
        "frames beyond the queue were dropped: {got}"
    );
}

/// `recv_timeout` on one transport: times out with `None` on a quiet bus (after about the
/// timeout, not at once), returns a frame sent from another thread, and shares its queue with
/// `try_recv`.
fn blocking_receive_contract<B: CanBus + 'static>(tx: Arc<dyn Fn(CanFrame) + Send + Sync>, rx: &B) {
    let t0 = std::time::Instant::now();
    assert_eq!(rx.recv_timeout(Duration::from_millis(30)).unwrap(), None);
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(30),
        "returned after {waited:?}, before its timeout"
    );
    // A frame sent while the receiver is blocked wakes it.
    let tx2 = tx.clone();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(20));
        tx2(numbered(7));
    });
    let got = rx
        .recv_timeout(Duration::from_secs(10))
        .unwrap()
        .expect("the frame sent during the wait");
    assert_eq!(sequence_of(&got.frame), 7);
    sender.join().unwrap();
    // One queue: a frame is taken by exactly one of the two receive calls.
    tx(numbered(8));
    tx(numbered(9));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let first = loop {
        if let Some(f) = rx.try_recv().unwrap() {
            break f;
        }
        assert!(std::time::Instant::now() < deadline, "frame 8 never came");
        std::thread::sleep(Duration::from_millis(1));
    };
    assert_eq!(sequence_of(&first.frame), 8);
    let second = rx.recv_timeout(Duration::from_secs(10)).unwrap().unwrap();
    assert_eq!(sequence_of(&second.frame), 9);
    assert_eq!(rx.try_recv().unwrap(), None);
}

#[test]
fn inproc_recv_timeout_blocks_wakes_and_shares_the_queue() {
    let bus = InprocBus::new(MonotonicClock::shared());
    let tx = bus.handle();
    let rx = bus.handle();
    blocking_receive_contract(Arc::new(move |f| tx.try_send(f).unwrap()), &rx);
}

#[test]
fn inproc_recv_timeout_reports_an_overflow_once() {
    let bus = InprocBus::with_capacity(MonotonicClock::shared(), 2);
    let tx = bus.handle();
    let rx = bus.handle();
    for i in 0..5 {
        tx.try_send(numbered(i)).unwrap();
    }
    match rx.recv_timeout(Duration::from_millis(10)) {
        Err(Error::RxOverflow { dropped }) => assert_eq!(dropped, 3),
        other => panic!("expected the overflow, got {other:?}"),
    }
    assert_eq!(
        sequence_of(&rx.recv_timeout(Duration::ZERO).unwrap().unwrap().frame),
        0
    );
}

#[test]
fn tcp_recv_timeout_blocks_wakes_and_shares_the_queue_and_sees_a_lost_server() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (bus, server, port) = rt.block_on(server());
    let c = rt.block_on(client(port));
    let local = bus.handle();
    blocking_receive_contract(Arc::new(move |f| local.try_send(f).unwrap()), &c);
    // The server goes away while the client is blocked: the wait ends with Closed, not a hang.
    let dropper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(20));
        drop(server);
    });
    let e = c
        .recv_timeout(Duration::from_secs(10))
        .expect_err("server gone");
    assert!(matches!(e, Error::Closed(_)), "{e}");
    dropper.join().unwrap();
}

#[test]
fn inproc_burst_arrives_whole_in_order_filtered_and_counted() {
    let bus = InprocBus::with_capacity(MonotonicClock::shared(), 8);
    let tx = bus.handle();
    let rx = Arc::new(bus.handle());
    let own = bus.handle_with(true);
    rx.set_filters(&[IdFilter::masked(CanId::Standard(0x100), 0x700)])
        .unwrap();
    // A receiver blocked before the burst finds the whole burst queued once it wakes.
    let rx2 = rx.clone();
    let waiter = std::thread::spawn(move || {
        let first = rx2.recv_timeout(Duration::from_secs(10)).unwrap().unwrap();
        let mut rest = Vec::new();
        while let Some(f) = rx2.try_recv().unwrap() {
            rest.push(f);
        }
        (first, rest)
    });
    std::thread::sleep(Duration::from_millis(30));
    let burst: Vec<CanFrame> = (0..6u8)
        .map(|i| {
            // ids 0x100.. pass the filter, 0x300.. do not
            let id = if i % 3 == 2 { 0x300 } else { 0x100 } + u16::from(i);
            CanFrame::new(CanId::Standard(id), &[i]).unwrap()
        })
        .collect();
    tx.try_send_burst(&burst).unwrap();
    let (first, rest) = waiter.join().unwrap();
    let got: Vec<u8> = std::iter::once(&first)
        .chain(&rest)
        .map(|f| f.frame.data()[0])
        .collect();
    assert_eq!(
        got,
        [0, 1, 3, 4],
        "the accepted frames, in order, all there at the wake-up"
    );
    let mut last = Duration::ZERO;
    for f in std::iter::once(&first).chain(&rest) {
        assert!(f.timestamp >= last, "timestamps never decrease in a burst");
        last = f.timestamp;
    }
    // Every other handle (and an own-receiving one) gets the burst; the sender counts it.
    let mut own_got = 0;
    while own.try_recv().unwrap().is_some() {
        own_got += 1;
    }
    assert_eq!(own_got, 6);
    assert_eq!(tx.status().tx_frames, 6);
    // Overflow inside a burst: counted and reported, never silent.
    let big: Vec<CanFrame> = (0..12u32).map(numbered).collect();
    tx.try_send_burst(&big).unwrap();
    match own.try_recv() {
        Err(Error::RxOverflow { dropped }) => assert_eq!(dropped, 4),
        other => panic!("expected an overflow of 4, got {other:?}"),
    }
    assert_eq!(own.status().rx_overflows, 4);
    // A burst longer than one delivery piece keeps its order.
    let bus = InprocBus::new(MonotonicClock::shared());
    let (a, b) = (bus.handle(), bus.handle());
    let long: Vec<CanFrame> = (0..100u32).map(numbered).collect();
    a.try_send_burst(&long).unwrap();
    for i in 0..100u32 {
        assert_eq!(sequence_of(&b.try_recv().unwrap().unwrap().frame), i);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_burst_is_sent_frame_by_frame_and_a_closed_link_says_how_far_it_got() {
    let (bus, server, port) = server().await;
    let c = client(port).await;
    let local = bus.handle();
    let burst: Vec<CanFrame> = (0..5u32).map(numbered).collect();
    c.try_send_burst(&burst).unwrap();
    for i in 0..5u32 {
        let rx = tokio::time::timeout(Duration::from_secs(10), local.recv())
            .await
            .unwrap()
            .unwrap();
        assert_eq!(sequence_of(&rx.frame), i);
    }
    drop(server);
    // Wait until the client has seen the loss, then a burst fails at its first frame.
    let e = tokio::time::timeout(Duration::from_secs(10), c.recv())
        .await
        .unwrap()
        .expect_err("server gone");
    assert!(matches!(e, Error::Closed(_)), "{e}");
    match c.try_send_burst(&burst) {
        Err((0, Error::Closed(_))) => {}
        other => panic!("expected (0, Closed), got {other:?}"),
    }
}
