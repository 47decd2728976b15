//! The faults a scenario injects: kinds, the nodes they act on, their windows.

use std::fmt;

use serde::{Deserialize, Serialize};

/// The kinds of fault the simulated vehicle injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The IMU sends nothing (IMU_TILT and IMU_YAW).
    ImuSilence,
    /// A wheel-motor ECU sends no status (the motor itself keeps working).
    WheelSilence,
    /// The node's frames carry a wrong CHECKSUM.
    BadCrc,
    /// The node's COUNTER advances by `jump` instead of 1 on each frame in the window.
    CounterJump,
    /// The IMU's values freeze at their value at `t`; counter and CRC stay valid.
    StuckImu,
    /// A wheel motor reports a fault bit and MOTOR_STATE FAULT and applies no torque.
    MotorFault,
    /// The node's frames are held back by `delay_s`.
    FrameDelay,
}

impl FaultKind {
    /// The name used in scenario files and summaries.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::ImuSilence => "imu_silence",
            FaultKind::WheelSilence => "wheel_silence",
            FaultKind::BadCrc => "bad_crc",
            FaultKind::CounterJump => "counter_jump",
            FaultKind::StuckImu => "stuck_imu",
            FaultKind::MotorFault => "motor_fault",
            FaultKind::FrameDelay => "frame_delay",
        }
    }

    /// The nodes this kind can be injected on.
    pub fn allowed_nodes(self) -> &'static [Node] {
        match self {
            FaultKind::ImuSilence | FaultKind::StuckImu => &[Node::Imu],
            FaultKind::WheelSilence | FaultKind::MotorFault => &[Node::WheelLeft, Node::WheelRight],
            FaultKind::BadCrc | FaultKind::CounterJump | FaultKind::FrameDelay => &Node::ALL,
        }
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An emulated node of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Node {
    /// The IMU (IMU_TILT, IMU_YAW).
    Imu,
    /// The left wheel-motor ECU (WHEEL_L_STATUS).
    WheelLeft,
    /// The right wheel-motor ECU (WHEEL_R_STATUS).
    WheelRight,
    /// The pedal node (PEDALS).
    Pedals,
}

impl Node {
    /// Every node.
    pub const ALL: [Node; 4] = [Node::Imu, Node::WheelLeft, Node::WheelRight, Node::Pedals];

    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Node::Imu => "imu",
            Node::WheelLeft => "wheel_left",
            Node::WheelRight => "wheel_right",
            Node::Pedals => "pedals",
        }
    }
}

impl fmt::Display for Node {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Which fault bit a `motor_fault` sets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorFaultBit {
    /// FAULT_OVERCURRENT (the default).
    #[default]
    Overcurrent,
    /// FAULT_OVERTEMP.
    Overtemp,
    /// FAULT_ENCODER.
    Encoder,
}

/// One injected fault, active on `[t, t + duration)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Start, s (required).
    pub t: f64,
    /// What happens (required).
    pub kind: FaultKind,
    /// How long, s (required, >= 0). With 0, `bad_crc`, `counter_jump` and `frame_delay` hit
    /// exactly one frame (the first one due at or after `t`); the other kinds need > 0.
    pub duration: f64,
    /// The node it hits. Required, except for `imu_silence` and `stuck_imu` (always the IMU);
    /// filled in by validation.
    #[serde(default)]
    pub node: Option<Node>,
    /// `frame_delay` only (required there): how long each frame is held back, s (> 0, <= 1).
    #[serde(default)]
    pub delay_s: Option<f64>,
    /// `counter_jump` only: the COUNTER step on each frame in the window, 2..=14 (default 4).
    #[serde(default)]
    pub jump: Option<u8>,
    /// `motor_fault` only: the fault bit set (default overcurrent).
    #[serde(default)]
    pub bit: Option<MotorFaultBit>,
}

impl Fault {
    /// The node (always set on a validated scenario).
    pub fn node(&self) -> Node {
        self.node.unwrap_or(Node::Imu)
    }

    /// End of the window, s.
    pub fn end(&self) -> f64 {
        self.t + self.duration
    }

    /// True when t is inside `[t, t + duration)`.
    pub fn active(&self, t: f64) -> bool {
        t >= self.t && t < self.end()
    }
}
