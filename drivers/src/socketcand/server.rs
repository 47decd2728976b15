//! socketcand server: exposes an [`InprocBus`] over TCP so other processes (our client,
//! python-can's `socketcand` interface, any socketcand client) join the bus.
//!
//! Supported: the handshake (`< hi >`, `< open BUS >` -> `< ok >`), `< rawmode >`,
//! `< bcmmode >`, `< echo >` and `< send ... >` (in both modes). In raw mode every frame on the
//! bus except the client's own is forwarded as `< frame ID SECS.USECS DATA >`, timestamped with
//! the bus clock. BCM jobs (`add`, `subscribe`, `filter`, ...) are answered with
//! `< error ... >`. When a client's queue overflows (it reads too slowly), the loss is reported
//! to it as a controller-problem error frame `< error 004 SECS.USECS >` and logged.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::task::{JoinHandle, JoinSet};

use super::proto::{self, ClientMessage, MessageSplitter};
use crate::Error;
use crate::bus::CanBus;
use crate::frame::IdFilter;
use crate::inproc::{InprocBus, InprocHandle};
use crate::state::err;

/// A running socketcand server. Dropping it stops the server and closes its connections.
#[derive(Debug)]
pub struct SocketcandServer {
    local_addr: SocketAddr,
    clients: Arc<AtomicUsize>,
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
        let clients = Arc::new(AtomicUsize::new(0));
        let task = tokio::spawn(accept_loop(
            listener,
            bus,
            bus_name.to_string(),
            clients.clone(),
        ));
        tracing::info!(%local_addr, bus_name, "socketcand server listening");
        Ok(SocketcandServer {
            local_addr,
            clients,
            task,
        })
    }

    /// The address actually bound (with the port chosen by the OS for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Clients connected right now.
    pub fn connected_clients(&self) -> usize {
        self.clients.load(Ordering::Acquire)
    }
}

async fn accept_loop(
    listener: TcpListener,
    bus: InprocBus,
    name: String,
    clients: Arc<AtomicUsize>,
) {
    let mut conns = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    let bus = bus.clone();
                    let name = name.clone();
                    let clients = clients.clone();
                    clients.fetch_add(1, Ordering::AcqRel);
                    conns.spawn(async move {
                        match serve(stream, peer, bus, &name).await {
                            Ok(()) => tracing::info!(%peer, "socketcand client left"),
                            Err(e) => tracing::warn!(%peer, error = %e, "socketcand client dropped"),
                        }
                        clients.fetch_sub(1, Ordering::AcqRel);
                    });
                }
                Err(e) => {
                    tracing::warn!(error = %e, "socketcand server: accept failed");
                    tokio::time::sleep(std::time::Duration::from_millis(10)).await;
                }
            },
            Some(_) = conns.join_next(), if !conns.is_empty() => {}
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

async fn serve(
    stream: TcpStream,
    peer: SocketAddr,
    bus: InprocBus,
    name: &str,
) -> Result<(), Error> {
    let io = |what: &str| {
        let what = format!("socketcand server, client {peer}: {what}");
        move |e| Error::io(what, e)
    };
    stream.set_nodelay(true).map_err(io("TCP_NODELAY"))?;
    let (mut read, mut write) = stream.into_split();
    write.write_all(b"< hi >").await.map_err(io("write"))?;
    let mut split = MessageSplitter::new();
    let mut session = Session {
        peer,
        bus: &bus,
        name,
        mode: Mode::NoBus,
        handle: None,
        hold_frames_until: None,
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
            if let Err(refusal) = session.answer(msg, &mut out)? {
                write
                    .write_all(refusal.reply.as_bytes())
                    .await
                    .map_err(io("write"))?;
                return Err(refusal.error);
            }
        }
        if !out.is_empty() {
            write.write_all(out.as_bytes()).await.map_err(io("write"))?;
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
                write.write_all(out.as_bytes()).await.map_err(io("write"))?;
            }
        }
    }
}
