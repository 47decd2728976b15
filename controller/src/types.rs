//! The values that cross the controller's boundary.

use serde::{Deserialize, Serialize};

/// What the controller measures each cycle (from the IMU and the wheel encoders).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// theta, rad (unwrapped).
    pub heading: f64,
    /// omega, rad/s.
    pub heading_rate: f64,
    /// alpha, rad (positive = leaning forward).
    pub tilt: f64,
    /// alpha_dot, rad/s.
    pub tilt_rate: f64,
    /// v, m/s (from the wheel speeds).
    pub speed: f64,
}

impl Measurement {
    /// Whether every field is finite (a controller refuses to act on anything else).
    pub fn is_finite(&self) -> bool {
        [
            self.heading,
            self.heading_rate,
            self.tilt,
            self.tilt_rate,
            self.speed,
        ]
        .iter()
        .all(|x| x.is_finite())
    }
}

/// The references and their derivatives (the filtered errors need up to the second).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// theta_d, rad.
    pub heading: f64,
    /// theta_d dot, rad/s.
    pub heading_rate: f64,
    /// theta_d ddot, rad/s^2.
    pub heading_accel: f64,
    /// alpha_d, rad.
    pub tilt: f64,
    /// alpha_d dot, rad/s.
    pub tilt_rate: f64,
    /// alpha_d ddot, rad/s^2.
    pub tilt_accel: f64,
}

impl Reference {
    /// Whether every field is finite.
    pub fn is_finite(&self) -> bool {
        [
            self.heading,
            self.heading_rate,
            self.heading_accel,
            self.tilt,
            self.tilt_rate,
            self.tilt_accel,
        ]
        .iter()
        .all(|x| x.is_finite())
    }
}

/// Per-wheel torque commands, N m (positive drives forward).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WheelTorques {
    /// Left wheel, N m.
    pub left: f64,
    /// Right wheel, N m.
    pub right: f64,
}

impl WheelTorques {
    /// Both torques clamped to +-`limit`.
    pub fn clamped(self, limit: f64) -> WheelTorques {
        WheelTorques {
            left: self.left.clamp(-limit, limit),
            right: self.right.clamp(-limit, limit),
        }
    }

    /// The larger magnitude of the two.
    pub fn max_abs(self) -> f64 {
        self.left.abs().max(self.right.abs())
    }
}

/// The input map's geometry: the paper's "known B1" (a function of fixed geometry).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Geometry {
    /// r, wheel radius, m.
    pub wheel_radius: f64,
    /// d, track width, m.
    pub track_width: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            wheel_radius: 0.5,
            track_width: 0.5,
        }
    }
}

impl Geometry {
    /// Generalised forces (tau1 on the heading row, tau2 on the forward row) -> wheel torques:
    /// the inverse of tau2 = (tau_l + tau_r)/r, tau1 = d (tau_r - tau_l)/(2 r).
    pub fn wheel_torques(&self, tau_heading: f64, tau_forward: f64) -> WheelTorques {
        let (r, d) = (self.wheel_radius, self.track_width);
        WheelTorques {
            left: r * (0.5 * tau_forward - tau_heading / d),
            right: r * (0.5 * tau_forward + tau_heading / d),
        }
    }
}

/// Internal signals of the last step, for telemetry and the study's figures. Fields that a
/// controller does not have are 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Internals {
    /// r1 = e1_dot + Lambda1 e1 (heading), rad/s.
    pub filtered_error_heading: f64,
    /// r3 = e3_dot + Lambda2 e3 (tilt), rad/s.
    pub filtered_error_tilt: f64,
    /// W1^T S1(Z1), the heading network's output (N m).
    pub network_output_heading: f64,
    /// W3^T S3(Z3), the tilt network's output (control units: -N on the forward row).
    pub network_output_tilt: f64,
    /// ||W1||.
    pub weight_norm_heading: f64,
    /// ||W3||.
    pub weight_norm_tilt: f64,
    /// The smoothed robust term of the heading channel.
    pub robust_heading: f64,
    /// The smoothed robust term of the tilt channel.
    pub robust_tilt: f64,
    /// tau1 commanded on the heading row before wheel clamping, N m.
    pub tau_heading: f64,
    /// tau2 commanded on the forward row before wheel clamping, N.
    pub tau_forward: f64,
    /// Whether a wheel command was clamped at the torque limit this step.
    pub saturated: bool,
}
