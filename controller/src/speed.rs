//! The outer speed loop: a speed reference (the pedals) becomes a bounded, rate-limited tilt
//! reference, as ArduPilot's balance bot turns throttle into a target pitch.
//!
//! Holding the body at a forward tilt alpha_d makes the car accelerate at about g tan(alpha_d), so
//! a PI on the speed error whose output is the tilt reference drives the speed to its reference;
//! the inner (tilt) loop stays the one that balances. Output clamped to +-`max_tilt`, slewed at
//! most `max_tilt_rate`, with conditional integration (no wind-up while clamped); the measured
//! speed is low-pass filtered first (wheel-speed noise would otherwise shake the tilt reference).
//! Defaults: kp = 0.1 rad per m/s, ki = 0.04 rad per m, so the speed loop (v_dot ~ g alpha_d) has
//! its poles at about omega = sqrt(g ki) = 0.63 rad/s with damping g kp / (2 omega) = 0.78.

use crate::error::{ConfigError, non_negative, positive};
use crate::types::Reference;
use serde::{Deserialize, Serialize};

/// Configuration of [`SpeedLoop`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpeedLoopConfig {
    /// Proportional gain, rad of tilt per m/s of speed error.
    pub kp: f64,
    /// Integral gain, rad per m.
    pub ki: f64,
    /// Bound on the tilt reference, rad.
    pub max_tilt: f64,
    /// Bound on the tilt reference's rate, rad/s.
    pub max_tilt_rate: f64,
    /// Time constant of the first-order filter on the measured speed, s (0 = none).
    pub speed_filter_s: f64,
}

impl Default for SpeedLoopConfig {
    fn default() -> Self {
        SpeedLoopConfig {
            kp: 0.1,
            ki: 0.04,
            max_tilt: 0.1,
            max_tilt_rate: 0.2,
            speed_filter_s: 0.2,
        }
    }
}

/// The outer speed loop's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedLoop {
    cfg: SpeedLoopConfig,
    integral: f64,
    tilt: f64,
    tilt_rate: f64,
    speed: Option<f64>,
}

impl SpeedLoop {
    /// Builds the loop, checking the gains.
    pub fn new(cfg: SpeedLoopConfig) -> Result<Self, ConfigError> {
        non_negative("speed.kp", cfg.kp)?;
        non_negative("speed.ki", cfg.ki)?;
        positive("speed.max_tilt", cfg.max_tilt)?;
        positive("speed.max_tilt_rate", cfg.max_tilt_rate)?;
        non_negative("speed.speed_filter_s", cfg.speed_filter_s)?;
        Ok(SpeedLoop {
            cfg,
            integral: 0.0,
            tilt: 0.0,
            tilt_rate: 0.0,
            speed: None,
        })
    }

    /// One step: updates the tilt reference from the speed reference and measurement; returns
    /// `reference` with its tilt fields set (alpha_d, its rate; the acceleration 0).
    pub fn step(
        &mut self,
        speed_ref: f64,
        speed: f64,
        mut reference: Reference,
        dt: f64,
    ) -> Reference {
        let c = self.cfg;
        let speed = match self.speed {
            Some(prev) if c.speed_filter_s > 0.0 => {
                prev + dt / (c.speed_filter_s + dt) * (speed - prev)
            }
            _ => speed,
        };
        self.speed = Some(speed);
        let err = speed_ref - speed;
        let unclamped = c.kp * err + c.ki * (self.integral + err * dt);
        // Integrate only while the output is not pushing further into its bound.
        if unclamped.abs() < c.max_tilt || unclamped.signum() != err.signum() {
            self.integral += err * dt;
        }
        let target = (c.kp * err + c.ki * self.integral).clamp(-c.max_tilt, c.max_tilt);
        let step = (target - self.tilt).clamp(-c.max_tilt_rate * dt, c.max_tilt_rate * dt);
        self.tilt += step;
        self.tilt_rate = if dt > 0.0 { step / dt } else { 0.0 };
        reference.tilt = self.tilt;
        reference.tilt_rate = self.tilt_rate;
        reference.tilt_accel = 0.0;
        reference
    }

    /// The current tilt reference, rad.
    pub fn tilt(&self) -> f64 {
        self.tilt
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.tilt = 0.0;
        self.tilt_rate = 0.0;
        self.speed = None;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn output_is_bounded_and_rate_limited() {
        let mut s = SpeedLoop::new(SpeedLoopConfig::default()).unwrap();
        let mut prev = 0.0;
        for _ in 0..5000 {
            let r = s.step(10.0, 0.0, Reference::default(), 0.002);
            assert!(r.tilt <= 0.1 + 1e-12);
            assert!((r.tilt - prev).abs() <= 0.2 * 0.002 + 1e-12);
            prev = r.tilt;
        }
        assert!((prev - 0.1).abs() < 1e-12, "saturates at max_tilt");
        // Reversal: no wind-up, the output leaves the bound at once.
        let r = s.step(-10.0, 0.0, Reference::default(), 0.002);
        assert!(r.tilt < 0.1);
    }

    #[test]
    fn positive_speed_error_leans_forward() {
        let mut s = SpeedLoop::new(SpeedLoopConfig::default()).unwrap();
        let r = s.step(1.0, 0.0, Reference::default(), 0.002);
        assert!(r.tilt > 0.0 && r.tilt_rate > 0.0);
    }
}
