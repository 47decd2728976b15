//! The WIP-car's reduced dynamics in zeta = [heading theta, distance s, tilt alpha].
//!
//! ```text
//! M1(alpha) zeta_ddot + V1(alpha, zeta_dot) zeta_dot + G1(alpha) + D1 = B1 tau,  B1 tau = [tau1, tau2, 0]
//! ```
//!
//! derived from ONE Lagrangian (the paper's printed matrices disagree with each other; the full
//! derivation is in `docs/dynamics.md`). With p = m + M (pendulum plus chair and driver, centre of
//! mass at distance l from the axle), the kinetic energy of the two wheels (translation and spin)
//! and of the body is
//!
//! ```text
//! T = 1/2 m11(alpha) omega^2 + 1/2 m22 v^2 + c cos(alpha) v alpha_dot + 1/2 m33 alpha_dot^2
//! m11 = d^2/(4 r^2) (2 M_w r^2 + 2 I_w) + I_m + p l^2 sin^2(alpha)
//! m22 = 2 M_w + 2 I_w / r^2 + p,   m33 = p l^2 + I_m,   c = p l
//! U = p g l cos(alpha)
//! ```
//!
//! and Euler-Lagrange gives, with the Christoffel split (so that M1_dot - 2 V1 is skew):
//!
//! ```text
//! V1 = [[ 1/2 p l^2 sin(2a) a_dot, 0, 1/2 p l^2 sin(2a) omega ],
//!       [ 0,                       0, -c sin(a) a_dot         ],
//!       [ -1/2 p l^2 sin(2a) omega, 0, 0                      ]]
//! G1 = [0, 0, -p g l sin(alpha)]
//! ```
//!
//! Wheel torques (positive drives forward) map to the generalised forces by virtual work:
//! tau2 = (tau_l + tau_r) / r on the forward row, tau1 = d (tau_r - tau_l) / (2 r) on the heading
//! row; the tilt row is unactuated (the paper's B1, which neglects the motors' reaction torque on
//! the body). The disturbance `D1` enters on the left-hand side as in the paper's eq. (5).
//!
//! [`rk4_step`] is a fixed-step classical Runge-Kutta step; [`VehicleParams::energy`] is T + U, conserved with no
//! input and no disturbance (the model has no friction).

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

/// Time derivative of a [`State`]: zeta_dot and zeta_ddot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StateDerivative {
    /// theta_dot = omega, rad/s.
    pub heading_rate: f64,
    /// s_dot = v, m/s.
    pub speed: f64,
    /// alpha_dot, rad/s.
    pub tilt_rate: f64,
    /// omega_dot, rad/s^2.
    pub heading_accel: f64,
    /// v_dot, m/s^2.
    pub accel: f64,
    /// alpha_ddot, rad/s^2.
    pub tilt_accel: f64,
}

/// Per-wheel torques in N m (positive drives the car forward).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WheelTorques {
    /// Left wheel, N m.
    pub left: f64,
    /// Right wheel, N m.
    pub right: f64,
}

/// Generalised forces `[tau1, tau2]` on the heading and forward rows (N m, N).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct GeneralisedInput {
    /// tau1 = d (tau_r - tau_l) / (2 r), heading row, N m.
    pub heading: f64,
    /// tau2 = (tau_l + tau_r) / r, forward row, N.
    pub forward: f64,
}

impl State {
    /// The state as `[theta, s, alpha, omega, v, alpha_dot]`.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.heading,
            self.distance,
            self.tilt,
            self.heading_rate,
            self.speed,
            self.tilt_rate,
        ]
    }

    /// Inverse of [`State::to_array`].
    pub fn from_array(x: [f64; 6]) -> Self {
        State {
            heading: x[0],
            distance: x[1],
            tilt: x[2],
            heading_rate: x[3],
            speed: x[4],
            tilt_rate: x[5],
        }
    }

    /// `self + h * k`, the RK4 stage combination.
    fn advanced(&self, k: &StateDerivative, h: f64) -> State {
        State {
            heading: self.heading + h * k.heading_rate,
            distance: self.distance + h * k.speed,
            tilt: self.tilt + h * k.tilt_rate,
            heading_rate: self.heading_rate + h * k.heading_accel,
            speed: self.speed + h * k.accel,
            tilt_rate: self.tilt_rate + h * k.tilt_accel,
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|x| x.is_finite())
    }
}

impl VehicleParams {
    /// p = m + M, the mass carried by the pendulum, kg.
    pub fn body_mass(&self) -> f64 {
        self.pendulum_mass + self.payload_mass
    }

