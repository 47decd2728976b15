//! The transports: one tokio task per link (per TCP client), all fed by one broadcast queue of
//! outgoing frames, all feeding one queue of received frames. A link that cannot keep up lags
//! behind the broadcast queue and loses the oldest frames (counted in [`LinkCounters`]); nothing
//! upstream ever waits for a link.
//!
//! A `tcpin` endpoint serves at most [`MAX_CLIENTS`] clients. Idle or hostile peers must not
//! lock a real ground station out, so a new connection is never refused: when the endpoint is
//! full, the client that has gone longest without sending a valid MAVLink frame is closed to make
//! room (clients that never sent one go first, oldest connection first; a ground station sends a
//! HEARTBEAT every second, so it is the last to go). A client whose socket has not taken a single
//! frame for [`WRITE_STALL`] (it stopped reading) is closed as well. Both are counted
//! ([`LinkCounters::tcp_evicted`], [`LinkCounters::tcp_stalled`]). A peer that keeps sending
//! valid frames cannot be told from a ground station at this layer: against such peers use a
//! signing key and a firewall.

use std::collections::HashMap;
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

/// Most TCP clients served at once per `tcpin` endpoint (and UDP peers per `udpin`); one more
/// connection closes the client silent longest (see the module documentation).
pub const MAX_CLIENTS: usize = 16;
/// A `tcpin` client whose socket takes no frame for this long (its peer stopped reading and the
/// socket buffer is full) is closed. A live ground station reads continuously, so 10 s of no
/// progress at all means the peer is gone or hung.
pub const WRITE_STALL: Duration = Duration::from_secs(10);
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
    /// TCP clients closed to make room for a new one ([`MAX_CLIENTS`] were connected).
    pub tcp_evicted: AtomicU64,
    /// TCP clients closed because their socket took no frame for [`WRITE_STALL`].
    pub tcp_stalled: AtomicU64,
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

/// Hands every complete frame of `parser` to the service; `false` when the service is gone.
/// `heard` is called once per valid frame (a TCP client's activity, see [`Activity`]).
async fn deliver(
    ctx: &LinkContext,
    link: usize,
    parser: &mut FrameParser,
    heard: &mut impl FnMut(),
) -> bool {
    while let Some(frame) = parser.next_frame() {
        heard();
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
            // A radio has no peer to evict and may legitimately block on flow control.
            tasks.spawn(stream_task(port, rx, link, ctx.clone(), None, || ()));
            Ok(None)
        }
    }
}

/// Whether `ep` can be opened now, without sending anything: a listening endpoint (`udpin`,
/// `tcpin`) is bound for a moment and released, a serial device must exist; a `udpout` needs
/// only an ephemeral port. `check` runs this so that it passes only configurations whose links
/// `run` can open ([`open`] fails the same way); the error text is [`LinkError`]'s.
pub fn probe(ep: &Endpoint) -> Result<(), LinkError> {
    let fail = |source| LinkError {
        endpoint: ep.to_string(),
        source,
    };
    match ep {
        Endpoint::UdpOut(_) => Ok(()),
        Endpoint::UdpIn(bind) => std::net::UdpSocket::bind(bind).map(drop).map_err(fail),
        Endpoint::TcpIn(bind) => std::net::TcpListener::bind(bind).map(drop).map_err(fail),
        // Opening a tty can reset what is attached (DTR): only its existence is checked. The
        // text is worded as tokio-serial's in `open` ("No such file or directory").
        Endpoint::Serial { device, .. } => std::fs::metadata(device).map(drop).map_err(|e| {
            let text = e.to_string();
            let text = text.split(" (os error").next().unwrap_or(&text).to_string();
            fail(std::io::Error::other(text))
        }),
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
                if !deliver(&ctx, link, &mut parser, &mut || ()).await {
                    return;
                }
            }
        }
    }
}

/// When a `tcpin` client last sent a valid MAVLink frame, written by its task and read by the
/// listener when it must choose whom to evict.
struct Activity {
    /// The listener's start.
    epoch: Instant,
    /// Milliseconds from `epoch` to the last valid frame, plus one; 0 = none yet.
    last_valid_ms: AtomicU64,
}

