//! Compiled per-message codecs: bit extraction and insertion, scaling, range checks.
//!
//! A [`MessageCodec`] is built once from the DBC (see [`crate::Database`]) and is cheap to clone
//! (it shares its compiled tables behind an `Arc`). Decoding writes physical values into a
//! caller-provided `&mut [f64]` (one slot per signal, in DBC order) and allocates nothing;
//! errors carry the message name as a shared `Arc<str>`.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crate::error::{DecodeError, EncodeError, LookupError};
use crate::frame::{CanFrame, CanId, FdFlags};

/// Bit numbering and byte order of a signal, as in the DBC's `@1` / `@0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ByteOrder {
    /// `@1`: little endian; the start bit is the least significant bit.
    Intel,
    /// `@0`: big endian; the start bit is the most significant bit (DBC "sawtooth" numbering).
    Motorola,
}

/// How a signal's raw bits are interpreted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ValueKind {
    /// `+`: unsigned integer.
    Unsigned,
    /// `-`: two's complement signed integer.
    Signed,
    /// `SIG_VALTYPE_ ... : 1`: IEEE 754 single precision (32 bits).
    Float32,
    /// `SIG_VALTYPE_ ... : 2`: IEEE 754 double precision (64 bits).
    Float64,
}

/// A signal's role in simple multiplexing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Multiplex {
    /// Always present.
    Plain,
    /// `M`: the multiplexor (switch) of the message.
    Multiplexor,
    /// `mN`: present only while the multiplexor's raw value is N.
    Multiplexed(u64),
    /// `mNM`: a multiplexor that is itself multiplexed (extended multiplexing: present while
    /// its own multiplexor's value is N, and selects signals by its value).
    MultiplexedMultiplexor(u64),
}

mod bit_layout;
mod mux_tree;
mod signal_codec;

pub(crate) use bit_layout::{BitLayout, words};
pub(crate) use mux_tree::{MuxNode, MuxTree, SlicePos, TreeError};
pub(crate) use signal_codec::FastRange;
pub use signal_codec::SignalCodec;

use crate::warning::LoadWarning;

/// How `decode` of a classic frame runs for one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum DecodePlan {
    /// Every signal from the two 64-bit words, no multiplexing.
    Words,
    /// From the two words, simple multiplexing by signal `.0`.
    WordsMux(usize),
    /// Through the multiplexing tree from the byte slice (cantools' semantics): extended
    /// multiplexing, signals outside the first 8 bytes, layouts cantools cannot unpack.
    Tree,
}

/// Everything the codec of one message knows, shared by its clones.
#[derive(Debug, Clone)]
pub(crate) struct MessageInner {
    pub(crate) name: Arc<str>,
    pub(crate) id: CanId,
    pub(crate) len: usize,
    pub(crate) transmitter: Option<String>,
    pub(crate) comment: Option<String>,
    pub(crate) cycle_time: Option<Duration>,
    pub(crate) e2e_data_id: Option<u16>,
    pub(crate) e2e_profile: Option<String>,
    /// The E2E fields' signals, when the configuration named them (else the defaults).
    pub(crate) e2e_fields: Option<crate::E2eFields>,
    pub(crate) signals: Vec<SignalCodec>,
    /// `signals[i].layout()`, packed for the decode loop.
    pub(crate) layouts: Box<[BitLayout]>,
    /// Index of the multiplexor signal, if any.
    pub(crate) multiplexor: Option<usize>,
    pub(crate) decode_errors: ErrorCount,
    /// How `decode` runs.
    pub(crate) plan: DecodePlan,
    /// The byte-slice decoder (`decode_bytes`), for every message.
    pub(crate) tree: MuxTree,
    /// Every signal fits the classic 8-byte words (the word paths need it).
    pub(crate) fits_words: bool,
    /// Every signal lies in the frame (encoding needs it).
    pub(crate) fits_frame: bool,
    /// CAN FD: longer than 8 bytes, or `VFrameFormat` CAN FD.
    pub(crate) is_fd: bool,
    /// Problems found at load time.
    pub(crate) warnings: Vec<LoadWarning>,
}

/// A message's count of refused frames. A copy (of a [`MessageInner`] that
/// [`crate::Database::set_e2e`] changes while its codec has clones) counts on from the
/// original's count on its own.
#[derive(Debug, Default)]
pub(crate) struct ErrorCount(AtomicU64);

