//! Problems of a DBC that cantools loads (non-strictly) and so does wipcar-dbc: each is attached
//! to its message, with the line, the message and the signal, so that a user of the message (the
//! gateway's configuration check) can turn them into errors and `wipcar-dbc check` can list
//! them.

use std::fmt;

/// What kind of problem a [`LoadWarning`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WarningKind {
    /// Two signals that can be present in one frame share bits. In one byte order and one
    /// multiplexing branch, cantools cannot unpack the frame (every such frame is a decode
    /// error); across byte orders or branches both decode at their positions.
    Overlap,
    /// A signal runs past the end of the frame: every frame reaching it is a decode error (as
    /// in cantools).
    OutOfFrame,
    /// Extended (`SG_MUL_VAL_`, `mNM`) or irregular multiplexing (several `M`, `mN` without
    /// `M`), decoded as cantools decodes it.
    Multiplexing,
}

impl WarningKind {
    /// A short stable name (`overlap`, `out-of-frame`, `multiplexing`).
    pub fn as_str(self) -> &'static str {
        match self {
            WarningKind::Overlap => "overlap",
            WarningKind::OutOfFrame => "out-of-frame",
            WarningKind::Multiplexing => "multiplexing",
        }
    }
}

/// A problem in one message that does not stop the DBC from loading.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoadWarning {
    /// What kind of problem.
    pub kind: WarningKind,
    /// 1-based line of the definition (the signal's `SG_`, or the message's `BO_`).
    pub line: Option<usize>,
    /// The message.
    pub message: String,
    /// The signal, when the problem is one signal's.
    pub signal: Option<String>,
    /// What is wrong and what it does to decoding.
    pub reason: String,
}

impl fmt::Display for LoadWarning {
    /// `LINE: message M, signal S: reason` (the line omitted when unknown).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(l) = self.line {
            write!(f, "line {l}: ")?;
        }
        write!(f, "message {}", self.message)?;
        if let Some(s) = &self.signal {
            write!(f, ", signal {s}")?;
        }
        write!(f, ": {} ({})", self.reason, self.kind.as_str())
    }
}
