//! socketcand client: a [`CanBus`] on a remote bus over TCP, in raw mode.
//!
//! Two background tasks own the socket: a reader that parses `< frame ... >` messages into the
//! receive queue (timestamped on arrival with the local clock) and a writer that drains the
//! transmit queue into `< send ... >` messages, batching what is queued into one write.

use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use wipcar_dbc::CanFrame;

use super::proto::{self, MessageSplitter, ProtocolError, ServerMessage};
use crate::Error;
use crate::bus::CanBus;
use crate::clock::SharedClock;
use crate::frame::{IdFilter, RxFrame};
use crate::queue::RxQueue;
use crate::state::BusStatus;

/// Receive queue length of a client unless set with [`SocketcandClient::connect_with`].
pub const DEFAULT_RX_CAPACITY: usize = 16384;
/// Transmit queue length of a client.
pub const TX_CAPACITY: usize = 4096;
/// How long each handshake step may take.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

/// What the writer task is asked to do.
#[derive(Debug)]
enum Outgoing {
    Frame(CanFrame),
    /// Answer once everything queued before has been written to the socket.
    Flush(tokio::sync::oneshot::Sender<()>),
}

/// A connection to a socketcand server (ours or the real daemon), in raw mode.
#[derive(Debug)]
pub struct SocketcandClient {
    peer: String,
    rx: Arc<RxQueue>,
    tx: mpsc::Sender<Outgoing>,
    reader: JoinHandle<()>,
    writer: JoinHandle<()>,
}

impl std::fmt::Debug for RxQueue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RxQueue").field("len", &self.len()).finish()
    }
}

impl Drop for SocketcandClient {
    fn drop(&mut self) {
        self.reader.abort();
        self.writer.abort();
    }
}

async fn expect(
    read: &mut OwnedReadHalf,
    split: &mut MessageSplitter,
    want: ServerMessage,
    peer: &str,
) -> Result<(), Error> {
    let step = async {
        let mut buf = [0u8; 512];
        loop {
            if let Some(msg) = split.next_message()? {
                let got = proto::parse_server(msg)?;
                if got == want {
                    return Ok(());
                }
                if let ServerMessage::Error(text) = got {
                    return Err(Error::Socketcand(ProtocolError::Server(text)));
                }
                return Err(Error::Socketcand(ProtocolError::Handshake {
                    expected: format!("{want:?}"),
                    got: msg.to_string(),
                }));
            }
            let n = read
                .read(&mut buf)
                .await
                .map_err(|e| Error::io(format!("socketcand {peer}: handshake read"), e))?;
            if n == 0 {
                return Err(Error::Closed(format!(
                    "socketcand {peer}: connection closed during handshake (waiting for {want:?})"
                )));
            }
            split.extend(&buf[..n]);
        }
    };
    tokio::time::timeout(HANDSHAKE_TIMEOUT, step)
        .await
        .map_err(|_| {
            Error::Closed(format!(
                "socketcand {peer}: no {want:?} within {HANDSHAKE_TIMEOUT:?}"
            ))
        })?
}

impl SocketcandClient {
    /// Connect to `host:port`, open `bus` and switch to raw mode.
    pub async fn connect(
        host: &str,
        port: u16,
        bus: &str,
        clock: SharedClock,
    ) -> Result<Self, Error> {
        SocketcandClient::connect_with(host, port, bus, clock, DEFAULT_RX_CAPACITY).await
    }

    /// As [`connect`](Self::connect), with the receive queue length.
    pub async fn connect_with(
        host: &str,
        port: u16,
        bus: &str,
        clock: SharedClock,
        rx_capacity: usize,
    ) -> Result<Self, Error> {
        let peer = format!("{host}:{port}");
        let stream = TcpStream::connect((host, port))
            .await
            .map_err(|e| Error::io(format!("socketcand: connect {peer}"), e))?;
        stream
            .set_nodelay(true)
            .map_err(|e| Error::io(format!("socketcand {peer}: TCP_NODELAY"), e))?;
        let (mut read, mut write) = stream.into_split();
        let mut split = MessageSplitter::new();
        expect(&mut read, &mut split, ServerMessage::Hi, &peer).await?;
        let hs_err = |e| Error::io(format!("socketcand {peer}: handshake write"), e);
        write
            .write_all(format!("< open {bus} >").as_bytes())
            .await
            .map_err(hs_err)?;
        expect(&mut read, &mut split, ServerMessage::Ok, &peer).await?;
        write.write_all(b"< rawmode >").await.map_err(hs_err)?;
        expect(&mut read, &mut split, ServerMessage::Ok, &peer).await?;
        tracing::debug!(%peer, bus, "socketcand connected in raw mode");

        let rx = Arc::new(RxQueue::new(rx_capacity));
        let (tx, tx_rx) = mpsc::channel(TX_CAPACITY);
        let reader = tokio::spawn(read_loop(read, split, rx.clone(), clock, peer.clone()));
        let writer = tokio::spawn(write_loop(write, tx_rx, rx.clone(), peer.clone()));
        Ok(SocketcandClient {
            peer,
            rx,
            tx,
            reader,
            writer,
        })
    }

    /// The server's address as given.
    pub fn peer(&self) -> &str {
        &self.peer
    }

