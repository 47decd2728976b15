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
use std::time::Duration;

use crc::{CRC_8_SAE_J1850, Crc};

use crate::codec::{MessageCodec, Multiplex, SignalCodec, ValueKind};
use crate::error::{EncodeError, LookupError};
use crate::frame::{CanFrame, CanId};

/// The CRC used by the E2E scheme: CRC-8/SAE-J1850 as catalogued.
pub const E2E_CRC: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// The largest counter value sent (the counter runs 0..=14; 15 is never sent).
pub const COUNTER_MAX: u8 = 14;

/// Name of the checksum signal every E2E protected message carries.
pub const CHECKSUM_SIGNAL: &str = "CHECKSUM";
/// Name of the counter signal every E2E protected message carries.
pub const COUNTER_SIGNAL: &str = "COUNTER";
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

/// Result of checking one received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum E2eCheck {
    /// CRC correct, counter advanced by 1..=`max_delta_counter` (or first frame): use the data.
    Ok,
    /// CRC correct, same counter as the last accepted frame: stale data, do not use.
    Repeated,
    /// CRC correct, counter jumped (frames lost) or is 15: do not use.
    WrongSequence,
    /// CRC wrong, or a frame of the wrong id or length: do not use.
    WrongCrc,
}

/// The receiver's state (AUTOSAR E2E_SM).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum E2eState {
    /// Nothing accepted yet.
    NoData,
    /// Receiving, not yet enough good frames to trust the stream.
    Init,
    /// The stream is trustworthy.
    Valid,
    /// Too many errors, or timed out.
    Invalid,
}

/// Tuning of an [`E2eReceiver`]. The defaults suit a 2 ms control stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct E2eConfig {
    /// Timeout as a multiple of the message's `GenMsgCycleTime` (default 5).
    pub timeout_cycles: u32,
    /// Timeout given directly, overriding `timeout_cycles` (needed when the DBC has no cycle).
    pub timeout: Option<Duration>,
    /// Largest counter step still `Ok` (default 1: any lost frame is `WrongSequence`).
    pub max_delta_counter: u8,
    /// Results kept in the window, 1..=16 (default 3).
    pub window_size: u8,
    /// OKs needed in `Init` to become `Valid` (default 2).
    pub min_ok_init: u8,
    /// Errors tolerated in `Init` (default 0).
    pub max_error_init: u8,
    /// OKs needed to stay `Valid` (default 1).
    pub min_ok_valid: u8,
    /// Errors tolerated while `Valid` (default 1).
    pub max_error_valid: u8,
    /// OKs needed to leave `Invalid` (default 3).
    pub min_ok_invalid: u8,
    /// Errors tolerated to leave `Invalid` (default 0).
    pub max_error_invalid: u8,
}

impl Default for E2eConfig {
    fn default() -> Self {
        E2eConfig {
            timeout_cycles: 5,
            timeout: None,
            max_delta_counter: 1,
            window_size: 3,
            min_ok_init: 2,
            max_error_init: 0,
            min_ok_valid: 1,
            max_error_valid: 1,
            min_ok_invalid: 3,
            max_error_invalid: 0,
        }
    }
}

/// Counts of check results and timeouts since creation (or [`E2eReceiver::reset`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct E2eStats {
    /// `Ok` frames.
    pub ok: u64,
    /// `Repeated` frames.
    pub repeated: u64,
    /// `WrongSequence` frames.
    pub wrong_sequence: u64,
    /// `WrongCrc` frames.
    pub wrong_crc: u64,
    /// Times the receiver timed out.
    pub timeouts: u64,
}

const WINDOW_MAX: usize = 16;
const W_NEUTRAL: u8 = 0;
const W_OK: u8 = 1;
const W_ERROR: u8 = 2;

/// The receiving side of one message: checks each frame and tracks the stream's state.
/// Allocation-free; all times are passed in.
#[derive(Debug, Clone)]
pub struct E2eReceiver {
    layout: E2eLayout,
    cfg: E2eConfig,
    timeout: Duration,
    state: E2eState,
    timed_out: bool,
    last_counter: Option<u8>,
    last_ok: Option<Duration>,
    last_check: Option<E2eCheck>,
    window: [u8; WINDOW_MAX],
    pos: usize,
    filled: usize,
    ok_count: u8,
    err_count: u8,
    stats: E2eStats,
}

