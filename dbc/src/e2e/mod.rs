//! End-to-end protection: a counter and a CRC per message under one of several profiles
//! ([`E2eProfile`]: wipcar's own, AUTOSAR Profile 1 variants 1A/1B/1C, Profile 5), and the
//! receiver's state machine after AUTOSAR E2E_SM.
//!
//! # The `wipcar` profile (what a firmware team implements for dbc/wipcar.dbc)
//! Every protected message has an 8-bit, byte-aligned signal `CHECKSUM` and a 4-bit signal
//! `COUNTER`; its Data ID is the message attribute `E2EDataID` (in wipcar.dbc: CHECKSUM =
//! byte 0, COUNTER = bits 8..11, Data ID = frame id).
//! - The sender increments COUNTER by one per transmitted frame, 0, 1, ..., 14, 0, ...
//!   (15 is never sent), writes it and every other signal, then writes CHECKSUM last.
//! - CHECKSUM = CRC-8/SAE-J1850 (width 8, poly 0x1D, init 0xFF, not reflected, xorout 0xFF;
//!   check("123456789") = 0x4B) over `[DataID & 0xFF, DataID >> 8]` followed by every data
//!   byte of the frame except the CHECKSUM byte, in order (wipcar.dbc: bytes 1..=7).
//!
//! # The receiver
//! [`E2eReceiver::check`] classifies each frame ([`E2eCheck`]): `WrongCrc` (CRC mismatch, or
//! id/length not those of the DBC: the CRC covers exactly the DBC's bytes), then by the counter
//! delta to the last accepted counter, modulo the counter's range (15, or 256 in Profile 5):
//! 0 = `Repeated`, 1..=`max_delta_counter` = `Ok`, otherwise (or a 4-bit COUNTER = 15)
//! `WrongSequence`. In Profile 1C a frame without the Data ID's nibble is `WrongCrc`. The first frame, and the first after a
//! timeout, has no reference and counts as `Ok` (it synchronises the counter). A
//! `WrongSequence` with a valid counter resynchronises to it.
//!
//! The state ([`E2eState`]) follows AUTOSAR E2E_SM over a sliding window of the last
//! `window_size` results, in which `Ok` counts as OK, `WrongCrc` and `WrongSequence` count as
//! errors, and `Repeated` counts as neither:
//! - `NoData` -> `Init` on the first `Ok` frame (window restarted);
//! - `Init` -> `Valid` when errors <= `max_error_init` and OKs >= `min_ok_init`;
//!   `Init` -> `Invalid` when errors > `max_error_init`;
//! - `Valid` stays while errors <= `max_error_valid` and OKs >= `min_ok_valid`, else `Invalid`;
//! - `Invalid` -> `Valid` when errors <= `max_error_invalid` and OKs >= `min_ok_invalid`.
//!
//! A message without E2E ([`NO_E2E`], `none`: the `E2EProfile` attribute or
//! [`crate::Database::set_e2e`]) has no layout: its receiver counts each frame of the
//! message's id and length as `Ok` and anything else as `WrongCrc`; the window, the states and
//! the timeout are the same.
//!
//! Timeout (like opendbc's `can_valid`): when no `Ok` frame arrived for
//! `GenMsgCycleTime x timeout_cycles` (or [`E2eConfig::timeout`]), the receiver is timed out:
//! state `Invalid`, counter reference dropped, window cleared; the next `Ok` frame restarts it
//! in `Init`. Time is passed in as a `Duration` (no clock is read here).

use std::sync::Arc;

use crate::codec::{ByteOrder, MessageCodec, Multiplex, SignalCodec, ValueKind};
use crate::error::{EncodeError, LookupError};
use crate::frame::{CanFrame, CanId};

mod crc_table;
mod profile;

use crc_table::CrcTable;

pub use profile::{E2eProfile, P01_CRC, P01DataIdMode, P05_CRC, UnknownProfile, WIPCAR_CRC};

/// The `wipcar` profile's CRC (CRC-8/SAE-J1850), under its older name.
pub const E2E_CRC: crc::Crc<u8> = WIPCAR_CRC;

