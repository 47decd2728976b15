//! `Pd`: the neural-adaptive controller's filtered-error feedback with the networks, the
//! compensator and the robust term switched off: what the adaptation buys.

use crate::error::{ConfigError, non_negative, positive};
use crate::regulator::{ControlLaw, Forces, Regulator};
use crate::types::{Geometry, Measurement, Reference};
use serde::{Deserialize, Serialize};

/// Configuration of [`Pd`]: `tau1 = -k1 r1`, `tau2 = +k2 r3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PdConfig {
    /// The input map's geometry.
    pub geometry: Geometry,
    /// Per-wheel torque limit, N m.
    pub torque_limit: f64,
    /// k1P, N m per rad/s.
    pub heading_kp: f64,
    /// Lambda1, rad/s.
    pub heading_lambda: f64,
    /// k2P, N per rad/s.
    pub tilt_kp: f64,
    /// Lambda2, rad/s.
    pub tilt_lambda: f64,
    /// Heading complementary filter time constant, s (0 = raw heading).
    pub heading_filter_s: f64,
    /// Bound on the heading error the law sees, rad: a reference further away is approached
    /// at about `heading_lambda` x this (see `heading_error_limited`).
    pub max_heading_error: f64,
}

impl Default for PdConfig {
    /// The same gains as [`crate::NeuralAdaptiveConfig::default`].
    fn default() -> Self {
        PdConfig {
            geometry: Geometry::default(),
            torque_limit: 200.0,
            heading_kp: 200.0,
            heading_lambda: 5.0,
            tilt_kp: 1000.0,
            tilt_lambda: 10.0,
            heading_filter_s: 0.5,
            max_heading_error: crate::regulator::DEFAULT_MAX_HEADING_ERROR,
        }
    }
}

impl PdConfig {
    /// The paper's gains (k1P = 200, Lambda1 = 5, k2P = 6000, Lambda2 = 10).
    pub fn paper() -> Self {
        PdConfig {
            tilt_kp: 6000.0,
            ..PdConfig::default()
        }
    }
}

/// The filtered-error PD law: `tau1 = -k1 r1`, `tau2 = +k2 r3`, no state of its own.
#[derive(Debug, Clone)]
pub struct PdLaw {
    cfg: PdConfig,
}

impl ControlLaw for PdLaw {
    const NAME: &'static str = "pd";

    fn forces(&mut self, meas: &Measurement, reference: &Reference, _dt: f64) -> Forces {
        let c = &self.cfg;
        let r1 = (meas.heading_rate - reference.heading_rate)
            + c.heading_lambda * (meas.heading - reference.heading);
        let r3 =
            (meas.tilt_rate - reference.tilt_rate) + c.tilt_lambda * (meas.tilt - reference.tilt);
        Forces {
            filtered_error_heading: r1,
            filtered_error_tilt: r3,
            tau_heading: -c.heading_kp * r1,
            tau_forward: c.tilt_kp * r3,
        }
    }
}

/// Filtered-error PD on heading and tilt: [`PdLaw`] in the shared [`Regulator`].
pub type Pd = Regulator<PdLaw>;

impl Pd {
    /// Builds the controller, checking the gains.
    pub fn new(cfg: PdConfig) -> Result<Self, ConfigError> {
        positive("torque_limit", cfg.torque_limit)?;
        positive("heading_kp", cfg.heading_kp)?;
        positive("heading_lambda", cfg.heading_lambda)?;
        positive("tilt_kp", cfg.tilt_kp)?;
        positive("tilt_lambda", cfg.tilt_lambda)?;
        positive("geometry.wheel_radius", cfg.geometry.wheel_radius)?;
        positive("geometry.track_width", cfg.geometry.track_width)?;
        non_negative("heading_filter_s", cfg.heading_filter_s)?;
        positive("max_heading_error", cfg.max_heading_error)?;
        Ok(Regulator::with_law(
            PdLaw { cfg },
            cfg.geometry,
            cfg.torque_limit,
            cfg.heading_filter_s,
            cfg.max_heading_error,
        ))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::Controller;
    use crate::regulator::test_support::step_tilted;

    #[test]
    fn pd_law_by_hand() {
        let mut c = Pd::new(PdConfig {
            heading_filter_s: 0.0,
            ..PdConfig::default()
        })
        .unwrap();
        let out = c.step(
            &Measurement {
                heading: 0.01,
                tilt: 0.002,
                tilt_rate: 0.01,
                ..Measurement::default()
            },
            &Reference::default(),
            0.002,
        );
        // r1 = 5 * 0.01 = 0.05 -> tau1 = -10; r3 = 0.01 + 10 * 0.002 = 0.03 -> tau2 = 30.
        // wheels: r (tau2/2 -+ tau1/d) = 0.5 (15 -+ -20) -> left 17.5, right -2.5.
        assert!(
            (out.left - 17.5).abs() < 1e-12 && (out.right + 2.5).abs() < 1e-12,
            "{out:?}"
        );
        assert!((c.internals().filtered_error_tilt - 0.03).abs() < 1e-15);
    }

    #[test]
    fn torques_are_clamped() {
        let mut c = Pd::new(PdConfig::default()).unwrap();
        let out = step_tilted(&mut c, 1.0);
        assert_eq!(out.max_abs(), 200.0);
        assert!(c.internals().saturated);
    }
}
