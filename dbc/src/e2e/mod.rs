//! End-to-end protection: AUTOSAR E2E Profile 1 style counter + CRC, and the receiver's
//! state machine after AUTOSAR E2E_SM.
//!
//! # The scheme (what a firmware team implements)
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
//! delta to the last accepted counter, modulo 15: 0 = `Repeated`, 1..=`max_delta_counter` =
//! `Ok`, otherwise (or COUNTER = 15) `WrongSequence`. The first frame, and the first after a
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
//! Timeout (like opendbc's `can_valid`): when no `Ok` frame arrived for
//! `GenMsgCycleTime x timeout_cycles` (or [`E2eConfig::timeout`]), the receiver is timed out:
//! state `Invalid`, counter reference dropped, window cleared; the next `Ok` frame restarts it
//! in `Init`. Time is passed in as a `Duration` (no clock is read here).

use std::sync::Arc;

use crc::{CRC_8_SAE_J1850, Crc};

use crate::codec::{MessageCodec, Multiplex, SignalCodec, ValueKind};
use crate::error::{EncodeError, LookupError};
use crate::frame::{CanFrame, CanId};

/// The CRC used by the E2E scheme: CRC-8/SAE-J1850 as catalogued.
pub const E2E_CRC: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// The largest counter value sent (the counter runs 0..=14; 15 is never sent).
pub const COUNTER_MAX: u8 = 14;

/// Name of the checksum signal every E2E protected message carries.
pub const CHECKSUM_SIGNAL: &str = crate::vocab::signal::CHECKSUM;
/// Name of the counter signal every E2E protected message carries.
pub const COUNTER_SIGNAL: &str = crate::vocab::signal::COUNTER;
/// Name of the message attribute holding the Data ID.
pub const DATA_ID_ATTRIBUTE: &str = "E2EDataID";

/// Where the E2E fields of one message sit, taken from its DBC definition.
#[derive(Debug, Clone)]
pub struct E2eLayout {
    message: Arc<str>,
    id: CanId,
    len: usize,
    checksum_byte: usize,
    counter: SignalCodec,
    data_id: u16,
    /// The CRC register after the two Data ID bytes (they are the same for every frame).
    crc_after_data_id: u8,
}

impl E2eLayout {
    /// The layout of `codec`'s message: needs an 8-bit byte-aligned unsigned plain `CHECKSUM`
    /// signal, a 4-bit unsigned plain `COUNTER` signal and an `E2EDataID` attribute.
    pub fn from_codec(codec: &MessageCodec) -> Result<Self, LookupError> {
        let not_e2e = |reason: String| LookupError::NotE2e {
            message: codec.name().to_owned(),
            reason,
        };
        let find = |name: &str| {
            codec
                .signal_index(name)
                .map_err(|_| not_e2e(format!("no {name} signal")))
                .map(|i| &codec.signals()[i])
        };
        let checksum = find(CHECKSUM_SIGNAL)?;
        let counter = find(COUNTER_SIGNAL)?;
        let mask = checksum.le_bit_mask();
        if checksum.bit_len() != 8
            || checksum.kind() != ValueKind::Unsigned
            || checksum.multiplex() != Multiplex::Plain
            || mask.trailing_zeros() % 8 != 0
            || mask.count_ones() != 8
            || (mask >> mask.trailing_zeros()) != 0xFF
        {
            return Err(not_e2e(format!(
                "{CHECKSUM_SIGNAL} must be an unsigned plain 8-bit signal filling one byte"
            )));
        }
        if counter.bit_len() != 4
            || counter.kind() != ValueKind::Unsigned
            || counter.multiplex() != Multiplex::Plain
        {
            return Err(not_e2e(format!(
                "{COUNTER_SIGNAL} must be an unsigned plain 4-bit signal"
            )));
        }
        let data_id = codec
            .e2e_data_id()
            .ok_or_else(|| not_e2e(format!("no {DATA_ID_ATTRIBUTE} attribute")))?;
        Ok(E2eLayout {
            message: codec.name_arc().clone(),
            id: codec.id(),
            len: codec.len(),
            checksum_byte: (mask.trailing_zeros() / 8) as usize,
            counter: counter.clone(),
            data_id,
            // Non-reflected width-8 CRC: finalize only applies xorout, so undo it to get the
            // register; digest_with_initial resumes from it.
            crc_after_data_id: E2E_CRC.checksum(&data_id.to_le_bytes()) ^ CRC_8_SAE_J1850.xorout,
        })
    }

