//! The values that cross the controller's boundary.

use serde::{Deserialize, Serialize};

/// What the controller measures each cycle (from the IMU and the wheel encoders).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// theta, rad (unwrapped).
    pub heading: f64,
    /// omega, rad/s.
    pub heading_rate: f64,
    /// alpha, rad (positive = leaning forward).
    pub tilt: f64,
    /// alpha_dot, rad/s.
    pub tilt_rate: f64,
    /// v, m/s (from the wheel speeds).
    pub speed: f64,
}

impl Measurement {
    /// Whether every field is finite (a controller refuses to act on anything else).
    pub fn is_finite(&self) -> bool {
        [
            self.heading,
            self.heading_rate,
            self.tilt,
            self.tilt_rate,
            self.speed,
        ]
        .iter()
        .all(|x| x.is_finite())
    }
}

/// The references and their derivatives (the filtered errors need up to the second).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// theta_d, rad.
    pub heading: f64,
    /// theta_d dot, rad/s.
    pub heading_rate: f64,
    /// theta_d ddot, rad/s^2.
    pub heading_accel: f64,
    /// alpha_d, rad.
    pub tilt: f64,
    /// alpha_d dot, rad/s.
    pub tilt_rate: f64,
    /// alpha_d ddot, rad/s^2.
    pub tilt_accel: f64,
}

impl Reference {
    /// Whether every field is finite.
    pub fn is_finite(&self) -> bool {
        [
            self.heading,
            self.heading_rate,
            self.heading_accel,
            self.tilt,
            self.tilt_rate,
            self.tilt_accel,
        ]
        .iter()
        .all(|x| x.is_finite())
    }
}

/// Per-wheel torque commands, N m (positive drives forward).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WheelTorques {
    /// Left wheel, N m.
    pub left: f64,
    /// Right wheel, N m.
    pub right: f64,
}

impl WheelTorques {
    /// Both torques within +-`limit`, balance first: see [`WheelTorques::within`].
    pub fn clamped(self, limit: f64) -> WheelTorques {
        let bound = WheelTorques {
            left: limit,
            right: limit,
        };
        self.within(-bound, bound)
    }

    /// The torques brought inside the box `low..=high` (per wheel), balance first.
    ///
    /// The common-mode torque (the mean of the two wheels, which drives the forward row and so
    /// balances the tilt) is kept as close to the request as the box allows; the differential
    /// torque (half the difference, the heading row) gets only what is left. Clamping each wheel
    /// on its own instead cuts the common mode whenever the heading asks for more than the
    /// wheels give: a heading loop asking +-300 N m of a 10 N m motor with 6 N m of balance
    /// torque gets -10/+10, common mode 0, and the car falls while it turns. This way it gets
    /// 2/10: the 6 N m of balance whole, 4 N m of turn.
    ///
    /// The box is every wheel's torque limit, or (the gateway's limiter) the intersection of the
    /// limit with what the slew rate allows from the last output, with `low <= high` per wheel
    /// (otherwise the output is still finite, not meaningful, and there is no panic). A
    /// non-finite request counts as zero.
    pub fn within(self, low: WheelTorques, high: WheelTorques) -> WheelTorques {
        // `x.max(lo).min(hi)` rather than `clamp`, which panics on lo > hi or a NaN bound.
        let limit = |x: f64, lo: f64, hi: f64| x.max(lo).min(hi);
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let (left, right) = (finite(self.left), finite(self.right));
        // Common mode first: anything between the box's lowest and highest mean is reachable.
        let common = limit(
            0.5 * (left + right),
            0.5 * (low.left + low.right),
            0.5 * (high.left + high.right),
        );
        // Then the differential d with left = common - d and right = common + d inside the box.
        let d_low = (common - high.left).max(low.right - common);
        let d_high = (common - low.left).min(high.right - common);
        let differential = limit(0.5 * (right - left), d_low, d_high);
        WheelTorques {
            left: limit(common - differential, low.left, high.left),
            right: limit(common + differential, low.right, high.right),
        }
    }

    /// The larger magnitude of the two.
    pub fn max_abs(self) -> f64 {
        self.left.abs().max(self.right.abs())
    }
}

impl std::ops::Neg for WheelTorques {
    type Output = WheelTorques;
    fn neg(self) -> WheelTorques {
        WheelTorques {
            left: -self.left,
            right: -self.right,
        }
    }
}

/// The input map's geometry: the paper's "known B1" (a function of fixed geometry).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Geometry {
    /// r, wheel radius, m.
    pub wheel_radius: f64,
    /// d, track width, m.
    pub track_width: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            wheel_radius: 0.5,
            track_width: 0.5,
        }
    }
}

impl Geometry {
    /// Generalised forces (tau1 on the heading row, tau2 on the forward row) -> wheel torques:
    /// the inverse of tau2 = (tau_l + tau_r)/r, tau1 = d (tau_r - tau_l)/(2 r).
    pub fn wheel_torques(&self, tau_heading: f64, tau_forward: f64) -> WheelTorques {
        let (r, d) = (self.wheel_radius, self.track_width);
        WheelTorques {
            left: r * (0.5 * tau_forward - tau_heading / d),
            right: r * (0.5 * tau_forward + tau_heading / d),
        }
    }
}

