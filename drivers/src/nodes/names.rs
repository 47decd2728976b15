//! The DBC names the node drivers look up at start-up: one struct per node, gathered in
//! [`SignalMap`]. Every default is the name in `dbc/wipcar.dbc` ([`wipcar_dbc::vocab`]); the
//! gateway configuration can override each one for a DBC that names things differently.

use serde::{Deserialize, Serialize};
use wipcar_dbc::vocab::{Side, message, signal};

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
            tilt_message: message::IMU_TILT.into(),
            yaw_message: message::IMU_YAW.into(),
            status: signal::IMU_STATUS.into(),
            tilt: signal::TILT.into(),
            tilt_rate: signal::TILT_RATE.into(),
            long_accel: signal::LONG_ACCEL.into(),
            heading: signal::HEADING.into(),
            yaw_rate: signal::YAW_RATE.into(),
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
        WheelNames::for_side(Side::Left)
    }

    /// The names for the right wheel (`WHEEL_R_*`).
    pub fn right() -> Self {
        WheelNames::for_side(Side::Right)
    }

    /// The names for the wheel on `side`.
    pub fn for_side(side: Side) -> Self {
        WheelNames {
            status_message: side.status_message().into(),
            command_message: side.command_message().into(),
            motor_state: signal::MOTOR_STATE.into(),
            wheel_speed: signal::WHEEL_SPEED.into(),
            wheel_pos: signal::WHEEL_POS.into(),
            meas_torque: signal::MEAS_TORQUE.into(),
            temperature: signal::TEMPERATURE.into(),
            fault_overcurrent: signal::FAULT_OVERCURRENT.into(),
            fault_overtemp: signal::FAULT_OVERTEMP.into(),
            fault_encoder: signal::FAULT_ENCODER.into(),
            fault_watchdog: signal::FAULT_WATCHDOG.into(),
            mode: signal::MODE.into(),
            torque_req: signal::TORQUE_REQ.into(),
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
            message: message::PEDALS.into(),
            status: signal::PEDAL_STATUS.into(),
            accel_pedal: signal::ACCEL_PEDAL.into(),
            decel_pedal: signal::DECEL_PEDAL.into(),
            seat_pos: signal::SEAT_POS.into(),
            seat_occupied: signal::SW_SEAT_OCCUPIED.into(),
            estop: signal::SW_ESTOP.into(),
            arm: signal::SW_ARM.into(),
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
            message: message::GW_STATE.into(),
            sup_state: signal::SUP_STATE.into(),
            fault_code: signal::FAULT_CODE.into(),
            estop: signal::ESTOP.into(),
            speed_ref: signal::SPEED_REF.into(),
            heading_ref: signal::HEADING_REF.into(),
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

impl SignalMap {
    /// The names of the wheel on `side`.
    pub fn wheel(&self, side: Side) -> &WheelNames {
        match side {
            Side::Left => &self.wheel_left,
            Side::Right => &self.wheel_right,
        }
    }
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
