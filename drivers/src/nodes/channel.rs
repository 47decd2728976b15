//! One received and one sent message of a node driver: the DBC codec with its E2E receiver or
//! sender and the buffers, allocated once, that the per-frame paths reuse.

use std::time::Duration;

use wipcar_dbc::{
    CanFrame, Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender, E2eState, E2eStats,
    MessageCodec,
};

use super::{FrameCheck, Latest};
use crate::Error;
use crate::frame::RxFrame;

/// One received message: E2E receiver, decode buffer (allocated once) and the latest value.
#[derive(Debug, Clone)]
pub(crate) struct RxChannel<T> {
    pub(crate) codec: MessageCodec,
    e2e: E2eReceiver,
    buf: Vec<f64>,
    latest: Option<(T, Duration)>,
    rejected: u64,
}

impl<T: Copy> RxChannel<T> {
    pub(crate) fn new(db: &Database, message: &str, e2e: E2eConfig) -> Result<Self, Error> {
        let codec = db.message(message)?.clone();
        let e2e = E2eReceiver::new(&codec, e2e)?;
        let buf = vec![0.0; codec.signal_count()];
        Ok(RxChannel {
            codec,
            e2e,
            buf,
            latest: None,
            rejected: 0,
        })
    }

    pub(crate) fn index(&self, signal: &str) -> Result<usize, Error> {
        Ok(self.codec.signal_index(signal)?)
    }

    /// Checks and decodes `rx` if it is this message; `convert` turns the decoded signals into
    /// the value (`None` when an enum signal is outside its value table).
    pub(crate) fn accept(
        &mut self,
        rx: &RxFrame,
        convert: impl FnOnce(&[f64]) -> Option<T>,
    ) -> FrameCheck {
        if rx.frame.id() != self.codec.id() {
            return FrameCheck::NotMine;
        }
        let check = self.e2e.check(&rx.frame, rx.timestamp);
        if check == E2eCheck::Ok {
            match self.codec.decode(&rx.frame, &mut self.buf) {
                Ok(()) => match convert(&self.buf) {
                    Some(v) => self.latest = Some((v, rx.timestamp)),
                    None => {
                        self.rejected += 1;
                        tracing::warn!(message = %self.codec.name(), "enum value outside the DBC value table");
                    }
                },
                Err(e) => {
                    self.rejected += 1;
                    tracing::warn!(error = %e, "decode failed after a good E2E check");
                }
            }
        }
        FrameCheck::Checked(check)
    }

    pub(crate) fn latest(&self, now: Duration) -> Option<Latest<T>> {
        self.latest.map(|(value, at)| Latest {
            value,
            received_at: at,
            age: now.saturating_sub(at),
            valid: self.e2e.is_valid(now),
        })
    }

    pub(crate) fn poll(&mut self, now: Duration) -> E2eState {
        self.e2e.poll(now)
    }

    pub(crate) fn health(&self) -> MessageHealth {
        MessageHealth {
            state: self.e2e.state(),
            last_check: self.e2e.last_check(),
            stats: self.e2e.stats(),
            rejected: self.rejected,
        }
    }
}

impl MessageHealth {
    /// Frames whose value was taken as the latest (E2E `Ok`, decoded, enums in their tables).
    /// A change of this count after [`super::ImuNode::handle`] (etc.) means a new value arrived.
    pub fn updates(&self) -> u64 {
        self.stats.ok.saturating_sub(self.rejected)
    }

    /// Frames refused by the E2E check (wrong CRC, id or length, or a counter jump); repeated
    /// counters are not errors.
    pub fn e2e_errors(&self) -> u64 {
        self.stats.wrong_crc + self.stats.wrong_sequence
    }
}

/// The E2E health of one received message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageHealth {
    /// E2E state (as of the last frame or poll).
    pub state: E2eState,
    /// The last frame's check result.
    pub last_check: Option<E2eCheck>,
    /// Counts of check results and timeouts.
    pub stats: E2eStats,
    /// Frames that passed E2E but could not be used (enum value outside the value table).
    pub rejected: u64,
}

/// One sent message: E2E sender, value buffer and frame (allocated once).
#[derive(Debug, Clone)]
pub(crate) struct TxChannel {
    pub(crate) codec: MessageCodec,
    e2e: E2eSender,
    pub(crate) values: Vec<f64>,
    frame: CanFrame,
}

impl TxChannel {
    pub(crate) fn new(db: &Database, message: &str) -> Result<Self, Error> {
        let codec = db.message(message)?.clone();
        let e2e = E2eSender::new(&codec)?;
        let values = codec.initial_values();
        let frame = codec.encode(&values)?;
        Ok(TxChannel {
            codec,
            e2e,
            values,
            frame,
        })
    }

    pub(crate) fn index(&self, signal: &str) -> Result<usize, Error> {
        Ok(self.codec.signal_index(signal)?)
    }

    /// Sets signal `idx` to `v` clamped into its DBC range (a non-finite `v` becomes 0).
    pub(crate) fn set_saturating(&mut self, idx: usize, v: f64) {
        let s = &self.codec.signals()[idx];
        let mut v = if v.is_finite() { v } else { 0.0 };
        if let Some(lo) = s.minimum() {
            v = v.max(lo);
        }
        if let Some(hi) = s.maximum() {
            v = v.min(hi);
        }
        self.values[idx] = v;
    }

    /// Makes the next frame follow `last` (a frame of this message that another encoder sent):
    /// its COUNTER is `last`'s plus one, as the receiver's E2E check expects (nothing to
    /// follow for a message without E2E).
    pub(crate) fn follow(&mut self, last: &CanFrame) {
        if let Some(layout) = self.e2e.layout() {
            let c = layout.counter(last);
            self.e2e.set_next_counter(c.wrapping_add(1));
        }
    }

    pub(crate) fn build(&mut self) -> Result<CanFrame, Error> {
        self.codec.encode_into(&self.values, &mut self.frame)?;
        self.e2e.protect(&mut self.frame)?;
        Ok(self.frame)
    }
}
