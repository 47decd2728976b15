//! socketcand server: exposes an [`InprocBus`] over TCP so other processes (our client,
//! python-can's `socketcand` interface, any socketcand client) join the bus.
//!
//! Supported: the handshake (`< hi >`, `< open BUS >` -> `< ok >`), `< rawmode >`,
//! `< bcmmode >`, `< echo >` and `< send ... >` (in both modes). In raw mode every frame on the
//! bus except the client's own is forwarded as `< frame ID SECS.USECS DATA >`, timestamped with
//! the bus clock. BCM jobs (`add`, `subscribe`, `filter`, ...) are answered with
//! `< error ... >`. When a client's queue overflows (it reads too slowly), the loss is reported
//! to it as a controller-problem error frame `< error 004 SECS.USECS >` and logged.
//!
//! Idle or hostile peers cannot lock real clients out nor exhaust the process's file
//! descriptors: at most [`MAX_CLIENTS`] are served at once, and a new connection is never
//! refused: when the server is full, the client silent longest is closed to make room (clients
//! that never opened the bus go first, oldest connection first; then the one whose last message
//! is oldest). A client that has not opened the bus within [`HANDSHAKE_TIMEOUT`] is closed, and
//! so is one whose socket takes no data for [`WRITE_STALL`] (it stopped reading). Each is
//! counted in [`ServerStats`].

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::{TcpListener, TcpStream};
use tokio::task::{JoinHandle, JoinSet};
use tokio::time::Instant;

use super::proto::{self, ClientMessage, MessageSplitter};
use crate::Error;
use crate::bus::CanBus;
use crate::frame::IdFilter;
use crate::inproc::{InprocBus, InprocHandle};
use crate::state::err;

/// Most clients served at once. Each holds a socket (a file descriptor) and about 128 KiB of
/// buffers; a real bus has a handful of clients (the gateway, a logger, a test tool).
pub const MAX_CLIENTS: usize = 64;
/// A client that has not opened the bus (`< open BUS >`) this long after connecting is closed.
/// Real clients send the handshake at once.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
/// A client whose socket takes no data for this long (its peer stopped reading and the socket
/// buffer is full) is closed.
pub const WRITE_STALL: Duration = Duration::from_secs(10);

/// What the server has done with its clients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServerStats {
    /// Clients connected now.
    pub connected: usize,
    /// Clients closed to make room for a new one ([`MAX_CLIENTS`] were connected).
    pub evicted: u64,
    /// Clients closed because they had not opened the bus within [`HANDSHAKE_TIMEOUT`].
    pub handshake_timeouts: u64,
    /// Clients closed because their socket took no data for [`WRITE_STALL`].
    pub stalled: u64,
    /// CAN FD frames of the bus not forwarded to a client (socketcand's protocol carries only
    /// classic frames), summed over clients.
    pub fd_not_forwarded: u64,
}

#[derive(Debug, Default)]
struct Counters {
    connected: AtomicUsize,
    evicted: AtomicU64,
    handshake_timeouts: AtomicU64,
    stalled: AtomicU64,
    fd_not_forwarded: AtomicU64,
}

/// A running socketcand server. Dropping it stops the server and closes its connections.
#[derive(Debug)]
pub struct SocketcandServer {
    local_addr: SocketAddr,
    counters: Arc<Counters>,
    task: JoinHandle<()>,
}

impl Drop for SocketcandServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl SocketcandServer {
    /// Listen on `addr` (e.g. `127.0.0.1:0` for a free port) and serve `bus` under the name
    /// `bus_name` (what clients pass to `< open ... >`).
    pub async fn bind(addr: &str, bus: InprocBus, bus_name: &str) -> Result<Self, Error> {
        let listener = TcpListener::bind(addr)
            .await
            .map_err(|e| Error::io(format!("socketcand server: bind {addr}"), e))?;
        let local_addr = listener
            .local_addr()
            .map_err(|e| Error::io("socketcand server: local address", e))?;
        let counters = Arc::new(Counters::default());
        let task = tokio::spawn(accept_loop(
            listener,
            bus,
            bus_name.to_string(),
            counters.clone(),
        ));
        tracing::info!(%local_addr, bus_name, "socketcand server listening");
        Ok(SocketcandServer {
            local_addr,
            counters,
            task,
        })
    }

    /// The address actually bound (with the port chosen by the OS for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Clients connected right now.
    pub fn connected_clients(&self) -> usize {
        self.counters.connected.load(Ordering::Acquire)
    }

    /// The client counters now.
    pub fn stats(&self) -> ServerStats {
        let c = &self.counters;
        ServerStats {
            connected: c.connected.load(Ordering::Acquire),
            evicted: c.evicted.load(Ordering::Relaxed),
            handshake_timeouts: c.handshake_timeouts.load(Ordering::Relaxed),
            stalled: c.stalled.load(Ordering::Relaxed),
            fd_not_forwarded: c.fd_not_forwarded.load(Ordering::Relaxed),
        }
    }
}

