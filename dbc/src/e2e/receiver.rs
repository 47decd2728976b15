//! The receiving side: the check of each frame, the AUTOSAR E2E_SM state over a sliding window,
//! timeouts, and a monitor over several messages.

use std::time::Duration;

use super::{E2eLayout, FrameKey};
use crate::codec::MessageCodec;
use crate::error::LookupError;
use crate::frame::{CanFrame, CanId};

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
/// The largest counter of any profile (Profile 5's 8-bit counter): the bound on
/// `max_delta_counter` for a message without E2E, which has no counter of its own.
const COUNTER_MAX_ANY: u8 = u8::MAX;

const W_NEUTRAL: u8 = 0;
const W_OK: u8 = 1;
const W_ERROR: u8 = 2;

/// The receiving side of one message: checks each frame and tracks the stream's state.
/// Allocation-free; all times are passed in.
#[derive(Debug, Clone)]
pub struct E2eReceiver {
    key: FrameKey,
    /// `None`: a message without E2E ([`super::NO_E2E`]), checked by id, length and timeout.
    layout: Option<E2eLayout>,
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
    /// A receiver for `codec`'s message under the protection its DBC names
    /// ([`E2eLayout::protection`]). Fails when the message's E2E fields do not fit its profile,
    /// no timeout can be derived (no `GenMsgCycleTime` and no `config.timeout`), or `config` is
    /// inconsistent.
    ///
    /// A message without E2E ([`super::NO_E2E`]) has neither CRC nor counter: each frame of
    /// its id and length is `Ok` (other frames `WrongCrc`), nothing is ever `Repeated` or
    /// `WrongSequence`, and the timeout and the state machine work as for the others.
    pub fn new(codec: &MessageCodec, config: E2eConfig) -> Result<Self, LookupError> {
        Self::build(codec, E2eLayout::protection(codec)?, config)
    }

    /// A receiver for `codec`'s message under `layout` (any profile: [`E2eLayout::with_profile`]).
    /// Fails as [`E2eReceiver::new`] does.
    pub fn with_layout(
        codec: &MessageCodec,
        layout: E2eLayout,
        config: E2eConfig,
    ) -> Result<Self, LookupError> {
        Self::build(codec, Some(layout), config)
    }

    fn build(
        codec: &MessageCodec,
        layout: Option<E2eLayout>,
        config: E2eConfig,
    ) -> Result<Self, LookupError> {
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
        // Without a counter, max_delta_counter only has to be one a counter could use.
        let (counter_max, profile) = layout
            .as_ref()
            .map_or((COUNTER_MAX_ANY, super::NO_E2E), |l| {
                (l.counter_max(), l.profile().name())
            });
        if config.max_delta_counter == 0 || config.max_delta_counter > counter_max {
            return Err(bad(&format!(
                "max_delta_counter must be 1..={counter_max} (profile {profile})"
            )));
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
            key: FrameKey::of(codec),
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
            tracing::debug!(message = %self.key.message, "E2E timeout");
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
        let Some(layout) = &self.layout else {
            return if self.key.matches(frame) {
                E2eCheck::Ok
            } else {
                E2eCheck::WrongCrc
            };
        };
        if !layout.verify(frame) {
            return E2eCheck::WrongCrc;
        }
        let c = layout.counter(frame);
        let max = layout.counter_max();
        if c > max {
            return E2eCheck::WrongSequence;
        }
        let result = match self.last_counter {
            None => E2eCheck::Ok,
            Some(last) => {
                // Both counters are in 0..=max, so the delta modulo max + 1 needs no division.
                let (c, last) = (u16::from(c), u16::from(last));
                let delta = if c >= last {
                    c - last
                } else {
                    c + u16::from(max) + 1 - last
                };
                if delta == 0 {
                    E2eCheck::Repeated
                } else if delta <= u16::from(self.cfg.max_delta_counter) {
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

    /// The message's E2E layout (`None` without E2E).
    pub fn layout(&self) -> Option<&E2eLayout> {
        self.layout.as_ref()
    }

    /// The message's name.
    pub fn message(&self) -> &str {
        &self.key.message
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
mod tests;
