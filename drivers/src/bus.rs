//! The [`CanBus`] trait every transport implements, and [`Bus`], the transport chosen at run
//! time from an address string.

use std::future::Future;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Duration;

use wipcar_dbc::CanFrame;

use crate::Error;
use crate::clock::{MonotonicClock, SharedClock};
use crate::frame::{IdFilter, RxFrame};
use crate::inproc::{InprocBus, InprocHandle};
use crate::socketcan::SocketCanBus;
use crate::socketcand::SocketcandClient;
use crate::state::{BusState, BusStatus};

/// One handle on a CAN bus.
///
/// Every method takes `&self`, so one handle can be shared (in an `Arc`) between a receiving
/// task and a sending task.
///
/// Contract (every implementation):
/// - `send` MUST queue the frame for transmission or fail; it MUST NOT silently drop it. It MAY
///   wait for room in a transmit queue; it MUST NOT wait for other handles to read.
/// - `try_send` MUST NOT block or await: it queues the frame or returns
///   [`Error::TxQueueFull`] (or another error).
/// - `recv` MUST return frames in the order the bus carried them, each exactly once, with the
///   arrival timestamp taken from the transport's clock. It MUST NOT return frames this handle
///   sent, unless the handle was opened with "receive own" set. It MUST NOT return frames that
///   no filter accepts. Cancelling the `recv` future MUST NOT lose a frame.
/// - `try_recv` MUST NOT block: it returns the next frame if one is already there, else
///   `Ok(None)`. `recv` and `try_recv` share one queue.
/// - `recv_timeout` blocks the calling thread until a frame is there (returned at once, without
///   a hand-off to another thread) or `timeout` has passed (`Ok(None)`). It shares the queue of
///   `recv` and `try_recv`. It is for a dedicated thread, such as a control loop's: called from
///   an async task it would block the executor.
/// - Loss MUST NOT be silent: when frames were dropped (a full receive queue), the next
///   `recv`/`try_recv` MUST return [`Error::RxOverflow`] once, and [`BusStatus::rx_overflows`]
///   MUST count them.
/// - `set_filters` MUST apply to every frame received afterwards; an empty set accepts
///   nothing; a fresh handle accepts everything ([`IdFilter::ACCEPT_ALL`]).
/// - `status` MUST NOT block; it reports the latest known [`BusState`] and counters.
pub trait CanBus: Send + Sync {
    /// Send a frame (may wait for room in the transmit queue).
    fn send(&self, frame: CanFrame) -> impl Future<Output = Result<(), Error>> + Send;
    /// Send a frame without waiting.
    fn try_send(&self, frame: CanFrame) -> Result<(), Error>;
    /// Send frames back to back without waiting, in order, as `try_send` each; on the first
    /// failure, returns how many were sent before it and the error. A transport MAY hand the
    /// whole burst to each receiver at once, so a blocked receiver wakes once for it (the
    /// in-process bus does).
    fn try_send_burst(&self, frames: &[CanFrame]) -> Result<(), (usize, Error)> {
        for (i, f) in frames.iter().enumerate() {
            self.try_send(*f).map_err(|e| (i, e))?;
        }
        Ok(())
    }
    /// Wait for the next frame.
    fn recv(&self) -> impl Future<Output = Result<RxFrame, Error>> + Send;
    /// The next frame if one is already there.
    fn try_recv(&self) -> Result<Option<RxFrame>, Error>;
    /// Block the calling thread up to `timeout` for the next frame (`Ok(None)`: none came).
    fn recv_timeout(&self, timeout: Duration) -> Result<Option<RxFrame>, Error>;
    /// Replace the acceptance filters.
    fn set_filters(&self, filters: &[IdFilter]) -> Result<(), Error>;
    /// State and counters.
    fn status(&self) -> BusStatus;
    /// The fault confinement state (shorthand for `status().state`).
    fn state(&self) -> BusState {
        self.status().state
    }
}

