//! The pedal profile: pedal positions, seat position and switches over time.

use serde::{Deserialize, Serialize};

/// Pedal positions (and seat, switches) from time `t` on, until the next point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PedalPoint {
    /// From this time on, s (required).
    pub t: f64,
    /// Acceleration pedal, 0..1 (default 0).
    #[serde(default)]
    pub accel: f64,
    /// Deceleration pedal, 0..1 (default 0).
    #[serde(default)]
    pub decel: f64,
    /// Seat position, m, -0.2..0.2 (default 0).
    #[serde(default)]
    pub seat: f64,
    /// Seat-occupied switch (default true).
    #[serde(default = "yes")]
    pub seat_occupied: bool,
    /// E-stop switch (default false).
    #[serde(default)]
    pub estop: bool,
    /// Arm switch (default true).
    #[serde(default = "yes")]
    pub arm: bool,
}

fn yes() -> bool {
    true
}

impl PedalPoint {
    /// What the pedal node reports before the first point of a profile (and with no profile):
    /// pedals released, seat centred, driver seated, arm on, no e-stop.
    pub const IDLE: PedalPoint = PedalPoint {
        t: 0.0,
        accel: 0.0,
        decel: 0.0,
        seat: 0.0,
        seat_occupied: true,
        estop: false,
        arm: true,
    };
}

/// The pedal point in force at time t (the last one with `p.t <= t`, else [`PedalPoint::IDLE`]).
/// `profile` must be sorted by `t`, which [`Scenario`](super::Scenario) validation guarantees.
pub fn pedals_at(profile: &[PedalPoint], t: f64) -> PedalPoint {
    let n = profile.partition_point(|p| p.t <= t);
    if n == 0 {
        PedalPoint::IDLE
    } else {
        profile[n - 1]
    }
}