impl Activity {
    fn heard(&self) {
        let ms = u64::try_from(self.epoch.elapsed().as_millis()).unwrap_or(u64::MAX - 1);
        self.last_valid_ms.store(ms + 1, Ordering::Relaxed);
    }
}

/// One connected `tcpin` client, as the listener sees it.
struct Client {
    peer: SocketAddr,
    /// The connection's number on this endpoint (0, 1, ...): the order of connections, exact
    /// even when many arrive within one millisecond.
    seq: u64,
    activity: Arc<Activity>,
    abort: tokio::task::AbortHandle,
}

impl Client {
    /// Eviction order, smallest first: clients that never sent a valid frame (oldest
    /// connection first), then the one whose last valid frame is oldest (ties: oldest
    /// connection first).
    fn eviction_rank(&self) -> (bool, u64, u64) {
        match self.activity.last_valid_ms.load(Ordering::Relaxed) {
            0 => (false, 0, self.seq),
            t => (true, t - 1, self.seq),
        }
    }
}

/// Which client to close to make room: the smallest [`Client::eviction_rank`].
fn eviction_victim(clients: &HashMap<tokio::task::Id, Client>) -> Option<tokio::task::Id> {
    clients
        .iter()
        .min_by_key(|(_, c)| c.eviction_rank())
        .map(|(id, _)| *id)
}

/// Decrements [`LinkCounters::tcp_clients`] when a client's task ends, also when it is aborted.
struct ClientGuard(Arc<LinkCounters>);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.tcp_clients.fetch_sub(1, Ordering::Relaxed);
    }
}

