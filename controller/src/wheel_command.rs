//! The two ends every control law shares: the input check of the [`crate::Controller`] contract
//! before the law, and after it the mapping of its generalised forces to clamped wheel torques
//! with the step's common internals.

use crate::types::{Geometry, Internals, Measurement, Reference, WheelTorques};

/// Whether a step may act on (and learn from) its inputs: every measurement and reference
/// finite, and `dt` finite and positive. Otherwise the step gives zero torque and leaves the
/// state untouched.
pub(crate) fn inputs_usable(meas: &Measurement, reference: &Reference, dt: f64) -> bool {
    meas.is_finite() && reference.is_finite() && dt.is_finite() && dt > 0.0
}

/// The wheel torques of the generalised forces `tau_heading` (heading row, N m) and
/// `tau_forward` (forward row, N), clamped to +-`torque_limit`, and the internals every law
/// reports: the filtered errors `[heading, tilt]`, the forces and whether a wheel saturated.
/// A law with more internals adds them with struct update syntax.
pub(crate) fn wheel_command(
    geometry: &Geometry,
    torque_limit: f64,
    filtered_errors: [f64; 2],
    tau_heading: f64,
    tau_forward: f64,
) -> (WheelTorques, Internals) {
    let raw = geometry.wheel_torques(tau_heading, tau_forward);
    let out = raw.clamped(torque_limit);
    let internals = Internals {
        filtered_error_heading: filtered_errors[0],
        filtered_error_tilt: filtered_errors[1],
        tau_heading,
        tau_forward,
        saturated: out != raw,
        ..Internals::default()
    };
    (out, internals)
}
