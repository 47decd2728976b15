//! The socketcand ASCII protocol (raw mode subset): framing of `< ... >` messages out of a
//! byte stream, parsing of server and client messages, and formatting.
//!
//! Reference: socketcand's `doc/protocol.md` and its raw-mode implementation. What the server
//! sends for a data frame is `< frame ID SECS.USECS DATA >` with `ID` as 3 (standard) or 8
//! (extended) hex digits and `DATA` as one run of hex digit pairs (empty for no data); clients
//! send `< send ID LEN B0 B1 ... >` with one hex token per byte. Parsing here also accepts
//! `DATA` written as separate byte tokens, as in the protocol document's example.

use std::fmt::Write as _;
use std::time::Duration;

use wipcar_dbc::{CanFrame, CanId};

/// The longest message accepted (socketcand's own limit is smaller).
pub const MAX_MESSAGE_LEN: usize = 512;

/// A malformed socketcand message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// Bytes outside `< ... >` that are not white space.
    #[error("unexpected bytes outside a message: {0:?}")]
    Garbage(String),
    /// A message longer than [`MAX_MESSAGE_LEN`] without its closing `>`.
    #[error("message longer than {MAX_MESSAGE_LEN} bytes without a closing '>'")]
    Overlong,
    /// A message that is not ASCII text.
    #[error("message is not ASCII text")]
    NotAscii,
    /// A message not shaped `< word ... >`.
    #[error("malformed message {msg:?}: {reason}")]
    Malformed {
        /// The message text.
        msg: String,
        /// What is wrong.
        reason: String,
    },
    /// The peer answered something else during the handshake.
    #[error("handshake: expected {expected:?}, got {got:?}")]
    Handshake {
        /// What was expected.
        expected: String,
        /// What came.
        got: String,
    },
    /// The server reported an error (`< error TEXT >`).
    #[error("server error: {0}")]
    Server(String),
}

/// Splits a byte stream into `< ... >` messages.
#[derive(Debug, Default)]
pub struct MessageSplitter {
    buf: Vec<u8>,
    start: usize,
}

impl MessageSplitter {
    /// An empty splitter.
    pub fn new() -> Self {
        MessageSplitter::default()
    }

    /// Append bytes read from the stream.
    pub fn extend(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start == self.buf.len() {
            self.buf.clear();
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes buffered but not yet returned as messages.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// The next complete message (including its `<` and `>`), `Ok(None)` when more bytes are
    /// needed, or an error for bytes that cannot be a message (which are then discarded, so
    /// calling again continues with the rest of the stream).
    pub fn next_message(&mut self) -> Result<Option<&str>, ProtocolError> {
        let rest = &self.buf[self.start..];
        let Some(open) = rest.iter().position(|&b| b == b'<') else {
            let junk_at = rest.iter().position(|b| !b.is_ascii_whitespace());
            let err = junk_at.map(|_| garbage(rest));
            self.start = self.buf.len();
            self.compact();
            return err.map_or(Ok(None), Err);
        };
        if rest[..open].iter().any(|b| !b.is_ascii_whitespace()) {
            let err = garbage(&rest[..open]);
            self.start += open;
            return Err(err);
        }
        let body = &rest[open..];
        let Some(close) = body.iter().position(|&b| b == b'>') else {
            if body.len() > MAX_MESSAGE_LEN {
                self.start = self.buf.len();
                self.compact();
                return Err(ProtocolError::Overlong);
            }
            // keep the partial message at the front
            self.start += open;
            self.compact();
            return Ok(None);
        };
        if close > MAX_MESSAGE_LEN {
            self.start += open + close + 1;
            return Err(ProtocolError::Overlong);
        }
        let from = self.start + open;
        let to = from + close + 1;
        self.start = to;
        let msg = &self.buf[from..to];
        if !msg.is_ascii() {
            return Err(ProtocolError::NotAscii);
        }
        std::str::from_utf8(msg)
            .map(Some)
            .map_err(|_| ProtocolError::NotAscii)
    }

    fn compact(&mut self) {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
    }
}

fn garbage(bytes: &[u8]) -> ProtocolError {
    let shown: Vec<u8> = bytes.iter().copied().take(40).collect();
    ProtocolError::Garbage(String::from_utf8_lossy(&shown).into_owned())
}

/// A message from a socketcand server.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ServerMessage {
    /// `< hi >`
    Hi,
    /// `< ok >`
    Ok,
    /// `< echo >`
    Echo,
    /// `< frame ID SECS.USECS DATA >`
    Frame {
        /// The frame.
        frame: CanFrame,
        /// The server's timestamp.
        timestamp: Duration,
    },
    /// `< error CLASS SECS.USECS >`: a CAN error frame with its error class bits.
    ErrorFrame {
        /// Error class (`linux/can/error.h`).
        class: u32,
        /// The server's timestamp.
        timestamp: Duration,
    },
    /// `< error TEXT >`: the server refused a command.
    Error(String),
    /// Any other well-formed message (`< rtr ... >`, `< fdframe ... >`, `< stat ... >`, ...).
    Other(String),
}

/// A message from a socketcand client.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClientMessage {
    /// `< open BUS >`
    Open(String),
    /// `< rawmode >`
    RawMode,
    /// `< bcmmode >`
    BcmMode,
    /// `< echo >`
    Echo,
    /// `< send ID LEN DATA... >`
    Send(CanFrame),
    /// Any other well-formed command (not supported by this server).
    Other(String),
}

