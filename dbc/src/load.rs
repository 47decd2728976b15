//! DBC text -> [`Database`]: parse with can-dbc, validate, compile every signal's bit layout.
//!
//! can-dbc reports syntax errors with a position; the semantic checks here (signal outside its
//! frame, overlapping signals, unsupported features, dangling `VAL_` ...) find the line of the
//! offending definition in the text themselves.

use std::collections::{HashMap, HashSet};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::AtomicU64;
use std::time::Duration;

use can_dbc::{
    AttributeValue, ByteOrder as DbcByteOrder, Comment, Dbc, DbcError, Message, MessageId,
    MultiplexIndicator, NumericValue, Signal, SignalExtendedValueType, ValueDescription, ValueType,
};

use crate::codec::{
    ByteOrder, DecodePlan, FastRange, MessageCodec, MessageInner, Multiplex, SignalCodec, ValueKind,
};
use crate::database::Database;
use crate::e2e::DATA_ID_ATTRIBUTE;
use crate::error::LoadError;
use crate::frame::CanId;
use crate::warning::{LoadWarning, WarningKind};

mod mux;

/// Bits of the longest CAN FD frame (64 bytes).
const MAX_FRAME_BITS: u64 = 512;

/// The cycle-time attribute.
const CYCLE_ATTRIBUTE: &str = "GenMsgCycleTime";
/// The frame-format attribute (`StandardCAN`, `ExtendedCAN`, `StandardCAN_FD`, ...).
const FRAME_FORMAT_ATTRIBUTE: &str = "VFrameFormat";
/// The pseudo-message DBC editors use to hold signals of no message.
const INDEPENDENT_SIGNALS: &str = "VECTOR__INDEPENDENT_SIG_MSG";

/// Lines of the definitions in the source text, to name them in errors.
#[derive(Default)]
struct SourceIndex<'a> {
    lines: Vec<&'a str>,
    /// Message name -> (line, id token as written) of each definition.
    messages: HashMap<&'a str, Vec<(usize, &'a str)>>,
    /// (message name, signal name) -> line.
    signals: HashMap<(&'a str, &'a str), usize>,
    /// (keyword, id token, name) -> line, for `VAL_`, `SIG_VALTYPE_`, `SG_MUL_VAL_`.
    refs: HashMap<(&'a str, &'a str, &'a str), usize>,
}

impl<'a> SourceIndex<'a> {
    fn new(text: &'a str) -> Self {
        let mut idx = SourceIndex {
            lines: text.lines().collect(),
            ..Default::default()
        };
        let mut current: Option<&'a str> = None;
        for (n, raw) in idx.lines.iter().enumerate() {
            let line = n + 1;
            let mut tok = raw.split_whitespace();
            match tok.next() {
                Some("BO_") => {
                    let id = tok.next().unwrap_or("");
                    let name = tok.next().unwrap_or("").trim_end_matches(':');
                    idx.messages.entry(name).or_default().push((line, id));
                    current = Some(name);
                }
                Some("SG_") => {
                    if let (Some(m), Some(s)) = (current, tok.next()) {
                        idx.signals.entry((m, s)).or_insert(line);
                    }
                }
                Some(kw @ ("VAL_" | "SIG_VALTYPE_" | "SG_MUL_VAL_")) => {
                    current = None;
                    let id = tok.next().unwrap_or("");
                    let name = tok.next().unwrap_or("");
                    idx.refs.entry((kw, id, name)).or_insert(line);
                }
                Some(_) => current = None,
                None => {}
            }
        }
        idx
    }

    fn message_line(&self, name: &str) -> Option<usize> {
        self.messages
            .get(name)
            .and_then(|v| v.first())
            .map(|(l, _)| *l)
    }

    /// Line of the second definition of a message name, if any.
    fn duplicate_line(&self, name: &str) -> Option<usize> {
        self.messages
            .get(name)
            .and_then(|v| v.get(1))
            .map(|(l, _)| *l)
    }

    fn signal_line(&self, message: &str, signal: &str) -> Option<usize> {
        self.signals
            .get(&(message, signal))
            .copied()
            .or_else(|| self.message_line(message))
    }

