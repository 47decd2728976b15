//! Measurement noise of the emulated sensors.

use serde::{Deserialize, Serialize};

/// Measurement noise: zero-mean Gaussian, independent per signal and sample, with standard
/// deviation `sqrt((ratio * |x|)^2 + std^2)` for a true value x (`ratio` is the paper's
/// noise-to-signal ratio, the `*_std` keys an absolute floor per signal).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Noise-to-signal ratio on every measured state, 0..1 (paper: 0.05).
    pub ratio: f64,
    /// Absolute noise on the tilt, rad.
    pub tilt_std: f64,
    /// Absolute noise on the tilt rate, rad/s.
    pub tilt_rate_std: f64,
    /// Absolute noise on the heading, rad.
    pub heading_std: f64,
    /// Absolute noise on the yaw rate, rad/s.
    pub yaw_rate_std: f64,
    /// Absolute noise on each wheel speed, rad/s.
    pub wheel_speed_std: f64,
}

impl Noise {
    /// The standard deviation for a true value `x` with absolute floor `floor`.
    pub fn std_dev(&self, x: f64, floor: f64) -> f64 {
        ((self.ratio * x).powi(2) + floor * floor).sqrt()
    }

    /// True when no noise at all is configured.
    pub fn is_zero(&self) -> bool {
        self.ratio == 0.0
            && self.tilt_std == 0.0
            && self.tilt_rate_std == 0.0
            && self.heading_std == 0.0
            && self.yaw_rate_std == 0.0
            && self.wheel_speed_std == 0.0
    }
}
