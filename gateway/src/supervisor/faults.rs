//! The supervisor's fault vocabulary: what it saw ([`FaultCause`], finer than the
//! [`FaultCode`] the bus carries), what it did ([`FaultAction`]) and the record of both.

use std::fmt;
use std::time::Duration;

use super::{FaultCode, SupState};

/// What the supervisor saw: finer than [`FaultCode`] (which is what the bus carries).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultCause {
    /// No valid IMU frame within the timeout.
    ImuTimeout,
    /// IMU frames failing the E2E check (CRC or counter).
    ImuE2e,
    /// The IMU's measurement is unusable: IMU_STATUS other than OK, or a non-finite value.
    ImuStatus,
    /// IMU values bit-identical for too many frames while the counter runs.
    ImuStuck,
    /// No valid left wheel status within the timeout.
    WheelLeftTimeout,
    /// No valid right wheel status within the timeout.
    WheelRightTimeout,
    /// Left wheel status failing E2E.
    WheelLeftE2e,
    /// Right wheel status failing E2E.
    WheelRightE2e,
    /// Left motor reports a fault (state FAULT/WATCHDOG or a fault bit).
    MotorLeft,
    /// Right motor reports a fault.
    MotorRight,
    /// The CAN controller is bus-off.
    BusOff,
    /// |tilt| past the fall limit.
    TiltLimit,
    /// No valid pedal frame within the timeout (or pedal status FAULT).
    PedalsTimeout,
    /// Emergency stop switch or command.
    EstopRequest,
    /// Too many consecutive control-cycle overruns.
    Overrun,
    /// The ground-station link is lost while armed (speed to zero; `telemetry.link_loss_action`).
    GcsLinkLoss,
    /// The gateway's own failure: a non-finite torque from the controller (in the core); a
    /// panic or a stalled loop (in the torque-off gate, [`crate::torque_off`]).
    Internal,
}

impl FaultCause {
    /// The code on the bus.
    pub fn code(self) -> FaultCode {
        match self {
            FaultCause::ImuTimeout | FaultCause::ImuStuck => FaultCode::ImuTimeout,
            FaultCause::ImuE2e | FaultCause::ImuStatus => FaultCode::ImuE2e,
            FaultCause::WheelLeftTimeout => FaultCode::WheelLTimeout,
            FaultCause::WheelRightTimeout => FaultCode::WheelRTimeout,
            FaultCause::WheelLeftE2e => FaultCode::WheelLE2e,
            FaultCause::WheelRightE2e => FaultCode::WheelRE2e,
            FaultCause::MotorLeft => FaultCode::MotorFaultL,
            FaultCause::MotorRight => FaultCode::MotorFaultR,
            FaultCause::BusOff => FaultCode::BusOff,
            FaultCause::TiltLimit => FaultCode::TiltLimit,
            FaultCause::PedalsTimeout => FaultCode::PedalsTimeout,
            FaultCause::EstopRequest => FaultCode::EstopRequest,
            FaultCause::Overrun => FaultCode::Overrun,
            FaultCause::GcsLinkLoss => FaultCode::GcsLinkLoss,
            FaultCause::Internal => FaultCode::Internal,
        }
    }

    /// snake_case name (summary.json).
    pub fn name(self) -> &'static str {
        match self {
            FaultCause::ImuTimeout => "imu_timeout",
            FaultCause::ImuE2e => "imu_e2e",
            FaultCause::ImuStatus => "imu_status_fault",
            FaultCause::ImuStuck => "imu_stuck",
            FaultCause::WheelLeftTimeout => "wheel_left_timeout",
            FaultCause::WheelRightTimeout => "wheel_right_timeout",
            FaultCause::WheelLeftE2e => "wheel_left_e2e",
            FaultCause::WheelRightE2e => "wheel_right_e2e",
            FaultCause::MotorLeft => "motor_fault_left",
            FaultCause::MotorRight => "motor_fault_right",
            FaultCause::BusOff => "bus_off",
            FaultCause::TiltLimit => "tilt_limit",
            FaultCause::PedalsTimeout => "pedals_timeout",
            FaultCause::EstopRequest => "estop_request",
            FaultCause::Overrun => "overrun",
            FaultCause::GcsLinkLoss => "gcs_link_loss",
            FaultCause::Internal => "internal",
        }
    }
}

impl fmt::Display for FaultCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What the supervisor did about a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultAction {
    /// Zero torque and motors disabled (Fault state).
    TorqueOff,
    /// Zero torque and motors disabled (EStop state).
    Estop,
    /// Still balancing; the speed reference ramps to zero.
    SpeedToZero,
}

impl FaultAction {
    /// snake_case name (summary.json).
    pub fn name(self) -> &'static str {
        match self {
            FaultAction::TorqueOff => "torque_off",
            FaultAction::Estop => "estop",
            FaultAction::SpeedToZero => "speed_to_zero",
        }
    }
}

/// One recorded fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRecord {
    /// Detection time (the caller's clock).
    pub t: Duration,
    /// What was seen.
    pub cause: FaultCause,
    /// What was done.
    pub action: FaultAction,
    /// The state it was detected in.
    pub from: SupState,
}