impl E2eReceiver {
    /// A receiver for `codec`'s message. Fails when the message has no E2E layout, no timeout
    /// can be derived (no `GenMsgCycleTime` and no `config.timeout`), or `config` is
    /// inconsistent.
    pub fn new(codec: &MessageCodec, config: E2eConfig) -> Result<Self, LookupError> {
        let layout = E2eLayout::from_codec(codec)?;
        let bad = |reason: &str| LookupError::InvalidE2eConfig {
            message: codec.name().to_owned(),
            reason: reason.to_owned(),
        };
        let timeout = match config.timeout {
            Some(t) => t,
            None => {
                let cycle = codec.cycle_time().ok_or_else(|| LookupError::NotE2e {
                    message: codec.name().to_owned(),
                    reason:
                        "no GenMsgCycleTime to derive the timeout from (set E2eConfig::timeout)"
                            .to_owned(),
                })?;
                cycle * config.timeout_cycles
            }
        };
        if timeout.is_zero() {
            return Err(bad("timeout is zero"));
        }
        if config.window_size == 0 || usize::from(config.window_size) > WINDOW_MAX {
            return Err(bad("window_size must be 1..=16"));
        }
        if config.max_delta_counter == 0 || config.max_delta_counter > COUNTER_MAX {
            return Err(bad("max_delta_counter must be 1..=14"));
        }
        for (name, v) in [
            ("min_ok_init", config.min_ok_init),
            ("min_ok_valid", config.min_ok_valid),
            ("min_ok_invalid", config.min_ok_invalid),
        ] {
            if v > config.window_size {
                return Err(LookupError::InvalidE2eConfig {
                    message: codec.name().to_owned(),
                    reason: format!(
                        "{name} = {v} exceeds window_size = {}: the state could never be reached",
                        config.window_size
                    ),
                });
            }
        }
        Ok(E2eReceiver {
            layout,
            cfg: config,
            timeout,
            state: E2eState::NoData,
            timed_out: false,
            last_counter: None,
            last_ok: None,
            last_check: None,
            window: [W_NEUTRAL; WINDOW_MAX],
            pos: 0,
            filled: 0,
            ok_count: 0,
            err_count: 0,
            stats: E2eStats::default(),
        })
    }

    /// Back to `NoData`, statistics cleared.
    pub fn reset(&mut self) {
        self.state = E2eState::NoData;
        self.timed_out = false;
        self.last_counter = None;
        self.last_ok = None;
        self.last_check = None;
        self.clear_window();
        self.stats = E2eStats::default();
    }

    fn clear_window(&mut self) {
        self.window = [W_NEUTRAL; WINDOW_MAX];
        self.pos = 0;
        self.filled = 0;
        self.ok_count = 0;
        self.err_count = 0;
    }

    fn push(&mut self, entry: u8) {
        let size = usize::from(self.cfg.window_size);
        if self.filled == size {
            match self.window[self.pos] {
                W_OK => self.ok_count -= 1,
                W_ERROR => self.err_count -= 1,
                _ => {}
            }
        } else {
            self.filled += 1;
        }
        self.window[self.pos] = entry;
        match entry {
            W_OK => self.ok_count += 1,
            W_ERROR => self.err_count += 1,
            _ => {}
        }
        self.pos += 1;
        if self.pos == size {
            self.pos = 0;
        }
    }

    fn evaluate(&mut self) {
        let (ok, err, c) = (self.ok_count, self.err_count, &self.cfg);
        self.state = match self.state {
            E2eState::NoData => E2eState::NoData,
            E2eState::Init => {
                if err <= c.max_error_init && ok >= c.min_ok_init {
                    E2eState::Valid
                } else if err > c.max_error_init {
                    E2eState::Invalid
                } else {
                    E2eState::Init
                }
            }
            E2eState::Valid => {
                if err <= c.max_error_valid && ok >= c.min_ok_valid {
                    E2eState::Valid
                } else {
                    E2eState::Invalid
                }
            }
            E2eState::Invalid => {
                if err <= c.max_error_invalid && ok >= c.min_ok_invalid {
                    E2eState::Valid
                } else {
                    E2eState::Invalid
                }
            }
        };
    }

