//! The references the controller follows: heading and tilt as functions of time, and their
//! derivatives.

use serde::{Deserialize, Serialize};

/// The references: theta_d(t) = heading_rate t + heading_amplitude sin(heading_frequency t)
/// (+ `heading_offset`), alpha_d = tilt (constant).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reference {
    /// Constant heading rate of the reference, rad/s (paper: 0.2).
    pub heading_rate: f64,
    /// Amplitude of the sinusoidal part of the heading reference, rad.
    pub heading_amplitude: f64,
    /// Angular frequency of the sinusoidal part, rad/s (>= 0).
    pub heading_frequency: f64,
    /// theta_d(0), rad (extension; default 0).
    pub heading_offset: f64,
    /// alpha_d, rad (paper: 0).
    pub tilt: f64,
    /// Forward speed reference, m/s (extension). Absent: the paper's setting, the velocity is
    /// internal dynamics (or the pedals set it, through the gateway's outer loop).
    pub speed: Option<f64>,
}

impl Default for Reference {
    fn default() -> Self {
        Reference {
            heading_rate: 0.0,
            heading_amplitude: 0.0,
            heading_frequency: 0.0,
            heading_offset: 0.0,
            tilt: 0.0,
            speed: None,
        }
    }
}

impl Reference {
    /// theta_d(t), rad (not wrapped).
    pub fn heading(&self, t: f64) -> f64 {
        self.heading_offset
            + self.heading_rate * t
            + self.heading_amplitude * (self.heading_frequency * t).sin()
    }

    /// d theta_d / dt, rad/s.
    pub fn heading_dot(&self, t: f64) -> f64 {
        self.heading_rate
            + self.heading_amplitude * self.heading_frequency * (self.heading_frequency * t).cos()
    }

    /// d^2 theta_d / dt^2, rad/s^2.
    pub fn heading_ddot(&self, t: f64) -> f64 {
        -self.heading_amplitude
            * self.heading_frequency
            * self.heading_frequency
            * (self.heading_frequency * t).sin()
    }

    /// alpha_d(t), rad (constant).
    pub fn tilt_at(&self, _t: f64) -> f64 {
        self.tilt
    }

    /// d alpha_d / dt (0: the tilt reference is constant).
    pub fn tilt_dot(&self, _t: f64) -> f64 {
        0.0
    }

    /// d^2 alpha_d / dt^2 (0).
    pub fn tilt_ddot(&self, _t: f64) -> f64 {
        0.0
    }
}

/// The references and their derivatives at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReferenceSample {
    /// theta_d, rad.
    pub heading: f64,
    /// theta_d dot, rad/s.
    pub heading_dot: f64,
    /// theta_d ddot, rad/s^2.
    pub heading_ddot: f64,
    /// alpha_d, rad.
    pub tilt: f64,
    /// alpha_d dot, rad/s.
    pub tilt_dot: f64,
    /// alpha_d ddot, rad/s^2.
    pub tilt_ddot: f64,
}
