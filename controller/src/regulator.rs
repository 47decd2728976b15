//! The one [`Controller`] implementation: a [`ControlLaw`] (pure math: generalised forces from
//! the filtered measurement) inside the runtime every law shares, [`Regulator`].
//!
//! Why: the three laws differ only in how they compute the heading torque and the forward force.
//! The input check of the [`Controller`] contract, the heading filter, the heading error's wrap
//! and bound, the mapping of the forces to wheel torques clamped balance first, the internals of
//! the last step, `reset` and `name` are the same for all of them, so they are written once here
//! and a law cannot get them subtly different.

use crate::types::{Geometry, Internals, Measurement, Reference, WheelTorques};
use crate::{Controller, HeadingFilter};

/// What a [`ControlLaw`] computes in one step: the generalised forces and the filtered errors
/// that produced them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Forces {
    /// Filtered heading error r1 (`e_dot + Lambda1 e`), rad/s.
    pub filtered_error_heading: f64,
    /// Filtered tilt error r3 (`e_dot + Lambda2 e`), rad/s.
    pub filtered_error_tilt: f64,
    /// Heading-row generalised torque tau1, N m.
    pub tau_heading: f64,
    /// Forward-row generalised force tau2, N.
    pub tau_forward: f64,
}

/// The default bound on the heading error a law sees, rad: with the default Lambda1 = 5 a far
/// heading reference is approached at about 5 x 0.3 = 1.5 rad/s, and the paper's scenario
/// (0.2 rad of initial heading error) is not touched by it.
pub const DEFAULT_MAX_HEADING_ERROR: f64 = 0.3;

/// A control law without its runtime: [`Regulator`] checks the inputs, filters the heading, maps
/// [`Forces`] to clamped wheel torques and keeps the internals, so a law is only its math.
///
/// [`ControlLaw::forces`] is called only with finite inputs and `dt > 0`, and MUST NOT allocate,
/// block or read a clock (it runs inside [`Controller::step`]).
pub trait ControlLaw {
    /// The law's short name, returned by [`Controller::name`].
    const NAME: &'static str;

    /// The generalised forces for the filtered measurement `meas` (its heading is the heading
    /// filter's estimate) and `reference`, `dt` seconds after the previous step; a law with state
    /// (compensators, adapted weights) advances it here.
    fn forces(&mut self, meas: &Measurement, reference: &Reference, dt: f64) -> Forces;

    /// The law's internal signals added to `common` (the filtered errors, forces and saturation
    /// of the step just taken); by default none.
    fn internals(&self, common: Internals) -> Internals {
        common
    }

    /// Forgets the law's own state, as at construction; by default it has none.
    fn reset(&mut self) {}
}

/// A [`ControlLaw`] in the shared runtime: the public controllers ([`crate::Pd`],
/// [`crate::ComputedTorque`], [`crate::NeuralAdaptive`]) are this type with their law, and their
/// `new` checks the configuration and builds it.
#[derive(Debug, Clone)]
pub struct Regulator<L> {
    pub(crate) law: L,
    geometry: Geometry,
    torque_limit: f64,
    max_heading_error: f64,
    filter: HeadingFilter,
    internals: Internals,
}

impl<L: ControlLaw> Regulator<L> {
    /// `law` commanding wheels of `geometry`, each within +-`torque_limit` N m (balance first,
    /// [`WheelTorques::clamped`]), with a heading complementary filter of time constant
    /// `heading_filter_s` (0 = raw heading) and the heading error the law sees limited to
    /// +-`max_heading_error` rad ([`heading_error_limited`]). The caller has checked the values.
    pub(crate) fn with_law(
        law: L,
        geometry: Geometry,
        torque_limit: f64,
        heading_filter_s: f64,
        max_heading_error: f64,
    ) -> Self {
        Regulator {
            law,
            geometry,
            torque_limit,
            max_heading_error,
            filter: HeadingFilter::new(heading_filter_s),
            internals: Internals::default(),
        }
    }
}

impl<L: ControlLaw> Controller for Regulator<L> {
    fn step(&mut self, meas: &Measurement, reference: &Reference, dt: f64) -> WheelTorques {
        if !inputs_usable(meas, reference, dt) {
            self.internals = Internals::default();
            return WheelTorques::default();
        }
        let filtered = Measurement {
            heading: self.filter.update(meas.heading, meas.heading_rate, dt),
            ..*meas
        };
        let reference = heading_error_limited(filtered.heading, reference, self.max_heading_error);
        let f = self.law.forces(&filtered, &reference, dt);
        let (out, common) = wheel_command(&self.geometry, self.torque_limit, &f);
        self.internals = self.law.internals(common);
        out
    }

    fn reset(&mut self) {
        self.law.reset();
        self.filter.reset();
        self.internals = Internals::default();
    }

    fn internals(&self) -> Internals {
        self.internals
    }

    fn name(&self) -> &'static str {
        L::NAME
    }
}

/// Whether a step may act on (and learn from) its inputs: every measurement and reference
/// finite, and `dt` finite and positive. Otherwise the step gives zero torque and leaves the
/// state untouched.
fn inputs_usable(meas: &Measurement, reference: &Reference, dt: f64) -> bool {
    meas.is_finite() && reference.is_finite() && dt.is_finite() && dt > 0.0
}