    /// The message's name.
    pub fn message(&self) -> &str {
        &self.message
    }
    /// The Data ID mixed into the CRC.
    pub fn data_id(&self) -> u16 {
        self.data_id
    }
    /// Index of the CHECKSUM byte in the frame.
    pub fn checksum_byte(&self) -> usize {
        self.checksum_byte
    }

    /// True if the frame has this message's id and DBC length.
    pub fn matches(&self, frame: &CanFrame) -> bool {
        frame.id() == self.id && frame.len() == self.len
    }

    /// The CRC the frame should carry (over Data ID and every byte but the CHECKSUM byte).
    /// For a frame that does not [`match`](Self::matches), the CRC over its bytes as they are.
    #[inline]
    pub fn compute_crc(&self, frame: &CanFrame) -> u8 {
        let data = frame.padded_data();
        let len = frame.len();
        let mut d = E2E_CRC.digest_with_initial(self.crc_after_data_id);
        let cb = self.checksum_byte.min(len);
        d.update(&data[..cb]);
        if cb < len {
            d.update(&data[cb + 1..len]);
        }
        d.finalize()
    }

    /// The CHECKSUM byte as received (0 if the frame is too short to hold it).
    pub fn checksum(&self, frame: &CanFrame) -> u8 {
        frame.data().get(self.checksum_byte).copied().unwrap_or(0)
    }

    /// The COUNTER as received (0..=15; 0 if the frame is too short).
    #[inline]
    pub fn counter(&self, frame: &CanFrame) -> u8 {
        let (le, be) = crate::codec::words(frame.padded_data());
        self.counter.extract(le, be) as u8
    }

    fn check_frame(&self, frame: &CanFrame) -> Result<(), EncodeError> {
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

    /// Writes COUNTER (any 4-bit value, 15 included: for fault injection) without touching
    /// CHECKSUM. Refuses a frame of another id or length.
    pub fn write_counter(&self, frame: &mut CanFrame, counter: u8) -> Result<(), EncodeError> {
        self.check_frame(frame)?;
        let mut data = *frame.padded_data();
        self.counter.insert(&mut data, u64::from(counter));
        let len = frame.len();
        frame.data_mut().copy_from_slice(&data[..len]);
        Ok(())
    }

    /// Writes the correct CHECKSUM for the frame's current bytes. Refuses a frame of another
    /// id or length.
    pub fn write_crc(&self, frame: &mut CanFrame) -> Result<(), EncodeError> {
        self.check_frame(frame)?;
        let crc = self.compute_crc(frame);
        frame.data_mut()[self.checksum_byte] = crc;
        Ok(())
    }
}

/// The sending side: fills COUNTER (0..=14, wrapping) and CHECKSUM of each frame.
#[derive(Debug, Clone)]
pub struct E2eSender {
    layout: E2eLayout,
    next: u8,
}

impl E2eSender {
    /// A sender for `codec`'s message, starting at counter 0.
    pub fn new(codec: &MessageCodec) -> Result<Self, LookupError> {
        Ok(E2eSender {
            layout: E2eLayout::from_codec(codec)?,
            next: 0,
        })
    }

    /// Writes the next COUNTER and then the CHECKSUM into an encoded frame, and advances the
    /// counter. Returns the counter written. Refuses a frame of another id or length.
    pub fn protect(&mut self, frame: &mut CanFrame) -> Result<u8, EncodeError> {
        let c = self.next;
        self.layout.write_counter(frame, c)?;
        self.layout.write_crc(frame)?;
        self.next = if c >= COUNTER_MAX { 0 } else { c + 1 };
        Ok(c)
    }

    /// The counter the next protected frame will carry.
    pub fn next_counter(&self) -> u8 {
        self.next
    }

    /// Sets the next counter (taken modulo 15).
    pub fn set_next_counter(&mut self, counter: u8) {
        self.next = counter % (COUNTER_MAX + 1);
    }

    /// The message's E2E layout.
    pub fn layout(&self) -> &E2eLayout {
        &self.layout
    }
}

mod receiver;

pub use receiver::{E2eCheck, E2eConfig, E2eMonitor, E2eReceiver, E2eState, E2eStats};
