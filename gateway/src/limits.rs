//! Output limits on the wheel torques: saturation and slew rate.
//!
//! The controller's torques are clipped to +-`max` and may change by at most `slew * dt` per
//! cycle. A disabled output (supervisor not Armed) is zero at once, not slewed: taking torque off
//! is the safe action and must not wait; the slew state restarts from zero.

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

    /// Limits one cycle's request [left, right]; a non-finite request counts as zero.
    pub fn apply(&mut self, request: [f64; 2], dt: f64) -> [f64; 2] {
        let step = self.limits.slew * dt.max(0.0);
        for (last, req) in self.last.iter_mut().zip(request) {
            let req = if req.is_finite() { req } else { 0.0 };
            let sat = req.clamp(-self.limits.max, self.limits.max);
            *last += (sat - *last).clamp(-step, step);
        }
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
        assert_eq!(l.apply([f64::NAN, f64::INFINITY], 0.002), [70.0, -75.0]);
        assert_eq!(l.off(), [0.0, 0.0], "off is immediate");
        assert_eq!(
            l.apply([50.0, 0.0], 0.002),
            [20.0, 0.0],
            "slews up again from zero"
        );
    }
}