/// What a client's task tells the accept loop about it, for choosing whom to evict.
#[derive(Debug)]
struct Activity {
    /// The accept loop's start.
    epoch: Instant,
    /// Whether the client has opened the bus.
    opened: AtomicBool,
    /// Milliseconds from `epoch` to the last message received (or the connection).
    last_ms: AtomicU64,
    /// The connection's number (0, 1, ...): the order of connections, exact even when many
    /// arrive within one millisecond.
    seq: u64,
}

impl Activity {
    fn new(epoch: Instant, seq: u64) -> Activity {
        let a = Activity {
            epoch,
            opened: AtomicBool::new(false),
            last_ms: AtomicU64::new(0),
            seq,
        };
        a.heard();
        a
    }

    fn heard(&self) {
        let ms = u64::try_from(self.epoch.elapsed().as_millis()).unwrap_or(u64::MAX);
        self.last_ms.store(ms, Ordering::Relaxed);
    }

    /// Eviction order, smallest first: clients that never opened the bus, oldest connection
    /// first (whatever else they sent), then the one whose last message is oldest (ties:
    /// oldest connection first).
    fn eviction_rank(&self) -> (bool, u64, u64) {
        if self.opened.load(Ordering::Relaxed) {
            (true, self.last_ms.load(Ordering::Relaxed), self.seq)
        } else {
            (false, 0, self.seq)
        }
    }
}

/// One connected client, as the accept loop sees it.
struct Client {
    peer: SocketAddr,
    activity: Arc<Activity>,
    abort: tokio::task::AbortHandle,
}

/// Which client to close to make room: the smallest [`Activity::eviction_rank`].
fn eviction_victim(clients: &HashMap<tokio::task::Id, Client>) -> Option<tokio::task::Id> {
    clients
        .iter()
        .min_by_key(|(_, c)| c.activity.eviction_rank())
        .map(|(id, _)| *id)
}

/// Decrements the connected count when a client's task ends, also when it is aborted.
struct ConnectedGuard(Arc<Counters>);

impl Drop for ConnectedGuard {
    fn drop(&mut self) {
        self.0.connected.fetch_sub(1, Ordering::AcqRel);
    }
}

async fn accept_loop(listener: TcpListener, bus: InprocBus, name: String, counters: Arc<Counters>) {
    let epoch = Instant::now();
    let mut conns = JoinSet::new();
    let mut clients: HashMap<tokio::task::Id, Client> = HashMap::new();
    let mut next_seq = 0u64;
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    while clients.len() >= MAX_CLIENTS {
                        let Some(id) = eviction_victim(&clients) else { break };
                        if let Some(old) = clients.remove(&id) {
                            old.abort.abort();
                            counters.evicted.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!(
                                evicted = %old.peer,
                                new = %peer,
                                "socketcand client closed to make room ({MAX_CLIENTS} connected; it was silent longest)"
                            );
                        }
                    }
                    let bus = bus.clone();
                    let name = name.clone();
                    let activity = Arc::new(Activity::new(epoch, next_seq));
                    next_seq += 1;
                    let act = activity.clone();
                    counters.connected.fetch_add(1, Ordering::AcqRel);
                    let guard = ConnectedGuard(counters.clone());
                    let c = counters.clone();
                    let abort = conns.spawn(async move {
                        let _guard = guard;
                        match serve(stream, peer, bus, &name, &act, &c).await {
                            Ok(()) => tracing::info!(%peer, "socketcand client left"),
                            Err(e) => tracing::warn!(%peer, error = %e, "socketcand client dropped"),
                        }
                    });
                    clients.insert(abort.id(), Client { peer, activity, abort });
                }
                Err(e) => {
                    tracing::warn!(error = %e, "socketcand server: accept failed");
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            },
            Some(done) = conns.join_next_with_id(), if !conns.is_empty() => {
                let id = match done {
                    Ok((id, ())) => id,
                    Err(e) => e.id(),
                };
                clients.remove(&id);
            }
        }
    }
}

/// How long frames wait after the `< ok >` that answers `< rawmode >` (see `serve`).
const RAW_MODE_GRACE: std::time::Duration = std::time::Duration::from_millis(100);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    NoBus,
    Bcm,
    Raw,
}

/// The state of one client's session: its mode, its bus handle once open, and the end of the
/// wait after entering raw mode.
struct Session<'a> {
    peer: SocketAddr,
    bus: &'a InprocBus,
    name: &'a str,
    mode: Mode,
    handle: Option<InprocHandle>,
    /// After the `< ok >` that answers `< rawmode >`, frames wait RAW_MODE_GRACE (queued, not
    /// lost): python-can's handshake reads that `< ok >` with one `recv` and fails if a frame
    /// came in the same read.
    hold_frames_until: Option<tokio::time::Instant>,
    counters: &'a Counters,
    /// Whether this client was told that FD frames are not forwarded.
    fd_warned: std::cell::Cell<bool>,
}