    fn expired(&self, now: Duration) -> bool {
        match self.last_ok {
            Some(t) => now.saturating_sub(t) > self.timeout,
            None => false,
        }
    }

    /// Applies the timeout at time `now` and returns the state.
    pub fn poll(&mut self, now: Duration) -> E2eState {
        if self.state != E2eState::NoData && !self.timed_out && self.expired(now) {
            self.timed_out = true;
            self.state = E2eState::Invalid;
            self.last_counter = None;
            self.clear_window();
            self.stats.timeouts += 1;
            tracing::debug!(message = %self.layout.message, "E2E timeout");
        }
        self.state
    }

    /// Classifies the frame received at `now`, updates the state, and returns the check
    /// result. Only an `Ok` frame's data should be used. Never panics.
    pub fn check(&mut self, frame: &CanFrame, now: Duration) -> E2eCheck {
        self.poll(now);
        let result = self.classify(frame);
        match result {
            E2eCheck::Ok => {
                self.stats.ok += 1;
                self.last_ok = Some(now);
            }
            E2eCheck::Repeated => self.stats.repeated += 1,
            E2eCheck::WrongSequence => self.stats.wrong_sequence += 1,
            E2eCheck::WrongCrc => self.stats.wrong_crc += 1,
        }
        self.last_check = Some(result);
        if self.state == E2eState::NoData || self.timed_out {
            if result == E2eCheck::Ok {
                self.timed_out = false;
                self.clear_window();
                self.push(W_OK);
                self.state = E2eState::Init;
                self.evaluate();
            }
        } else {
            self.push(match result {
                E2eCheck::Ok => W_OK,
                E2eCheck::Repeated => W_NEUTRAL,
                E2eCheck::WrongSequence | E2eCheck::WrongCrc => W_ERROR,
            });
            self.evaluate();
        }
        result
    }

    fn classify(&mut self, frame: &CanFrame) -> E2eCheck {
        if !self.layout.matches(frame)
            || self.layout.compute_crc(frame) != self.layout.checksum(frame)
        {
            return E2eCheck::WrongCrc;
        }
        let c = self.layout.counter(frame);
        if c > COUNTER_MAX {
            return E2eCheck::WrongSequence;
        }
        let result = match self.last_counter {
            None => E2eCheck::Ok,
            Some(last) => {
                let delta = (c + COUNTER_MAX + 1 - last) % (COUNTER_MAX + 1);
                if delta == 0 {
                    E2eCheck::Repeated
                } else if delta <= self.cfg.max_delta_counter {
                    E2eCheck::Ok
                } else {
                    E2eCheck::WrongSequence
                }
            }
        };
        if result != E2eCheck::Repeated {
            self.last_counter = Some(c);
        }
        result
    }

    /// The state as of the last `check`/`poll` (call `poll` to apply a timeout first).
    pub fn state(&self) -> E2eState {
        self.state
    }

    /// True when the state is `Valid` and the last `Ok` frame is not older than the timeout
    /// at `now` (does not change the state; like opendbc's `can_valid`).
    pub fn is_valid(&self, now: Duration) -> bool {
        self.state == E2eState::Valid && !self.timed_out && !self.expired(now)
    }

    /// True while timed out (set by `poll`/`check`, cleared by the next `Ok` frame).
    pub fn timed_out(&self) -> bool {
        self.timed_out
    }

    /// The result of the last checked frame.
    pub fn last_check(&self) -> Option<E2eCheck> {
        self.last_check
    }

    /// When the last `Ok` frame arrived.
    pub fn last_ok_at(&self) -> Option<Duration> {
        self.last_ok
    }

    /// Age of the last `Ok` frame at `now`.
    pub fn age(&self, now: Duration) -> Option<Duration> {
        self.last_ok.map(|t| now.saturating_sub(t))
    }

    /// The timeout in use.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Result counts.
    pub fn stats(&self) -> E2eStats {
        self.stats
    }

    /// The message's E2E layout.
    pub fn layout(&self) -> &E2eLayout {
        &self.layout
    }

    /// The configuration in use.
    pub fn config(&self) -> &E2eConfig {
        &self.cfg
    }
}

