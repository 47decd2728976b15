//! The one error type of this crate.

use std::io;
use std::path::PathBuf;
use std::time::Duration;

/// Everything that can go wrong in a transport, a log file or a node driver.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An operating-system error, with what was being done.
    #[error("{context}: {source}")]
    Io {
        /// What was being done ("open vcan0", "connect 127.0.0.1:29536", ...).
        context: String,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// The bus or the peer is gone: no more frames will arrive.
    #[error("bus closed: {0}")]
    Closed(String),
    /// Frames were dropped because this handle's receive queue was full. Reported once by the
    /// next `recv`/`try_recv` after the loss; later calls deliver the frames that were kept.
    #[error("receive queue overflow: {dropped} frame(s) lost")]
    RxOverflow {
        /// Frames lost since the previous report.
        dropped: u64,
    },
    /// `try_send` could not queue the frame without waiting.
    #[error("transmit queue full")]
    TxQueueFull,
    /// The bus is off: the frame was not sent.
    #[error("bus is off: frame not sent")]
    BusOff,
    /// A bus address string could not be understood.
    #[error("bus address {addr:?}: {reason}")]
    Address {
        /// The address given.
        addr: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Opening an in-process bus needs the bus to join.
    #[error("bus address \"inproc\" needs an in-process bus in the open options")]
    NoInprocBus,
    /// A malformed or unexpected socketcand message.
    #[error("socketcand: {0}")]
    Socketcand(#[from] crate::socketcand::ProtocolError),
    /// A frame could not be built.
    #[error(transparent)]
    Frame(#[from] wipcar_dbc::FrameError),
    /// A CAN FD frame given to a transport that carries only classic frames.
    #[error(
        "{transport} carries only classic CAN frames: the CAN FD frame {id} ({len} bytes) was not sent"
    )]
    FdUnsupported {
        /// The transport ("socketcand").
        transport: &'static str,
        /// The frame's id.
        id: wipcar_dbc::CanId,
        /// Its length.
        len: usize,
    },
    /// A candump log line could not be parsed.
    #[error("{path}:{line}: {reason}")]
    Candump {
        /// The file (or "<input>" for an in-memory log).
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        reason: String,
    },
    /// A DBC message or signal named in the mapping is missing, or similar look-up failure.
    #[error(transparent)]
    Lookup(#[from] wipcar_dbc::LookupError),
    /// A value could not be encoded (out of range: the error names the signal).
    #[error(transparent)]
    Encode(#[from] wipcar_dbc::EncodeError),
    /// A frame could not be decoded.
    #[error(transparent)]
    Decode(#[from] wipcar_dbc::DecodeError),
    /// The DBC does not fit what a node driver needs.
    #[error("DBC message {message}: {reason}")]
    Mapping {
        /// The message.
        message: String,
        /// What is missing.
        reason: String,
    },
    /// A virtual clock was asked to go backwards.
    #[error("virtual clock cannot go back from {now:?} to {requested:?}")]
    ClockBackwards {
        /// The clock's time.
        now: Duration,
        /// The time asked for.
        requested: Duration,
    },
}

impl Error {
    /// An [`Error::Io`] with its context.
    pub fn io(context: impl Into<String>, source: io::Error) -> Self {
        Error::Io {
            context: context.into(),
            source,
        }
    }
}