    /// c = (m + M) l, the tilt-forward coupling coefficient, kg m.
    pub fn coupling(&self) -> f64 {
        self.body_mass() * self.com_length
    }

    /// m11(alpha), the heading inertia, kg m^2.
    pub fn m11(&self, tilt: f64) -> f64 {
        self.m11_of_sin(tilt.sin())
    }

    /// [`VehicleParams::m11`] from `sin(tilt)` (the integrator has it already).
    pub fn m11_of_sin(&self, s: f64) -> f64 {
        let (d, r) = (self.track_width, self.wheel_radius);
        d * d / (4.0 * r * r) * (2.0 * self.wheel_mass * r * r + 2.0 * self.wheel_inertia)
            + self.body_inertia
            + self.body_mass() * self.com_length * self.com_length * s * s
    }

    /// m22, the forward inertia (constant), kg.
    pub fn m22(&self) -> f64 {
        let r = self.wheel_radius;
        2.0 * self.wheel_mass + 2.0 * self.wheel_inertia / (r * r) + self.body_mass()
    }

    /// m33, the tilt inertia about the axle (constant), kg m^2.
    pub fn m33(&self) -> f64 {
        self.body_mass() * self.com_length * self.com_length + self.body_inertia
    }

    /// The mass matrix M1(alpha) (symmetric, positive definite for physical parameters).
    pub fn mass_matrix(&self, tilt: f64) -> [[f64; 3]; 3] {
        let m23 = self.coupling() * tilt.cos();
        [
            [self.m11(tilt), 0.0, 0.0],
            [0.0, self.m22(), m23],
            [0.0, m23, self.m33()],
        ]
    }

    /// The Coriolis/centrifugal matrix V1(alpha, zeta_dot) (Christoffel split: M1_dot - 2 V1 is
    /// skew-symmetric).
    pub fn coriolis_matrix(&self, s: &State) -> [[f64; 3]; 3] {
        let q = 0.5 * self.body_mass() * self.com_length * self.com_length * (2.0 * s.tilt).sin();
        let c = self.coupling();
        [
            [q * s.tilt_rate, 0.0, q * s.heading_rate],
            [0.0, 0.0, -c * s.tilt.sin() * s.tilt_rate],
            [-q * s.heading_rate, 0.0, 0.0],
        ]
    }

    /// The gravity vector G1(alpha) = [0, 0, -(m+M) g l sin(alpha)].
    pub fn gravity_vector(&self, tilt: f64) -> [f64; 3] {
        [0.0, 0.0, -self.coupling() * self.gravity * tilt.sin()]
    }

    /// Wheel torques -> generalised forces on the heading and forward rows.
    pub fn generalised_input(&self, wheels: WheelTorques) -> GeneralisedInput {
        let (d, r) = (self.track_width, self.wheel_radius);
        GeneralisedInput {
            heading: d * (wheels.right - wheels.left) / (2.0 * r),
            forward: (wheels.left + wheels.right) / r,
        }
    }

    /// Generalised forces -> wheel torques (inverse of [`VehicleParams::generalised_input`]).
    pub fn wheel_torques(&self, input: GeneralisedInput) -> WheelTorques {
        let (d, r) = (self.track_width, self.wheel_radius);
        WheelTorques {
            left: r * (0.5 * input.forward - input.heading / d),
            right: r * (0.5 * input.forward + input.heading / d),
        }
    }

    /// Wheel angular speeds (left, right) in rad/s for a state (v = r (w_l + w_r)/2,
    /// omega = r (w_r - w_l)/d).
    pub fn wheel_speeds(&self, s: &State) -> (f64, f64) {
        let (d, r) = (self.track_width, self.wheel_radius);
        (
            (s.speed - 0.5 * d * s.heading_rate) / r,
            (s.speed + 0.5 * d * s.heading_rate) / r,
        )
    }

    /// Total energy T + U (J), with U = (m+M) g l cos(alpha) (zero at the axle height).
    pub fn energy(&self, s: &State) -> f64 {
        let c = self.coupling();
        0.5 * self.m11(s.tilt) * s.heading_rate * s.heading_rate
            + 0.5 * self.m22() * s.speed * s.speed
            + c * s.tilt.cos() * s.speed * s.tilt_rate
            + 0.5 * self.m33() * s.tilt_rate * s.tilt_rate
            + c * self.gravity * s.tilt.cos()
    }

