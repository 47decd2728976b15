//! Node drivers: typed, freshness-tracked views of the vehicle's CAN messages, built on the
//! DBC codecs and E2E checks of `wipcar-dbc`.
//!
//! Every message and signal is found by NAME in the DBC at start-up ([`SignalMap`], whose
//! defaults are the names of `dbc/wipcar.dbc`, and which the gateway configuration can
//! override), so the hot path only uses indices and allocates nothing per frame. Enum signals
//! are mapped by their value-table names (e.g. `IMU_STATUS` "OK"), also looked up at start-up.
//!
//! Receiving nodes feed every frame through [`ImuNode::handle`] (etc.) and expose, per message,
//! the latest value whose frame passed the E2E check ([`E2eCheck::Ok`]) and decoded, with its
//! age and whether the E2E state machine considers the stream valid now ([`Latest`]).
//! Sending nodes ([`WheelNode::command`], [`GatewayStateTx::frame`]) encode with range checks
//! and fill COUNTER and CHECKSUM.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use wipcar_dbc::{
    CanFrame, Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender, E2eState, E2eStats,
    MessageCodec,
};

use crate::Error;
use crate::frame::{IdFilter, RxFrame};

/// The latest valid value of a message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latest<T> {
    /// The decoded value.
    pub value: T,
    /// When its frame arrived (the bus clock).
    pub received_at: Duration,
    /// How old it is at the time asked.
    pub age: Duration,
    /// True when the E2E state is Valid and the stream has not timed out at the time asked.
    pub valid: bool,
}

fn s(v: &str) -> String {
    v.to_string()
}

/// Names of IMU_TILT and IMU_YAW and their signals.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuNames {
    /// Tilt message.
    pub tilt_message: String,
    /// Yaw message.
    pub yaw_message: String,
    /// Status signal (in both messages).
    pub status: String,
    /// Tilt angle.
    pub tilt: String,
    /// Tilt rate.
    pub tilt_rate: String,
    /// Longitudinal acceleration.
    pub long_accel: String,
    /// Heading (wrapped to [0, 2 pi)).
    pub heading: String,
    /// Yaw rate.
    pub yaw_rate: String,
}

impl Default for ImuNames {
    fn default() -> Self {
        ImuNames {
            tilt_message: s("IMU_TILT"),
            yaw_message: s("IMU_YAW"),
            status: s("IMU_STATUS"),
            tilt: s("TILT"),
            tilt_rate: s("TILT_RATE"),
            long_accel: s("LONG_ACCEL"),
            heading: s("HEADING"),
            yaw_rate: s("YAW_RATE"),
        }
    }
}

/// Names of one wheel motor's status and command messages and their signals.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WheelNames {
    /// Status message (motor -> gateway).
    pub status_message: String,
    /// Command message (gateway -> motor).
    pub command_message: String,
    /// Motor state enum.
    pub motor_state: String,
    /// Wheel angular speed.
    pub wheel_speed: String,
    /// Wheel (encoder) position.
    pub wheel_pos: String,
    /// Measured torque.
    pub meas_torque: String,
    /// Temperature.
    pub temperature: String,
    /// Over-current fault bit.
    pub fault_overcurrent: String,
    /// Over-temperature fault bit.
    pub fault_overtemp: String,
    /// Encoder fault bit.
    pub fault_encoder: String,
    /// Watchdog fault bit.
    pub fault_watchdog: String,
    /// Command mode enum.
    pub mode: String,
    /// Torque request.
    pub torque_req: String,
}

impl WheelNames {
    /// The names for the left wheel (`WHEEL_L_*`).
    pub fn left() -> Self {
        WheelNames::for_side("L")
    }

    /// The names for the right wheel (`WHEEL_R_*`).
    pub fn right() -> Self {
        WheelNames::for_side("R")
    }