/// Internal signals of the last step, for telemetry and the study's figures. Fields that a
/// controller does not have are 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Internals {
    /// r1 = e1_dot + Lambda1 e1 (heading), rad/s.
    pub filtered_error_heading: f64,
    /// r3 = e3_dot + Lambda2 e3 (tilt), rad/s.
    pub filtered_error_tilt: f64,
    /// W1^T S1(Z1), the heading network's output (N m).
    pub network_output_heading: f64,
    /// W3^T S3(Z3), the tilt network's output (control units: -N on the forward row).
    pub network_output_tilt: f64,
    /// ||W1||.
    pub weight_norm_heading: f64,
    /// ||W3||.
    pub weight_norm_tilt: f64,
    /// The smoothed robust term of the heading channel.
    pub robust_heading: f64,
    /// The smoothed robust term of the tilt channel.
    pub robust_tilt: f64,
    /// tau1 commanded on the heading row before wheel clamping, N m.
    pub tau_heading: f64,
    /// tau2 commanded on the forward row before wheel clamping, N.
    pub tau_forward: f64,
    /// Whether a wheel command was clamped at the torque limit this step.
    pub saturated: bool,
}

#[cfg(test)]
mod tests {
    use super::WheelTorques;

    fn t(left: f64, right: f64) -> WheelTorques {
        WheelTorques { left, right }
    }

    #[test]
    fn within_the_limit_nothing_changes() {
        assert_eq!(t(3.0, -4.0).clamped(10.0), t(3.0, -4.0));
    }

    #[test]
    fn the_common_mode_keeps_priority_over_the_heading() {
        // Balance asks 6 N m on both wheels, the heading loop +-300 N m: the common mode stays
        // whole, the differential gets the 4 N m left (a wheel-by-wheel clamp gave -10/+10,
        // common mode 0).
        assert_eq!(t(6.0 - 300.0, 6.0 + 300.0).clamped(10.0), t(2.0, 10.0));
        assert_eq!(t(-6.0 + 300.0, -6.0 - 300.0).clamped(10.0), t(-2.0, -10.0));
        // A common mode beyond the limit is cut to it and leaves no room to turn.
        assert_eq!(t(40.0, 20.0).clamped(10.0), t(10.0, 10.0));
        // Non-finite requests count as zero.
        assert_eq!(t(f64::NAN, f64::INFINITY).clamped(10.0), t(0.0, 0.0));
    }

    #[test]
    fn a_box_upside_down_or_with_nan_gives_a_finite_answer_not_a_panic() {
        let out = t(5.0, 5.0).within(t(10.0, 10.0), t(-10.0, -10.0));
        assert!(out.left.is_finite() && out.right.is_finite(), "{out:?}");
        let out = t(5.0, -5.0).within(t(f64::NAN, -1.0), t(1.0, f64::NAN));
        assert!(out.left.is_finite() && out.right.is_finite(), "{out:?}");
    }

    #[test]
    fn an_uneven_box_keeps_the_common_mode_it_can() {
        // The slew box of a limiter at (-10, 10) moving at most 1 per step, limit 10: the right
        // wheel cannot rise, so the common mode asked (+1) is approached with the left wheel
        // alone, by +1 (common +0.5, the mean of the box's highest corner).
        let (low, high) = (t(-11.0, 9.0), t(-9.0, 10.0));
        assert_eq!(t(1.0, 1.0).within(low, high), t(-9.0, 10.0));
        // The heading reversing against the same box: common mode 0 kept, the turn eases.
        assert_eq!(t(10.0, -10.0).within(low, high), t(-9.0, 9.0));
    }

    #[test]
    fn every_output_is_in_the_box_and_keeps_the_best_common_mode() {
        let mut x = 0.123_f64;
        let mut next = || {
            x = (x * 7919.0 + 0.37).fract();
            x
        };
        for _ in 0..10_000 {
            let req = t(800.0 * (next() - 0.5), 800.0 * (next() - 0.5));
            let (a, b) = (50.0 * (next() - 0.5), 50.0 * (next() - 0.5));
            let (c, d) = (a + 30.0 * next(), b + 30.0 * next());
            let (low, high) = (t(a, b), t(c, d));
            let out = req.within(low, high);
            assert!(
                out.left >= a && out.left <= c && out.right >= b && out.right <= d,
                "{req:?} in {low:?}..{high:?} gave {out:?}"
            );
            // No point of the box has a common mode closer to the request's.
            let want = (0.5 * (req.left + req.right)).clamp(0.5 * (a + b), 0.5 * (c + d));
            let got = 0.5 * (out.left + out.right);
            assert!((got - want).abs() < 1e-9, "{req:?}: common {got} vs {want}");
        }
    }
}
