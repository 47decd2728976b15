//! The lockstep link between the simulated vehicle and the gateway across processes: the
//! simulation-only messages of `dbc/sim.dbc` ([`wipcar_dbc::vocab::sim`]) as typed values, and
//! the step counter that refuses a lost or repeated step.
//!
//! Per step n, on one ordered connection (one socketcand connection, or one SocketCAN socket
//! per side):
//! ```text
//! simulator                                  gateway
//!   advance to t = min(next due, deadline)
//!   vehicle frames due at t  ───────────▶    buffered
//!   SIM_CLOCK(t, n)          ───────────▶    frames fed to the core stamped t, cycles at t
//!                            ◀───────────    commands (stamped t by the simulator)
//!                            ◀───────────    SIM_SYNC(n, next deadline)
//!   step n + 1
//! ```
//! Before step 0 the gateway sends SIM_SYNC acknowledging step 255 (the step before 0) with its
//! first deadline: the simulator sends nothing before that, so no frame can go out before the
//! gateway listens. The last step carries `SIM_FINAL`; the gateway answers it with its torque-off
//! frames and SIM_SYNC with `SYNC_DONE`.
//!
//! Times travel in whole microseconds (48 bits, about 8.9 years); a time with a fraction of a
//! microsecond is refused ([`SimLinkError::NotWholeMicros`]), because rounding it would change
//! the instant a cycle runs and the two sides would part.

use std::time::Duration;

use wipcar_dbc::vocab::sim::{self, message, signal};
use wipcar_dbc::{CanFrame, CanId, Database, MessageCodec};

/// The step acknowledged by the gateway's first SIM_SYNC, before step 0.
pub const HELLO_STEP: u8 = 255;

/// How long a peer may stay silent (no SIM_CLOCK, no SIM_SYNC), on the wall clock, before the
/// run ends with [`SimLinkError::Silent`]: long enough that either process survives being
/// stopped for half a second (or a slow start of the other), short enough that a dead peer is
/// reported in seconds, never a hang.
pub const PEER_SILENCE: Duration = Duration::from_secs(5);

/// A lockstep link error: each ends the run with this one-line reason.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimLinkError {
    /// sim.dbc did not load or lacks a message or signal of the protocol.
    #[error("sim.dbc: {0}")]
    Dbc(String),
    /// A step counter other than the expected one.
    #[error("lockstep: {what} step {got} where step {expected} was due ({kind})")]
    Step {
        /// Which message carried it (SIM_CLOCK or SIM_SYNC).
        what: &'static str,
        /// The counter expected.
        expected: u8,
        /// The counter received.
        got: u8,
        /// "repeated step" or "lost step".
        kind: &'static str,
    },
    /// The peer sent nothing for [`PEER_SILENCE`] (wall clock).
    #[error("lockstep: the {peer} sent no {what} for {:.1} s (wall clock): it stopped or died", waited.as_secs_f64())]
    Silent {
        /// "simulator" or "gateway".
        peer: &'static str,
        /// The message waited for.
        what: &'static str,
        /// How long it was waited for.
        waited: Duration,
    },
    /// A time that is not a whole number of microseconds, or beyond 48 bits of them.
    #[error("lockstep: time {0:?} is not a whole number of microseconds below 2^48")]
    NotWholeMicros(Duration),
    /// A malformed SIM_ frame.
    #[error("lockstep: {0}")]
    Frame(String),
}

/// SIM_CLOCK: the simulator's step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimClock {
    /// Simulated time of the step.
    pub t: Duration,
    /// Step counter (wraps).
    pub step: u8,
    /// The run's last step.
    pub last: bool,
}

/// SIM_SYNC: the gateway's answer to a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimSync {
    /// The step acknowledged.
    pub step: u8,
    /// The gateway has ended its run.
    pub done: bool,
    /// The gateway's next deadline (None: none).
    pub deadline: Option<Duration>,
}

/// A SIM_ message received.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimMessage {
    /// From the simulator.
    Clock(SimClock),
    /// From the gateway.
    Sync(SimSync),
}

/// The codecs of sim.dbc's two messages.
#[derive(Debug, Clone)]
pub struct SimLink {
    clock: MessageCodec,
    sync: MessageCodec,
    none_raw: u64,
}