/// The largest counter value a 4-bit counter sends (it runs 0..=14; 15 is never sent).
pub const COUNTER_MAX: u8 = 14;

/// Name of the checksum signal of an E2E protected message, unless [`E2eFields`] say otherwise.
pub const CHECKSUM_SIGNAL: &str = crate::vocab::signal::CHECKSUM;
/// Name of the counter signal of an E2E protected message, unless [`E2eFields`] say otherwise.
pub const COUNTER_SIGNAL: &str = crate::vocab::signal::COUNTER;
/// Name of the signal that carries the Data ID's nibble in AUTOSAR Profile 1C, unless
/// [`E2eFields`] say otherwise.
pub const DATA_ID_NIBBLE_SIGNAL: &str = "DATA_ID_NIBBLE";

/// The signals that hold a message's E2E fields (AUTOSAR's CRCOffset, CounterOffset and, in
/// Profile 1C, the Data ID nibble's offset are those signals' positions). Real databases name
/// them as they like (`CRC_DRIVE`, `ALIVE_COUNTER`, ...): the configuration says which
/// ([`crate::Database::set_e2e_with`]); the default is `CHECKSUM`, `COUNTER`, `DATA_ID_NIBBLE`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct E2eFields {
    /// The CRC's signal.
    pub checksum: String,
    /// The counter's signal.
    pub counter: String,
    /// Profile 1C's Data ID nibble's signal.
    pub data_id_nibble: String,
}

impl Default for E2eFields {
    fn default() -> Self {
        E2eFields {
            checksum: CHECKSUM_SIGNAL.to_owned(),
            counter: COUNTER_SIGNAL.to_owned(),
            data_id_nibble: DATA_ID_NIBBLE_SIGNAL.to_owned(),
        }
    }
}
/// Name of the message attribute holding the Data ID.
pub const DATA_ID_ATTRIBUTE: &str = "E2EDataID";
/// Name of the message attribute (a string) naming the E2E profile ([`E2eProfile::ALL`]'s
/// names, or [`NO_E2E`]; none or empty: `wipcar`).
pub const PROFILE_ATTRIBUTE: &str = "E2EProfile";
/// The profile name of a message without E2E protection: no CRC and no counter, only the
/// receiver's timeout (and its id and length check). Senders send the encoded frame as it is.
pub const NO_E2E: &str = "none";

/// Which frames are one message's: its id and DBC length (the CRC covers exactly the DBC's
/// bytes), and its name for errors. Shared by layouts, senders and receivers, with or without
/// E2E.
#[derive(Debug, Clone)]
pub(crate) struct FrameKey {
    pub(crate) message: Arc<str>,
    id: CanId,
    pub(crate) len: usize,
}

impl FrameKey {
    pub(crate) fn of(codec: &MessageCodec) -> Self {
        FrameKey {
            message: codec.name_arc().clone(),
            id: codec.id(),
            len: codec.len(),
        }
    }

    /// True if the frame has the message's id and DBC length.
    #[inline]
    pub(crate) fn matches(&self, frame: &CanFrame) -> bool {
        frame.id() == self.id && frame.len() == self.len
    }

    /// `matches`, as the encoder's error.
    pub(crate) fn check(&self, frame: &CanFrame) -> Result<(), EncodeError> {
        if self.matches(frame) {
            Ok(())
        } else {
            Err(EncodeError::FrameMismatch {
                message: self.message.clone(),
                id: frame.id(),
                len: frame.len(),
            })
        }
    }
}

/// Where the E2E fields of one message sit, taken from its DBC definition, and the profile
/// that fills them.
#[derive(Debug, Clone)]
pub struct E2eLayout {
    key: FrameKey,
    profile: E2eProfile,
    checksum_byte: usize,
    /// Bytes of the CRC (1, or 2 little-endian for Profile 5).
    crc_len: usize,
    counter: SignalCodec,
    /// Profile 1C's DATA_ID_NIBBLE signal.
    nibble: Option<SignalCodec>,
    data_id: u16,
    /// The 8-bit CRC register after the Data ID bytes, for an even and an odd counter (the
    /// same but in Profile 1B); unused by Profile 5, whose Data ID comes last.
    crc_after_data_id: [u8; 2],
    /// The CRC as one lookup per byte, for frames of the message's length (classic frames).
    table: Option<Arc<CrcTable>>,
}