    fn ref_line(&self, kw: &str, id: MessageId, name: &str) -> Option<usize> {
        self.refs
            .get(&(kw, id.raw().to_string().as_str(), name))
            .copied()
    }

    /// First line containing `token` (for can-dbc errors that only quote the text).
    fn token_line(&self, token: &str) -> Option<usize> {
        if token.is_empty() {
            return None;
        }
        self.lines
            .iter()
            .position(|l| l.contains(token))
            .map(|n| n + 1)
    }
}

/// Builds a [`LoadError::Invalid`].
fn invalid(origin: &str, line: Option<usize>, reason: String) -> LoadError {
    LoadError::Invalid {
        origin: origin.to_owned(),
        line,
        reason,
    }
}

/// Turns can-dbc's error into one naming the line.
fn parse_error(e: &DbcError, origin: &str, idx: &SourceIndex) -> LoadError {
    if let DbcError::Pest(p) = e {
        // pest's Display: " --> L:C", the source line, a caret, "= expected ...".
        let text = p.to_string();
        let pos = text
            .lines()
            .find_map(|l| l.trim().strip_prefix("--> "))
            .and_then(|lc| {
                let (l, c) = lc.split_once(':')?;
                Some((l.trim().parse().ok()?, c.trim().parse().ok()?))
            });
        let what = text
            .lines()
            .find_map(|l| l.trim().strip_prefix("= "))
            .unwrap_or("unexpected text")
            .to_owned();
        let (line, column): (usize, usize) = pos.unwrap_or((0, 0));
        let found = idx
            .lines
            .get(line.saturating_sub(1))
            .map(|l| l.trim())
            .unwrap_or("");
        let shown: String = found.chars().take(80).collect();
        return LoadError::Syntax {
            origin: origin.to_owned(),
            line,
            column,
            reason: format!("{what} in `{shown}`"),
        };
    }
    let token = match e {
        DbcError::InvalidFloat(s)
        | DbcError::InvalidInt(s)
        | DbcError::InvalidUint(s)
        | DbcError::InvalidNumericValue(s)
        | DbcError::UnknownMultiplexIndicator(s) => s.clone(),
        DbcError::MessageIdOutOfRange(v) => v.to_string(),
        _ => String::new(),
    };
    invalid(origin, idx.token_line(&token), e.to_string())
}

