//! What the supervisor judges each cycle: every node's [`Freshness`] and the [`Health`] the
//! control loop gathers from the inputs.

/// Freshness and E2E state of one node's messages, as the node driver reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Freshness {
    /// Never heard (or not yet E2E-valid since start).
    #[default]
    Missing,
    /// Latest valid value younger than the timeout.
    Fresh,
    /// Latest valid value older than the timeout.
    Stale,
    /// Frames arrive but fail the E2E check.
    E2eInvalid,
}

impl Freshness {
    pub(super) fn ok(self) -> bool {
        self == Freshness::Fresh
    }
}

/// Everything the supervisor judges, gathered by the control loop each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Health {
    /// IMU (tilt and heading messages, the worse of the two).
    pub imu: Freshness,
    /// The IMU's measurement is unusable: IMU_STATUS other than OK (INITIALISING, DEGRADED,
    /// FAULT) or a value that is not a finite number.
    pub imu_status_fault: bool,
    /// IMU values frozen.
    pub imu_stuck: bool,
    /// Left wheel status.
    pub wheel_left: Freshness,
    /// Right wheel status.
    pub wheel_right: Freshness,
    /// Left motor reports ENABLED (it applies the torque commanded).
    pub motor_enabled_left: bool,
    /// Right motor reports ENABLED.
    pub motor_enabled_right: bool,
    /// Left motor reports a fault.
    pub motor_fault_left: bool,
    /// Right motor reports a fault.
    pub motor_fault_right: bool,
    /// Pedals (status FAULT counts as stale).
    pub pedals: Freshness,
    /// Bus-off.
    pub bus_off: bool,
    /// The CAN controller is error-passive (reported, not a fault).
    pub bus_error_passive: bool,
    /// Latest valid tilt, rad.
    pub tilt: Option<f64>,
    /// The pedal node's e-stop switch.
    pub estop_switch: bool,
    /// The seat-occupied switch.
    pub seat_occupied: bool,
    /// The pedal node's arm switch (also the e-stop reset: see the supervisor).
    pub arm_switch: bool,
    /// Measured forward speed, m/s (the controlled stop after a pedal loss waits for
    /// standstill).
    pub speed: Option<f64>,
    /// The ground-station link is lost (and `telemetry.link_loss_action` asks for more than a report).
    pub gcs_link_lost: bool,
    /// The overrun counter passed its fault threshold.
    pub overrun_fault: bool,
}