impl E2eLayout {
    /// The layout of `codec`'s message under the profile its DBC names (the `E2EProfile`
    /// attribute; `wipcar` without one), with its `E2EDataID`: for `wipcar`, an 8-bit
    /// byte-aligned unsigned plain `CHECKSUM` signal and a 4-bit unsigned plain `COUNTER`
    /// signal ([`E2eLayout::with_profile`] for the others). This is what the gateway's and the
    /// simulated vehicle's senders and receivers use, so a database says how each message is
    /// protected, for both ends.
    /// A message whose profile is [`NO_E2E`] has no layout: that is an error here
    /// ([`E2eLayout::protection`] takes it).
    pub fn from_codec(codec: &MessageCodec) -> Result<Self, LookupError> {
        Self::protection(codec)?.ok_or_else(|| LookupError::NotE2e {
            message: codec.name().to_owned(),
            reason: format!("{PROFILE_ATTRIBUTE} is {NO_E2E:?}: no E2E protection (timeout only)"),
        })
    }

    /// How `codec`'s message is protected: the layout of the profile its DBC names (as
    /// [`E2eLayout::from_codec`]), or `None` for [`NO_E2E`]. The receivers and senders of
    /// [`E2eReceiver::new`] and [`E2eSender::new`] follow it.
    pub fn protection(codec: &MessageCodec) -> Result<Option<Self>, LookupError> {
        let profile = match codec.e2e_profile_name() {
            None => Some(E2eProfile::Wipcar),
            Some(name) => E2eProfile::parse_or_none(name).map_err(|e| LookupError::NotE2e {
                message: codec.name().to_owned(),
                reason: format!("{PROFILE_ATTRIBUTE}: {e}"),
            })?,
        };
        match profile {
            Some(p) => Self::with_profile(codec, p, None).map(Some),
            None => Ok(None),
        }
    }