/// A client broke the protocol: the reply to send it before closing, and why.
struct Refusal {
    reply: String,
    error: Error,
}

impl Session<'_> {
    /// Answers one client message into `out`.
    fn answer(&mut self, msg: &str, out: &mut String) -> Result<Result<(), Refusal>, Error> {
        let peer = self.peer;
        match (self.mode, proto::parse_client(msg)) {
            (_, Err(e)) => {
                tracing::warn!(%peer, error = %e, "bad command from socketcand client");
                out.push_str("< error malformed command >");
            }
            (Mode::NoBus, Ok(ClientMessage::Open(bus_name))) => {
                if bus_name != self.name {
                    return Ok(Err(Refusal {
                        reply: format!("< error no such bus {bus_name} >"),
                        error: Error::Closed(format!(
                            "client {peer} asked for bus {bus_name:?}, this server has {:?}",
                            self.name
                        )),
                    }));
                }
                let h = self.bus.handle();
                // Nothing is forwarded before raw mode.
                h.set_filters(&[])?;
                self.handle = Some(h);
                self.mode = Mode::Bcm;
                out.push_str("< ok >");
            }
            (Mode::NoBus, Ok(ClientMessage::Echo)) => out.push_str("< echo >"),
            (Mode::NoBus, Ok(_)) => {
                return Ok(Err(Refusal {
                    reply: "< error open a bus first >".to_owned(),
                    error: Error::Closed(format!("client {peer} sent a command before open")),
                }));
            }
            (_, Ok(ClientMessage::Echo)) => out.push_str("< echo >"),
            (_, Ok(ClientMessage::RawMode)) => {
                if let Some(h) = &self.handle {
                    h.set_filters(&[IdFilter::ACCEPT_ALL])?;
                }
                self.mode = Mode::Raw;
                out.push_str("< ok >");
                self.hold_frames_until = Some(tokio::time::Instant::now() + RAW_MODE_GRACE);
            }
            (_, Ok(ClientMessage::BcmMode)) => {
                if let Some(h) = &self.handle {
                    h.set_filters(&[])?;
                    // frames queued before the switch are not forwarded
                    while let Ok(Some(_)) = h.try_recv() {}
                }
                self.mode = Mode::Bcm;
                out.push_str("< ok >");
            }
            (_, Ok(ClientMessage::Send(frame))) => {
                if let Some(h) = &self.handle {
                    h.try_send(frame)?;
                }
            }
            (_, Ok(ClientMessage::Open(_))) => out.push_str("< error bus already open >"),
            (_, Ok(ClientMessage::Other(cmd))) => {
                tracing::debug!(%peer, %cmd, "unsupported socketcand command");
                out.push_str("< error unsupported command >");
            }
        }
        Ok(Ok(()))
    }

    /// Writes `first` and what else the handle holds (at most 1024 frames) into `out` as
    /// `< frame ... >` messages; a loss is reported as an error frame.
    fn frames(
        &self,
        h: &InprocHandle,
        first: Result<crate::RxFrame, Error>,
        out: &mut String,
    ) -> Result<(), Error> {
        out.clear();
        let mut next = Some(first);
        let mut n = 0;
        while let Some(item) = next.take() {
            match item {
                Ok(rx) if rx.frame.is_fd() => {
                    // The protocol has no FD frames: counted, and said once per client.
                    let before = self
                        .counters
                        .fd_not_forwarded
                        .fetch_add(1, Ordering::Relaxed);
                    if !self.fd_warned.replace(true) {
                        let peer = self.peer;
                        tracing::warn!(%peer, id = %rx.frame.id(), total = before + 1,
                            "socketcand carries only classic CAN: CAN FD frames are not forwarded to this client");
                    }
                }
                Ok(rx) => proto::write_frame(out, &rx.frame, rx.timestamp),
                Err(Error::RxOverflow { dropped }) => {
                    let peer = self.peer;
                    tracing::warn!(%peer, dropped, "socketcand client too slow: frames lost");
                    let t = self.bus.clock().now();
                    out.push_str(&format!(
                        "< error {:03X} {}.{:06} >",
                        err::CRTL,
                        t.as_secs(),
                        t.subsec_micros()
                    ));
                }
                Err(e) => return Err(e),
            }
            n += 1;
            if n < 1024 {
                next = h.try_recv().transpose();
            }
        }
        Ok(())
    }
}