    fn for_side(side: &str) -> Self {
        WheelNames {
            status_message: format!("WHEEL_{side}_STATUS"),
            command_message: format!("WHEEL_{side}_CMD"),
            motor_state: s("MOTOR_STATE"),
            wheel_speed: s("WHEEL_SPEED"),
            wheel_pos: s("WHEEL_POS"),
            meas_torque: s("MEAS_TORQUE"),
            temperature: s("TEMPERATURE"),
            fault_overcurrent: s("FAULT_OVERCURRENT"),
            fault_overtemp: s("FAULT_OVERTEMP"),
            fault_encoder: s("FAULT_ENCODER"),
            fault_watchdog: s("FAULT_WATCHDOG"),
            mode: s("MODE"),
            torque_req: s("TORQUE_REQ"),
        }
    }
}

impl Default for WheelNames {
    fn default() -> Self {
        WheelNames::left()
    }
}

/// Names of PEDALS and its signals.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PedalNames {
    /// The message.
    pub message: String,
    /// Status enum.
    pub status: String,
    /// Acceleration pedal 0..1.
    pub accel_pedal: String,
    /// Deceleration pedal 0..1.
    pub decel_pedal: String,
    /// Seat position.
    pub seat_pos: String,
    /// Seat occupied switch.
    pub seat_occupied: String,
    /// E-stop switch.
    pub estop: String,
    /// Arm switch.
    pub arm: String,
}

impl Default for PedalNames {
    fn default() -> Self {
        PedalNames {
            message: s("PEDALS"),
            status: s("PEDAL_STATUS"),
            accel_pedal: s("ACCEL_PEDAL"),
            decel_pedal: s("DECEL_PEDAL"),
            seat_pos: s("SEAT_POS"),
            seat_occupied: s("SW_SEAT_OCCUPIED"),
            estop: s("SW_ESTOP"),
            arm: s("SW_ARM"),
        }
    }
}

/// Names of GW_STATE and its signals.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GatewayStateNames {
    /// The message.
    pub message: String,
    /// Supervisor state enum.
    pub sup_state: String,
    /// Fault code.
    pub fault_code: String,
    /// E-stop flag.
    pub estop: String,
    /// Speed reference.
    pub speed_ref: String,
    /// Heading reference.
    pub heading_ref: String,
}

impl Default for GatewayStateNames {
    fn default() -> Self {
        GatewayStateNames {
            message: s("GW_STATE"),
            sup_state: s("SUP_STATE"),
            fault_code: s("FAULT_CODE"),
            estop: s("ESTOP"),
            speed_ref: s("SPEED_REF"),
            heading_ref: s("HEADING_REF"),
        }
    }
}

/// The whole mapping from the node drivers to DBC names. Deserialisable (e.g. from the
/// gateway's TOML); every field defaults to the names of `dbc/wipcar.dbc`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SignalMap {
    /// IMU messages.
    pub imu: ImuNames,
    /// Left wheel motor.
    pub wheel_left: WheelNames,
    /// Right wheel motor.
    pub wheel_right: WheelNames,
    /// Pedals.
    pub pedals: PedalNames,
    /// Gateway state.
    pub gateway_state: GatewayStateNames,
}

impl Default for SignalMap {
    fn default() -> Self {
        SignalMap {
            imu: ImuNames::default(),
            wheel_left: WheelNames::left(),
            wheel_right: WheelNames::right(),
            pedals: PedalNames::default(),
            gateway_state: GatewayStateNames::default(),
        }
    }
}

macro_rules! dbc_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $var:ident = $label:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name { $($(#[$vm])* $var),+ }
        impl $name {
            /// Every variant, in order.
            pub const ALL: &'static [$name] = &[$($name::$var),+];
            /// The DBC value-table name of this variant.
            pub fn label(self) -> &'static str {
                match self { $($name::$var => $label),+ }
            }
        }
    };
}

