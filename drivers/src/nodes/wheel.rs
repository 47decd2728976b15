//! A wheel motor's driver: receives WHEEL_x_STATUS, builds WHEEL_x_CMD.

use std::time::Duration;

use wipcar_dbc::{CanFrame, Database, E2eConfig, MessageCodec};

use super::channel::{MessageHealth, RxChannel, TxChannel};
use super::value_codes::ValueCodes;
use super::{FrameCheck, Latest, MotorState, WheelMode, WheelNames};
use crate::Error;
use crate::frame::{IdFilter, RxFrame};

/// Wheel fault bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WheelFaults {
    /// Over-current.
    pub overcurrent: bool,
    /// Over-temperature.
    pub overtemp: bool,
    /// Encoder fault.
    pub encoder: bool,
    /// Command watchdog expired.
    pub watchdog: bool,
}

impl WheelFaults {
    /// True when any fault bit is set.
    pub fn any(&self) -> bool {
        self.overcurrent || self.overtemp || self.encoder || self.watchdog
    }
}

/// WHEEL_x_STATUS content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelStatus {
    /// Motor state.
    pub state: MotorState,
    /// Wheel angular speed \[rad/s\].
    pub speed: f64,
    /// Encoder angle, wrapped every revolution \[rad\] (unwrap on the receiving side).
    pub position: f64,
    /// Measured torque \[N m\].
    pub measured_torque: f64,
    /// Temperature \[degC\].
    pub temperature: f64,
    /// Fault bits.
    pub faults: WheelFaults,
}

/// One wheel motor: status in, torque command out.
#[derive(Debug, Clone)]
pub struct WheelNode {
    status: RxChannel<WheelStatus>,
    state_codes: ValueCodes<MotorState>,
    i: [usize; 9],
    cmd: TxChannel,
    mode_codes: ValueCodes<WheelMode>,
    i_mode: usize,
    i_torque: usize,
}

impl WheelNode {
    /// Look up the messages and signals named in `names`.
    pub fn new(db: &Database, names: &WheelNames, e2e: E2eConfig) -> Result<Self, Error> {
        let status = RxChannel::new(db, &names.status_message, e2e)?;
        let i = [
            status.index(&names.motor_state)?,
            status.index(&names.wheel_speed)?,
            status.index(&names.wheel_pos)?,
            status.index(&names.meas_torque)?,
            status.index(&names.temperature)?,
            status.index(&names.fault_overcurrent)?,
            status.index(&names.fault_overtemp)?,
            status.index(&names.fault_encoder)?,
            status.index(&names.fault_watchdog)?,
        ];
        let state_codes = ValueCodes::new(&status.codec, i[0])?;
        let cmd = TxChannel::new(db, &names.command_message)?;
        let i_mode = cmd.index(&names.mode)?;
        let i_torque = cmd.index(&names.torque_req)?;
        let mode_codes = ValueCodes::new(&cmd.codec, i_mode)?;
        Ok(WheelNode {
            status,
            state_codes,
            i,
            cmd,
            mode_codes,
            i_mode,
            i_torque,
        })
    }

    /// Filter accepting this node's status message.
    pub fn filters(&self) -> [IdFilter; 1] {
        [IdFilter::exact(self.status.codec.id())]
    }

    /// Feed one received frame.
    pub fn handle(&mut self, rx: &RxFrame) -> FrameCheck {
        let (sc, i) = (&self.state_codes, self.i);
        self.status.accept(rx, |v| {
            Some(WheelStatus {
                state: sc.decode(v[i[0]])?,
                speed: v[i[1]],
                position: v[i[2]],
                measured_torque: v[i[3]],
                temperature: v[i[4]],
                faults: WheelFaults {
                    overcurrent: v[i[5]] != 0.0,
                    overtemp: v[i[6]] != 0.0,
                    encoder: v[i[7]] != 0.0,
                    watchdog: v[i[8]] != 0.0,
                },
            })
        })
    }

    /// Apply the E2E timeout at `now`.
    pub fn poll(&mut self, now: Duration) {
        self.status.poll(now);
    }

    /// Latest valid status.
    pub fn status(&self, now: Duration) -> Option<Latest<WheelStatus>> {
        self.status.latest(now)
    }

    /// E2E health of the status message.
    pub fn status_health(&self) -> MessageHealth {
        self.status.health()
    }

    /// The status message's codec.
    pub fn status_codec(&self) -> &MessageCodec {
        &self.status.codec
    }

    /// The command message's codec.
    pub fn command_codec(&self) -> &MessageCodec {
        &self.cmd.codec
    }

    /// Makes the next command frame follow `last`, a command frame another encoder of this
    /// message sent (its COUNTER plus one): a second sender, such as a watchdog's torque-off,
    /// then passes the motor's E2E sequence check.
    pub fn follow_command(&mut self, last: &CanFrame) {
        self.cmd.follow(last);
    }

    /// The next command frame (range-checked, COUNTER and CHECKSUM filled). Allocation-free.
    pub fn command(&mut self, mode: WheelMode, torque: f64) -> Result<CanFrame, Error> {
        self.cmd.values[self.i_mode] = self.mode_codes.encode(mode);
        self.cmd.values[self.i_torque] = torque;
        self.cmd.build()
    }

    /// The next command frame with the torque clamped into its DBC range (a non-finite torque
    /// becomes 0), for a controller whose every cycle must put a command on the bus: the
    /// gateway limits the torque itself, the clamp only keeps a limit wider than the DBC's from
    /// turning into a missing frame. Allocation-free.
    pub fn command_saturating(&mut self, mode: WheelMode, torque: f64) -> Result<CanFrame, Error> {
        self.cmd.values[self.i_mode] = self.mode_codes.encode(mode);
        self.cmd.set_saturating(self.i_torque, torque);
        self.cmd.build()
    }
}