    /// Wait until every frame sent so far has been written to the TCP socket.
    pub async fn flush(&self) -> Result<(), Error> {
        let closed = || Error::Closed(format!("socketcand {}: writer stopped", self.peer));
        let (done, wait) = tokio::sync::oneshot::channel();
        self.tx
            .send(Outgoing::Flush(done))
            .await
            .map_err(|_| closed())?;
        wait.await.map_err(|_| closed())
    }
}

async fn read_loop(
    mut read: OwnedReadHalf,
    mut split: MessageSplitter,
    rx: Arc<RxQueue>,
    clock: SharedClock,
    peer: String,
) {
    let mut buf = vec![0u8; 64 * 1024];
    let why = loop {
        loop {
            match split.next_message() {
                Ok(None) => break,
                Ok(Some(msg)) => match proto::parse_server(msg) {
                    Ok(ServerMessage::Frame { frame, .. }) => {
                        rx.push(RxFrame::new(frame, clock.now()));
                    }
                    Ok(ServerMessage::ErrorFrame { class, .. }) => {
                        rx.with_tracker(|t| t.apply_error_frame(class, &[0; 8]));
                        tracing::warn!(%peer, class = format_args!("{class:#x}"), "CAN error frame from socketcand");
                    }
                    Ok(ServerMessage::Error(text)) => {
                        tracing::warn!(%peer, %text, "socketcand server error");
                    }
                    Ok(ServerMessage::Echo) => {}
                    Ok(other) => tracing::debug!(%peer, ?other, "socketcand message ignored"),
                    Err(e) => tracing::warn!(%peer, error = %e, "bad socketcand message"),
                },
                Err(e) => tracing::warn!(%peer, error = %e, "bad socketcand data"),
            }
        }
        match read.read(&mut buf).await {
            Ok(0) => break format!("socketcand {peer}: server closed the connection"),
            Ok(n) => split.extend(&buf[..n]),
            Err(e) => break format!("socketcand {peer}: read: {e}"),
        }
    };
    tracing::info!(%peer, reason = %why, "socketcand connection ended");
    rx.close(why);
}

async fn write_loop(
    mut write: OwnedWriteHalf,
    mut queue: mpsc::Receiver<Outgoing>,
    rx: Arc<RxQueue>,
    peer: String,
) {
    let mut text = String::with_capacity(64 * 1024);
    let mut flushes = Vec::new();
    while let Some(first) = queue.recv().await {
        text.clear();
        let mut next = Some(first);
        let mut n = 0;
        while let Some(item) = next.take() {
            match item {
                Outgoing::Frame(f) => proto::write_send(&mut text, &f),
                Outgoing::Flush(done) => flushes.push(done),
            }
            n += 1;
            if n < 1024 {
                next = queue.try_recv().ok();
            }
        }
        if !text.is_empty()
            && let Err(e) = write.write_all(text.as_bytes()).await
        {
            rx.close(format!("socketcand {peer}: write: {e}"));
            return;
        }
        for done in flushes.drain(..) {
            let _ = done.send(());
        }
    }
    let _ = write.shutdown().await;
}

/// socketcand's protocol (`< send ID LEN B0 .. >`, `< frame ... >`) has no CAN FD frames: an FD
/// frame is refused here, before it reaches the connection.
fn refuse_fd(frame: &CanFrame) -> Result<(), Error> {
    if frame.is_fd() {
        return Err(Error::FdUnsupported {
            transport: "socketcand",
            id: frame.id(),
            len: frame.len(),
        });
    }
    Ok(())
}

impl CanBus for SocketcandClient {
    async fn send(&self, frame: CanFrame) -> Result<(), Error> {
        refuse_fd(&frame)?;
        if self.rx.is_closed() {
            return Err(Error::Closed(format!(
                "socketcand {}: connection ended",
                self.peer
            )));
        }
        self.tx
            .send(Outgoing::Frame(frame))
            .await
            .map_err(|_| Error::Closed(format!("socketcand {}: writer stopped", self.peer)))?;
        self.rx.count_tx(1);
        Ok(())
    }

    fn try_send(&self, frame: CanFrame) -> Result<(), Error> {
        refuse_fd(&frame)?;
        if self.rx.is_closed() {
            return Err(Error::Closed(format!(
                "socketcand {}: connection ended",
                self.peer
            )));
        }
        match self.tx.try_send(Outgoing::Frame(frame)) {
            Ok(()) => {
                self.rx.count_tx(1);
                Ok(())
            }
            Err(mpsc::error::TrySendError::Full(_)) => Err(Error::TxQueueFull),
            Err(mpsc::error::TrySendError::Closed(_)) => Err(Error::Closed(format!(
                "socketcand {}: writer stopped",
                self.peer
            ))),
        }
    }

    async fn recv(&self) -> Result<RxFrame, Error> {
        self.rx.pop().await
    }

    fn try_recv(&self) -> Result<Option<RxFrame>, Error> {
        self.rx.try_pop()
    }

    fn recv_timeout(&self, timeout: std::time::Duration) -> Result<Option<RxFrame>, Error> {
        self.rx.pop_timeout(timeout)
    }

    fn set_filters(&self, filters: &[IdFilter]) -> Result<(), Error> {
        // Raw mode has no filter command: filtering happens here, on arrival.
        self.rx.set_filters(filters);
        Ok(())
    }

    fn status(&self) -> BusStatus {
        self.rx.status()
    }
}