dbc_enum!(
    /// IMU status (`IMU_STATUS`).
    ImuStatus { /** Measuring. */ Ok = "OK", /** Starting. */ Initialising = "INITIALISING", /** Reduced quality. */ Degraded = "DEGRADED", /** Failed. */ Fault = "FAULT" }
);
dbc_enum!(
    /// Motor state (`MOTOR_STATE`).
    MotorState { /** Off. */ Off = "OFF", /** Ready. */ Ready = "READY", /** Following torque commands. */ Enabled = "ENABLED", /** Fault. */ Fault = "FAULT", /** Command watchdog expired. */ Watchdog = "WATCHDOG" }
);
dbc_enum!(
    /// Pedal unit status (`PEDAL_STATUS`).
    PedalStatus { /** Measuring. */ Ok = "OK", /** Failed. */ Fault = "FAULT" }
);
dbc_enum!(
    /// Wheel command mode (`MODE`).
    WheelMode { /** Motor disabled (no torque). */ Disabled = "DISABLED", /** Torque control. */ Torque = "TORQUE" }
);
dbc_enum!(
    /// Supervisor state (`SUP_STATE`).
    SupState { /** Starting. */ Init = "INIT", /** Waiting to arm. */ Standby = "STANDBY", /** Controlling. */ Armed = "ARMED", /** Fault: zero torque. */ Fault = "FAULT", /** Emergency stop. */ Estop = "ESTOP" }
);

/// Raw codes of an enum's variants, read from the signal's value table at start-up.
#[derive(Debug, Clone)]
struct EnumCodes<E: Copy + 'static> {
    all: &'static [E],
    codes: Vec<f64>,
}

impl<E: Copy + PartialEq + 'static> EnumCodes<E> {
    fn new(
        codec: &MessageCodec,
        index: usize,
        all: &'static [E],
        label: fn(E) -> &'static str,
    ) -> Result<Self, Error> {
        let sig = codec.signal(index).ok_or_else(|| Error::Mapping {
            message: codec.name().to_string(),
            reason: format!("no signal index {index}"),
        })?;
        let mut codes = Vec::with_capacity(all.len());
        for &v in all {
            let code = sig.value_of(label(v)).ok_or_else(|| Error::Mapping {
                message: codec.name().to_string(),
                reason: format!(
                    "signal {} has no value-table entry {:?}",
                    sig.name(),
                    label(v)
                ),
            })?;
            codes.push(code);
        }
        Ok(EnumCodes { all, codes })
    }

    fn decode(&self, phys: f64) -> Option<E> {
        self.codes
            .iter()
            .position(|&c| c == phys)
            .map(|i| self.all[i])
    }

    fn encode(&self, v: E) -> f64 {
        let i = self.all.iter().position(|&x| x == v).unwrap_or(0);
        self.codes[i]
    }
}

/// One received message: E2E receiver, decode buffer (allocated once) and the latest value.
#[derive(Debug, Clone)]
struct RxChannel<T> {
    codec: MessageCodec,
    e2e: E2eReceiver,
    buf: Vec<f64>,
    latest: Option<(T, Duration)>,
    rejected: u64,
}