fn num(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

fn attr_number(v: &AttributeValue) -> Option<f64> {
    match v {
        AttributeValue::Uint(u) => Some(*u as f64),
        AttributeValue::Int(i) => Some(*i as f64),
        AttributeValue::Double(d) => Some(*d),
        AttributeValue::String(_) => None,
    }
}

/// Compiles DBC text into a database; `origin` names the text in errors.
pub(crate) fn compile(text: &str, origin: &str) -> Result<Database, LoadError> {
    let idx = SourceIndex::new(text);
    // can-dbc is not expected to panic, but a DBC loader must never take the process down.
    let parsed = catch_unwind(AssertUnwindSafe(|| Dbc::try_from(text))).map_err(|_| {
        invalid(
            origin,
            None,
            "the can-dbc parser failed on this text (internal panic)".to_owned(),
        )
    })?;
    let dbc = parsed.map_err(|e| parse_error(&e, origin, &idx))?;
    build(&dbc, origin, &idx)
}

fn build(dbc: &Dbc, origin: &str, idx: &SourceIndex) -> Result<Database, LoadError> {
    let messages: Vec<&Message> = dbc
        .messages
        .iter()
        .filter(|m| m.name != INDEPENDENT_SIGNALS)
        .collect();

    check_references(dbc, &messages, origin, idx)?;

    let mut codecs = Vec::with_capacity(messages.len());
    let mut by_name = HashMap::new();
    let mut by_id = HashMap::new();
    let mut names = HashSet::new();
    for m in &messages {
        if !names.insert(m.name.as_str()) {
            return Err(invalid(
                origin,
                idx.duplicate_line(&m.name),
                format!("message name {} defined twice", m.name),
            ));
        }
    }
    for m in messages {
        let line = idx.message_line(&m.name);
        let codec = build_message(dbc, m, origin, idx)?;
        by_name.insert(m.name.clone(), codecs.len());
        if let Some(other) = by_id.insert(codec.id(), codecs.len()) {
            let other: &MessageCodec = &codecs[other];
            return Err(invalid(
                origin,
                line,
                format!(
                    "message {} has id {}, already used by message {}",
                    m.name,
                    codec.id(),
                    other.name()
                ),
            ));
        }
        codecs.push(codec);
    }

    let comment = dbc.comments.iter().find_map(|c| match c {
        Comment::Plain { comment } => Some(comment.clone()),
        _ => None,
    });
    Ok(Database {
        origin: Arc::from(origin),
        version: dbc.version.0.clone(),
        comment,
        nodes: dbc.nodes.iter().map(|n| n.0.clone()).collect(),
        messages: codecs,
        by_name,
        by_id,
        unknown_ids: Arc::new(AtomicU64::new(0)),
    })
}

/// Dangling references that would change decoding are errors; dangling comments are logged.
fn check_references(
    dbc: &Dbc,
    messages: &[&Message],
    origin: &str,
    idx: &SourceIndex,
) -> Result<(), LoadError> {
    // Dangling references that would change decoding are errors.
    for vd in &dbc.value_descriptions {
        if let ValueDescription::Signal {
            message_id, name, ..
        } = vd
            && dbc.signal_by_name(*message_id, name).is_none()
        {
            return Err(invalid(
                origin,
                idx.ref_line("VAL_", *message_id, name),
                format!(
                    "VAL_ for signal {name} of message id {}, which the DBC does not define",
                    message_id.raw()
                ),
            ));
        }
    }
    for vt in &dbc.signal_extended_value_type_list {
        if dbc.signal_by_name(vt.message_id, &vt.signal_name).is_none() {
            return Err(invalid(
                origin,
                idx.ref_line("SIG_VALTYPE_", vt.message_id, &vt.signal_name),
                format!(
                    "SIG_VALTYPE_ for signal {} of message id {}, which the DBC does not define",
                    vt.signal_name,
                    vt.message_id.raw()
                ),
            ));
        }
    }
    for c in &dbc.comments {
        let dangling = match c {
            Comment::Message { id, .. } => !messages.iter().any(|m| m.id == *id),
            Comment::Signal {
                message_id, name, ..
            } => dbc.signal_by_name(*message_id, name).is_none(),
            _ => false,
        };
        if dangling {
            tracing::warn!(origin, comment = ?c, "DBC comment for an undefined message or signal ignored");
        }
    }
    Ok(())
}

/// A message's length in bytes: a CAN frame carries at most 64 (CAN FD); a longer length is no
/// frame at all (and would overflow the bit arithmetic of the layout).
fn message_len(size: u64) -> Result<usize, String> {
    usize::try_from(size)
        .ok()
        .filter(|&n| n <= 64)
        .ok_or_else(|| format!("length {size} bytes: a CAN frame carries at most 64 (CAN FD)"))
}

fn build_message(
    dbc: &Dbc,
    m: &Message,
    origin: &str,
    idx: &SourceIndex,
) -> Result<MessageCodec, LoadError> {
    let line = idx.message_line(&m.name);
    let err = |reason: String| invalid(origin, line, format!("message {}: {reason}", m.name));
    let id = message_id(m, idx, &err)?;
    let len = message_len(m.size).map_err(err)?;
    let name: Arc<str> = Arc::from(m.name.as_str());

    let mut signals: Vec<SignalCodec> = Vec::with_capacity(m.signals.len());
    let mut seen = HashSet::new();
    let mut multiplexor = None;
    for s in &m.signals {
        let sline = idx.signal_line(&m.name, &s.name);
        let serr = |reason: String| {
            invalid(
                origin,
                sline,
                format!("message {}, signal {}: {reason}", m.name, s.name),
            )
        };
        if !seen.insert(s.name.as_str()) {
            return Err(serr("defined twice in the message".to_owned()));
        }
        let signal = build_signal(dbc, m, s, &serr)?;
        if signal.multiplex == Multiplex::Multiplexor && multiplexor.is_none() {
            multiplexor = Some(signals.len());
        }
        signals.push(signal);
    }
    let (cycle_time, e2e_data_id, fd_format, e2e_profile) = message_attributes(dbc, m, &err)?;
    let is_fd = len > 8 || fd_format;

    let mut warnings = Vec::new();
    let warn = |kind, signal: Option<&str>, reason: String| LoadWarning {
        kind,
        line: signal.and_then(|s| idx.signal_line(&m.name, s)).or(line),
        message: m.name.clone(),
        signal: signal.map(str::to_owned),
        reason,
    };
    let frame_bits = 8 * len as u64;
    let mut in_frame = Vec::with_capacity(signals.len());
    for sig in &signals {
        let ok = sig.network_end() <= frame_bits;
        if !ok {
            warnings.push(warn(
                WarningKind::OutOfFrame,
                Some(&sig.name),
                format!(
                    "start bit {} with {} bits ({:?}) runs past the {len}-byte frame: its frames do not decode (as in cantools)",
                    sig.start_bit, sig.len, sig.byte_order
                ),
            ));
        }
        in_frame.push(ok);
    }
    let fits_frame = in_frame.iter().all(|&ok| ok);
    let fits_words = len <= 8 && fits_frame;

    let tree = mux::build_tree(dbc, m, &signals, &in_frame, &mut warnings, &warn).map_err(err)?;
    let irregular = warnings.iter().any(|w| w.kind == WarningKind::Multiplexing);
    let broken = tree.nodes.iter().any(|n| n.broken);
    let mux_is_raw = multiplexor.is_none_or(|i: usize| {
        let s = &signals[i];
        s.factor == 1.0 && s.offset == 0.0
    });
    let plan = if !fits_words || broken || irregular || !mux_is_raw {
        DecodePlan::Tree
    } else {
        match multiplexor {
            Some(i) => DecodePlan::WordsMux(i),
            None => DecodePlan::Words,
        }
    };

    let layouts = signals.iter().map(SignalCodec::layout).collect();
    Ok(MessageCodec {
        inner: Arc::new(MessageInner {
            name,
            id,
            len,
            transmitter: m.transmitter.clone(),
            comment: dbc.message_comment(m.id).map(str::to_owned),
            cycle_time,
            e2e_data_id,
            e2e_profile,
            e2e_fields: None,
            signals,
            layouts,
            multiplexor,
            decode_errors: Default::default(),
            plan,
            tree,
            fits_words,
            fits_frame,
            is_fd,
            warnings,
        }),
    })
}

/// The message's frame id, checked against the text (can-dbc truncates standard ids to 16 bits).
fn message_id(
    m: &Message,
    idx: &SourceIndex,
    err: &dyn Fn(String) -> LoadError,
) -> Result<CanId, LoadError> {
    if let Some((_, tok)) = idx.messages.get(m.name.as_str()).and_then(|v| v.first())
        && let Ok(written) = tok.parse::<u64>()
        && written != u64::from(m.id.raw())
    {
        return Err(err(format!(
            "id {written} is out of range (standard ids are 0..=2047, extended ids are written with bit 31 set)"
        )));
    }
    match m.id {
        MessageId::Standard(v) if v <= 0x7FF => Ok(CanId::Standard(v)),
        MessageId::Standard(v) => Err(err(format!(
            "standard id {v} is out of range 0..=2047 (write extended ids with bit 31 set)"
        ))),
        MessageId::Extended(v) => Ok(CanId::Extended(v & 0x1FFF_FFFF)),
    }
}

/// One signal of message `m` (a frame of `len` bytes), checked; `has_multiplexor` when an
/// earlier signal of the message is its multiplexor.
fn build_signal(
    dbc: &Dbc,
    m: &Message,
    s: &Signal,
    serr: &dyn Fn(String) -> LoadError,
) -> Result<SignalCodec, LoadError> {
    if s.size == 0 || s.size > 64 {
        return Err(serr(format!("length {} bits is not 1..=64", s.size)));
    }
    if s.start_bit >= MAX_FRAME_BITS {
        return Err(serr(format!(
            "start bit {} is beyond any CAN FD frame ({MAX_FRAME_BITS} bits)",
            s.start_bit
        )));
    }
    let size = s.size as u8;
    let kind = signal_kind(dbc, m, s, serr)?;
    let (byte_order, shift) = signal_position(s);
    if !s.factor.is_finite() || s.factor == 0.0 {
        return Err(serr(format!(
            "factor {} must be finite and non-zero",
            s.factor
        )));
    }
    if !s.offset.is_finite() {
        return Err(serr(format!("offset {} must be finite", s.offset)));
    }
    let (min, max) = (num(&s.min), num(&s.max));
    if !min.is_finite() || !max.is_finite() {
        return Err(serr(format!("range [{min}|{max}] must be finite")));
    }
    let (min, max) = if min == 0.0 && max == 0.0 {
        (None, None)
    } else if min > max {
        return Err(serr(format!("range [{min}|{max}]: minimum above maximum")));
    } else {
        (Some(min), Some(max))
    };
    let multiplex = match s.multiplexer_indicator {
        MultiplexIndicator::Plain => Multiplex::Plain,
        MultiplexIndicator::Multiplexor => {
            if matches!(kind, ValueKind::Float32 | ValueKind::Float64) {
                return Err(serr("a multiplexor cannot be a float signal".to_owned()));
            }
            Multiplex::Multiplexor
        }
        MultiplexIndicator::MultiplexedSignal(v) => Multiplex::Multiplexed(v),
        MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => {
            Multiplex::MultiplexedMultiplexor(v)
        }
    };
    let values = dbc
        .value_descriptions_for_signal(m.id, &s.name)
        .map(|v| {
            v.iter()
                .map(|d| (d.id, d.description.clone()))
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    let mask = if size == 64 {
        u64::MAX
    } else {
        (1u64 << size) - 1
    };
    let mut codec = SignalCodec {
        name: Arc::from(s.name.as_str()),
        start_bit: s.start_bit as u16,
        len: size,
        byte_order,
        kind,
        factor: s.factor,
        offset: s.offset,
        min,
        max,
        unit: s.unit.clone(),
        multiplex,
        values,
        comment: dbc.signal_comment(m.id, &s.name).map(str::to_owned),
        receivers: s.receivers.clone(),
        shift,
        mask,
        inv_factor: 1.0 / s.factor,
        fast: FastRange::NONE,
    };
    codec.fast = FastRange::of(&codec);
    Ok(codec)
}

/// The signal's value kind (`SIG_VALTYPE_` or its sign), with the float widths checked.
fn signal_kind(
    dbc: &Dbc,
    m: &Message,
    s: &Signal,
    serr: &dyn Fn(String) -> LoadError,
) -> Result<ValueKind, LoadError> {
    let kind = match dbc.extended_value_type_for_signal(m.id, &s.name) {
        Some(SignalExtendedValueType::IEEEfloat32Bit) => ValueKind::Float32,
        Some(SignalExtendedValueType::IEEEdouble64bit) => ValueKind::Float64,
        Some(SignalExtendedValueType::SignedOrUnsignedInteger) | None => match s.value_type {
            ValueType::Signed => ValueKind::Signed,
            ValueType::Unsigned => ValueKind::Unsigned,
        },
    };
    match kind {
        ValueKind::Float32 if s.size != 32 => Err(serr(format!(
            "IEEE float signal must be 32 bits, not {}",
            s.size
        ))),
        ValueKind::Float64 if s.size != 64 => Err(serr(format!(
            "IEEE double signal must be 64 bits, not {}",
            s.size
        ))),
        _ => Ok(kind),
    }
}

/// The signal's byte order and the shift of its least significant bit in the 64-bit word of
/// that order (0 for a signal outside the first 8 bytes: the word paths never read those).
fn signal_position(s: &Signal) -> (ByteOrder, u8) {
    match s.byte_order {
        DbcByteOrder::LittleEndian => {
            let fits = s.start_bit.saturating_add(s.size) <= 64;
            (ByteOrder::Intel, if fits { s.start_bit as u8 } else { 0 })
        }
        DbcByteOrder::BigEndian => {
            // Position counted from the first byte's most significant bit.
            let msb = (s.start_bit / 8) * 8 + 7 - (s.start_bit % 8);
            let fits = s.start_bit < 64 && msb + s.size <= 64;
            let shift = if fits { 63 - (msb + s.size - 1) } else { 0 };
            (ByteOrder::Motorola, shift as u8)
        }
    }
}

/// The message's E2E profile attribute (its default included): the profile's name, checked
/// where it is used ([`crate::E2eLayout::from_codec`]), so that a bad name in a message nobody
/// protects does not refuse the file.
const PROFILE_ATTRIBUTE: &str = crate::e2e::PROFILE_ATTRIBUTE;

/// The message's cycle time and E2E Data ID attributes, checked; its FD frame format; its E2E
/// profile's name (`None` when not given or empty).
#[allow(clippy::type_complexity)]
fn message_attributes(
    dbc: &Dbc,
    m: &Message,
    err: &dyn Fn(String) -> LoadError,
) -> Result<(Option<Duration>, Option<u16>, bool, Option<String>), LoadError> {
    let cycle_time = match dbc.resolved_message_attribute(m.id, CYCLE_ATTRIBUTE) {
        None => None,
        Some(v) => {
            let ms = attr_number(v)
                .filter(|ms| ms.is_finite() && (0.0..=1.0e9).contains(ms))
                .ok_or_else(|| {
                    err(format!(
                        "{CYCLE_ATTRIBUTE} = {v:?} is not a number of milliseconds"
                    ))
                })?;
            (ms > 0.0).then(|| Duration::from_micros((ms * 1000.0).round() as u64))
        }
    };
    let e2e_data_id = match dbc.message_attribute(m.id, DATA_ID_ATTRIBUTE) {
        None => None,
        Some(v) => {
            let n = attr_number(v)
                .filter(|n| n.fract() == 0.0 && (0.0..=65535.0).contains(n))
                .ok_or_else(|| {
                    err(format!(
                        "{DATA_ID_ATTRIBUTE} = {v:?} is not an integer 0..=65535"
                    ))
                })?;
            Some(n as u16)
        }
    };
    // `VFrameFormat` as an enum string (`StandardCAN_FD`, `ExtendedCAN_FD`), as cantools reads it.
    let fd_format = matches!(
        dbc.resolved_message_attribute(m.id, FRAME_FORMAT_ATTRIBUTE),
        Some(AttributeValue::String(f)) if f.ends_with("CAN_FD")
    );
    let e2e_profile = match dbc.resolved_message_attribute(m.id, PROFILE_ATTRIBUTE) {
        Some(AttributeValue::String(p)) if !p.trim().is_empty() => Some(p.trim().to_owned()),
        _ => None,
    };
    Ok((cycle_time, e2e_data_id, fd_format, e2e_profile))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_index_finds_definitions() {
        let text = "VERSION \"\"\n\nBO_ 10 A: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\n\nBO_ 2147483659 B: 8 TX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" RX\nVAL_ 10 S 0 \"Z\" ;\n";
        let idx = SourceIndex::new(text);
        assert_eq!(idx.message_line("A"), Some(3));
        assert_eq!(idx.message_line("B"), Some(6));
        assert_eq!(idx.signal_line("A", "S"), Some(4));
        assert_eq!(idx.signal_line("B", "S"), Some(7));
        assert_eq!(
            idx.signal_line("B", "NOPE"),
            Some(6),
            "falls back to the message"
        );
        assert_eq!(idx.ref_line("VAL_", MessageId::Standard(10), "S"), Some(8));
        assert_eq!(idx.ref_line("VAL_", MessageId::Extended(11), "S"), None);
        assert_eq!(idx.token_line("2147483659"), Some(6));
        assert_eq!(idx.messages["B"][0].1, "2147483659");
    }

    #[test]
    fn pest_errors_become_line_and_column() {
        let text = "VERSION \"\"\nBO_ 1 A: 8 TX\n SG_ S : x|8@1+ (1,0) [0|0] \"\" RX\n";
        let e = compile(text, "f.dbc").expect_err("bad start bit");
        match e {
            LoadError::Syntax {
                origin,
                line,
                column,
                reason,
            } => {
                assert_eq!((origin.as_str(), line), ("f.dbc", 3));
                assert!(column >= 2, "column {column}");
                assert!(reason.contains("SG_ S : x|8"), "{reason}");
            }
            other => panic!("expected a syntax error, got {other:?}"),
        }
    }
}
