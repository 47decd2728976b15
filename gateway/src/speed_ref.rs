//! Pedals -> speed reference, with bounded acceleration and deceleration.
//!
//! The acceleration pedal asks for a speed proportional to its travel (full travel = the
//! configured top speed); the deceleration pedal scales that request down (full travel = stop),
//! and, when reverse is allowed and the acceleration pedal is released, asks for reverse speed.
//! The reference moves toward the request no faster than `accel_mps2` away from zero and
//! `decel_mps2` toward zero, so the outer speed loop never sees a step. Pure: time comes in as
//! `dt`.

/// Limits of the speed reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedRefLimits {
    /// Speed at full acceleration pedal, m/s.
    pub max_forward: f64,
    /// Reverse speed at full deceleration pedal with the acceleration pedal released, m/s.
    pub max_reverse: f64,
    /// Bound on |v| rising, m/s^2.
    pub accel: f64,
    /// Bound on |v| falling, m/s^2.
    pub decel: f64,
}

/// The speed reference generator.
#[derive(Debug, Clone)]
pub struct SpeedRef {
    limits: SpeedRefLimits,
    v: f64,
}

impl SpeedRef {
    /// Starts at rest.
    pub fn new(limits: SpeedRefLimits) -> Self {
        SpeedRef { limits, v: 0.0 }
    }

    /// The current reference, m/s.
    pub fn value(&self) -> f64 {
        self.v
    }

    /// Resets the reference to `v` (for example to the measured speed when arming).
    pub fn reset(&mut self, v: f64) {
        self.v = if v.is_finite() { v } else { 0.0 };
    }

    /// The speed the pedals ask for (before rate limiting). Pedal values are clamped to 0..1.
    pub fn target(&self, accel_pedal: f64, decel_pedal: f64) -> f64 {
        let a = clamp01(accel_pedal);
        let d = clamp01(decel_pedal);
        let forward = self.limits.max_forward * a * (1.0 - d);
        if a == 0.0 {
            -self.limits.max_reverse * d
        } else {
            forward
        }
    }

    /// Advances by `dt` seconds toward the pedals' request (or toward zero when `to_zero`).
    pub fn step(&mut self, accel_pedal: f64, decel_pedal: f64, to_zero: bool, dt: f64) -> f64 {
        let target = if to_zero {
            0.0
        } else {
            self.target(accel_pedal, decel_pedal)
        };
        self.step_toward(target, dt)
    }

    /// Advances by `dt` seconds toward `target` (clamped to the speed limits).
    pub fn step_toward(&mut self, target: f64, dt: f64) -> f64 {
        let target = if target.is_finite() {
            target.clamp(-self.limits.max_reverse, self.limits.max_forward)
        } else {
            0.0
        };
        let dt = dt.max(0.0);
        let delta = target - self.v;
        // Moving away from zero (|v| grows) is bounded by accel, toward zero by decel.
        let growing = (self.v >= 0.0 && delta > 0.0) || (self.v <= 0.0 && delta < 0.0);
        let bound = if growing {
            self.limits.accel
        } else {
            self.limits.decel
        } * dt;
        let mut next = self.v + delta.clamp(-bound, bound);
        // Crossing zero: stop at zero this step (the next step accelerates the other way).
        if self.v != 0.0 && next != 0.0 && next.signum() != self.v.signum() {
            next = 0.0;
        }
        self.v = next;
        self.v
    }
}

fn clamp01(x: f64) -> f64 {
    if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIM: SpeedRefLimits = SpeedRefLimits {
        max_forward: 3.0,
        max_reverse: 1.0,
        accel: 0.5,
        decel: 1.0,
    };

    #[test]
    fn targets() {
        let s = SpeedRef::new(LIM);
        assert_eq!(s.target(0.0, 0.0), 0.0);
        assert_eq!(s.target(1.0, 0.0), 3.0);
        assert!((s.target(0.5, 0.5) - 0.75).abs() < 1e-12);
        assert_eq!(s.target(1.0, 1.0), 0.0);
        assert_eq!(s.target(0.0, 1.0), -1.0);
        assert_eq!(s.target(2.0, -1.0), 3.0, "clamped");
        assert_eq!(s.target(f64::NAN, 0.0), 0.0);
        let no_rev = SpeedRef::new(SpeedRefLimits {
            max_reverse: 0.0,
            ..LIM
        });
        assert_eq!(no_rev.target(0.0, 1.0), 0.0);
    }

    #[test]
    fn acceleration_is_bounded() {
        let mut s = SpeedRef::new(LIM);
        let dt = 0.002;
        let mut prev = 0.0;
        for i in 1..=1000 {
            let v = s.step(1.0, 0.0, false, dt);
            assert!(v - prev <= LIM.accel * dt + 1e-12, "step {i}");
            prev = v;
        }
        // 2 s at 0.5 m/s^2.
        assert!((s.value() - 1.0).abs() < 1e-9, "{}", s.value());
        for _ in 0..5000 {
            s.step(1.0, 0.0, false, dt);
        }
        assert!(
            (s.value() - 3.0).abs() < 1e-9,
            "reaches the top speed, no further"
        );
    }

    #[test]
    fn deceleration_is_bounded_and_stops_at_zero() {
        let mut s = SpeedRef::new(LIM);
        s.reset(2.0);
        let dt = 0.01;
        let mut prev = 2.0;
        let mut steps = 0;
        while s.value() > 0.0 {
            let v = s.step(0.0, 0.5, true, dt);
            assert!(prev - v <= LIM.decel * dt + 1e-12);
            prev = v;
            steps += 1;
        }
        assert_eq!(s.value(), 0.0);
        assert!((199..=201).contains(&steps), "{steps}");
        // to_zero holds it at zero even with the reverse request.
        assert_eq!(s.step(0.0, 1.0, true, dt), 0.0);
    }

    #[test]
    fn reverse_crosses_zero_then_accelerates_backwards() {
        let mut s = SpeedRef::new(LIM);
        s.reset(0.004);
        assert_eq!(s.step(0.0, 1.0, false, 0.01), 0.0, "stops at zero first");
        let v = s.step(0.0, 1.0, false, 0.01);
        assert!((v + 0.005).abs() < 1e-12, "{v}");
        s.reset(f64::INFINITY);
        assert_eq!(s.value(), 0.0);
        // A fixed target is clamped to the limits and approached at the accel bound.
        assert!((s.step_toward(10.0, 0.1) - 0.05).abs() < 1e-12);
        for _ in 0..1000 {
            s.step_toward(10.0, 0.1);
        }
        assert_eq!(s.value(), 3.0);
    }
}
