//! Typed errors of wipcar-dbc.
//!
//! Load-time errors ([`LoadError`], [`LookupError`]) may allocate. Hot-path errors
//! ([`DecodeError`], [`EncodeError`]) carry the message and signal names as shared `Arc<str>`
//! taken from the codec, so building one never allocates.

use std::path::PathBuf;
use std::sync::Arc;

use crate::frame::CanId;

/// A DBC file could not be loaded or compiled. The text names the origin (file path or
/// `<string>`), the line when known, and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("{}: cannot read DBC file: {reason}", path.display())]
    Io {
        /// The path given.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The text is not valid DBC syntax (reported by the can-dbc parser).
    #[error("{origin}:{line}:{column}: DBC syntax error: {reason}")]
    Syntax {
        /// File path or `<string>`.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser expected or found.
        reason: String,
    },
    /// The syntax is valid but the content cannot be compiled into codecs (a signal outside its
    /// frame, a duplicate id, an unsupported feature ...).
    #[error("{origin}{}: {reason}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// File path or `<string>`.
        origin: String,
        /// 1-based line of the offending definition, when it could be located.
        line: Option<usize>,
        /// What is wrong, naming the message and signal.
        reason: String,
    },
}

/// A name or an E2E layout was not found in the database (start-up time only).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LookupError {
    /// No message of that name.
    #[error("no message named {0:?} in the DBC")]
    UnknownMessage(String),
    /// No message with that id.
    #[error("no message with id {0} in the DBC")]
    UnknownId(CanId),
    /// The message has no signal of that name.
    #[error("message {message} has no signal named {signal:?}")]
    UnknownSignal {
        /// The message.
        message: String,
        /// The signal asked for.
        signal: String,
    },
    /// The message cannot be E2E protected as the DBC describes it.
    #[error("message {message} is not E2E protected: {reason}")]
    NotE2e {
        /// The message.
        message: String,
        /// Why (missing CHECKSUM/COUNTER signal, E2EDataID, cycle time ...).
        reason: String,
    },
    /// An [`crate::E2eConfig`] value is inconsistent.
    #[error("E2E receiver for {message}: invalid configuration: {reason}")]
    InvalidE2eConfig {
        /// The message.
        message: String,
        /// Which field and why.
        reason: String,
    },
}

/// A frame could not be decoded. Counted by the codec ([`crate::MessageCodec::decode_errors`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The frame's length differs from the DBC's (short or long frame).
    #[error("message {message}: frame has {actual} data bytes, the DBC says {expected}")]
    Length {
        /// The message.
        message: Arc<str>,
        /// Length from the DBC.
        expected: usize,
        /// Length received.
        actual: usize,
    },
    /// The frame's id is not the codec's id.
    #[error("message {message} has id {expected}, frame has id {actual}")]
    WrongId {
        /// The message.
        message: Arc<str>,
        /// The codec's id.
        expected: CanId,
        /// The frame's id.
        actual: CanId,
    },
    /// The output buffer is shorter than the message's signal count.
    #[error("message {message}: output buffer holds {actual} values, {expected} signals needed")]
    BufferTooSmall {
        /// The message.
        message: Arc<str>,
        /// Signals in the message.
        expected: usize,
        /// Buffer length given.
        actual: usize,
    },
    /// No message with this frame's id in the database ([`crate::Database::decode`] only).
    #[error("no message with id {0} in the DBC")]
    UnknownId(CanId),
    /// The message's layout cannot be unpacked as cantools unpacks it (overlapping signals in
    /// one byte order, or a signal past the frame: see [`crate::WarningKind`]).
    #[error("message {message}: unpacking failed (overlapping signals or a signal past the frame)")]
    Unpack {
        /// The message.
        message: Arc<str>,
    },
    /// A multiplexor's value selects no signals and is not in its value table.
    #[error("message {message}: multiplexor {signal} = {value} selects no signals in the DBC")]
    UnknownMultiplexor {
        /// The message.
        message: Arc<str>,
        /// The multiplexor signal.
        signal: Arc<str>,
        /// `int()` of the multiplexor's physical value, as cantools takes it.
        value: i64,
    },
    /// A signal index out of range ([`crate::MessageCodec::decode_signal`]).
    #[error("message {message} has {count} signals, no signal index {index}")]
    NoSuchSignal {
        /// The message.
        message: Arc<str>,
        /// The index given.
        index: usize,
        /// Signals in the message.
        count: usize,
    },
}

/// Physical values could not be encoded into a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The value is outside the signal's DBC range or what its bits can carry.
    #[error("message {message}: signal {signal} = {value} is out of range [{min}, {max}]")]
    OutOfRange {
        /// The message.
        message: Arc<str>,
        /// The signal.
        signal: Arc<str>,
        /// The value given.
        value: f64,
        /// Smallest value accepted.
        min: f64,
        /// Largest value accepted.
        max: f64,
    },
    /// NaN or infinite value.
    #[error("message {message}: signal {signal} = {value} is not a finite number")]
    NotFinite {
        /// The message.
        message: Arc<str>,
        /// The signal.
        signal: Arc<str>,
        /// The value given.
        value: f64,
    },
    /// The value slice is shorter than the message's signal count.
    #[error("message {message}: {actual} values given, {expected} signals needed")]
    ValueCount {
        /// The message.
        message: Arc<str>,
        /// Signals in the message.
        expected: usize,
        /// Values given.
        actual: usize,
    },
    /// The multiplexor value selects no multiplexed signal group known to the DBC.
    #[error("message {message}: multiplexor {signal} = {value} selects no signals in the DBC")]
    UnknownMultiplex {
        /// The message.
        message: Arc<str>,
        /// The multiplexor signal.
        signal: Arc<str>,
        /// The raw multiplexor value.
        value: u64,
    },
    /// The message cannot be encoded into a classic frame (see its load warnings).
    #[error("message {message} cannot be encoded: {reason}")]
    Unsupported {
        /// The message.
        message: Arc<str>,
        /// Why.
        reason: &'static str,
    },
    /// The frame given for E2E protection has the wrong id or length.
    #[error("message {message}: frame {id} with {len} bytes does not match the E2E layout")]
    FrameMismatch {
        /// The message.
        message: Arc<str>,
        /// The frame's id.
        id: CanId,
        /// The frame's length.
        len: usize,
    },
}

/// Any error of this crate, for callers that want one type to convert from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// See [`LoadError`].
    #[error(transparent)]
    Load(#[from] LoadError),
    /// See [`LookupError`].
    #[error(transparent)]
    Lookup(#[from] LookupError),
    /// See [`DecodeError`].
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// See [`EncodeError`].
    #[error(transparent)]
    Encode(#[from] EncodeError),
}