impl<B: CanBus + ?Sized> CanBus for Arc<B> {
    fn send(&self, frame: CanFrame) -> impl Future<Output = Result<(), Error>> + Send {
        (**self).send(frame)
    }
    fn try_send(&self, frame: CanFrame) -> Result<(), Error> {
        (**self).try_send(frame)
    }
    fn try_send_burst(&self, frames: &[CanFrame]) -> Result<(), (usize, Error)> {
        (**self).try_send_burst(frames)
    }
    fn recv(&self) -> impl Future<Output = Result<RxFrame, Error>> + Send {
        (**self).recv()
    }
    fn try_recv(&self) -> Result<Option<RxFrame>, Error> {
        (**self).try_recv()
    }
    fn recv_timeout(&self, timeout: Duration) -> Result<Option<RxFrame>, Error> {
        (**self).recv_timeout(timeout)
    }
    fn set_filters(&self, filters: &[IdFilter]) -> Result<(), Error> {
        (**self).set_filters(filters)
    }
    fn status(&self) -> BusStatus {
        (**self).status()
    }
}

/// Where a bus is, parsed from a string:
/// - `inproc`: an in-process bus (the bus itself is passed in [`OpenOptions::inproc`]);
/// - `tcp://HOST:PORT` or `tcp://HOST:PORT/BUS`: a socketcand server (bus name default `can0`);
/// - anything else that is a valid Linux interface name (`vcan0`, `can0`, ...): SocketCAN.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusAddr {
    /// The in-process bus.
    Inproc,
    /// A SocketCAN interface.
    SocketCan {
        /// Interface name.
        iface: String,
    },
    /// A socketcand server.
    Socketcand {
        /// Host name or address.
        host: String,
        /// TCP port.
        port: u16,
        /// Bus name to open on the server.
        bus: String,
    },
}

/// The bus name a `tcp://` address opens when it names none.
pub const DEFAULT_SOCKETCAND_BUS: &str = "can0";

impl FromStr for BusAddr {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        let bad = |reason: &str| Error::Address {
            addr: s.to_string(),
            reason: reason.to_string(),
        };
        if s == "inproc" {
            return Ok(BusAddr::Inproc);
        }
        if let Some(rest) = s.strip_prefix("tcp://") {
            let (hostport, bus) = match rest.split_once('/') {
                Some((hp, b)) => (hp, b),
                None => (rest, DEFAULT_SOCKETCAND_BUS),
            };
            if bus.is_empty()
                || bus.len() > 16
                || bus
                    .chars()
                    .any(|c| c.is_whitespace() || c == '<' || c == '>')
            {
                return Err(bad(
                    "socketcand bus name must be 1..16 characters without spaces or <>",
                ));
            }
            let (host, port) = hostport
                .rsplit_once(':')
                .ok_or_else(|| bad("expected tcp://HOST:PORT"))?;
            let host = host.trim_start_matches('[').trim_end_matches(']');
            if host.is_empty() {
                return Err(bad("empty host"));
            }
            let port: u16 = port
                .parse()
                .map_err(|_| bad("port must be a number 0..65535"))?;
            return Ok(BusAddr::Socketcand {
                host: host.to_string(),
                port,
                bus: bus.to_string(),
            });
        }
        if s.contains("://") {
            return Err(bad("unknown scheme (known: tcp://)"));
        }
        let valid_iface = !s.is_empty()
            && s.len() < 16
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
        if valid_iface {
            Ok(BusAddr::SocketCan {
                iface: s.to_string(),
            })
        } else {
            Err(bad(
                "not \"inproc\", \"tcp://HOST:PORT\" or a network interface name (1..15 of [A-Za-z0-9_.-])",
            ))
        }
    }
}

/// What [`Bus::open`] needs besides the address.
#[derive(Debug, Clone)]
pub struct OpenOptions {
    /// The clock for receive timestamps.
    pub clock: SharedClock,
    /// The in-process bus to join for the address `inproc`.
    pub inproc: Option<InprocBus>,
    /// Receive the frames this handle sends itself.
    pub receive_own: bool,
}

impl Default for OpenOptions {
    fn default() -> Self {
        OpenOptions {
            clock: Arc::new(MonotonicClock::new()),
            inproc: None,
            receive_own: false,
        }
    }
}

