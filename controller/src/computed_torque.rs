//! `ComputedTorque`: feedback linearisation with the exact model, the best one can do knowing
//! every parameter (but not the disturbance): the reference the adaptive controller is measured
//! against.
//!
//! Heading (fully actuated): `tau1 = m11(alpha) (theta_r_ddot - K1 r1) + p l^2 sin(2 alpha)
//! alpha_dot omega`. Tilt (unactuated, through the coupling): choose the tilt acceleration
//! `a* = alpha_r_ddot - K3 r3`, get the forward acceleration that produces it from the tilt row
//! and the force that produces both from the forward row (non-collocated partial feedback
//! linearisation):
//!
//! ```text
//! v_dot* = (-m33 a* + 1/2 p l^2 sin(2 alpha) omega^2 + p g l sin(alpha)) / (c cos(alpha))
//! tau2   = m22 v_dot* + c cos(alpha) a* - c sin(alpha) alpha_dot^2
//! ```
//!
//! so that `r_dot = -K r` on both channels: the closed-loop poles are -Lambda and -K, set by
//! default to those of the filtered-error loops of [`crate::Pd`] at the paper's parameters.

use crate::error::{ConfigError, positive};
use crate::regulator::{ControlLaw, Forces, Regulator};
use crate::types::{Geometry, Measurement, Reference};
use serde::{Deserialize, Serialize};

/// The model [`ComputedTorque`] inverts: the same fields (and `[vehicle]` keys) as the simulator's
/// vehicle parameters, defined here so the controller crate does not depend on the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelParams {
    /// I_w, kg m^2.
    pub wheel_inertia: f64,
    /// M_w, kg.
    pub wheel_mass: f64,
    /// I_m, kg m^2.
    pub body_inertia: f64,
    /// M, kg.
    pub payload_mass: f64,
    /// m, kg.
    pub pendulum_mass: f64,
    /// l, m.
    pub com_length: f64,
    /// d, m.
    pub track_width: f64,
    /// r, m.
    pub wheel_radius: f64,
    /// g, m/s^2.
    pub gravity: f64,
}

impl Default for ModelParams {
    /// The paper's Sec. IV values.
    fn default() -> Self {
        ModelParams {
            wheel_inertia: 0.5,
            wheel_mass: 0.2,
            body_inertia: 2.5,
            payload_mass: 50.0,
            pendulum_mass: 5.0,
            com_length: 1.0,
            track_width: 0.5,
            wheel_radius: 0.5,
            gravity: 9.81,
        }
    }
}

impl ModelParams {
    /// The input map's geometry.
    pub fn geometry(&self) -> Geometry {
        Geometry {
            wheel_radius: self.wheel_radius,
            track_width: self.track_width,
        }
    }

    fn p(&self) -> f64 {
        self.pendulum_mass + self.payload_mass
    }

    /// The heading's nominal input gain upright: theta_ddot per N m of tau1, 1 / m11(0).
    pub fn heading_input_gain(&self) -> f64 {
        1.0 / self.m11(0.0)
    }

    /// The tilt's nominal input gain upright: alpha_ddot per N of -tau2 (a forward push tilts
    /// the body back), c / (m22 m33 - c^2) with the coupling c = (m + M) l, from the tilt and
    /// forward rows of the mass matrix at alpha = 0.
    pub fn tilt_input_gain(&self) -> f64 {
        let c = self.p() * self.com_length;
        c / (self.m22() * self.m33() - c * c)
    }

    fn m11(&self, tilt: f64) -> f64 {
        let (d, r) = (self.track_width, self.wheel_radius);
        let s = tilt.sin();
        d * d / (4.0 * r * r) * (2.0 * self.wheel_mass * r * r + 2.0 * self.wheel_inertia)
            + self.body_inertia
            + self.p() * self.com_length * self.com_length * s * s
    }

    fn m22(&self) -> f64 {
        2.0 * self.wheel_mass
            + 2.0 * self.wheel_inertia / (self.wheel_radius * self.wheel_radius)
            + self.p()
    }

    fn m33(&self) -> f64 {
        self.p() * self.com_length * self.com_length + self.body_inertia
    }
}

/// Configuration of [`ComputedTorque`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComputedTorqueConfig {
    /// The exact model.
    pub model: ModelParams,
    /// Per-wheel torque limit, N m.
    pub torque_limit: f64,
    /// Lambda1, rad/s.
    pub heading_lambda: f64,
    /// K1, the heading's r-pole, 1/s.
    pub heading_pole: f64,
    /// Lambda2, rad/s.
    pub tilt_lambda: f64,
    /// K3, the tilt's r-pole, 1/s.
    pub tilt_pole: f64,
    /// Heading complementary filter time constant, s (0 = raw heading).
    pub heading_filter_s: f64,
    /// |cos(alpha)| below which the tilt inversion is held at this value (it is singular at
    /// +-90 degrees).
    pub min_cos_tilt: f64,
    /// Bound on the heading error the law sees, rad: a reference further away is approached
    /// at about `heading_lambda` x this (see `heading_error_limited`).
    pub max_heading_error: f64,
}