fn malformed(msg: &str, reason: impl Into<String>) -> ProtocolError {
    ProtocolError::Malformed {
        msg: msg.chars().take(80).collect(),
        reason: reason.into(),
    }
}

/// More words than any frame message has (`< send ID LEN D0 .. D7 >` has 11).
const MAX_WORDS: usize = 12;

/// The words between `<` and `>`, split without allocating (this runs once per frame): the
/// first [`MAX_WORDS`] of them, the total count and the text for free-text messages.
struct Words<'a> {
    first: [&'a str; MAX_WORDS],
    count: usize,
    inner: &'a str,
}

impl<'a> Words<'a> {
    /// The first `min(count, MAX_WORDS)` words: a longer message still shows as too long to
    /// every length check below (each allows fewer than `MAX_WORDS`).
    fn slice(&self) -> &[&'a str] {
        &self.first[..self.count.min(MAX_WORDS)]
    }

    /// All words from `skip` on, joined by single spaces (free text; allocates).
    fn join_from(&self, skip: usize) -> String {
        let mut out = String::new();
        for w in self.inner.split_ascii_whitespace().skip(skip) {
            if !out.is_empty() {
                out.push(' ');
            }
            out.push_str(w);
        }
        out
    }
}

fn words(msg: &str) -> Result<Words<'_>, ProtocolError> {
    let inner = msg
        .strip_prefix('<')
        .and_then(|m| m.strip_suffix('>'))
        .ok_or_else(|| malformed(msg, "not enclosed in '<' '>'"))?;
    let mut w = Words {
        first: [""; MAX_WORDS],
        count: 0,
        inner,
    };
    for tok in inner.split_ascii_whitespace() {
        if let Some(slot) = w.first.get_mut(w.count) {
            *slot = tok;
        }
        w.count += 1;
    }
    if w.count == 0 {
        return Err(malformed(msg, "empty message"));
    }
    Ok(w)
}

fn parse_id(msg: &str, tok: &str) -> Result<CanId, ProtocolError> {
    if !tok.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(malformed(msg, format!("CAN id {tok:?} is not hex")));
    }
    let value = u32::from_str_radix(tok, 16)
        .map_err(|_| malformed(msg, format!("CAN id {tok:?} is not hex")))?;
    match tok.len() {
        8 => CanId::extended(value).map_err(|e| malformed(msg, e.to_string())),
        1..=3 => u16::try_from(value)
            .ok()
            .and_then(|v| CanId::standard(v).ok())
            .ok_or_else(|| malformed(msg, format!("standard CAN id {tok} above 7FF"))),
        _ => Err(malformed(
            msg,
            format!("CAN id {tok:?} must have 1..3 (standard) or 8 (extended) hex digits"),
        )),
    }
}

