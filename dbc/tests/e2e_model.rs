//! Model-based test of the E2E receiver: random event sequences (good frames, lost frames,
//! repeats, corrupt CRCs, counter 15, silences) against a plain reference model of the
//! documented rules (window recomputed from a list, no incremental counters), with random
//! configurations.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::VecDeque;
use std::time::Duration;

use proptest::prelude::*;
use wipcar_dbc::{CanFrame, E2eCheck, E2eConfig, E2eLayout, E2eReceiver, E2eState};

#[derive(Debug, Clone, Copy)]
enum Event {
    /// The next frame, `skip` frames lost before it, after `gap` ms.
    Next { skip: u8, gap: u8 },
    /// The last frame again.
    Repeat { gap: u8 },
    /// The next frame with a flipped CRC bit.
    Corrupt { gap: u8 },
    /// A frame with COUNTER = 15.
    Fifteen { gap: u8 },
}

fn event() -> impl Strategy<Value = Event> {
    prop_oneof![
        6 => (0u8..3, 0u8..6).prop_map(|(s, g)| Event::Next { skip: if s == 2 { 5 } else { s / 2 }, gap: g }),
        1 => (0u8..6).prop_map(|g| Event::Repeat { gap: g }),
        1 => (0u8..6).prop_map(|g| Event::Corrupt { gap: g }),
        1 => (0u8..6).prop_map(|g| Event::Fifteen { gap: g }),
        1 => (11u8..40).prop_map(|g| Event::Next { skip: 0, gap: g }),
    ]
}

fn config() -> impl Strategy<Value = E2eConfig> {
    (1u8..=6, 1u8..=3, 0u8..=2, 1u8..=3, 1u8..=6, 1u8..=4).prop_map(
        |(w, delta, max_err, min_ok_valid, min_ok_invalid, timeout_cycles)| E2eConfig {
            window_size: w,
            max_delta_counter: delta,
            min_ok_init: 2.min(w),
            max_error_init: max_err.min(1),
            min_ok_valid: min_ok_valid.min(w),
            max_error_valid: max_err,
            min_ok_invalid: min_ok_invalid.min(w),
            max_error_invalid: 0,
            timeout_cycles: u32::from(timeout_cycles),
            timeout: None,
        },
    )
}

/// The documented rules, written plainly.
struct Model {
    cfg: E2eConfig,
    timeout: Duration,
    state: E2eState,
    timed_out: bool,
    reference: Option<u8>,
    last_ok: Option<Duration>,
    window: VecDeque<E2eCheck>,
}

impl Model {
    fn poll(&mut self, now: Duration) {
        if self.state != E2eState::NoData
            && !self.timed_out
            && self.last_ok.is_some_and(|t| now - t > self.timeout)
        {
            self.timed_out = true;
            self.state = E2eState::Invalid;
            self.reference = None;
            self.window.clear();
        }
    }

    fn check(&mut self, crc_ok: bool, counter: u8, now: Duration) -> E2eCheck {
        self.poll(now);
        let r = if !crc_ok {
            E2eCheck::WrongCrc
        } else if counter == 15 {
            E2eCheck::WrongSequence
        } else {
            let r = match self.reference {
                None => E2eCheck::Ok,
                Some(last) => match (counter + 15 - last) % 15 {
                    0 => E2eCheck::Repeated,
                    d if d <= self.cfg.max_delta_counter => E2eCheck::Ok,
                    _ => E2eCheck::WrongSequence,
                },
            };
            if r != E2eCheck::Repeated {
                self.reference = Some(counter);
            }
            r
        };
        if r == E2eCheck::Ok {
            self.last_ok = Some(now);
        }
        if self.state == E2eState::NoData || self.timed_out {
            if r != E2eCheck::Ok {
                return r;
            }
            self.timed_out = false;
            self.window.clear();
            self.state = E2eState::Init;
        }
        self.window.push_back(r);
        if self.window.len() > usize::from(self.cfg.window_size) {
            self.window.pop_front();
        }
        let ok = self.window.iter().filter(|c| **c == E2eCheck::Ok).count() as u8;
        let err = self
            .window
            .iter()
            .filter(|c| matches!(c, E2eCheck::WrongCrc | E2eCheck::WrongSequence))
            .count() as u8;
        let c = &self.cfg;
        self.state = match self.state {
            E2eState::Init if err <= c.max_error_init && ok >= c.min_ok_init => E2eState::Valid,
            E2eState::Init if err > c.max_error_init => E2eState::Invalid,
            E2eState::Init => E2eState::Init,
            E2eState::Valid if err <= c.max_error_valid && ok >= c.min_ok_valid => E2eState::Valid,
            E2eState::Invalid if err <= c.max_error_invalid && ok >= c.min_ok_invalid => {
                E2eState::Valid
            }
            _ => E2eState::Invalid,
        };
        r
    }
}

fn frame(codec: &wipcar_dbc::MessageCodec, layout: &E2eLayout, counter: u8) -> CanFrame {
    let mut f = codec.encode(&codec.initial_values()).unwrap();
    layout.write_counter(&mut f, counter).unwrap();
    layout.write_crc(&mut f).unwrap();
    f
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn receiver_follows_the_documented_rules(
        cfg in config(),
        events in prop::collection::vec(event(), 1..80),
    ) {
        let db = &common::cached()[0].1;
        let codec = db.message("IMU_TILT").unwrap();
        let layout = E2eLayout::from_codec(codec).unwrap();
        let mut rx = E2eReceiver::new(codec, cfg).unwrap();
        let mut model = Model {
            cfg,
            timeout: rx.timeout(),
            state: E2eState::NoData,
            timed_out: false,
            reference: None,
            last_ok: None,
            window: VecDeque::new(),
        };
        let (mut next, mut last, mut t) = (0u8, 0u8, Duration::ZERO);
        for (n, e) in events.iter().enumerate() {
            let (crc_ok, counter, gap) = match *e {
                Event::Next { skip, gap } => {
                    let c = (next + skip) % 15;
                    next = (c + 1) % 15;
                    last = c;
                    (true, c, gap)
                }
                Event::Repeat { gap } => (true, last, gap),
                Event::Corrupt { gap } => {
                    let c = next;
                    next = (c + 1) % 15;
                    (false, c, gap)
                }
                Event::Fifteen { gap } => (true, 15, gap),
            };
            t += Duration::from_millis(u64::from(gap));
            let mut f = frame(codec, &layout, counter);
            if !crc_ok {
                f.data_mut()[0] ^= 0x80;
            }
            let got = rx.check(&f, t);
            let want = model.check(crc_ok, counter, t);
            prop_assert_eq!(got, want, "event {} {:?}", n, e);
            prop_assert_eq!(rx.state(), model.state, "event {} {:?}", n, e);
            prop_assert_eq!(rx.timed_out(), model.timed_out, "event {} {:?}", n, e);
            // Polling later never disagrees either.
            let later = t + Duration::from_millis(u64::from(gap) * 3);
            let mut rx2 = rx.clone();
            model_poll_matches(&mut rx2, &model, later)?;
        }
    }
}

fn model_poll_matches(
    rx: &mut E2eReceiver,
    model: &Model,
    at: Duration,
) -> Result<(), TestCaseError> {
    let expired = model.state != E2eState::NoData
        && !model.timed_out
        && model.last_ok.is_some_and(|t| at - t > model.timeout);
    let want = if expired {
        E2eState::Invalid
    } else {
        model.state
    };
    prop_assert_eq!(
        rx.is_valid(at),
        want == E2eState::Valid && !expired && !model.timed_out
    );
    prop_assert_eq!(rx.poll(at), want);
    Ok(())
}