impl ErrorCount {
    pub(crate) fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
    pub(crate) fn bump(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
}

impl Clone for ErrorCount {
    fn clone(&self) -> Self {
        ErrorCount(AtomicU64::new(self.get()))
    }
}

/// The compiled codec of one message. Cheap to clone; clones share the decode-error counter.
///
/// ```
/// # fn main() -> Result<(), wipcar_dbc::Error> {
/// let db = wipcar_dbc::Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/wipcar.dbc"))?;
/// let tilt = db.message("IMU_TILT")?;          // once, at start-up
/// let i_tilt = tilt.signal_index("TILT")?;     // once, at start-up
/// let mut values = vec![0.0; tilt.signal_count()];
/// values[i_tilt] = 0.05;
/// let frame = tilt.encode(&values)?;
/// let mut out = vec![0.0; tilt.signal_count()]; // once; decode allocates nothing
/// tilt.decode(&frame, &mut out)?;
/// assert!((out[i_tilt] - 0.05).abs() < 1e-9);
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct MessageCodec {
    pub(crate) inner: Arc<MessageInner>,
}

impl MessageCodec {
    /// The message's name.
    pub fn name(&self) -> &str {
        &self.inner.name
    }
    /// The message's name as the shared string that errors carry.
    pub fn name_arc(&self) -> &Arc<str> {
        &self.inner.name
    }
    /// The frame id.
    pub fn id(&self) -> CanId {
        self.inner.id
    }
    /// The frame length in bytes from the DBC (the only length `decode` accepts).
    pub fn len(&self) -> usize {
        self.inner.len
    }
    /// True for a 0-byte message.
    pub fn is_empty(&self) -> bool {
        self.inner.len == 0
    }
    /// The sending node, if the DBC names one.
    pub fn transmitter(&self) -> Option<&str> {
        self.inner.transmitter.as_deref()
    }
    /// The DBC comment (`CM_ BO_`).
    pub fn comment(&self) -> Option<&str> {
        self.inner.comment.as_deref()
    }
    /// The cycle time from the `GenMsgCycleTime` attribute (ms); `None` when absent or 0.
    pub fn cycle_time(&self) -> Option<Duration> {
        self.inner.cycle_time
    }
    /// The E2E Data ID from the `E2EDataID` attribute; `None` when the message has none.
    pub fn e2e_data_id(&self) -> Option<u16> {
        self.inner.e2e_data_id
    }

    /// The E2E profile's name from the `E2EProfile` attribute (or its default, or
    /// [`crate::Database::set_e2e`]); `None` when the message has none, which means the
    /// `wipcar` profile. [`crate::NO_E2E`] (`none`): no protection, timeout only.
    pub fn e2e_profile_name(&self) -> Option<&str> {
        self.inner.e2e_profile.as_deref()
    }

    /// The signals of the E2E fields: `CHECKSUM`, `COUNTER`, `DATA_ID_NIBBLE` unless
    /// [`crate::Database::set_e2e_with`] named others.
    pub fn e2e_fields(&self) -> std::borrow::Cow<'_, crate::E2eFields> {
        match &self.inner.e2e_fields {
            Some(f) => std::borrow::Cow::Borrowed(f),
            None => std::borrow::Cow::Owned(crate::E2eFields::default()),
        }
    }
    /// All signals, in DBC order; value slices of `decode` / `encode` use the same order.
    pub fn signals(&self) -> &[SignalCodec] {
        &self.inner.signals
    }
    /// Number of signals (the length `decode` and `encode` need).
    pub fn signal_count(&self) -> usize {
        self.inner.signals.len()
    }
    /// One signal by index.
    pub fn signal(&self, index: usize) -> Option<&SignalCodec> {
        self.inner.signals.get(index)
    }
    /// The index of a signal by name. Look it up once at start-up and keep the index.
    pub fn signal_index(&self, name: &str) -> Result<usize, LookupError> {
        self.inner
            .signals
            .iter()
            .position(|s| &*s.name == name)
            .ok_or_else(|| LookupError::UnknownSignal {
                message: self.name().to_owned(),
                signal: name.to_owned(),
            })
    }
    /// The index of the multiplexor signal, if the message is multiplexed.
    pub fn multiplexor(&self) -> Option<usize> {
        self.inner.multiplexor
    }
    /// True for a CAN FD message (longer than 8 bytes, or `VFrameFormat` `*CAN_FD`). Its
    /// frames decode with [`decode_bytes`](Self::decode_bytes).
    pub fn is_fd(&self) -> bool {
        self.inner.is_fd
    }
    /// The problems found in this message at load time (overlapping signals, signals past the
    /// frame, CAN FD, extended multiplexing), each with its line, message and signal. A user
    /// of the message can treat them as errors.
    pub fn warnings(&self) -> &[LoadWarning] {
        &self.inner.warnings
    }
    /// Frames refused by `decode`/`decode_signal` so far (wrong length or id), over all clones.
    pub fn decode_errors(&self) -> u64 {
        self.inner.decode_errors.get()
    }

