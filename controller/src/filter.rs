//! A complementary filter for the heading: integrates the yaw rate and corrects slowly towards
//! the (noisier) heading measurement.

/// Complementary heading filter: `theta_hat += omega dt + k (theta_meas - theta_hat - omega dt)`
/// with `k = dt / (tau + dt)`. `tau = 0` passes the measurement through.
///
/// Why: with the paper's noise model (5 % of the signal) the heading's noise grows with the
/// heading itself (0.3 rad standard deviation at 6 rad), and fed straight into a heading gain of
/// 1000 N m/rad it saturates the wheels and takes the tilt's authority away. The yaw rate's noise
/// is 5 % of 0.2 rad/s, so the blend is far cleaner at a time constant of a fraction of a second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingFilter {
    tau: f64,
    estimate: f64,
    initialised: bool,
}

impl HeadingFilter {
    /// A filter with time constant `tau` seconds (0 = pass-through).
    pub fn new(tau: f64) -> Self {
        HeadingFilter {
            tau,
            estimate: 0.0,
            initialised: false,
        }
    }

    /// Feeds one sample; returns the heading estimate.
    pub fn update(&mut self, heading: f64, heading_rate: f64, dt: f64) -> f64 {
        if self.tau <= 0.0 || !self.initialised || !self.estimate.is_finite() {
            self.estimate = heading;
            self.initialised = true;
            return heading;
        }
        let predicted = self.estimate + heading_rate * dt;
        let k = dt / (self.tau + dt);
        self.estimate = predicted + k * (heading - predicted);
        self.estimate
    }

    /// Forgets the estimate (the next sample initialises it).
    pub fn reset(&mut self) {
        self.initialised = false;
        self.estimate = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracks_a_ramp_without_lag_and_rejects_heading_noise() {
        let mut f = HeadingFilter::new(0.5);
        let dt = 0.002;
        let mut worst: f64 = 0.0;
        for k in 0..5000 {
            let t = k as f64 * dt;
            // A deterministic +-0.3 rad "noise" alternating every sample.
            let noise = if k % 2 == 0 { 0.3 } else { -0.3 };
            let est = f.update(0.2 * t + noise, 0.2, dt);
            if t > 3.0 {
                worst = worst.max((est - 0.2 * t).abs());
            }
        }
        assert!(worst < 0.01, "worst error {worst}");
    }

    #[test]
    fn zero_time_constant_passes_through() {
        let mut f = HeadingFilter::new(0.0);
        assert_eq!(f.update(1.0, 5.0, 0.002), 1.0);
        assert_eq!(f.update(-2.0, 5.0, 0.002), -2.0);
    }
}