impl Default for ComputedTorqueConfig {
    /// Poles of the default filtered-error loops at the paper's parameters: heading
    /// k1P / m11(0) = 200 / 2.775 = 72 1/s, tilt k2P c / det = 1000 * 55 / 390.5 = 141 1/s.
    fn default() -> Self {
        ComputedTorqueConfig {
            model: ModelParams::default(),
            torque_limit: 200.0,
            heading_lambda: 5.0,
            heading_pole: 72.0,
            tilt_lambda: 10.0,
            tilt_pole: 141.0,
            heading_filter_s: 0.5,
            min_cos_tilt: 0.2,
            max_heading_error: crate::regulator::DEFAULT_MAX_HEADING_ERROR,
        }
    }
}

/// The computed-torque law: the exact model inverted, no state of its own.
#[derive(Debug, Clone)]
pub struct ComputedTorqueLaw {
    cfg: ComputedTorqueConfig,
}

/// Computed-torque control with the exact model: [`ComputedTorqueLaw`] in the shared
/// [`Regulator`].
pub type ComputedTorque = Regulator<ComputedTorqueLaw>;

impl ComputedTorque {
    /// Builds the controller, checking the model and gains.
    pub fn new(cfg: ComputedTorqueConfig) -> Result<Self, ConfigError> {
        let m = &cfg.model;
        for (name, v) in [
            ("model.wheel_inertia", m.wheel_inertia),
            ("model.wheel_mass", m.wheel_mass),
            ("model.body_inertia", m.body_inertia),
            ("model.payload_mass", m.payload_mass),
            ("model.pendulum_mass", m.pendulum_mass),
            ("model.com_length", m.com_length),
            ("model.track_width", m.track_width),
            ("model.wheel_radius", m.wheel_radius),
            ("torque_limit", cfg.torque_limit),
            ("heading_lambda", cfg.heading_lambda),
            ("heading_pole", cfg.heading_pole),
            ("tilt_lambda", cfg.tilt_lambda),
            ("tilt_pole", cfg.tilt_pole),
            ("min_cos_tilt", cfg.min_cos_tilt),
            ("max_heading_error", cfg.max_heading_error),
        ] {
            positive(name, v)?;
        }
        Ok(Regulator::with_law(
            ComputedTorqueLaw { cfg },
            cfg.model.geometry(),
            cfg.torque_limit,
            cfg.heading_filter_s,
            cfg.max_heading_error,
        ))
    }
}

impl ControlLaw for ComputedTorqueLaw {
    const NAME: &'static str = "computed-torque";

    fn forces(&mut self, meas: &Measurement, reference: &Reference, _dt: f64) -> Forces {
        let c = &self.cfg;
        let m = &c.model;
        let (a, w, ad) = (meas.tilt, meas.heading_rate, meas.tilt_rate);
        let p = m.p();
        let pl2 = p * m.com_length * m.com_length;
        let cc = p * m.com_length;
        let (sa, ca) = a.sin_cos();
        let ca = if ca.abs() < c.min_cos_tilt {
            c.min_cos_tilt.copysign(ca)
        } else {
            ca
        };

        let e1 = meas.heading - reference.heading;
        let e1d = w - reference.heading_rate;
        let r1 = e1d + c.heading_lambda * e1;
        let acc1 = reference.heading_accel - c.heading_lambda * e1d - c.heading_pole * r1;
        let tau1 = m.m11(a) * acc1 + pl2 * (2.0 * a).sin() * ad * w;

        let e3 = a - reference.tilt;
        let e3d = ad - reference.tilt_rate;
        let r3 = e3d + c.tilt_lambda * e3;
        let acc3 = reference.tilt_accel - c.tilt_lambda * e3d - c.tilt_pole * r3;
        let v_dot = (-m.m33() * acc3 + 0.5 * pl2 * (2.0 * a).sin() * w * w + cc * m.gravity * sa)
            / (cc * ca);
        let tau2 = m.m22() * v_dot + cc * ca * acc3 - cc * sa * ad * ad;

        Forces {
            filtered_error_heading: r1,
            filtered_error_tilt: r3,
            tau_heading: tau1,
            tau_forward: tau2,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::WheelTorques;
    use crate::regulator::test_support::step_tilted;

    #[test]
    fn holds_the_upright_equilibrium_with_zero_torque() {
        let mut c = ComputedTorque::new(ComputedTorqueConfig::default()).unwrap();
        assert_eq!(step_tilted(&mut c, 0.0), WheelTorques::default());
    }

    #[test]
    fn leaning_forward_pushes_forward() {
        let mut c = ComputedTorque::new(ComputedTorqueConfig::default()).unwrap();
        let out = step_tilted(&mut c, 0.02);
        assert!(
            out.left > 0.0 && (out.left - out.right).abs() < 1e-9,
            "{out:?}"
        );
    }
}