    /// The layout of `codec`'s message under `profile`, with `data_id` (else the message's
    /// `E2EDataID` attribute). The message needs a `CHECKSUM` signal of the profile's CRC width
    /// filling whole bytes (16-bit: little-endian), a `COUNTER` signal of its counter width,
    /// both unsigned and not multiplexed, and for Profile 1C a 4-bit `DATA_ID_NIBBLE` signal
    /// and a Data ID below 0x1000 (the signals' names: the message's [`E2eFields`]), all in
    /// the frame's first 8 bytes.
    pub fn with_profile(
        codec: &MessageCodec,
        profile: E2eProfile,
        data_id: Option<u16>,
    ) -> Result<Self, LookupError> {
        let not_e2e = |reason: String| LookupError::NotE2e {
            message: codec.name().to_owned(),
            reason: format!("profile {profile}: {reason}"),
        };
        let find = |name: &str| {
            codec
                .signal_index(name)
                .map_err(|_| not_e2e(format!("no {name} signal")))
                .map(|i| &codec.signals()[i])
        };
        let plain_unsigned =
            |s: &SignalCodec| s.kind() == ValueKind::Unsigned && s.multiplex() == Multiplex::Plain;
        let fields = codec.e2e_fields();
        let (cs_name, ct_name) = (fields.checksum.as_str(), fields.counter.as_str());
        let checksum = find(cs_name)?;
        let counter = find(ct_name)?;
        let crc_bits = profile.crc_bits();
        let mask = checksum.le_bit_mask();
        let full = if crc_bits == 8 { 0xFF } else { 0xFFFF };
        if checksum.bit_len() != crc_bits
            || !plain_unsigned(checksum)
            || mask.trailing_zeros() % 8 != 0
            || (mask >> mask.trailing_zeros()) != full
            || (crc_bits == 16 && checksum.byte_order() != ByteOrder::Intel)
        {
            return Err(not_e2e(format!(
                "{cs_name} must be an unsigned plain {crc_bits}-bit signal filling {}",
                if crc_bits == 8 {
                    "one byte"
                } else {
                    "two bytes, little-endian (@1)"
                }
            )));
        }
        let past_the_frame = |s: &SignalCodec, name: &str| {
            field_outside(s, codec.len()).map_or(Ok(()), |why| {
                Err(not_e2e(format!("{name} lies past the frame's {why}")))
            })
        };
        past_the_frame(checksum, cs_name)?;
        past_the_frame(counter, ct_name)?;
        let checksum_byte = (mask.trailing_zeros() / 8) as usize;
        let counter_bits = profile.counter_bits();
        if counter.bit_len() != counter_bits || !plain_unsigned(counter) {
            return Err(not_e2e(format!(
                "{ct_name} must be an unsigned plain {counter_bits}-bit signal"
            )));
        }
        let data_id = match data_id.or_else(|| codec.e2e_data_id()) {
            Some(d) => d,
            None => {
                return Err(not_e2e(format!(
                    "no {DATA_ID_ATTRIBUTE} attribute (or data_id in the configuration)"
                )));
            }
        };
        let nibble = if profile == E2eProfile::P01(P01DataIdMode::Nibble) {
            let nb_name = fields.data_id_nibble.as_str();
            let n = find(nb_name)?;
            past_the_frame(n, nb_name)?;
            if n.bit_len() != 4 || !plain_unsigned(n) {
                return Err(not_e2e(format!(
                    "{nb_name} must be an unsigned plain 4-bit signal"
                )));
            }
            if data_id > 0x0FFF {
                return Err(not_e2e(format!(
                    "Data ID 0x{data_id:04X} has a non-zero top nibble, which variant 1C cannot send"
                )));
            }
            Some(n.clone())
        } else {
            None
        };
        let crc_after_data_id = crc_after_data_id(profile, data_id);
        let mut layout = E2eLayout {
            key: FrameKey::of(codec),
            profile,
            checksum_byte,
            crc_len: usize::from(crc_bits / 8),
            counter: counter.clone(),
            nibble,
            data_id,
            crc_after_data_id,
            table: None,
        };
        let crc_bytes = layout.checksum_byte..layout.checksum_byte + layout.crc_len;
        layout.table = CrcTable::build(layout.key.len, crc_bytes, crc_bits == 16, |d, parity| {
            layout.digest_crc(d, parity)
        })
        .map(Arc::new);
        Ok(layout)
    }

    /// The message's name.
    pub fn message(&self) -> &str {
        &self.key.message
    }
    /// The profile.
    pub fn profile(&self) -> E2eProfile {
        self.profile
    }
    /// The Data ID mixed into the CRC.
    pub fn data_id(&self) -> u16 {
        self.data_id
    }
    /// Index of the (first) CHECKSUM byte in the frame.
    pub fn checksum_byte(&self) -> usize {
        self.checksum_byte
    }
    /// The largest counter value sent (14, or 255 in Profile 5).
    pub fn counter_max(&self) -> u8 {
        self.profile.counter_max()
    }

    /// True if the frame has this message's id and DBC length.
    #[inline]
    pub fn matches(&self, frame: &CanFrame) -> bool {
        self.key.matches(frame)
    }

    /// The CRC the frame should carry (over the Data ID and every byte but the CRC's own, as
    /// the profile says). For a frame that does not [`match`](Self::matches), the CRC over its
    /// bytes as they are.
    #[inline]
    pub fn compute_crc(&self, frame: &CanFrame) -> u16 {
        let len = frame.len();
        let data = frame.data();
        let parity = match self.profile {
            E2eProfile::P01(P01DataIdMode::Alt) => usize::from(self.counter(frame) & 1),
            _ => 0,
        };
        match &self.table {
            Some(t) if len == self.key.len => t.crc(data, parity),
            _ => self.digest_crc(data, parity),
        }
    }

