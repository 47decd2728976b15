//! Unwrapping of angles that their sender wraps every revolution.

/// Unwraps an angle that the sender wraps every revolution (the IMU's HEADING in [0, 2 pi), a
/// wheel's encoder angle WHEEL_POS): each sample adds the shortest-way difference to the last
/// one, so the result is continuous as long as consecutive samples are less than half a turn
/// apart. Allocation-free.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AngleUnwrap {
    /// (last raw sample, unwrapped value).
    last: Option<(f64, f64)>,
}

impl AngleUnwrap {
    /// Nothing received yet.
    pub fn new() -> Self {
        AngleUnwrap::default()
    }

    /// Feeds one raw (wrapped) sample; returns the unwrapped angle. The first sample is
    /// reported as `start` (e.g. the raw value moved to the turn nearest a reference, or 0 for
    /// a distance counted from the first sample).
    pub fn update(&mut self, raw: f64, start: f64) -> f64 {
        use std::f64::consts::{PI, TAU};
        let unwrapped = match self.last {
            None => start,
            Some((last, acc)) => {
                let mut d = raw - last;
                if d > PI {
                    d -= TAU;
                } else if d < -PI {
                    d += TAU;
                }
                acc + d
            }
        };
        self.last = Some((raw, unwrapped));
        unwrapped
    }

    /// The unwrapped angle so far (None before the first sample).
    pub fn value(&self) -> Option<f64> {
        self.last.map(|(_, acc)| acc)
    }
}

#[cfg(test)]
mod tests {
    use super::AngleUnwrap;
    use std::f64::consts::TAU;

    #[test]
    fn unwraps_across_the_wrap_both_ways_and_starts_where_told() {
        let mut u = AngleUnwrap::new();
        assert_eq!(u.value(), None);
        assert_eq!(u.update(6.2, 6.2 - TAU), 6.2 - TAU);
        // 6.2 -> 0.1 is +0.183 the short way round, not -6.1.
        let v = u.update(0.1, 0.0);
        assert!((v - (0.1)).abs() < 1e-12, "{v}");
        let v = u.update(6.25, 0.0);
        assert!((v - (6.25 - TAU)).abs() < 1e-12, "{v}");
        // Ten forward turns in steps of 1 rad.
        let mut w = AngleUnwrap::new();
        let mut raw = 0.0;
        w.update(raw, 0.0);
        for _ in 0..63 {
            raw = (raw + 1.0) % TAU;
            w.update(raw, 0.0);
        }
        assert!((w.value().expect("samples fed") - 63.0).abs() < 1e-9);
    }
}