/// `reference` with its heading moved so that the heading error `heading - reference.heading`
/// is the shortest way round, in (-pi, pi], and at most `max_error` rad either way.
///
/// Why: the measured heading is unwrapped (it counts whole turns) and the reference may be any
/// number, so without the wrap a reference 6 rad "ahead" would be chased the long way round.
/// And a law fed the whole error of a far reference (pi rad: a filtered error of Lambda1 pi,
/// thousands of N m asked of the heading) saturates the wheels and spins the car at the motors'
/// limit (11.6 rad/s measured on the paper's vehicle) with a person on the seat. With the error
/// limited, a far reference is approached at a steady turn rate of about Lambda1 `max_error`
/// (1.5 rad/s with the default gains): the filtered error `e_dot + Lambda1 e` settles at zero
/// once `e_dot = -Lambda1 max_error`. Only the heading itself moves: its rate and acceleration
/// (the reference's own turn) are kept, and an error within the bound is not touched.
pub fn heading_error_limited(heading: f64, reference: &Reference, max_error: f64) -> Reference {
    use std::f64::consts::{PI, TAU};
    let mut e = (heading - reference.heading).rem_euclid(TAU);
    if e > PI {
        e -= TAU;
    }
    // `max`/`min`, not `clamp`: no panic on a NaN or negative bound (then no bound at all).
    let e = e.max(-max_error).min(max_error);
    Reference {
        heading: heading - e,
        ..*reference
    }
}

/// The wheel torques of the forces `f` within +-`torque_limit`, the balance (common mode) first,
/// and the internals every law reports: the filtered errors, the forces and whether a wheel
/// saturated.
fn wheel_command(geometry: &Geometry, torque_limit: f64, f: &Forces) -> (WheelTorques, Internals) {
    let raw = geometry.wheel_torques(f.tau_heading, f.tau_forward);
    let out = raw.clamped(torque_limit);
    let internals = Internals {
        filtered_error_heading: f.filtered_error_heading,
        filtered_error_tilt: f.filtered_error_tilt,
        tau_heading: f.tau_heading,
        tau_forward: f.tau_forward,
        saturated: out != raw,
        ..Internals::default()
    };
    (out, internals)
}

/// Test helpers shared by the laws' unit tests.
#[cfg(test)]
pub(crate) mod test_support {
    use crate::{Controller, Measurement, Reference, WheelTorques};

    /// One 2 ms step of `c` at rest but tilted by `tilt` rad, tracking the zero reference.
    pub(crate) fn step_tilted(c: &mut dyn Controller, tilt: f64) -> WheelTorques {
        let meas = Measurement {
            tilt,
            ..Measurement::default()
        };
        c.step(&meas, &Reference::default(), 0.002)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::heading_error_limited;
    use super::test_support::step_tilted;
    use crate::{Controller, Internals, Measurement, Pd, PdConfig, Reference, WheelTorques};

    /// A non-finite input gives zero torque and clears the last step's internals, whatever the
    /// law; the name is the law's.
    #[test]
    fn unusable_inputs_give_zero_torque_and_default_internals() {
        let bad = Measurement {
            tilt: f64::NAN,
            ..Measurement::default()
        };
        let mut c = Pd::new(PdConfig::default()).unwrap();
        assert_ne!(step_tilted(&mut c, 0.1), WheelTorques::default());
        assert_ne!(c.internals(), Internals::default());
        let out = c.step(&bad, &Reference::default(), 0.002);
        assert_eq!(out, WheelTorques::default());
        assert_eq!(c.internals(), Internals::default());
        assert_eq!(c.name(), "pd");
    }

    fn limited(heading: f64, reference: f64, max: f64) -> f64 {
        let r = Reference {
            heading: reference,
            heading_rate: 0.3,
            heading_accel: -0.1,
            ..Reference::default()
        };
        let out = heading_error_limited(heading, &r, max);
        assert_eq!(
            (out.heading_rate, out.heading_accel),
            (0.3, -0.1),
            "rates kept"
        );
        heading - out.heading
    }

    #[test]
    fn the_heading_error_is_the_shortest_way_round_and_limited() {
        use std::f64::consts::PI;
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        // Within the bound: untouched.
        assert!(close(limited(0.1, 0.0, 0.3), 0.1));
        assert!(close(limited(-0.25, 0.0, 0.3), -0.25));
        // Beyond it, either side: cut to the bound with the sign kept.
        assert!(close(limited(2.6, 0.0, 0.3), 0.3));
        assert!(close(limited(-2.6, 0.0, 0.3), -0.3));
        // Whole turns do not count: 6 rad ahead is 0.28 rad behind.
        assert!(close(limited(6.0, 0.0, 10.0), 6.0 - 2.0 * PI));
        assert!(close(limited(0.0, 4.0 * PI + 0.2, 10.0), -0.2));
        // Exactly pi away: +pi (the interval is (-pi, pi]); pi - eps and -pi + eps keep their
        // side.
        assert!(close(limited(PI, 0.0, 10.0), PI));
        assert!(close(limited(-PI, 0.0, 10.0), PI));
        assert!(close(limited(PI - 1e-3, 0.0, 10.0), PI - 1e-3));
        assert!(close(limited(-PI + 1e-3, 0.0, 10.0), -PI + 1e-3));
    }

    /// A reference pi - 0.1 rad away: the law sees at most the bound (PD's heading torque is
    /// -k1P (e_dot + Lambda1 e): 200 x 5 x 0.3 = 300 N m from rest, not 3000).
    #[test]
    fn a_far_reference_asks_only_the_limited_error() {
        let mut c = Pd::new(PdConfig {
            heading_filter_s: 0.0,
            ..PdConfig::default()
        })
        .unwrap();
        let far = Reference {
            heading: std::f64::consts::PI - 0.1,
            ..Reference::default()
        };
        c.step(&Measurement::default(), &far, 0.002);
        let i = c.internals();
        assert!(
            (i.filtered_error_heading + 5.0 * 0.3).abs() < 1e-12,
            "{i:?}"
        );
        assert!((i.tau_heading - 300.0).abs() < 1e-9, "{i:?}");
    }
}