    /// Check the parameters are physical: every mass, inertia and length finite and positive
    /// (gravity finite and non-negative). Returns the offending field name.
    pub fn validate(&self) -> Result<(), &'static str> {
        let positive = [
            ("wheel_inertia", self.wheel_inertia),
            ("wheel_mass", self.wheel_mass),
            ("body_inertia", self.body_inertia),
            ("payload_mass", self.payload_mass),
            ("pendulum_mass", self.pendulum_mass),
            ("com_length", self.com_length),
            ("track_width", self.track_width),
            ("wheel_radius", self.wheel_radius),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(name);
            }
        }
        if !(self.gravity.is_finite() && self.gravity >= 0.0) {
            return Err("gravity");
        }
        Ok(())
    }
}

/// zeta_dot and zeta_ddot for a state, wheel torques (left, right) and the disturbance
/// `D1 = [d1, d2, d3]` (generalised forces on the heading, forward and tilt rows, entering
/// `M1 zeta_ddot + V1 zeta_dot + G1 + D1 = B1 tau`).
///
/// The heading row is decoupled (m12 = m13 = 0); the forward-tilt block is solved in closed form
/// (its determinant m22 m33 - c^2 cos^2(alpha) > 0 because m22 > m + M and m33 > (m + M) l^2).
pub fn derivatives(
    p: &VehicleParams,
    s: &State,
    wheels: WheelTorques,
    disturbance: [f64; 3],
) -> StateDerivative {
    let u = p.generalised_input(wheels);
    let (sa, ca) = s.tilt.sin_cos();
    let pl2 = p.body_mass() * p.com_length * p.com_length;
    let c = p.coupling();
    // q = (1/2) M l^2 sin(2 alpha) = M l^2 sin(alpha) cos(alpha): one sin_cos serves the step.
    let q = pl2 * sa * ca;
    // Right-hand sides: B1 tau - V1 zeta_dot - G1 - D1.
    let f1 = u.heading - 2.0 * q * s.tilt_rate * s.heading_rate - disturbance[0];
    let f2 = u.forward + c * sa * s.tilt_rate * s.tilt_rate - disturbance[1];
    let f3 = q * s.heading_rate * s.heading_rate + c * p.gravity * sa - disturbance[2];
    let (m22, m23, m33) = (p.m22(), c * ca, p.m33());
    let det = m22 * m33 - m23 * m23;
    StateDerivative {
        heading_rate: s.heading_rate,
        speed: s.speed,
        tilt_rate: s.tilt_rate,
        heading_accel: f1 / p.m11_of_sin(sa),
        accel: (m33 * f2 - m23 * f3) / det,
        tilt_accel: (m22 * f3 - m23 * f2) / det,
    }
}

/// One classical fourth-order Runge-Kutta step of length `h` seconds with the wheel torques and the
/// disturbance held constant over the step (zero-order hold, as a motor command is).
pub fn rk4_step(
    p: &VehicleParams,
    s: &State,
    wheels: WheelTorques,
    disturbance: [f64; 3],
    h: f64,
) -> State {
    let k1 = derivatives(p, s, wheels, disturbance);
    let k2 = derivatives(p, &s.advanced(&k1, 0.5 * h), wheels, disturbance);
    let k3 = derivatives(p, &s.advanced(&k2, 0.5 * h), wheels, disturbance);
    let k4 = derivatives(p, &s.advanced(&k3, h), wheels, disturbance);
    let x = s.to_array();
    let ks = [k1, k2, k3, k4].map(|k| {
        [
            k.heading_rate,
            k.speed,
            k.tilt_rate,
            k.heading_accel,
            k.accel,
            k.tilt_accel,
        ]
    });
    let mut out = [0.0; 6];
    for i in 0..6 {
        out[i] = x[i] + h / 6.0 * (ks[0][i] + 2.0 * ks[1][i] + 2.0 * ks[2][i] + ks[3][i]);
    }
    State::from_array(out)
}

/// A fixed-step integrator at a configurable rate: advances the plant by whole steps of
/// `1 / rate_hz` seconds (default 1 kHz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Integrator {
    /// Vehicle parameters.
    pub params: VehicleParams,
    /// Step length, s.
    pub step_s: f64,
}

impl Integrator {
    /// An integrator at `rate_hz` steps per second (must be finite and positive).
    pub fn new(params: VehicleParams, rate_hz: f64) -> Self {
        Integrator {
            params,
            step_s: 1.0 / rate_hz,
        }
    }

    /// Advance `n` steps with constant input and disturbance.
    pub fn advance(
        &self,
        s: &State,
        wheels: WheelTorques,
        disturbance: [f64; 3],
        n: usize,
    ) -> State {
        let mut x = *s;
        for _ in 0..n {
            x = rk4_step(&self.params, &x, wheels, disturbance, self.step_s);
        }
        x
    }
}

impl Default for Integrator {
    fn default() -> Self {
        Integrator::new(VehicleParams::default(), 1000.0)
    }
}
