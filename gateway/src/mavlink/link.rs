//! The transports: one tokio task per link (per TCP client), all fed by one broadcast queue of
//! outgoing frames, all feeding one queue of received frames. A link that cannot keep up lags
//! behind the broadcast queue and loses the oldest frames (counted in [`LinkCounters`]); nothing
//! upstream ever waits for a link.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use mavlink::MAVLinkMessageRaw;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::{broadcast, mpsc};
use tokio::task::JoinSet;

use super::endpoint::Endpoint;
use super::frame::FrameParser;

/// Most TCP clients served at once per `tcpin` endpoint (and UDP peers per `udpin`).
pub const MAX_CLIENTS: usize = 16;
/// A `udpin` peer silent this long stops receiving telemetry.
pub const PEER_EXPIRY: Duration = Duration::from_secs(30);

/// Link-layer counters, shared by every link task.
#[derive(Debug, Default)]
pub struct LinkCounters {
    /// Outgoing frames a link lost because it lagged (slow or blocked peer).
    pub tx_dropped: AtomicU64,
    /// Send errors (peer gone, network unreachable).
    pub tx_errors: AtomicU64,
    /// Frames handed to links for sending (per link).
    pub tx_frames: AtomicU64,
    /// Bytes received.
    pub rx_bytes: AtomicU64,
    /// TCP clients connected now.
    pub tcp_clients: AtomicU64,
    /// TCP clients refused because [`MAX_CLIENTS`] were connected.
    pub tcp_refused: AtomicU64,
}

/// A received frame and the link it came from.
pub struct Inbound {
    /// Index of the endpoint in the configuration.
    pub link: usize,
    /// The frame.
    pub frame: MAVLinkMessageRaw,
}

/// What the service needs to run links.
#[derive(Clone)]
pub struct LinkContext {
    /// Outgoing frames.
    pub out: broadcast::Sender<Arc<[u8]>>,
    /// Received frames.
    pub inbound: mpsc::Sender<Inbound>,
    /// Counters.
    pub counters: Arc<LinkCounters>,
}

/// Errors opening a link.
#[derive(Debug, thiserror::Error)]
#[error("MAVLink endpoint {endpoint}: {source}")]
pub struct LinkError {
    /// The endpoint.
    pub endpoint: String,
    /// Why it could not be opened.
    pub source: std::io::Error,
}

