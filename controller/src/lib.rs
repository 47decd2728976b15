//! wipcar-controller: the WIP-car's control laws, pure (no I/O, no tokio, no clock reads; `step`
//! allocates nothing).
//!
//! - [`NeuralAdaptive`]: the paper's neural-adaptive implicit controller: filtered tracking errors
//!   `r = e_dot + Lambda e` for heading and tilt, a pseudo-control made of proportional feedback, a
//!   linear dynamic compensator and an adaptive term (Gaussian RBF networks on evenly spaced grids
//!   whose weights learn online along `B^T P X`, P from a Lyapunov equation), with the projection
//!   operator of Lavretsky and Gibson bounding the weights and a smoothed robust term.
//! - [`Pd`]: the same filtered-error feedback with networks and compensator switched off.
//! - [`ComputedTorque`]: feedback linearisation with the exact model ([`ModelParams`]).
//! - [`SpeedLoop`]: the outer loop that turns a speed reference (the pedals) into a bounded tilt
//!   reference, as ArduPilot's balance bot turns throttle into a target pitch.
//!
//! Each is a [`ControlLaw`] (the law's math: generalised forces from the filtered measurement,
//! its own state and reset) inside [`Regulator`], the one implementation of [`Controller`]: the
//! input check, the heading filter, the bounded heading error, the wheel torques clamped balance
//! first, the internals, `reset` and `name` are written once for all three. The only vehicle
//! knowledge `NeuralAdaptive` and `Pd` use is the input map's geometry ([`Geometry`]: wheel radius
//! and track width, the paper's "known B") and the sign of the control directions. See
//! `docs/controller.md` for the design and its choices.

mod computed_torque;
mod error;
mod filter;
mod lyapunov;
mod neural;
mod pd;
mod rbf;
mod regulator;
mod speed;
mod types;

pub use computed_torque::{ComputedTorque, ComputedTorqueConfig, ComputedTorqueLaw, ModelParams};
pub use error::ConfigError;
pub use filter::HeadingFilter;
pub use lyapunov::solve_lyapunov;
pub use neural::{AdaptiveChannelConfig, NeuralAdaptive, NeuralAdaptiveConfig, NeuralAdaptiveLaw};
pub use pd::{Pd, PdConfig, PdLaw};
pub use rbf::{GridAxis, RbfGrid};
pub use regulator::{
    ControlLaw, DEFAULT_MAX_HEADING_ERROR, Forces, Regulator, heading_error_limited,
};
pub use speed::{SpeedLoop, SpeedLoopConfig};
pub use types::{Geometry, Internals, Measurement, Reference, WheelTorques};

/// A control law for the WIP-car: measurements and references in, wheel torques out.
///
/// Implementations MUST NOT allocate, block or read a clock in [`Controller::step`]; `dt` is the
/// time since the previous step (the control period), in seconds. A non-finite measurement,
/// reference or `dt` (or `dt <= 0`) gives zero torque and leaves the state untouched.
pub trait Controller {
    /// One control step: returns the wheel torques to command (N m, positive drives forward),
    /// already clamped to the controller's torque limit.
    fn step(&mut self, meas: &Measurement, reference: &Reference, dt: f64) -> WheelTorques;
    /// Forget all internal state (filters, compensator, adapted weights back to their initial
    /// values), as at construction.
    fn reset(&mut self);
    /// Internal signals of the last step, for telemetry.
    fn internals(&self) -> Internals;
    /// A short name (`neural-adaptive`, `pd`, `computed-torque`).
    fn name(&self) -> &'static str;
}

/// Which controller, by its command-line / summary name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// [`NeuralAdaptive`].
    NeuralAdaptive,
    /// [`Pd`].
    Pd,
    /// [`ComputedTorque`].
    ComputedTorque,
}

impl ControllerKind {
    /// All kinds, in the order studies report them.
    pub const ALL: [ControllerKind; 3] = [
        ControllerKind::NeuralAdaptive,
        ControllerKind::Pd,
        ControllerKind::ComputedTorque,
    ];

    /// The name used on the command line and in summaries.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::NeuralAdaptive => "neural-adaptive",
            ControllerKind::Pd => "pd",
            ControllerKind::ComputedTorque => "computed-torque",
        }
    }
}

impl std::str::FromStr for ControllerKind {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ControllerKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| ConfigError::UnknownController(s.to_string()))
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
