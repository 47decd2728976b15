//! Idle or hostile TCP peers cannot lock real clients out of the socketcand server (issue 13,
//! item 9): 1,000 clients connect and never read or write; the server keeps at most
//! `MAX_CLIENTS` of them (so it cannot run out of file descriptors), and socketcand clients that
//! connect afterwards still join and exchange frames; clients that opened the bus keep their
//! place while more idle peers come; an idle client is closed after the handshake timeout.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use tokio::io::AsyncReadExt;
use tokio::net::TcpStream;
use wipcar_drivers::socketcand::server::{HANDSHAKE_TIMEOUT, MAX_CLIENTS, ServerStats};
use wipcar_drivers::{
    CanBus, CanFrame, CanId, InprocBus, MonotonicClock, SocketcandClient, SocketcandServer,
};

const IDLE: usize = 1000;

/// Raises the soft RLIMIT_NOFILE to the hard limit when `need` descriptors do not fit, or fails
/// saying so (this process holds both ends: 1,000 idle sockets and the server's).
fn descriptors_for(need: u64) {
    use nix::sys::resource::{Resource, getrlimit, setrlimit};
    let (soft, hard) = getrlimit(Resource::RLIMIT_NOFILE).unwrap();
    if soft >= need {
        return;
    }
    assert!(
        hard >= need,
        "this test needs {need} file descriptors; the hard limit is {hard} (raise it: ulimit -Hn)"
    );
    setrlimit(Resource::RLIMIT_NOFILE, hard, hard).unwrap();
}

async fn stats_reach(
    server: &SocketcandServer,
    cond: impl Fn(&ServerStats) -> bool,
) -> ServerStats {
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        let st = server.stats();
        if cond(&st) || Instant::now() > end {
            return st;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

async fn joined(port: u16) -> (SocketcandClient, Duration) {
    let t0 = Instant::now();
    let c = SocketcandClient::connect("127.0.0.1", port, "can0", MonotonicClock::shared())
        .await
        .unwrap();
    (c, t0.elapsed())
}

/// A frame from `a` reaches `b` unchanged, and one from `b` reaches `a`.
async fn exchange(a: &SocketcandClient, b: &SocketcandClient, tag: u8) {
    for (tx, rx, id) in [(a, b, 0x123), (b, a, 0x321)] {
        let f = CanFrame::new(CanId::Standard(id), &[tag, 0xA5]).unwrap();
        tx.send(f).await.unwrap();
        let got = tokio::time::timeout(Duration::from_secs(10), rx.recv())
            .await
            .expect("the frame arrives")
            .unwrap();
        assert_eq!(got.frame, f);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_thousand_idle_clients_do_not_lock_out_real_ones() {
    descriptors_for(IDLE as u64 + 2 * MAX_CLIENTS as u64 + 100);
    let bus = InprocBus::new(MonotonicClock::shared());
    let server = SocketcandServer::bind("127.0.0.1:0", bus, "can0")
        .await
        .unwrap();
    let port = server.local_addr().port();
    let mut idle = Vec::with_capacity(IDLE);
    for _ in 0..IDLE {
        idle.push(TcpStream::connect(("127.0.0.1", port)).await.unwrap());
    }
    let evicted = (IDLE - MAX_CLIENTS) as u64;
    let st = stats_reach(&server, |s| {
        s.evicted == evicted && s.connected == MAX_CLIENTS
    })
    .await;
    assert_eq!((st.connected, st.evicted), (MAX_CLIENTS, evicted), "{st:?}");

    let (a, ta) = joined(port).await;
    let (b, tb) = joined(port).await;
    println!("joined behind {IDLE} idle clients in {ta:?} and {tb:?}");
    exchange(&a, &b, 1).await;
    let st = stats_reach(&server, |s| s.evicted == evicted + 2).await;
    assert_eq!(
        (st.connected, st.evicted),
        (MAX_CLIENTS, evicted + 2),
        "{st:?}"
    );
    // The oldest idle connection was closed by the server; the newest is still open.
    let mut buf = [0u8; 64];
    let first = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            match idle[0].read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
        }
    })
    .await;
    assert!(first.is_ok(), "the oldest idle client was closed");
    let n = tokio::time::timeout(Duration::from_secs(5), idle[IDLE - 1].read(&mut buf))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(
        &buf[..n],
        b"< hi >",
        "the newest idle client is still served"
    );

    // More idle peers: the two clients that opened the bus keep their place.
    for _ in 0..2 * MAX_CLIENTS {
        idle.push(TcpStream::connect(("127.0.0.1", port)).await.unwrap());
    }
    let want = evicted + 2 + 2 * MAX_CLIENTS as u64;
    let st = stats_reach(&server, |s| s.evicted == want).await;
    assert_eq!(st.evicted, want, "{st:?}");
    exchange(&a, &b, 2).await;
    assert_eq!(server.stats().stalled, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_never_opens_the_bus_is_closed_after_the_handshake_timeout() {
    let bus = InprocBus::new(MonotonicClock::shared());
    let server = SocketcandServer::bind("127.0.0.1:0", bus, "can0")
        .await
        .unwrap();
    let mut s = TcpStream::connect(server.local_addr()).await.unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 64];
    let closed = tokio::time::timeout(HANDSHAKE_TIMEOUT + Duration::from_secs(5), async {
        loop {
            match s.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => got.extend_from_slice(&buf[..n]),
            }
        }
    })
    .await;
    assert!(closed.is_ok(), "the idle client was closed");
    assert_eq!(got, b"< hi >");
    // The count drops when the client's task has ended, just after its socket closed.
    let st = stats_reach(&server, |s| s.connected == 0).await;
    assert_eq!((st.handshake_timeouts, st.connected), (1, 0), "{st:?}");
}