impl<T: Copy> RxChannel<T> {
    fn new(db: &Database, message: &str, e2e: E2eConfig) -> Result<Self, Error> {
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

    fn index(&self, signal: &str) -> Result<usize, Error> {
        Ok(self.codec.signal_index(signal)?)
    }

    /// `None` when the frame is not this message; else the E2E result.
    fn accept(
        &mut self,
        rx: &RxFrame,
        convert: impl FnOnce(&[f64]) -> Option<T>,
    ) -> Option<E2eCheck> {
        if rx.frame.id() != self.codec.id() {
            return None;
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
        Some(check)
    }

    fn latest(&self, now: Duration) -> Option<Latest<T>> {
        self.latest.map(|(value, at)| Latest {
            value,
            received_at: at,
            age: now.saturating_sub(at),
            valid: self.e2e.is_valid(now),
        })
    }

    fn poll(&mut self, now: Duration) -> E2eState {
        self.e2e.poll(now)
    }

    fn health(&self) -> MessageHealth {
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
    /// A change of this count after [`ImuNode::handle`] (etc.) means a new value arrived.
    pub fn updates(&self) -> u64 {
        self.stats.ok.saturating_sub(self.rejected)
    }

    /// Frames refused by the E2E check (wrong CRC, id or length, or a counter jump); repeated
    /// counters are not errors.
    pub fn e2e_errors(&self) -> u64 {
        self.stats.wrong_crc + self.stats.wrong_sequence
    }
}

/// Unwraps an angle that the sender wraps every revolution (the IMU's HEADING in [0, 2 pi), a
/// wheel's encoder angle WHEEL_POS): each sample adds the shortest-way difference to the last
/// one, so the result is continuous as long as consecutive samples are less than half a turn
/// apart. Allocation-free.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AngleUnwrap {
    /// (last raw sample, unwrapped value).
    last: Option<(f64, f64)>,
}

impl AngleUnwrap {
    /// Nothing received yet.
    pub fn new() -> Self {
        AngleUnwrap::default()
    }

    /// Feeds one raw (wrapped) sample; returns the unwrapped angle. The first sample is
    /// reported as `start` (e.g. the raw value moved to the turn nearest a reference, or 0 for
    /// a distance counted from the first sample).
    pub fn update(&mut self, raw: f64, start: f64) -> f64 {
        use std::f64::consts::{PI, TAU};
        let unwrapped = match self.last {
            None => start,
            Some((last, acc)) => {
                let mut d = raw - last;
                if d > PI {
                    d -= TAU;
                } else if d < -PI {
                    d += TAU;
                }
                acc + d
            }
        };
        self.last = Some((raw, unwrapped));
        unwrapped
    }

    /// The unwrapped angle so far (None before the first sample).
    pub fn value(&self) -> Option<f64> {
        self.last.map(|(_, acc)| acc)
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
struct TxChannel {
    codec: MessageCodec,
    e2e: E2eSender,
    values: Vec<f64>,
    frame: CanFrame,
}

impl TxChannel {
    fn new(db: &Database, message: &str) -> Result<Self, Error> {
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

    fn index(&self, signal: &str) -> Result<usize, Error> {
        Ok(self.codec.signal_index(signal)?)
    }

    /// Sets signal `idx` to `v` clamped into its DBC range (a non-finite `v` becomes 0).
    fn set_saturating(&mut self, idx: usize, v: f64) {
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

    fn build(&mut self) -> Result<CanFrame, Error> {
        self.codec.encode_into(&self.values, &mut self.frame)?;
        self.e2e.protect(&mut self.frame)?;
        Ok(self.frame)
    }
}

/// What a node did with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handled {
    /// Not a message of this node.
    NotMine,
    /// One of this node's messages, with its E2E result (only `Ok` updates the value).
    Checked(E2eCheck),
}

fn handled(c: Option<E2eCheck>) -> Handled {
    c.map_or(Handled::NotMine, Handled::Checked)
}

/// IMU_TILT content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuTilt {
    /// IMU status.
    pub status: ImuStatus,
    /// Tilt angle \[rad\].
    pub tilt: f64,
    /// Tilt rate \[rad/s\].
    pub tilt_rate: f64,
    /// Longitudinal acceleration \[m/s^2\].
    pub long_accel: f64,
}

/// IMU_YAW content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuYaw {
    /// IMU status.
    pub status: ImuStatus,
    /// Heading, wrapped to [0, 2 pi) \[rad\] (unwrap on the receiving side).
    pub heading: f64,
    /// Yaw rate \[rad/s\].
    pub yaw_rate: f64,
}

/// The IMU (receives IMU_TILT and IMU_YAW).
#[derive(Debug, Clone)]
pub struct ImuNode {
    tilt: RxChannel<ImuTilt>,
    yaw: RxChannel<ImuYaw>,
    tilt_status: EnumCodes<ImuStatus>,
    yaw_status: EnumCodes<ImuStatus>,
    i_tilt: [usize; 4],
    i_yaw: [usize; 3],
}

impl ImuNode {
    /// Look up the messages and signals named in `names`.
    pub fn new(db: &Database, names: &ImuNames, e2e: E2eConfig) -> Result<Self, Error> {
        let tilt = RxChannel::new(db, &names.tilt_message, e2e)?;
        let yaw = RxChannel::new(db, &names.yaw_message, e2e)?;
        let i_tilt = [
            tilt.index(&names.status)?,
            tilt.index(&names.tilt)?,
            tilt.index(&names.tilt_rate)?,
            tilt.index(&names.long_accel)?,
        ];
        let i_yaw = [
            yaw.index(&names.status)?,
            yaw.index(&names.heading)?,
            yaw.index(&names.yaw_rate)?,
        ];
        let tilt_status = EnumCodes::new(&tilt.codec, i_tilt[0], ImuStatus::ALL, ImuStatus::label)?;
        let yaw_status = EnumCodes::new(&yaw.codec, i_yaw[0], ImuStatus::ALL, ImuStatus::label)?;
        Ok(ImuNode {
            tilt,
            yaw,
            tilt_status,
            yaw_status,
            i_tilt,
            i_yaw,
        })
    }

    /// Kernel/bus filters accepting this node's messages.
    pub fn filters(&self) -> [IdFilter; 2] {
        [
            IdFilter::exact(self.tilt.codec.id()),
            IdFilter::exact(self.yaw.codec.id()),
        ]
    }

    /// Feed one received frame.
    pub fn handle(&mut self, rx: &RxFrame) -> Handled {
        let (st, i) = (&self.tilt_status, self.i_tilt);
        if let Some(c) = self.tilt.accept(rx, |v| {
            Some(ImuTilt {
                status: st.decode(v[i[0]])?,
                tilt: v[i[1]],
                tilt_rate: v[i[2]],
                long_accel: v[i[3]],
            })
        }) {
            return Handled::Checked(c);
        }
        let (st, i) = (&self.yaw_status, self.i_yaw);
        handled(self.yaw.accept(rx, |v| {
            Some(ImuYaw {
                status: st.decode(v[i[0]])?,
                heading: v[i[1]],
                yaw_rate: v[i[2]],
            })
        }))
    }

    /// Apply E2E timeouts at `now` (call once per control cycle).
    pub fn poll(&mut self, now: Duration) {
        self.tilt.poll(now);
        self.yaw.poll(now);
    }

    /// Latest valid IMU_TILT.
    pub fn tilt(&self, now: Duration) -> Option<Latest<ImuTilt>> {
        self.tilt.latest(now)
    }

    /// Latest valid IMU_YAW.
    pub fn yaw(&self, now: Duration) -> Option<Latest<ImuYaw>> {
        self.yaw.latest(now)
    }

    /// E2E health of IMU_TILT.
    pub fn tilt_health(&self) -> MessageHealth {
        self.tilt.health()
    }

    /// E2E health of IMU_YAW.
    pub fn yaw_health(&self) -> MessageHealth {
        self.yaw.health()
    }

    /// The IMU_TILT codec (e.g. to recognise the trigger frame of the control loop).
    pub fn tilt_codec(&self) -> &MessageCodec {
        &self.tilt.codec
    }

    /// The IMU_YAW codec.
    pub fn yaw_codec(&self) -> &MessageCodec {
        &self.yaw.codec
    }
}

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
    state_codes: EnumCodes<MotorState>,
    i: [usize; 9],
    cmd: TxChannel,
    mode_codes: EnumCodes<WheelMode>,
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
        let state_codes = EnumCodes::new(&status.codec, i[0], MotorState::ALL, MotorState::label)?;
        let cmd = TxChannel::new(db, &names.command_message)?;
        let i_mode = cmd.index(&names.mode)?;
        let i_torque = cmd.index(&names.torque_req)?;
        let mode_codes = EnumCodes::new(&cmd.codec, i_mode, WheelMode::ALL, WheelMode::label)?;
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
    pub fn handle(&mut self, rx: &RxFrame) -> Handled {
        let (sc, i) = (&self.state_codes, self.i);
        handled(self.status.accept(rx, |v| {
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
        }))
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
    status_codes: EnumCodes<PedalStatus>,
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
        let status_codes = EnumCodes::new(&rx.codec, i[0], PedalStatus::ALL, PedalStatus::label)?;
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
    pub fn handle(&mut self, rx: &RxFrame) -> Handled {
        let (sc, i) = (&self.status_codes, self.i);
        handled(self.rx.accept(rx, |v| {
            Some(Pedals {
                status: sc.decode(v[i[0]])?,
                accel: v[i[1]],
                decel: v[i[2]],
                seat_pos: v[i[3]],
                seat_occupied: v[i[4]] != 0.0,
                estop: v[i[5]] != 0.0,
                arm: v[i[6]] != 0.0,
            })
        }))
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

/// GW_STATE content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GatewayState {
    /// Supervisor state.
    pub sup_state: SupState,
    /// Fault code (raw value of the DBC's FAULT_CODE table; 0 = NONE).
    pub fault_code: u8,
    /// E-stop active.
    pub estop: bool,
    /// Speed reference \[m/s\].
    pub speed_ref: f64,
    /// Heading reference \[rad\], in [0, 2 pi).
    pub heading_ref: f64,
}

/// Builds GW_STATE frames.
#[derive(Debug, Clone)]
pub struct GatewayStateTx {
    tx: TxChannel,
    sup_codes: EnumCodes<SupState>,
    i: [usize; 5],
}

impl GatewayStateTx {
    /// Look up the message and signals named in `names`.
    pub fn new(db: &Database, names: &GatewayStateNames) -> Result<Self, Error> {
        let tx = TxChannel::new(db, &names.message)?;
        let i = [
            tx.index(&names.sup_state)?,
            tx.index(&names.fault_code)?,
            tx.index(&names.estop)?,
            tx.index(&names.speed_ref)?,
            tx.index(&names.heading_ref)?,
        ];
        let sup_codes = EnumCodes::new(&tx.codec, i[0], SupState::ALL, SupState::label)?;
        Ok(GatewayStateTx { tx, sup_codes, i })
    }

    /// The next GW_STATE frame (range-checked, COUNTER and CHECKSUM filled). Allocation-free.
    pub fn frame(&mut self, state: &GatewayState) -> Result<CanFrame, Error> {
        let i = self.i;
        self.set_codes(state);
        self.tx.values[i[3]] = state.speed_ref;
        self.tx.values[i[4]] = state.heading_ref;
        self.tx.build()
    }

    /// The next GW_STATE frame with the speed and heading references clamped into their DBC
    /// ranges (non-finite values become 0): the state and fault code always go out.
    /// Allocation-free.
    pub fn frame_saturating(&mut self, state: &GatewayState) -> Result<CanFrame, Error> {
        let i = self.i;
        self.set_codes(state);
        self.tx.set_saturating(i[3], state.speed_ref);
        self.tx.set_saturating(i[4], state.heading_ref);
        self.tx.build()
    }

    fn set_codes(&mut self, state: &GatewayState) {
        let i = self.i;
        self.tx.values[i[0]] = self.sup_codes.encode(state.sup_state);
        self.tx.values[i[1]] = f64::from(state.fault_code);
        self.tx.values[i[2]] = if state.estop { 1.0 } else { 0.0 };
    }

    /// The GW_STATE codec.
    pub fn codec(&self) -> &MessageCodec {
        &self.tx.codec
    }
}

#[cfg(test)]
mod unwrap_tests {
    use super::AngleUnwrap;
    use std::f64::consts::TAU;

    #[test]
    fn unwraps_across_the_wrap_both_ways_and_starts_where_told() {
        let mut u = AngleUnwrap::new();
        assert_eq!(u.value(), None);
        assert_eq!(u.update(6.2, 6.2 - TAU), 6.2 - TAU);
        // 6.2 -> 0.1 is +0.183 the short way round, not -6.1.
        let v = u.update(0.1, 0.0);
        assert!((v - (0.1)).abs() < 1e-12, "{v}");
        let v = u.update(6.25, 0.0);
        assert!((v - (6.25 - TAU)).abs() < 1e-12, "{v}");
        // Ten forward turns in steps of 1 rad.
        let mut w = AngleUnwrap::new();
        let mut raw = 0.0;
        w.update(raw, 0.0);
        for _ in 0..63 {
            raw = (raw + 1.0) % TAU;
            w.update(raw, 0.0);
        }
        assert!((w.value().expect("samples fed") - 63.0).abs() < 1e-9);
    }
}
