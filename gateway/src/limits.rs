//! Output limits on the wheel torques: saturation and slew rate.
//!
//! Each wheel's torque stays within +-`max` and changes by at most `slew * dt` per cycle. Both
//! bounds together make a box of allowed [left, right] outputs around the last one, and the
//! request is brought into it balance first ([`WheelTorques::within`]): the common-mode torque
//! (what balances the tilt) as close to the request as the box allows, the differential torque
//! (the heading) with what is left. Clipping and slewing each wheel on its own would cut the
//! common mode whenever the heading's request is the larger one. A disabled output (supervisor
//! not Armed) is zero at once, not slewed: taking torque off is the safe action and must not
//! wait; the slew state restarts from zero.

use wipcar_controller::WheelTorques;

/// Torque limits for both wheels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLimits {
    /// |torque| bound per wheel, N m.
    pub max: f64,
    /// |d torque / dt| bound per wheel, N m/s.
    pub slew: f64,
}

/// Applies the limits cycle by cycle; remembers the last output of each wheel.
#[derive(Debug, Clone)]
pub struct TorqueLimiter {
    limits: TorqueLimits,
    last: [f64; 2],
}

impl TorqueLimiter {
    /// Starts from zero torque.
    pub fn new(limits: TorqueLimits) -> Self {
        TorqueLimiter {
            limits,
            last: [0.0; 2],
        }
    }

    /// The last outputs [left, right].
    pub fn last(&self) -> [f64; 2] {
        self.last
    }

    /// Limits one cycle's request [left, right], balance first; a non-finite request counts as
    /// zero.
    pub fn apply(&mut self, request: [f64; 2], dt: f64) -> [f64; 2] {
        let (max, step) = (self.limits.max, self.limits.slew * dt.max(0.0));
        let [l, r] = self.last;
        let low = WheelTorques {
            left: (l - step).max(-max),
            right: (r - step).max(-max),
        };
        let high = WheelTorques {
            left: (l + step).min(max),
            right: (r + step).min(max),
        };
        let out = WheelTorques {
            left: request[0],
            right: request[1],
        }
        .within(low, high);
        self.last = [out.left, out.right];
        self.last
    }

    /// Zero output now (disabled motors); the next `apply` slews up from zero.
    pub fn off(&mut self) -> [f64; 2] {
        self.last = [0.0; 2];
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturates_and_slews() {
        let mut l = TorqueLimiter::new(TorqueLimits {
            max: 100.0,
            slew: 10_000.0,
        });
        // 10000 N m/s * 2 ms = 20 N m per cycle.
        assert_eq!(l.apply([500.0, -500.0], 0.002), [20.0, -20.0]);
        assert_eq!(l.apply([500.0, -500.0], 0.002), [40.0, -40.0]);
        for _ in 0..10 {
            l.apply([500.0, -500.0], 0.002);
        }
        assert_eq!(l.last(), [100.0, -100.0], "saturated");
        assert_eq!(
            l.apply([90.0, -95.0], 0.002),
            [90.0, -95.0],
            "small steps pass"
        );
        // NaN and infinity count as zero: the common mode goes from -2.5 to 0 at once (left
        // -15, right +20), the differential eases by what the slew leaves.
        assert_eq!(l.apply([f64::NAN, f64::INFINITY], 0.002), [75.0, -75.0]);
        assert_eq!(l.off(), [0.0, 0.0], "off is immediate");
        // From zero, [50, 0] asks a common mode of 25: the slew allows 20, on both wheels
        // (the common mode first), and the differential follows in the next steps.
        assert_eq!(
            l.apply([50.0, 0.0], 0.002),
            [20.0, 20.0],
            "slews up again from zero"
        );
        assert_eq!(l.apply([50.0, 0.0], 0.002), [40.0, 10.0]);
        assert_eq!(l.apply([50.0, 0.0], 0.002), [50.0, 0.0]);
    }

    #[test]
    fn the_common_mode_keeps_priority_at_the_limit_and_in_the_slew() {
        let mut l = TorqueLimiter::new(TorqueLimits {
            max: 100.0,
            slew: 1e9,
        });
        // Balance asks 30 N m on both wheels, the heading +-400: the 30 stay, the turn gets 70.
        assert_eq!(l.apply([30.0 - 400.0, 30.0 + 400.0], 0.002), [-40.0, 100.0]);
        // The heading reversing within the slew bound (20 N m per wheel per step): the common
        // mode holds at 30 and the differential turns by 20 per step, not the right wheel alone.
        let mut l = TorqueLimiter::new(TorqueLimits {
            max: 100.0,
            slew: 10_000.0,
        });
        for _ in 0..20 {
            l.apply([30.0 - 400.0, 30.0 + 400.0], 0.002);
        }
        assert_eq!(l.last(), [-40.0, 100.0]);
        let out = l.apply([30.0 + 400.0, 30.0 - 400.0], 0.002);
        assert_eq!(out, [-20.0, 80.0]);
        assert!((0.5 * (out[0] + out[1]) - 30.0).abs() < 1e-12);
        // The common mode changing fast and the heading wanting more: the common mode's step
        // goes first (a wheel-by-wheel slew kept it at 30: left went on down to -40, right
        // stayed at its limit).
        let out = l.apply([80.0 - 400.0, 80.0 + 400.0], 0.002);
        assert_eq!(
            out,
            [0.0, 100.0],
            "common 30 -> 50: left +20, right at its bound"
        );
    }
}
