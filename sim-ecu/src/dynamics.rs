//! The WIP-car's reduced dynamics in zeta = [heading, distance, tilt] (filled in by issue 7).

use serde::{Deserialize, Serialize};

/// Physical parameters of the vehicle (the paper's Sec. IV values by default). Field names are the
/// `[vehicle]` keys of a scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// I_w, inertia of each wheel about its axle, kg m^2.
    pub wheel_inertia: f64,
    /// M_w, mass of each wheel, kg.
    pub wheel_mass: f64,
    /// I_m, inertia of the pendulum body, kg m^2.
    pub body_inertia: f64,
    /// M, mass of the chair and driver, kg.
    pub payload_mass: f64,
    /// m, mass of the pendulum, kg.
    pub pendulum_mass: f64,
    /// l, distance from the axle to the centre of mass, m.
    pub com_length: f64,
    /// d, distance between the wheels, m.
    pub track_width: f64,
    /// r, wheel radius, m.
    pub wheel_radius: f64,
    /// g, m/s^2.
    pub gravity: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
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

/// The generalised coordinates and their rates: zeta = [heading, distance, tilt] and zeta_dot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// theta, rad.
    pub heading: f64,
    /// s, distance travelled along the path, m.
    pub distance: f64,
    /// alpha, tilt of the pendulum from upright, rad (positive = leaning forward).
    pub tilt: f64,
    /// omega = theta_dot, rad/s.
    pub heading_rate: f64,
    /// v = s_dot, m/s.
    pub speed: f64,
    /// alpha_dot, rad/s.
    pub tilt_rate: f64,
}