fn parse_time(msg: &str, tok: &str) -> Result<Duration, ProtocolError> {
    let (secs, frac) = tok.split_once('.').unwrap_or((tok, ""));
    let bad = || malformed(msg, format!("timestamp {tok:?} is not SECS.USECS"));
    if secs.is_empty() || !secs.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    if frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let secs: u64 = secs.parse().map_err(|_| bad())?;
    let mut nanos: u32 = 0;
    for (i, d) in frac.bytes().enumerate() {
        nanos += u32::from(d - b'0') * 10u32.pow(8 - i as u32);
    }
    Ok(Duration::new(secs, nanos))
}

fn hex_byte(msg: &str, tok: &str) -> Result<u8, ProtocolError> {
    if tok.is_empty() || tok.len() > 2 || !tok.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(malformed(
            msg,
            format!("data byte {tok:?} is not 1..2 hex digits"),
        ));
    }
    u8::from_str_radix(tok, 16).map_err(|_| malformed(msg, format!("bad data byte {tok:?}")))
}

/// Parse one message from a server.
pub fn parse_server(msg: &str) -> Result<ServerMessage, ProtocolError> {
    let words = words(msg)?;
    let w = words.slice();
    match w[0] {
        "hi" if w.len() == 1 => Ok(ServerMessage::Hi),
        "ok" if w.len() == 1 => Ok(ServerMessage::Ok),
        "echo" if w.len() == 1 => Ok(ServerMessage::Echo),
        "frame" => {
            if w.len() < 3 {
                return Err(malformed(msg, "frame needs ID and SECS.USECS"));
            }
            let id = parse_id(msg, w[1])?;
            let timestamp = parse_time(msg, w[2])?;
            let mut data = [0u8; 8];
            let mut len = 0usize;
            let toks = &w[3..];
            if toks.len() == 1 {
                let t = toks[0];
                if t.len() % 2 != 0 || t.len() > 16 {
                    return Err(malformed(
                        msg,
                        format!("data {t:?} is not 0..8 hex byte pairs"),
                    ));
                }
                for i in 0..t.len() / 2 {
                    data[i] = hex_byte(msg, &t[2 * i..2 * i + 2])?;
                }
                len = t.len() / 2;
            } else {
                if toks.len() > 8 {
                    return Err(malformed(msg, "more than 8 data bytes"));
                }
                for (i, t) in toks.iter().enumerate() {
                    data[i] = hex_byte(msg, t)?;
                    len += 1;
                }
            }
            let frame =
                CanFrame::new(id, &data[..len]).map_err(|e| malformed(msg, e.to_string()))?;
            Ok(ServerMessage::Frame { frame, timestamp })
        }
        "error" => {
            // `< error CLASS SECS.USECS >` (error frame) or `< error free text >`.
            if w.len() == 3
                && w[1].len() <= 8
                && w[1].bytes().all(|b| b.is_ascii_hexdigit())
                && let Ok(timestamp) = parse_time(msg, w[2])
            {
                let class =
                    u32::from_str_radix(w[1], 16).map_err(|_| malformed(msg, "bad error class"))?;
                return Ok(ServerMessage::ErrorFrame { class, timestamp });
            }
            Ok(ServerMessage::Error(words.join_from(1)))
        }
        _ => Ok(ServerMessage::Other(words.join_from(0))),
    }
}

