//! `--foxglove HOST:PORT`: the run's channels served live over the Foxglove WebSocket protocol
//! by the foxglove crate's server, on its own one-thread tokio runtime. The server is one more
//! sink of the channels' context: the recorder's thread hands each message to it with a
//! `try_send` into each client's outbox, so a slow client never delays the recorder, let alone
//! the control loop. A client that falls behind loses the oldest messages of its outbox (the
//! server's backlog, [`BACKLOG`] messages), counted: [`FoxgloveServer::dropped`], with what is
//! still queued for a client when the server stops. The count comes from our patch of the
//! foxglove crate (vendor/foxglove/PATCH.md): 0.30.3 drops those messages without counting
//! them.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use foxglove::{Context, WebSocketServer, WebSocketServerHandle};

/// Messages each client's outbox holds before the oldest are dropped: about 1 s of a run's
/// channels at 500 Hz.
pub const BACKLOG: usize = 8192;

/// How long the clients get to take their close frames when the run ends (a client that
/// reads nothing would otherwise hold the command's exit).
pub const CLOSE_WAIT: std::time::Duration = std::time::Duration::from_secs(1);

/// `HOST:PORT` checked: a host (name, IPv4, or `[IPv6]`) and a port 0..65535 (0: any free
/// port, reported by [`FoxgloveServer::port`]).
pub fn parse_addr(s: &str) -> Result<(String, u16), String> {
    let bad =
        |why: &str| format!("--foxglove {s}: {why} (expected HOST:PORT, e.g. 127.0.0.1:8765)");
    let (host, port) = s.rsplit_once(':').ok_or_else(|| bad("no port"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(bad("no host"));
    }
    if host.contains(char::is_whitespace) {
        return Err(bad("a host has no spaces"));
    }
    let port: u16 = port
        .parse()
        .map_err(|_| bad("the port must be a number 0..65535"))?;
    Ok((host.to_string(), port))
}

/// The live server of a run.
pub struct FoxgloveServer {
    handle: Option<WebSocketServerHandle>,
    rt: Option<tokio::runtime::Runtime>,
    host: String,
    port: u16,
    dropped: Arc<AtomicU64>,
}

impl FoxgloveServer {
    /// Starts serving `ctx`'s channels at `addr` (`HOST:PORT`). The error is one line naming
    /// the address and the reason (a bad address, a port in use, a host that does not resolve).
    pub fn start(ctx: &Arc<Context>, addr: &str) -> Result<Self, String> {
        let (host, port) = parse_addr(addr)?;
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("gw-foxglove")
            .enable_all()
            .build()
            .map_err(|e| format!("--foxglove {addr}: cannot start its runtime: {e}"))?;
        let server = WebSocketServer::new()
            .name("wipcar-gateway")
            .bind(host.clone(), port)
            .message_backlog_size(BACKLOG)
            .tokio_runtime(rt.handle())
            .context(ctx);
        let handle = rt
            .block_on(server.start())
            .map_err(|e| format!("--foxglove {addr}: {e}"))?;
        let port = handle.port();
        let dropped = handle.dropped_messages_counter();
        Ok(FoxgloveServer {
            handle: Some(handle),
            rt: Some(rt),
            host,
            port,
            dropped,
        })
    }

    /// The port it listens on (the one chosen for port 0).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// `ws://HOST:PORT`.
    pub fn url(&self) -> String {
        if self.host.contains(':') {
            format!("ws://[{}]:{}", self.host, self.port)
        } else {
            format!("ws://{}:{}", self.host, self.port)
        }
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.handle
            .as_ref()
            .map_or(0, WebSocketServerHandle::client_count)
    }

    /// Messages dropped so far because a client fell behind (its outbox of [`BACKLOG`] messages
    /// was full, so the oldest went), all clients together.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Closes the clients' connections and the listener; returns the messages dropped in all,
    /// those still queued for the clients at the close included. (At most one more per
    /// client is not counted: the one being written to a client when the server stopped.)
    pub fn stop(mut self) -> u64 {
        self.shutdown();
        self.dropped()
    }

    fn shutdown(&mut self) {
        if let (Some(h), Some(rt)) = (self.handle.take(), self.rt.as_ref()) {
            let wait = h.stop();
            // A client that reads nothing never takes its close frame: it gets CLOSE_WAIT,
            // then its connection is dropped with the runtime. (Its task is aborted, so it is
            // never unregistered: it stays a sink of the context until the context goes with
            // the run's channels. The server stops last, after every message is written.)
            let _ = rt.block_on(async { tokio::time::timeout(CLOSE_WAIT, wait.wait()).await });
        }
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

impl Drop for FoxgloveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn addresses_are_checked_with_the_reason() {
        assert_eq!(parse_addr("127.0.0.1:0").unwrap(), ("127.0.0.1".into(), 0));
        assert_eq!(parse_addr("[::1]:8765").unwrap(), ("::1".into(), 8765));
        assert_eq!(
            parse_addr("localhost:8765").unwrap(),
            ("localhost".into(), 8765)
        );
        for (bad, why) in [
            ("8765", "no port"),
            (":8765", "no host"),
            ("127.0.0.1:99999", "0..65535"),
            ("127.0.0.1:x", "0..65535"),
            ("127.0.0.1:", "0..65535"),
        ] {
            let e = parse_addr(bad).unwrap_err();
            assert!(e.starts_with(&format!("--foxglove {bad}: ")), "{e}");
            assert!(e.contains(why), "{e}");
        }
    }

    #[test]
    fn a_port_in_use_is_one_line_naming_the_address() {
        let ctx = Context::new();
        let first = FoxgloveServer::start(&ctx, "127.0.0.1:0").unwrap();
        assert_ne!(first.port(), 0);
        let addr = format!("127.0.0.1:{}", first.port());
        let e = FoxgloveServer::start(&Context::new(), &addr).err().unwrap();
        assert!(e.starts_with(&format!("--foxglove {addr}: ")), "{e}");
        assert!(!e.contains('\n'), "{e}");
        assert!(e.to_lowercase().contains("in use"), "{e}");
        assert_eq!(first.url(), format!("ws://127.0.0.1:{}", first.port()));
        first.stop();
    }
}