fn count(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

async fn deliver(ctx: &LinkContext, link: usize, parser: &mut FrameParser) -> bool {
    while let Some(frame) = parser.next_frame() {
        if ctx.inbound.send(Inbound { link, frame }).await.is_err() {
            return false;
        }
    }
    true
}

/// Open a link: bind/connect now (errors are reported here), serve it in tasks of `tasks`.
/// Returns the bound local address (useful with port 0).
pub async fn open(
    ep: &Endpoint,
    link: usize,
    ctx: &LinkContext,
    tasks: &mut JoinSet<()>,
) -> Result<Option<SocketAddr>, LinkError> {
    let fail = |source| LinkError {
        endpoint: ep.to_string(),
        source,
    };
    match ep {
        Endpoint::UdpOut(target) => {
            let local = match (target.ip().is_loopback(), target.ip()) {
                (true, IpAddr::V4(_)) => IpAddr::V4(Ipv4Addr::LOCALHOST),
                (true, IpAddr::V6(_)) => IpAddr::V6(Ipv6Addr::LOCALHOST),
                (false, IpAddr::V4(_)) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
                (false, IpAddr::V6(_)) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
            };
            let sock = UdpSocket::bind(SocketAddr::new(local, 0))
                .await
                .map_err(fail)?;
            let addr = sock.local_addr().ok();
            tasks.spawn(udp_task(sock, Some(*target), link, ctx.clone()));
            Ok(addr)
        }
        Endpoint::UdpIn(bind) => {
            let sock = UdpSocket::bind(bind).await.map_err(fail)?;
            let addr = sock.local_addr().ok();
            tasks.spawn(udp_task(sock, None, link, ctx.clone()));
            Ok(addr)
        }
        Endpoint::TcpIn(bind) => {
            let listener = TcpListener::bind(bind).await.map_err(fail)?;
            let addr = listener.local_addr().ok();
            tasks.spawn(tcp_listener(listener, link, ctx.clone()));
            Ok(addr)
        }
        Endpoint::Serial { device, baud } => {
            use tokio_serial::SerialPortBuilderExt;
            let port = tokio_serial::new(device, *baud)
                .open_native_async()
                .map_err(|e| fail(std::io::Error::other(e.to_string())))?;
            let rx = ctx.out.subscribe();
            tasks.spawn(stream_task(port, rx, link, ctx.clone()));
            Ok(None)
        }
    }
}

/// `udpout` (fixed `target`) or `udpin` (peers learnt from what they send).
async fn udp_task(sock: UdpSocket, target: Option<SocketAddr>, link: usize, ctx: LinkContext) {
    let mut rx = ctx.out.subscribe();
    let mut peers: Vec<(SocketAddr, Instant)> = Vec::new();
    let mut buf = vec![0u8; 65536];
    loop {
        tokio::select! {
            r = rx.recv() => match r {
                Ok(frame) => {
                    let now = Instant::now();
                    peers.retain(|(_, seen)| now.duration_since(*seen) < PEER_EXPIRY);
                    let dests = target.into_iter().chain(peers.iter().map(|p| p.0));
                    for d in dests {
                        count(&ctx.counters.tx_frames, 1);
                        // try_send_to: a full socket buffer drops the frame instead of waiting.
                        if sock.try_send_to(&frame, d).is_err() {
                            count(&ctx.counters.tx_errors, 1);
                        }
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => count(&ctx.counters.tx_dropped, n),
                Err(broadcast::error::RecvError::Closed) => return,
            },
            r = sock.recv_from(&mut buf) => {
                let Ok((n, from)) = r else { continue };
                count(&ctx.counters.rx_bytes, n as u64);
                match target {
                    Some(t) if t != from => continue, // udpout: only the ground station we send to
                    Some(_) => {}
                    None => {
                        if let Some(p) = peers.iter_mut().find(|p| p.0 == from) {
                            p.1 = Instant::now();
                        } else if peers.len() < MAX_CLIENTS {
                            peers.push((from, Instant::now()));
                        }
                    }
                }
                // Datagrams carry whole frames: a fresh parser per datagram keeps peers apart.
                let mut parser = FrameParser::default();
                parser.push(&buf[..n]);
                if !deliver(&ctx, link, &mut parser).await {
                    return;
                }
            }
        }
    }
}

async fn tcp_listener(listener: TcpListener, link: usize, ctx: LinkContext) {
    let mut clients = JoinSet::new();
    loop {
        tokio::select! {
            r = listener.accept() => {
                let Ok((stream, peer)) = r else { continue };
                if clients.len() >= MAX_CLIENTS {
                    count(&ctx.counters.tcp_refused, 1);
                    tracing::warn!(%peer, "MAVLink TCP client refused: {MAX_CLIENTS} connected");
                    continue;
                }
                let _ = stream.set_nodelay(true);
                tracing::info!(%peer, "MAVLink TCP client connected");
                let rx = ctx.out.subscribe();
                let ctx2 = ctx.clone();
                count(&ctx.counters.tcp_clients, 1);
                clients.spawn(async move {
                    stream_task(stream, rx, link, ctx2.clone()).await;
                    ctx2.counters.tcp_clients.fetch_sub(1, Ordering::Relaxed);
                    tracing::info!(%peer, "MAVLink TCP client gone");
                });
            }
            Some(_) = clients.join_next(), if !clients.is_empty() => {}
        }
    }
}

/// A byte stream (TCP client, serial port): reader and writer run side by side; the link ends
/// when either side fails.
async fn stream_task<S: AsyncRead + AsyncWrite + Send + 'static>(
    stream: S,
    mut rx: broadcast::Receiver<Arc<[u8]>>,
    link: usize,
    ctx: LinkContext,
) {
    let (mut rd, mut wr) = tokio::io::split(stream);
    let counters = ctx.counters.clone();
    let writer = async move {
        loop {
            match rx.recv().await {
                Ok(frame) => {
                    count(&counters.tx_frames, 1);
                    if wr.write_all(&frame).await.is_err() {
                        count(&counters.tx_errors, 1);
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => count(&counters.tx_dropped, n),
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    };
    let reader = async {
        let mut parser = FrameParser::default();
        let mut buf = vec![0u8; 4096];
        loop {
            match rd.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    count(&ctx.counters.rx_bytes, n as u64);
                    parser.push(&buf[..n]);
                    if !deliver(&ctx, link, &mut parser).await {
                        return;
                    }
                }
            }
        }
    };
    tokio::select! {
        _ = writer => {}
        _ = reader => {}
    }
}