    fn fail(&self, e: DecodeError) -> DecodeError {
        self.inner.decode_errors.bump();
        e
    }

    /// Checks id and length; returns the zero-padded data bytes.
    #[inline]
    fn check_frame<'f>(&self, frame: &'f CanFrame) -> Result<&'f [u8; 8], DecodeError> {
        if frame.id() != self.inner.id {
            return Err(self.fail(DecodeError::WrongId {
                message: self.inner.name.clone(),
                expected: self.inner.id,
                actual: frame.id(),
            }));
        }
        if frame.len() != self.inner.len {
            return Err(self.fail(DecodeError::Length {
                message: self.inner.name.clone(),
                expected: self.inner.len,
                actual: frame.len(),
            }));
        }
        Ok(frame.padded_data())
    }

    /// Decodes every signal into `out[i]` (physical value of signal i, DBC order). `out` must
    /// hold at least [`signal_count`](Self::signal_count) values; extra slots are untouched.
    ///
    /// In a multiplexed message the signals not selected by the multiplexor are not decoded
    /// and set to NaN (test with [`signal_is_active`](Self::signal_is_active)).
    ///
    /// A frame whose id or length differs from the DBC is refused and counted
    /// ([`decode_errors`](Self::decode_errors)); `out` is then left unchanged. Never panics,
    /// never allocates.
    pub fn decode(&self, frame: &CanFrame, out: &mut [f64]) -> Result<(), DecodeError> {
        let n = self.inner.signals.len();
        if out.len() < n {
            return Err(DecodeError::BufferTooSmall {
                message: self.inner.name.clone(),
                expected: n,
                actual: out.len(),
            });
        }
        let data = self.check_frame(frame)?;
        let layouts = &self.inner.layouts;
        match self.inner.plan {
            DecodePlan::Words => {
                let (le, be) = words(data);
                for (s, o) in layouts.iter().zip(out.iter_mut()) {
                    *o = s.physical(s.extract(le, be));
                }
            }
            DecodePlan::WordsMux(m) => {
                let (le, be) = words(data);
                let ms = &layouts[m];
                let sel = ms.raw_as_i64(ms.extract(le, be));
                for (s, o) in layouts.iter().zip(out.iter_mut()) {
                    *o = match s.mux {
                        Multiplex::Multiplexed(v) if v as i64 != sel => f64::NAN,
                        _ => s.physical(s.extract(le, be)),
                    };
                }
            }
            DecodePlan::Tree => return self.decode_tree_cold(frame.data(), out),
        }
        Ok(())
    }

    /// `decode` of a message that needs the tree: not the gateway's hot path.
    #[cold]
    #[inline(never)]
    fn decode_tree_cold(&self, data: &[u8], out: &mut [f64]) -> Result<(), DecodeError> {
        self.decode_tree(data, out, &mut [])
    }

    /// Decodes a frame given as its data bytes (classic or CAN FD, up to 64 bytes) with the
    /// semantics of cantools' `decode_message`: signals of multiplexing branches the frame
    /// does not select are NaN; a multiplexor value that selects nothing (and is not in its
    /// value table) and a layout cantools cannot unpack (see [`crate::WarningKind`]) are
    /// errors. `data` must have the DBC's length. Never panics, never allocates.
    pub fn decode_bytes(&self, data: &[u8], out: &mut [f64]) -> Result<(), DecodeError> {
        self.decode_bytes_active(data, out, &mut [])
    }

    /// Like [`decode_bytes`](Self::decode_bytes), and sets `active[i]` to true for every
    /// signal the frame carries (the caller clears `active`; a shorter slice marks fewer).
    pub fn decode_bytes_active(
        &self,
        data: &[u8],
        out: &mut [f64],
        active: &mut [bool],
    ) -> Result<(), DecodeError> {
        if data.len() != self.inner.len {
            return Err(self.fail(DecodeError::Length {
                message: self.inner.name.clone(),
                expected: self.inner.len,
                actual: data.len(),
            }));
        }
        self.decode_tree(data, out, active)
    }

    /// The tree decoder; kept out of line so that `decode`'s word paths stay small.
    #[inline(never)]
    fn decode_tree(
        &self,
        data: &[u8],
        out: &mut [f64],
        active: &mut [bool],
    ) -> Result<(), DecodeError> {
        let n = self.inner.signals.len();
        let Some(out) = out.get_mut(..n) else {
            return Err(DecodeError::BufferTooSmall {
                message: self.inner.name.clone(),
                expected: n,
                actual: out.len(),
            });
        };
        out.fill(f64::NAN);
        self.inner
            .tree
            .decode(&self.inner.layouts, data, out, active)
            .map_err(|e| {
                self.fail(match e {
                    TreeError::Unpack => DecodeError::Unpack {
                        message: self.inner.name.clone(),
                    },
                    TreeError::UnknownMux { signal, value } => DecodeError::UnknownMultiplexor {
                        message: self.inner.name.clone(),
                        signal: self.inner.signals[signal as usize].name.clone(),
                        value,
                    },
                })
            })
    }

    /// Signal `index`, or the error naming the message and its signal count.
    fn signal_at(&self, index: usize) -> Result<&SignalCodec, DecodeError> {
        self.inner
            .signals
            .get(index)
            .ok_or_else(|| DecodeError::NoSuchSignal {
                message: self.inner.name.clone(),
                index,
                count: self.inner.signals.len(),
            })
    }

    /// Decodes one signal (checks the frame like `decode`). Returns NaN for a multiplexed
    /// signal the frame's multiplexor does not select.
    pub fn decode_signal(&self, frame: &CanFrame, index: usize) -> Result<f64, DecodeError> {
        let s = self.signal_at(index)?;
        let data = self.check_frame(frame)?;
        if self.inner.plan == DecodePlan::Tree {
            // The tree decides whether the signal is active (allocates: not a hot-path message).
            let n = self.inner.signals.len();
            let (mut out, mut active) = (vec![f64::NAN; n], vec![false; n]);
            self.decode_tree(frame.data(), &mut out, &mut active)?;
            return Ok(if active[index] { out[index] } else { f64::NAN });
        }
        let (le, be) = words(data);
        if let (Multiplex::Multiplexed(v), Some(m)) = (s.multiplex, self.inner.multiplexor) {
            let ms = &self.inner.signals[m];
            if ms.raw_as_i64(ms.extract(le, be)) != v as i64 {
                return Ok(f64::NAN);
            }
        }
        Ok(s.to_physical(s.extract(le, be)))
    }

    /// Decodes one signal's raw integer bits (no scaling; float signals give their IEEE bits).
    pub fn decode_raw(&self, frame: &CanFrame, index: usize) -> Result<u64, DecodeError> {
        let s = self.signal_at(index)?;
        let data = self.check_frame(frame)?;
        if !self.inner.fits_words {
            let l = &self.inner.layouts[index];
            return Ok(self.inner.tree.pos[index].extract(frame.data(), l.order, l.mask));
        }
        let (le, be) = words(data);
        Ok(s.extract(le, be))
    }

    /// True if signal `index` is present in a frame whose decoded values are `decoded`, for
    /// simple multiplexing (for extended multiplexing use
    /// [`decode_bytes_active`](Self::decode_bytes_active), which marks the signals it decodes) (always
    /// true for plain signals and the multiplexor; for `mN` signals, true when int() of the
    /// decoded multiplexor's physical value is N: the decoder's and cantools' rule, which a
    /// scaled multiplexor makes differ from its raw value).
    pub fn signal_is_active(&self, index: usize, decoded: &[f64]) -> bool {
        let Some(s) = self.inner.signals.get(index) else {
            return false;
        };
        match (s.multiplex, self.inner.multiplexor) {
            (Multiplex::Multiplexed(v), Some(m)) => decoded
                .get(m)
                .is_some_and(|&phys| phys.is_finite() && phys.trunc() as i64 == v as i64),
            _ => true,
        }
    }

    /// Values that encode: for each signal the encodable value nearest to 0 (0 itself when
    /// the DBC range and the scaling allow it). A convenient start for building frames
    /// (allocates; start-up only). A multiplexor gets its first `mN` value.
    pub fn initial_values(&self) -> Vec<f64> {
        let first_mux = self
            .inner
            .signals
            .iter()
            .filter_map(|s| match s.multiplex {
                Multiplex::Multiplexed(v) => Some(v),
                _ => None,
            })
            .min();
        self.inner
            .signals
            .iter()
            .map(|s| match (s.multiplex, first_mux) {
                (Multiplex::Multiplexor, Some(v)) => v as f64 * s.factor + s.offset,
                _ => s.nearest_to_zero(),
            })
            .collect()
    }

    /// Encodes physical values (DBC order, at least [`signal_count`](Self::signal_count) of
    /// them) into a frame of the DBC's id and length; unused bits are 0.
    ///
    /// Every encoded value is checked against its DBC range (`[0|0]` = no limit; a
    /// value-table entry is accepted as cantools does) and against what its bits can carry;
    /// the error names the message and the signal. In a multiplexed message, only the
    /// signals the multiplexor value selects are encoded (the others' values are ignored).
    /// E2E fields are encoded like any signal: use [`crate::E2eSender::protect`] afterwards.
    pub fn encode(&self, values: &[f64]) -> Result<CanFrame, EncodeError> {
        self.check_encodable()?;
        let mut frame = CanFrame::new(self.inner.id, &[])
            .map_err(|_| self.mismatch(self.inner.id, self.inner.len))?;
        self.encode_into(values, &mut frame)?;
        Ok(frame)
    }

    /// Like [`encode`](Self::encode), into an existing frame (rebuilt with this message's id
    /// and length).
    pub fn encode_into(&self, values: &[f64], frame: &mut CanFrame) -> Result<(), EncodeError> {
        let signals = &self.inner.signals;
        let name = &self.inner.name;
        self.check_encodable()?;
        if values.len() < signals.len() {
            return Err(EncodeError::ValueCount {
                message: name.clone(),
                expected: signals.len(),
                actual: values.len(),
            });
        }
        let mut data = [0u8; crate::frame::MAX_FD_LEN];
        let sel = match self.inner.multiplexor {
            None => None,
            Some(m) => {
                let ms = &signals[m];
                let raw = ms.to_raw(name, values[m])?;
                // The branch a decoder takes: int() of the multiplexor's physical value as the
                // frame carries it (cantools' rule, after scaling), not its raw bits.
                let sel = ms.to_physical(raw).trunc() as i64;
                let known = signals
                    .iter()
                    .any(|s| matches!(s.multiplex, Multiplex::Multiplexed(v) if v as i64 == sel));
                let has_muxed = signals
                    .iter()
                    .any(|s| matches!(s.multiplex, Multiplex::Multiplexed(_)));
                if has_muxed && !known {
                    return Err(EncodeError::UnknownMultiplex {
                        message: name.clone(),
                        signal: ms.name.clone(),
                        value: raw,
                    });
                }
                Some(sel)
            }
        };
        for (i, (s, &v)) in signals.iter().zip(values).enumerate() {
            if let (Multiplex::Multiplexed(k), Some(sel)) = (s.multiplex, sel)
                && k as i64 != sel
            {
                continue;
            }
            let raw = s.to_raw(name, v)?;
            match (data.first_chunk_mut::<8>(), self.inner.fits_words) {
                (Some(head), true) => s.insert(head, raw),
                _ => {
                    let layout = &self.inner.layouts[i];
                    if let Some(p) = self.inner.tree.pos.get(i) {
                        p.insert(&mut data, layout.order, layout.mask, raw);
                    }
                }
            }
        }
        *frame = self
            .frame(&data[..self.inner.len])
            .map_err(|_| self.mismatch(self.inner.id, self.inner.len))?;
        Ok(())
    }

    /// A frame of this message carrying `payload`: its id, and CAN FD with the bit rate switch
    /// when the DBC marks the message FD (databases mark FD messages by their frame format; the
    /// bit rate switch is what FD buses run with, the data phase at the data bit rate). The
    /// error names a payload no frame of that kind can carry.
    pub fn frame(&self, payload: &[u8]) -> Result<CanFrame, crate::FrameError> {
        if self.inner.is_fd {
            let flags = FdFlags {
                brs: true,
                esi: false,
            };
            CanFrame::new_fd(self.inner.id, payload, flags)
        } else {
            CanFrame::new(self.inner.id, payload)
        }
    }

    /// Messages with load warnings that change the layout do not encode (as in cantools,
    /// whose encoder uses the same bit formats as its decoder).
    fn check_encodable(&self) -> Result<(), EncodeError> {
        let reason = if !self.inner.fits_frame {
            "a signal runs past the frame"
        } else if self.inner.tree.nodes.iter().any(|n| n.broken) {
            "signals overlap in one byte order"
        } else {
            return Ok(());
        };
        Err(EncodeError::Unsupported {
            message: self.inner.name.clone(),
            reason,
        })
    }

    fn mismatch(&self, id: CanId, len: usize) -> EncodeError {
        EncodeError::FrameMismatch {
            message: self.inner.name.clone(),
            id,
            len,
        }
    }
}