/// Parse one message from a client.
pub fn parse_client(msg: &str) -> Result<ClientMessage, ProtocolError> {
    let words = words(msg)?;
    let w = words.slice();
    match w[0] {
        "open" => match w.len() {
            2 if w[1].len() <= 16 => Ok(ClientMessage::Open(w[1].to_string())),
            2 => Err(malformed(msg, "bus name longer than 16 characters")),
            _ => Err(malformed(msg, "open takes exactly one bus name")),
        },
        "rawmode" if w.len() == 1 => Ok(ClientMessage::RawMode),
        "bcmmode" if w.len() == 1 => Ok(ClientMessage::BcmMode),
        "echo" if w.len() == 1 => Ok(ClientMessage::Echo),
        "send" => {
            if w.len() < 3 {
                return Err(malformed(msg, "send needs ID and LEN"));
            }
            let id = parse_id(msg, w[1])?;
            let len: usize = w[2]
                .parse()
                .ok()
                .filter(|l| *l <= 8)
                .ok_or_else(|| malformed(msg, format!("length {:?} is not 0..8", w[2])))?;
            let toks = &w[3..];
            if toks.len() != len {
                return Err(malformed(
                    msg,
                    format!("length {len} but {} data bytes", words.count - 3),
                ));
            }
            let mut data = [0u8; 8];
            for (i, t) in toks.iter().enumerate() {
                data[i] = hex_byte(msg, t)?;
            }
            let frame =
                CanFrame::new(id, &data[..len]).map_err(|e| malformed(msg, e.to_string()))?;
            Ok(ClientMessage::Send(frame))
        }
        _ => Ok(ClientMessage::Other(words.join_from(0))),
    }
}

/// Append `< frame ID SECS.USECS DATA >` (as socketcand's raw mode writes it).
pub fn write_frame(out: &mut String, frame: &CanFrame, timestamp: Duration) {
    let _ = write!(
        out,
        "< frame {} {}.{:06} ",
        frame.id(),
        timestamp.as_secs(),
        timestamp.subsec_micros()
    );
    for b in frame.data() {
        let _ = write!(out, "{b:02X}");
    }
    out.push_str(" >");
}

