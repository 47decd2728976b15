//! Disturbances: sinusoidal generalised forces on the rows of the dynamics.

use serde::{Deserialize, Serialize};

/// The row of the dynamics a disturbance acts on (a generalised force: N m, N, N m).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Row {
    /// Heading row (N m).
    Heading,
    /// Forward row (N).
    Forward,
    /// Tilt row (N m).
    Tilt,
}

impl Row {
    /// Index of the row in zeta = [heading, distance, tilt].
    pub fn index(self) -> usize {
        match self {
            Row::Heading => 0,
            Row::Forward => 1,
            Row::Tilt => 2,
        }
    }
}

/// `amplitude * sin(frequency * t + phase)` on one row of the dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Which row.
    pub row: Row,
    /// Amplitude (N m or N, >= 0).
    pub amplitude: f64,
    /// Angular frequency, rad/s (>= 0).
    pub frequency: f64,
    /// Phase, rad (default 0).
    #[serde(default)]
    pub phase: f64,
}

impl Disturbance {
    /// The disturbance's value at time t.
    pub fn value(&self, t: f64) -> f64 {
        self.amplitude * (self.frequency * t + self.phase).sin()
    }
}

/// The sum of the disturbances on each row at time t: [heading N m, forward N, tilt N m].
pub fn disturbance_forces(disturbances: &[Disturbance], t: f64) -> [f64; 3] {
    let mut d = [0.0; 3];
    for x in disturbances {
        d[x.row.index()] += x.value(t);
    }
    d
}