/// A bus handle of any transport, chosen at run time.
#[derive(Debug)]
#[non_exhaustive]
pub enum Bus {
    /// In-process bus.
    Inproc(InprocHandle),
    /// SocketCAN (vcan0, can0, ...).
    SocketCan(SocketCanBus),
    /// socketcand over TCP.
    Socketcand(SocketcandClient),
}

impl Bus {
    /// Open the bus named by `addr` (see [`BusAddr`]).
    pub async fn open(addr: &str, options: &OpenOptions) -> Result<Bus, Error> {
        let parsed: BusAddr = addr.parse()?;
        Bus::open_addr(&parsed, options).await
    }

    /// Open a parsed address.
    pub async fn open_addr(addr: &BusAddr, options: &OpenOptions) -> Result<Bus, Error> {
        match addr {
            BusAddr::Inproc => {
                let bus = options.inproc.as_ref().ok_or(Error::NoInprocBus)?;
                Ok(Bus::Inproc(bus.handle_with(options.receive_own)))
            }
            BusAddr::SocketCan { iface } => Ok(Bus::SocketCan(SocketCanBus::open_with(
                iface,
                options.clock.clone(),
                options.receive_own,
            )?)),
            BusAddr::Socketcand { host, port, bus } => Ok(Bus::Socketcand(
                SocketcandClient::connect(host, *port, bus, options.clock.clone()).await?,
            )),
        }
    }
}

macro_rules! dispatch {
    ($self:ident, $b:ident => $e:expr) => {
        match $self {
            Bus::Inproc($b) => $e,
            Bus::SocketCan($b) => $e,
            Bus::Socketcand($b) => $e,
        }
    };
}

impl CanBus for Bus {
    async fn send(&self, frame: CanFrame) -> Result<(), Error> {
        dispatch!(self, b => b.send(frame).await)
    }
    fn try_send(&self, frame: CanFrame) -> Result<(), Error> {
        dispatch!(self, b => b.try_send(frame))
    }
    fn try_send_burst(&self, frames: &[CanFrame]) -> Result<(), (usize, Error)> {
        dispatch!(self, b => b.try_send_burst(frames))
    }
    async fn recv(&self) -> Result<RxFrame, Error> {
        dispatch!(self, b => b.recv().await)
    }
    fn try_recv(&self) -> Result<Option<RxFrame>, Error> {
        dispatch!(self, b => b.try_recv())
    }
    fn recv_timeout(&self, timeout: Duration) -> Result<Option<RxFrame>, Error> {
        dispatch!(self, b => b.recv_timeout(timeout))
    }
    fn set_filters(&self, filters: &[IdFilter]) -> Result<(), Error> {
        dispatch!(self, b => b.set_filters(filters))
    }
    fn status(&self) -> BusStatus {
        dispatch!(self, b => b.status())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse() {
        assert_eq!("inproc".parse::<BusAddr>().ok(), Some(BusAddr::Inproc));
        assert_eq!(
            "vcan0".parse::<BusAddr>().ok(),
            Some(BusAddr::SocketCan {
                iface: "vcan0".into()
            })
        );
        assert_eq!(
            "tcp://127.0.0.1:29536".parse::<BusAddr>().ok(),
            Some(BusAddr::Socketcand {
                host: "127.0.0.1".into(),
                port: 29536,
                bus: "can0".into()
            })
        );
        assert_eq!(
            "tcp://[::1]:5/vcan1".parse::<BusAddr>().ok(),
            Some(BusAddr::Socketcand {
                host: "::1".into(),
                port: 5,
                bus: "vcan1".into()
            })
        );
        for bad in [
            "",
            "tcp://host",
            "tcp://:5",
            "tcp://h:99999",
            "udp://x:1",
            "a very long name!",
            "can 0",
            "tcp://h:1/",
        ] {
            let e = bad.parse::<BusAddr>().expect_err(bad);
            assert!(e.to_string().contains(&format!("{bad:?}")), "{e}");
        }
    }
}