/// Append `< send ID LEN B0 B1 ... >`.
pub fn write_send(out: &mut String, frame: &CanFrame) {
    let _ = write!(out, "< send {} {}", frame.id(), frame.len());
    for b in frame.data() {
        let _ = write!(out, " {b:02X}");
    }
    out.push_str(" >");
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn f(id: CanId, d: &[u8]) -> CanFrame {
        CanFrame::new(id, d).unwrap()
    }

    #[test]
    fn messages_longer_than_the_word_buffer_keep_every_word() {
        let long = "< error one two three four five six seven eight nine ten eleven twelve 13 >";
        assert_eq!(
            parse_server(long).unwrap(),
            ServerMessage::Error(
                "one two three four five six seven eight nine ten eleven twelve 13".into()
            )
        );
        let other = "<  a b   c d e f g h i j k l m n  >";
        assert_eq!(
            parse_client(other).unwrap(),
            ClientMessage::Other("a b c d e f g h i j k l m n".into())
        );
        let e = parse_client("< send 123 8 0 1 2 3 4 5 6 7 8 9 A B >").unwrap_err();
        assert!(e.to_string().contains("length 8 but 12 data bytes"), "{e}");
        let e = parse_server("< frame 123 1.000000 0 1 2 3 4 5 6 7 8 9 A >").unwrap_err();
        assert!(e.to_string().contains("more than 8 data bytes"), "{e}");
        let e = parse_client("< open a b c d e f g h i j k l m >").unwrap_err();
        assert!(e.to_string().contains("exactly one bus name"), "{e}");
    }

    #[test]
    fn frames_round_trip_through_text() {
        let cases = [
            f(CanId::Standard(0x123), &[0x11, 0x22, 0x33, 0x44]),
            f(CanId::Standard(0x7FF), &[]),
            f(
                CanId::Extended(0x1AAA_AAAA),
                &[1, 0xF1, 0, 0, 0, 0, 0, 0xFF],
            ),
        ];
        for fr in cases {
            let mut s = String::new();
            write_frame(&mut s, &fr, Duration::new(23, 424_242_000));
            assert_eq!(
                parse_server(&s).unwrap(),
                ServerMessage::Frame {
                    frame: fr,
                    timestamp: Duration::new(23, 424_242_000)
                },
                "{s}"
            );
            let mut s = String::new();
            write_send(&mut s, &fr);
            assert_eq!(parse_client(&s).unwrap(), ClientMessage::Send(fr), "{s}");
        }
        let mut s = String::new();
        write_frame(&mut s, &cases[0], Duration::new(23, 424_242_000));
        assert_eq!(s, "< frame 123 23.424242 11223344 >");
    }

    #[test]
    fn documented_examples_parse() {
        assert_eq!(
            parse_client("< send 1AAAAAAA 2 1 F1 >").unwrap(),
            ClientMessage::Send(f(CanId::Extended(0x1AAA_AAAA), &[1, 0xF1]))
        );
        assert_eq!(
            parse_client("< send 123 0 >").unwrap(),
            ClientMessage::Send(f(CanId::Standard(0x123), &[]))
        );
        // python-can writes lower-case bytes without padding
        assert_eq!(
            parse_client("< send 080 3 a 0 ff >").unwrap(),
            ClientMessage::Send(f(CanId::Standard(0x80), &[0xA, 0, 0xFF]))
        );
        assert_eq!(
            parse_server("< frame 123 23.424242 11 22 33 44 >").unwrap(),
            ServerMessage::Frame {
                frame: f(CanId::Standard(0x123), &[0x11, 0x22, 0x33, 0x44]),
                timestamp: Duration::new(23, 424_242_000)
            }
        );
        assert_eq!(
            parse_server("< error 040 1.5 >").unwrap(),
            ServerMessage::ErrorFrame {
                class: 0x40,
                timestamp: Duration::from_millis(1500)
            }
        );
        assert_eq!(
            parse_server("< error unknown command >").unwrap(),
            ServerMessage::Error("unknown command".into())
        );
        assert_eq!(
            parse_client("< open vcan0 >").unwrap(),
            ClientMessage::Open("vcan0".into())
        );
        assert_eq!(parse_server("< hi >").unwrap(), ServerMessage::Hi);
        assert_eq!(parse_client("<rawmode>").unwrap(), ClientMessage::RawMode);
    }

    #[test]
    fn bad_messages_are_errors_that_say_why() {
        for (m, why) in [
            ("< send 123 9 >", "length"),
            ("< send 123 2 11 >", "2 but 1"),
            ("< send 800 0 >", "above 7FF"),
            ("< send 12345 0 >", "1..3"),
            ("< send 1G3 0 >", "not hex"),
            ("< send 123 1 123 >", "data byte"),
            ("< >", "empty"),
            ("< open >", "exactly one"),
        ] {
            let e = parse_client(m).expect_err(m).to_string();
            assert!(e.contains(why), "{m}: {e}");
        }
        for (m, why) in [
            ("< frame 123 >", "needs ID"),
            ("< frame 123 1.x 00 >", "timestamp"),
            ("< frame 123 1.0 123 >", "hex byte pairs"),
            ("< frame 123 1.0 00112233445566778899 >", "hex byte pairs"),
            ("< frame 123 1.0 1 2 3 4 5 6 7 8 9 >", "more than 8"),
        ] {
            let e = parse_server(m).expect_err(m).to_string();
            assert!(e.contains(why), "{m}: {e}");
        }
    }

    #[test]
    fn splitter_handles_fragments_garbage_and_coalescing() {
        let mut s = MessageSplitter::new();
        s.extend(b"< hi >< ok ><fra");
        assert_eq!(s.next_message().unwrap(), Some("< hi >"));
        assert_eq!(s.next_message().unwrap(), Some("< ok >"));
        assert_eq!(s.next_message().unwrap(), None);
        s.extend(b"me 123 1.0 00 >\n  junk< echo >");
        assert_eq!(s.next_message().unwrap(), Some("<frame 123 1.0 00 >"));
        assert!(matches!(s.next_message(), Err(ProtocolError::Garbage(g)) if g.contains("junk")));
        assert_eq!(s.next_message().unwrap(), Some("< echo >"));
        assert_eq!(s.next_message().unwrap(), None);
        s.extend(&[b'<'; 600]);
        assert_eq!(s.next_message(), Err(ProtocolError::Overlong));
        assert_eq!(s.buffered(), 0);
        s.extend(b"< \xff >");
        assert_eq!(s.next_message(), Err(ProtocolError::NotAscii));
        s.extend(b"< ok >");
        assert_eq!(s.next_message().unwrap(), Some("< ok >"));
    }
}