    /// The profile's CRC of a frame's bytes `data`, a byte at a time, with the Data ID byte
    /// Profile 1B takes for a counter of this `parity` (0 or 1).
    fn digest_crc(&self, data: &[u8], parity: usize) -> u16 {
        let len = data.len();
        let cb = self.checksum_byte.min(len);
        let after = (cb + self.crc_len).min(len);
        let (before, rest) = (&data[..cb], &data[after..]);
        match self.profile {
            E2eProfile::Wipcar => {
                let mut d = WIPCAR_CRC.digest_with_initial(self.crc_after_data_id[0]);
                d.update(before);
                d.update(rest);
                u16::from(d.finalize())
            }
            E2eProfile::P01(_) => {
                let mut d = P01_CRC.digest_with_initial(self.crc_after_data_id[parity & 1]);
                d.update(before);
                d.update(rest);
                u16::from(d.finalize())
            }
            E2eProfile::P05 => {
                let mut d = P05_CRC.digest();
                d.update(before);
                d.update(rest);
                d.update(&self.data_id.to_le_bytes());
                d.finalize()
            }
        }
    }

    /// The CRC as received (little-endian over two bytes in Profile 5; 0 if the frame is too
    /// short to hold it).
    #[inline]
    pub fn checksum(&self, frame: &CanFrame) -> u16 {
        let d = frame.data();
        let b = |i: usize| u16::from(d.get(self.checksum_byte + i).copied().unwrap_or(0));
        if self.crc_len == 2 {
            b(0) | b(1) << 8
        } else {
            b(0)
        }
    }

    /// The COUNTER as received (0 if the frame is too short).
    #[inline]
    pub fn counter(&self, frame: &CanFrame) -> u8 {
        let (le, be) = crate::codec::words(frame.padded_data());
        self.counter.extract(le, be) as u8
    }

    /// True when the frame is this message's, its CRC is right and (Profile 1C) it carries
    /// the Data ID's nibble.
    #[inline]
    pub fn verify(&self, frame: &CanFrame) -> bool {
        if !self.matches(frame) || self.compute_crc(frame) != self.checksum(frame) {
            return false;
        }
        match &self.nibble {
            Some(n) => {
                let (le, be) = crate::codec::words(frame.padded_data());
                n.extract(le, be) == u64::from(self.data_id >> 8)
            }
            None => true,
        }
    }

    /// Writes COUNTER (any value of its width, 15 of a 4-bit one included: for fault
    /// injection) and, in Profile 1C, the Data ID's nibble, without touching CHECKSUM.
    /// Refuses a frame of another id or length.
    pub fn write_counter(&self, frame: &mut CanFrame, counter: u8) -> Result<(), EncodeError> {
        self.key.check(frame)?;
        // The fields lie in the first 8 bytes (checked when the layout was built).
        let mut head = *frame.padded_data();
        self.counter.insert(&mut head, u64::from(counter));
        if let Some(n) = &self.nibble {
            n.insert(&mut head, u64::from(self.data_id >> 8));
        }
        let n = frame.len().min(head.len());
        frame.data_mut()[..n].copy_from_slice(&head[..n]);
        Ok(())
    }

    /// Writes the correct CHECKSUM for the frame's current bytes. Refuses a frame of another
    /// id or length.
    pub fn write_crc(&self, frame: &mut CanFrame) -> Result<(), EncodeError> {
        self.key.check(frame)?;
        let crc = self.compute_crc(frame).to_le_bytes();
        let cb = self.checksum_byte;
        frame.data_mut()[cb..cb + self.crc_len].copy_from_slice(&crc[..self.crc_len]);
        Ok(())
    }
}

