//! The pedal box's driver: receives PEDALS.

use std::time::Duration;

use wipcar_dbc::{Database, E2eConfig, MessageCodec};

use super::channel::{MessageHealth, RxChannel};
use super::value_codes::ValueCodes;
use super::{FrameCheck, Latest, PedalNames, PedalStatus};
use crate::Error;
use crate::frame::{IdFilter, RxFrame};

/// PEDALS content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pedals {
    /// Pedal unit status.
    pub status: PedalStatus,
    /// Acceleration pedal 0..1.
    pub accel: f64,
    /// Deceleration pedal 0..1.
    pub decel: f64,
    /// Seat position \[m\].
    pub seat_pos: f64,
    /// Seat occupied.
    pub seat_occupied: bool,
    /// E-stop switch pressed.
    pub estop: bool,
    /// Arm switch on.
    pub arm: bool,
}

/// The pedal unit (receives PEDALS).
#[derive(Debug, Clone)]
pub struct PedalNode {
    rx: RxChannel<Pedals>,
    status_codes: ValueCodes<PedalStatus>,
    i: [usize; 7],
}

impl PedalNode {
    /// Look up the message and signals named in `names`.
    pub fn new(db: &Database, names: &PedalNames, e2e: E2eConfig) -> Result<Self, Error> {
        let rx = RxChannel::new(db, &names.message, e2e)?;
        let i = [
            rx.index(&names.status)?,
            rx.index(&names.accel_pedal)?,
            rx.index(&names.decel_pedal)?,
            rx.index(&names.seat_pos)?,
            rx.index(&names.seat_occupied)?,
            rx.index(&names.estop)?,
            rx.index(&names.arm)?,
        ];
        let status_codes = ValueCodes::new(&rx.codec, i[0])?;
        Ok(PedalNode {
            rx,
            status_codes,
            i,
        })
    }

    /// Filter accepting PEDALS.
    pub fn filters(&self) -> [IdFilter; 1] {
        [IdFilter::exact(self.rx.codec.id())]
    }

    /// Feed one received frame.
    pub fn handle(&mut self, rx: &RxFrame) -> FrameCheck {
        let (sc, i) = (&self.status_codes, self.i);
        self.rx.accept(rx, |v| {
            Some(Pedals {
                status: sc.decode(v[i[0]])?,
                accel: v[i[1]],
                decel: v[i[2]],
                seat_pos: v[i[3]],
                seat_occupied: v[i[4]] != 0.0,
                estop: v[i[5]] != 0.0,
                arm: v[i[6]] != 0.0,
            })
        })
    }

    /// Apply the E2E timeout at `now`.
    pub fn poll(&mut self, now: Duration) {
        self.rx.poll(now);
    }

    /// Latest valid pedals.
    pub fn pedals(&self, now: Duration) -> Option<Latest<Pedals>> {
        self.rx.latest(now)
    }

    /// E2E health of PEDALS.
    pub fn health(&self) -> MessageHealth {
        self.rx.health()
    }

    /// The PEDALS codec.
    pub fn codec(&self) -> &MessageCodec {
        &self.rx.codec
    }
}