/// Receivers for a set of messages, with opendbc's `can_valid`: true only while every
/// monitored message is valid. Frames are dispatched by id (a linear scan over a few ids).
#[derive(Debug, Clone)]
pub struct E2eMonitor {
    ids: Vec<CanId>,
    receivers: Vec<E2eReceiver>,
}

impl E2eMonitor {
    /// Monitors the named messages of `db`, each with `config`.
    pub fn new(
        db: &crate::Database,
        messages: &[&str],
        config: E2eConfig,
    ) -> Result<Self, LookupError> {
        let mut ids = Vec::with_capacity(messages.len());
        let mut receivers = Vec::with_capacity(messages.len());
        for name in messages {
            let codec = db.message(name)?;
            ids.push(codec.id());
            receivers.push(E2eReceiver::new(codec, config)?);
        }
        Ok(E2eMonitor { ids, receivers })
    }

    /// Checks a frame of a monitored message; returns its index (order of `messages`) and the
    /// result, or `None` for an id not monitored.
    pub fn check(&mut self, frame: &CanFrame, now: Duration) -> Option<(usize, E2eCheck)> {
        let i = self.ids.iter().position(|id| *id == frame.id())?;
        Some((i, self.receivers[i].check(frame, now)))
    }

    /// Applies the timeouts at `now` to every receiver.
    pub fn poll(&mut self, now: Duration) {
        for r in &mut self.receivers {
            r.poll(now);
        }
    }

    /// True when every monitored message is valid at `now` (see [`E2eReceiver::is_valid`]).
    pub fn can_valid(&self, now: Duration) -> bool {
        self.receivers.iter().all(|r| r.is_valid(now))
    }

    /// The receiver of message `index`.
    pub fn receiver(&self, index: usize) -> Option<&E2eReceiver> {
        self.receivers.get(index)
    }

    /// All receivers, in the order of `messages`.
    pub fn receivers(&self) -> &[E2eReceiver] {
        &self.receivers
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn receiver(window: u8) -> E2eReceiver {
        let db = crate::Database::from_str(
            "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 5 M: 2 A\n SG_ CHECKSUM : 0|8@1+ (1,0) [0|255] \"\" A\n SG_ COUNTER : 8|4@1+ (1,0) [0|14] \"\" A\nBA_DEF_ BO_ \"E2EDataID\" INT 0 65535;\nBA_ \"E2EDataID\" BO_ 5 4660;\n",
        )
        .expect("loads");
        let config = E2eConfig {
            window_size: window,
            timeout: Some(Duration::from_millis(10)),
            min_ok_init: 1,
            min_ok_valid: 1,
            min_ok_invalid: 1,
            ..E2eConfig::default()
        };
        E2eReceiver::new(&db.messages()[0], config).expect("E2E layout")
    }

    #[test]
    fn window_counts_stay_consistent_when_it_wraps() {
        let mut rx = receiver(4);
        let entries = [
            W_OK, W_ERROR, W_NEUTRAL, W_OK, W_ERROR, W_ERROR, W_OK, W_NEUTRAL, W_OK,
        ];
        for (n, e) in entries.iter().enumerate() {
            rx.push(*e);
            let start = (n + 1).saturating_sub(4);
            let last = &entries[start..=n];
            let ok = last.iter().filter(|x| **x == W_OK).count() as u8;
            let err = last.iter().filter(|x| **x == W_ERROR).count() as u8;
            assert_eq!((rx.ok_count, rx.err_count), (ok, err), "after {n}");
        }
    }

    #[test]
    fn layout_of_a_two_byte_message_with_a_16_bit_data_id() {
        let rx = receiver(1);
        let l = rx.layout();
        assert_eq!((l.data_id(), l.checksum_byte()), (0x1234, 0));
        let mut f = CanFrame::new(CanId::Standard(5), &[0, 0]).expect("2 bytes");
        l.write_counter(&mut f, 3).expect("matches");
        l.write_crc(&mut f).expect("matches");
        // CRC over [0x34, 0x12, byte 1 = 0x03].
        assert_eq!(f.data()[0], E2E_CRC.checksum(&[0x34, 0x12, 0x03]));
        assert_eq!(l.counter(&f), 3);
    }
}