async fn tcp_listener(listener: TcpListener, link: usize, ctx: LinkContext) {
    let epoch = Instant::now();
    let mut tasks = JoinSet::new();
    let mut clients: HashMap<tokio::task::Id, Client> = HashMap::new();
    let mut next_seq = 0u64;
    loop {
        tokio::select! {
            r = listener.accept() => {
                let (stream, peer) = match r {
                    Ok(c) => c,
                    Err(e) => {
                        // Out of file descriptors or similar: do not spin on the error.
                        tracing::warn!(error = %e, "MAVLink TCP accept failed");
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                };
                while clients.len() >= MAX_CLIENTS {
                    let Some(id) = eviction_victim(&clients) else { break };
                    if let Some(old) = clients.remove(&id) {
                        old.abort.abort();
                        count(&ctx.counters.tcp_evicted, 1);
                        tracing::warn!(
                            evicted = %old.peer,
                            new = %peer,
                            "MAVLink TCP client closed to make room ({MAX_CLIENTS} connected; it was silent longest)"
                        );
                    }
                }
                let _ = stream.set_nodelay(true);
                tracing::info!(%peer, "MAVLink TCP client connected");
                let rx = ctx.out.subscribe();
                let ctx2 = ctx.clone();
                count(&ctx.counters.tcp_clients, 1);
                let activity = Arc::new(Activity {
                    epoch,
                    last_valid_ms: AtomicU64::new(0),
                });
                let act = activity.clone();
                let guard = ClientGuard(ctx.counters.clone());
                let abort = tasks.spawn(async move {
                    let _guard = guard;
                    stream_task(stream, rx, link, ctx2, Some(WRITE_STALL), move || act.heard())
                        .await;
                    tracing::info!(%peer, "MAVLink TCP client gone");
                });
                clients.insert(abort.id(), Client { peer, seq: next_seq, activity, abort });
                next_seq += 1;
            }
            Some(done) = tasks.join_next_with_id(), if !tasks.is_empty() => {
                let id = match done {
                    Ok((id, ())) => id,
                    Err(e) => e.id(),
                };
                clients.remove(&id);
            }
        }
    }
}

/// A byte stream (TCP client, serial port): reader and writer run side by side; the link ends
/// when either side fails, or when one frame cannot be written within `stall` (when given).
/// `heard` is called for each valid frame received.
async fn stream_task<S: AsyncRead + AsyncWrite + Send + 'static>(
    stream: S,
    mut rx: broadcast::Receiver<Arc<[u8]>>,
    link: usize,
    ctx: LinkContext,
    stall: Option<Duration>,
    mut heard: impl FnMut() + Send,
) {
    let (mut rd, mut wr) = tokio::io::split(stream);
    let counters = ctx.counters.clone();
    let writer = async move {
        loop {
            match rx.recv().await {
                Ok(frame) => {
                    count(&counters.tx_frames, 1);
                    let written = match stall {
                        Some(limit) => tokio::time::timeout(limit, wr.write_all(&frame)).await,
                        None => Ok(wr.write_all(&frame).await),
                    };
                    match written {
                        Ok(Ok(())) => {}
                        Ok(Err(_)) => {
                            count(&counters.tx_errors, 1);
                            return;
                        }
                        Err(_) => {
                            count(&counters.tcp_stalled, 1);
                            tracing::warn!(
                                "MAVLink TCP client closed: it took no data for {limit:?}",
                                limit = stall.unwrap_or_default()
                            );
                            return;
                        }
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
                    if !deliver(&ctx, link, &mut parser, &mut heard).await {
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn context() -> (LinkContext, mpsc::Receiver<Inbound>) {
        let (out, _) = broadcast::channel(16);
        let (inbound, rx) = mpsc::channel(16);
        let ctx = LinkContext {
            out,
            inbound,
            counters: Arc::new(LinkCounters::default()),
        };
        (ctx, rx)
    }

    #[tokio::test]
    async fn the_client_silent_longest_is_the_one_evicted() {
        let epoch = Instant::now();
        let mut tasks = JoinSet::new();
        let mut clients = HashMap::new();
        // (connection number, last valid frame at ms: 0 = never, else t + 1)
        let shapes = [(1, 0), (2, 0), (0, 3_001), (3, 1_001), (4, 1_001)];
        let mut ids = Vec::new();
        for (seq, last) in shapes {
            let abort = tasks.spawn(std::future::pending::<()>());
            ids.push(abort.id());
            let activity = Arc::new(Activity {
                epoch,
                last_valid_ms: AtomicU64::new(last),
            });
            let peer: SocketAddr = "127.0.0.1:1".parse().unwrap();
            clients.insert(
                abort.id(),
                Client {
                    peer,
                    seq,
                    activity,
                    abort,
                },
            );
        }
        // Never heard from: the oldest connection (number 1) goes first, then number 2.
        let order: Vec<_> = std::iter::from_fn(|| {
            let id = eviction_victim(&clients)?;
            clients.remove(&id);
            Some(id)
        })
        .collect();
        // Then by the age of the last valid frame (1 s, a tie broken by the older connection,
        // then 3 s).
        assert_eq!(order, vec![ids[0], ids[1], ids[3], ids[4], ids[2]]);
        tasks.abort_all();
    }

    #[tokio::test]
    async fn a_peer_that_stops_reading_is_closed_and_counted() {
        let (ctx, _inbound) = context();
        // A 64-byte pipe whose far end is never read: the second frame cannot be written.
        let (near, _far) = tokio::io::duplex(64);
        let rx = ctx.out.subscribe();
        let counters = ctx.counters.clone();
        let out = ctx.out.clone();
        let task = tokio::spawn(stream_task(
            near,
            rx,
            0,
            ctx,
            Some(Duration::from_millis(50)),
            || (),
        ));
        for _ in 0..4 {
            out.send(Arc::from(vec![0u8; 100].into_boxed_slice()))
                .unwrap();
        }
        tokio::time::timeout(Duration::from_secs(10), task)
            .await
            .expect("the link ends once a frame could not be written")
            .unwrap();
        assert_eq!(counters.tcp_stalled.load(Ordering::Relaxed), 1);
        assert_eq!(counters.tx_errors.load(Ordering::Relaxed), 0);
    }
}