/// The largest time carried, us (48 bits).
const MAX_US: u64 = (1 << 48) - 1;

fn micros(t: Duration) -> Result<u64, SimLinkError> {
    let us = u64::try_from(t.as_micros()).map_err(|_| SimLinkError::NotWholeMicros(t))?;
    if !t.subsec_nanos().is_multiple_of(1000) || us >= MAX_US {
        return Err(SimLinkError::NotWholeMicros(t));
    }
    Ok(us)
}

#[allow(clippy::cast_precision_loss)] // below 2^48: exact in f64
fn as_f64(v: u64) -> f64 {
    v as f64
}

impl SimLink {
    /// The link on the built-in sim.dbc.
    pub fn new() -> Result<Self, SimLinkError> {
        let db = sim::sim_database().map_err(|e| SimLinkError::Dbc(e.to_string()))?;
        Self::with_database(&db)
    }

    /// The link on a loaded sim.dbc (its messages and signals found by name, in the order the
    /// protocol writes them).
    pub fn with_database(db: &Database) -> Result<Self, SimLinkError> {
        let err = |e: wipcar_dbc::LookupError| SimLinkError::Dbc(e.to_string());
        let clock = db.message(message::SIM_CLOCK).map_err(err)?.clone();
        let sync = db.message(message::SIM_SYNC).map_err(err)?.clone();
        for (codec, names) in [(&clock, sim::MESSAGES[0].1), (&sync, sim::MESSAGES[1].1)] {
            for (i, name) in names.iter().enumerate() {
                if codec.signal_index(name).map_err(err)? != i {
                    return Err(SimLinkError::Dbc(format!(
                        "{}: {name} is not signal {i}",
                        codec.name()
                    )));
                }
            }
        }
        let deadline = sync
            .signal(2)
            .ok_or_else(|| SimLinkError::Dbc("SIM_SYNC".into()))?;
        let none = deadline.value_of(sim::DEADLINE_NONE).ok_or_else(|| {
            SimLinkError::Dbc(format!(
                "{}: no value {}",
                signal::SYNC_DEADLINE_US,
                sim::DEADLINE_NONE
            ))
        })?;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let none_raw = none as u64;
        Ok(SimLink {
            clock,
            sync,
            none_raw,
        })
    }

    /// SIM_CLOCK's id.
    pub fn clock_id(&self) -> CanId {
        self.clock.id()
    }

    /// SIM_SYNC's id.
    pub fn sync_id(&self) -> CanId {
        self.sync.id()
    }

    /// Whether `id` is one of the link's.
    pub fn is_link_id(&self, id: CanId) -> bool {
        id == self.clock.id() || id == self.sync.id()
    }

    /// The SIM_CLOCK frame of `c`.
    pub fn clock_frame(&self, c: &SimClock) -> Result<CanFrame, SimLinkError> {
        let values = [
            as_f64(micros(c.t)?),
            f64::from(c.step),
            f64::from(u8::from(c.last)),
        ];
        self.clock
            .encode(&values)
            .map_err(|e| SimLinkError::Frame(e.to_string()))
    }

    /// The SIM_SYNC frame of `s`.
    pub fn sync_frame(&self, s: &SimSync) -> Result<CanFrame, SimLinkError> {
        let deadline = match s.deadline {
            Some(d) => micros(d)?,
            None => self.none_raw,
        };
        let values = [
            f64::from(s.step),
            f64::from(u8::from(s.done)),
            as_f64(deadline),
        ];
        self.sync
            .encode(&values)
            .map_err(|e| SimLinkError::Frame(e.to_string()))
    }