/// Writes all of `bytes` to the client, or fails if its socket takes nothing for
/// [`WRITE_STALL`] (counted).
async fn send_all(
    write: &mut OwnedWriteHalf,
    bytes: &[u8],
    peer: SocketAddr,
    counters: &Counters,
) -> Result<(), Error> {
    match tokio::time::timeout(WRITE_STALL, write.write_all(bytes)).await {
        Ok(r) => r.map_err(|e| Error::io(format!("socketcand server, client {peer}: write"), e)),
        Err(_) => {
            counters.stalled.fetch_add(1, Ordering::Relaxed);
            Err(Error::Closed(format!(
                "client {peer} took no data for {WRITE_STALL:?}: closed"
            )))
        }
    }
}

async fn serve(
    stream: TcpStream,
    peer: SocketAddr,
    bus: InprocBus,
    name: &str,
    activity: &Activity,
    counters: &Counters,
) -> Result<(), Error> {
    let io = |what: &str| {
        let what = format!("socketcand server, client {peer}: {what}");
        move |e| Error::io(what, e)
    };
    stream.set_nodelay(true).map_err(io("TCP_NODELAY"))?;
    let handshake_deadline = Instant::now() + HANDSHAKE_TIMEOUT;
    let (mut read, mut write) = stream.into_split();
    send_all(&mut write, b"< hi >", peer, counters).await?;
    let mut split = MessageSplitter::new();
    let mut session = Session {
        peer,
        bus: &bus,
        name,
        mode: Mode::NoBus,
        handle: None,
        hold_frames_until: None,
        counters,
        fd_warned: std::cell::Cell::new(false),
    };
    let mut buf = vec![0u8; 64 * 1024];
    let mut out = String::with_capacity(64 * 1024);
    loop {
        // Answer every complete command.
        out.clear();
        loop {
            let msg = match split.next_message() {
                Ok(Some(m)) => m,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(%peer, error = %e, "bad data from socketcand client");
                    out.push_str("< error malformed message >");
                    continue;
                }
            };
            activity.heard();
            if let Err(refusal) = session.answer(msg, &mut out)? {
                send_all(&mut write, refusal.reply.as_bytes(), peer, counters).await?;
                return Err(refusal.error);
            }
            if session.mode != Mode::NoBus {
                activity.opened.store(true, Ordering::Relaxed);
            }
        }
        if !out.is_empty() {
            send_all(&mut write, out.as_bytes(), peer, counters).await?;
        }
        if let Some(t) = session.hold_frames_until.take() {
            tokio::time::sleep_until(t).await;
        }

        let raw_handle = session
            .handle
            .as_ref()
            .filter(|_| session.mode == Mode::Raw);
        tokio::select! {
            n = read.read(&mut buf) => {
                let n = n.map_err(io("read"))?;
                if n == 0 {
                    return Ok(());
                }
                split.extend(&buf[..n]);
            }
            first = async { match raw_handle { Some(h) => h.recv().await, None => std::future::pending().await } } => {
                let h = raw_handle.ok_or_else(|| Error::Closed("no handle".into()))?;
                session.frames(h, first, &mut out)?;
                send_all(&mut write, out.as_bytes(), peer, counters).await?;
            }
            _ = tokio::time::sleep_until(handshake_deadline), if session.mode == Mode::NoBus => {
                counters.handshake_timeouts.fetch_add(1, Ordering::Relaxed);
                return Err(Error::Closed(format!(
                    "client {peer} did not open the bus within {HANDSHAKE_TIMEOUT:?}: closed"
                )));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[tokio::test]
    async fn clients_are_evicted_never_opened_first_then_silent_longest() {
        let epoch = Instant::now();
        let mut tasks = JoinSet::new();
        let mut clients = HashMap::new();
        // (connection number, opened the bus, last message at ms)
        let shapes = [
            (0, true, 500),
            (1, false, 900),
            (2, false, 100),
            (3, true, 200),
            (4, true, 200),
        ];
        let mut ids = Vec::new();
        for (seq, opened, last) in shapes {
            let abort = tasks.spawn(std::future::pending::<()>());
            ids.push(abort.id());
            let activity = Arc::new(Activity::new(epoch, seq));
            activity.opened.store(opened, Ordering::Relaxed);
            activity.last_ms.store(last, Ordering::Relaxed);
            let peer: SocketAddr = "127.0.0.1:1".parse().unwrap();
            clients.insert(
                abort.id(),
                Client {
                    peer,
                    activity,
                    abort,
                },
            );
        }
        let order: Vec<_> = std::iter::from_fn(|| {
            let id = eviction_victim(&clients)?;
            clients.remove(&id);
            Some(id)
        })
        .collect();
        // Never opened, by connection (what they sent does not count); then opened, by the age
        // of their last message, a tie going to the older connection.
        assert_eq!(order, vec![ids[1], ids[2], ids[3], ids[4], ids[0]]);
        tasks.abort_all();
    }
}