/// Why an E2E field's signal `s` cannot be one, in a frame of `len` bytes: it reaches past the
/// first 8 bytes (where the fields are read and written, in CAN FD frames too: AUTOSAR's
/// headers sit there), or past the frame (it would be written into the padding and cut off: a
/// CRC's slice, a counter that always reads 0). `None` when it fits.
fn field_outside(s: &SignalCodec, len: usize) -> Option<String> {
    if s.frame_bits()[1..].iter().any(|w| *w != 0) {
        return Some("first 8 bytes, where the E2E fields must be".to_owned());
    }
    let m = s.le_bit_mask();
    (m != 0 && (63 - m.leading_zeros() as usize) / 8 >= len).then(|| format!("{len} bytes"))
}

/// The 8-bit CRC register after the Data ID bytes, for an even and an odd counter (the same
/// but in Profile 1B); unused by Profile 5, whose Data ID comes last.
fn crc_after_data_id(profile: E2eProfile, data_id: u16) -> [u8; 2] {
    let [lo, hi] = data_id.to_le_bytes();
    // Non-reflected CRCs: finalize applies only xorout, so undoing it gives the register,
    // and digest_with_initial resumes from it.
    match profile {
        E2eProfile::Wipcar => {
            let r = WIPCAR_CRC.checksum(&[lo, hi]) ^ WIPCAR_CRC.algorithm.xorout;
            [r, r]
        }
        E2eProfile::P01(P01DataIdMode::Both) => [P01_CRC.checksum(&[lo, hi]); 2],
        E2eProfile::P01(P01DataIdMode::Alt) => [P01_CRC.checksum(&[lo]), P01_CRC.checksum(&[hi])],
        E2eProfile::P01(P01DataIdMode::Nibble) => [P01_CRC.checksum(&[lo, 0]); 2],
        E2eProfile::P05 => [0, 0],
    }
}

/// The sending side: fills COUNTER (0..=max, wrapping) and CHECKSUM of each frame, or, for a
/// message without E2E ([`NO_E2E`]), checks that the frame is the message's and leaves it as
/// encoded.
#[derive(Debug, Clone)]
pub struct E2eSender {
    key: FrameKey,
    layout: Option<E2eLayout>,
    next: u8,
}

impl E2eSender {
    /// A sender for `codec`'s message under the profile its DBC names
    /// ([`E2eLayout::protection`]: none for [`NO_E2E`]), starting at counter 0.
    pub fn new(codec: &MessageCodec) -> Result<Self, LookupError> {
        let layout = E2eLayout::protection(codec)?;
        Ok(E2eSender {
            key: FrameKey::of(codec),
            layout,
            next: 0,
        })
    }

    /// A sender with `layout` (any profile), starting at counter 0.
    pub fn with_layout(layout: E2eLayout) -> Self {
        E2eSender {
            key: layout.key.clone(),
            layout: Some(layout),
            next: 0,
        }
    }

    /// Writes the next COUNTER and then the CHECKSUM into an encoded frame, and advances the
    /// counter. Returns the counter written (`None` for a message without E2E, whose frame is
    /// left as it is). Refuses a frame of another id or length.
    pub fn protect(&mut self, frame: &mut CanFrame) -> Result<Option<u8>, EncodeError> {
        let Some(layout) = &self.layout else {
            return self.key.check(frame).map(|()| None);
        };
        let c = self.next;
        layout.write_counter(frame, c)?;
        layout.write_crc(frame)?;
        self.next = if c >= layout.counter_max() { 0 } else { c + 1 };
        Ok(Some(c))
    }

    /// The counter the next protected frame will carry (0 without E2E).
    pub fn next_counter(&self) -> u8 {
        self.next
    }

    /// Sets the next counter (taken modulo the counter's range: 15, or 256 in Profile 5).
    /// Without E2E there is no counter and this does nothing.
    pub fn set_next_counter(&mut self, counter: u8) {
        if let Some(layout) = &self.layout {
            let range = u16::from(layout.counter_max()) + 1;
            self.next = (u16::from(counter) % range) as u8;
        }
    }

    /// The message's E2E layout (`None` without E2E).
    pub fn layout(&self) -> Option<&E2eLayout> {
        self.layout.as_ref()
    }
}

mod receiver;

pub use receiver::{E2eCheck, E2eConfig, E2eMonitor, E2eReceiver, E2eState, E2eStats};