    /// The SIM_ message `frame` carries; `Ok(None)` for any other frame.
    pub fn decode(&self, frame: &CanFrame) -> Result<Option<SimMessage>, SimLinkError> {
        let raw = |codec: &MessageCodec, i: usize| {
            codec
                .decode_raw(frame, i)
                .map_err(|e| SimLinkError::Frame(e.to_string()))
        };
        #[allow(clippy::cast_possible_truncation)] // 8-bit signals
        if frame.id() == self.clock.id() {
            return Ok(Some(SimMessage::Clock(SimClock {
                t: Duration::from_micros(raw(&self.clock, 0)?),
                step: raw(&self.clock, 1)? as u8,
                last: raw(&self.clock, 2)? != 0,
            })));
        }
        #[allow(clippy::cast_possible_truncation)]
        if frame.id() == self.sync.id() {
            let d = raw(&self.sync, 2)?;
            return Ok(Some(SimMessage::Sync(SimSync {
                step: raw(&self.sync, 0)? as u8,
                done: raw(&self.sync, 1)? != 0,
                deadline: (d != self.none_raw).then(|| Duration::from_micros(d)),
            })));
        }
        Ok(None)
    }
}

/// The expected step counter of one direction: every step exactly once, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepCounter {
    what: &'static str,
    next: u8,
}

impl StepCounter {
    /// A counter for `what` (the message name, for errors) expecting `first`.
    pub fn new(what: &'static str, first: u8) -> Self {
        StepCounter { what, next: first }
    }

    /// The step expected next.
    pub fn expected(&self) -> u8 {
        self.next
    }

    /// Accepts `got` when it is the expected step (and expects the one after it); a lost or
    /// repeated step is an error.
    pub fn check(&mut self, got: u8) -> Result<(), SimLinkError> {
        if got == self.next {
            self.next = self.next.wrapping_add(1);
            return Ok(());
        }
        // Behind the expected step (within half the counter's range): seen before.
        let behind = self.next.wrapping_sub(got) <= 128;
        Err(SimLinkError::Step {
            what: self.what,
            expected: self.next,
            got,
            kind: if behind { "repeated step" } else { "lost step" },
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn frames_round_trip() {
        let link = SimLink::new().unwrap();
        let c = SimClock {
            t: Duration::from_micros(86_400_000_000 * 3 + 7),
            step: 254,
            last: true,
        };
        let f = link.clock_frame(&c).unwrap();
        assert_eq!(f.id(), CanId::Standard(0x7F0));
        assert_eq!(link.decode(&f).unwrap(), Some(SimMessage::Clock(c)));
        for deadline in [None, Some(Duration::from_millis(12)), Some(Duration::ZERO)] {
            let s = SimSync {
                step: 3,
                done: false,
                deadline,
            };
            let f = link.sync_frame(&s).unwrap();
            assert_eq!(f.id(), CanId::Standard(0x7F1));
            assert_eq!(link.decode(&f).unwrap(), Some(SimMessage::Sync(s)));
        }
        let other = CanFrame::new(CanId::Standard(0x80), &[0; 8]).unwrap();
        assert_eq!(link.decode(&other).unwrap(), None);
    }

    #[test]
    fn a_fraction_of_a_microsecond_is_refused() {
        let link = SimLink::new().unwrap();
        let c = SimClock {
            t: Duration::from_nanos(1500),
            step: 0,
            last: false,
        };
        assert_eq!(
            link.clock_frame(&c),
            Err(SimLinkError::NotWholeMicros(Duration::from_nanos(1500)))
        );
    }

    #[test]
    fn steps_in_order_pass_and_wrap() {
        let mut c = StepCounter::new("SIM_CLOCK", 254);
        for s in [254, 255, 0, 1] {
            c.check(s).unwrap();
        }
        assert_eq!(c.expected(), 2);
    }

    #[test]
    fn a_repeated_step_is_refused() {
        let mut c = StepCounter::new("SIM_CLOCK", 0);
        c.check(0).unwrap();
        let e = c.check(0).unwrap_err();
        assert!(e.to_string().contains("repeated step"), "{e}");
        assert!(
            e.to_string().contains("SIM_CLOCK step 0 where step 1"),
            "{e}"
        );
    }

    #[test]
    fn a_lost_step_is_refused() {
        let mut c = StepCounter::new("SIM_SYNC", 255);
        c.check(255).unwrap();
        let e = c.check(2).unwrap_err();
        assert!(e.to_string().contains("lost step"), "{e}");
        // An error leaves the expectation where it was: nothing is skipped silently.
        assert_eq!(c.expected(), 0);
    }
}
