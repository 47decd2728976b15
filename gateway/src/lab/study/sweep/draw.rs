//! The sweep's random cases: what is drawn, from which distributions, and how a draw becomes a
//! scenario.
//!
//! Case `i` of a sweep with seed `S` is drawn from its own ChaCha8 stream (seed `S`, stream
//! `i`), so a case is the same whatever the number of cases, the shard it falls in or the order
//! the jobs run it. Each draw takes its values in the same order whether or not an optional
//! part (pedals, a fault) is used (the fault's kind, node, duration and hold are drawn in every
//! case), so an option never shifts the other values of its case. cases.csv records what the
//! run applied: `pedals` 0 and no fault when the run ends before they would start (a short
//! `--duration`).
//!
//! | parameter | distribution | unit |
//! | --- | --- | --- |
//! | payload_mass (M) | uniform 30..150 | kg |
//! | com_length (l) | uniform 0.5..1.5 | m |
//! | wheel_radius (r) | uniform 0.4..0.6 | m |
//! | disturbance amplitude on each row | uniform 0..50 (heading), 0..300 (forward), 0..250 (tilt) | N m, N, N m |
//! | disturbance frequency, phase on each row | uniform 0.2..10, uniform 0..2 pi | rad/s, rad |
//! | noise ratio (every measured state) | uniform 0..0.10 | - |
//! | motor lag (first order) | uniform 0..0.03 | s |
//! | bus delay (IMU and both wheels' status frames) | uniform 0..0.006 | s |
//! | initial heading, tilt, speed | uniform -0.5..0.5, -0.17..0.17 (inside the 0.2 rad arming window), -1..1 | rad, rad, m/s |
//! | pedal profile (half the cases) | accel 0.1..0.6 from t 5..15 s for 2..8 s, then decel 0.1..0.6 for 1..4 s | |
//! | fault (probability `fault_rate`) | kind uniform over the seven, node uniform over its nodes, t 6..24 s, duration 0.005..0.3 s (frame_delay: holds of 1..50 ms) | |
//!
//! The controllers are not retuned: they are configured for the base scenario's vehicle (the
//! paper's), and the drawn vehicle differs from it.

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wipcar_sim_ecu::scenario::{
    Disturbance, Fault, FaultKind, Node, PedalPoint, Row as DisturbanceRow, Scenario, ScenarioError,
};

/// One distribution of the sweep: a parameter uniform on `[low, high)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Uniform {
    /// The parameter (the cases.csv column).
    pub name: &'static str,
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

const fn u(name: &'static str, low: f64, high: f64) -> Uniform {
    Uniform { name, low, high }
}

/// The distributions, in the order they are drawn (summary.json lists them; see the module
/// table).
pub const DISTRIBUTIONS: [Uniform; 24] = [
    u("payload_mass", 30.0, 150.0),
    u("com_length", 0.5, 1.5),
    u("wheel_radius", 0.4, 0.6),
    u("dist_heading_amplitude", 0.0, 50.0),
    u("dist_heading_frequency", 0.2, 10.0),
    u("dist_heading_phase", 0.0, std::f64::consts::TAU),
    u("dist_forward_amplitude", 0.0, 300.0),
    u("dist_forward_frequency", 0.2, 10.0),
    u("dist_forward_phase", 0.0, std::f64::consts::TAU),
    u("dist_tilt_amplitude", 0.0, 250.0),
    u("dist_tilt_frequency", 0.2, 10.0),
    u("dist_tilt_phase", 0.0, std::f64::consts::TAU),
    u("noise_ratio", 0.0, 0.1),
    u("motor_lag_s", 0.0, 0.03),
    u("bus_delay_s", 0.0, 0.006),
    u("initial_heading", -0.5, 0.5),
    u("initial_tilt", -0.17, 0.17),
    u("initial_speed", -1.0, 1.0),
    u("pedal_accel", 0.1, 0.6),
    u("pedal_accel_t", 5.0, 15.0),
    u("pedal_accel_s", 2.0, 8.0),
    u("pedal_decel", 0.1, 0.6),
    u("pedal_decel_s", 1.0, 4.0),
    u("fault_t", 6.0, 24.0),
];

/// The fault windows' durations, s (frame_delay's hold is drawn separately).
const FAULT_DURATION: (f64, f64) = (0.005, 0.3);
/// frame_delay's hold, s.
const FAULT_DELAY: (f64, f64) = (0.001, 0.05);
/// The fault kinds a case may get, in the order the draw indexes them.
const FAULT_KINDS: [FaultKind; 7] = [
    FaultKind::ImuSilence,
    FaultKind::WheelSilence,
    FaultKind::BadCrc,
    FaultKind::CounterJump,
    FaultKind::StuckImu,
    FaultKind::MotorFault,
    FaultKind::FrameDelay,
];

/// The fault a case injects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrawnFault {
    /// Its kind.
    pub kind: FaultKind,
    /// The node it hits.
    pub node: Node,
    /// Start, s.
    pub t: f64,
    /// Duration, s.
    pub duration: f64,
    /// frame_delay's hold, s.
    pub delay_s: Option<f64>,
}

/// One drawn case: every parameter of [`DISTRIBUTIONS`], whether it has its pedal profile and
/// its fault, and the seed of its measurement noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaseDraw {
    /// The case's index in the sweep, 0-based.
    pub index: u64,
    /// The scenario seed (measurement noise) of the case.
    pub noise_seed: u64,
    /// The values of [`DISTRIBUTIONS`], in its order.
    pub values: [f64; DISTRIBUTIONS.len()],
    /// Whether the pedal profile is used.
    pub pedals: bool,
    /// The injected fault, if any.
    pub fault: Option<DrawnFault>,
}

impl CaseDraw {
    /// Draws case `index` of the sweep with `seed`; a fault with probability `fault_rate`.
    pub fn draw(seed: u64, index: u64, fault_rate: f64) -> CaseDraw {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(index);
        let noise_seed = rng.next_u64();
        let mut values = [0.0; DISTRIBUTIONS.len()];
        for (v, d) in values.iter_mut().zip(DISTRIBUTIONS) {
            *v = d.low + (d.high - d.low) * rng.random::<f64>();
        }
        let pedals = rng.random_bool(0.5);
        let has_fault = rng.random::<f64>() < fault_rate;
        let kind = FAULT_KINDS[rng.random_range(0..FAULT_KINDS.len())];
        let nodes = kind.allowed_nodes();
        let node = nodes[rng.random_range(0..nodes.len())];
        let duration =
            FAULT_DURATION.0 + (FAULT_DURATION.1 - FAULT_DURATION.0) * rng.random::<f64>();
        let delay = FAULT_DELAY.0 + (FAULT_DELAY.1 - FAULT_DELAY.0) * rng.random::<f64>();
        let fault = has_fault.then(|| DrawnFault {
            kind,
            node,
            t: values[index_of("fault_t")],
            duration,
            delay_s: (kind == FaultKind::FrameDelay).then_some(delay),
        });
        CaseDraw {
            index,
            noise_seed,
            values,
            pedals,
            fault,
        }
    }

    /// The draw as a run of `duration_s` applies it (what cases.csv records): no pedal profile
    /// when its press would start at or after the end, no fault when it would. The drawn
    /// values themselves are kept (they are the case's draw whatever the run's length).
    pub fn applied(&self, duration_s: f64) -> CaseDraw {
        CaseDraw {
            pedals: self.pedals && self.get("pedal_accel_t") < duration_s,
            fault: self.fault.filter(|f| f.t < duration_s),
            ..*self
        }
    }

    /// The value of parameter `name` (one of [`DISTRIBUTIONS`]).
    pub fn get(&self, name: &str) -> f64 {
        self.values[index_of(name)]
    }

    /// The case as a scenario: `base` with the drawn vehicle, disturbances (replacing the
    /// base's), noise ratio, motor lag, bus delay (a frame_delay on the IMU and both wheels
    /// for the whole run), initial state, pedal profile and fault. Checked as a scenario file
    /// is (an error names the case).
    pub fn scenario(&self, base: &Scenario) -> Result<Scenario, ScenarioError> {
        let this = self.applied(base.duration_s);
        let g = |n: &str| this.get(n);
        let mut s = base.clone();
        s.name = format!("{}-case-{}", base.name, self.index);
        s.seed = self.noise_seed;
        s.vehicle.payload_mass = g("payload_mass");
        s.vehicle.com_length = g("com_length");
        s.vehicle.wheel_radius = g("wheel_radius");
        s.disturbance = [
            (DisturbanceRow::Heading, "heading"),
            (DisturbanceRow::Forward, "forward"),
            (DisturbanceRow::Tilt, "tilt"),
        ]
        .into_iter()
        .map(|(row, name)| Disturbance {
            row,
            amplitude: g(&format!("dist_{name}_amplitude")),
            frequency: g(&format!("dist_{name}_frequency")),
            phase: g(&format!("dist_{name}_phase")),
        })
        .collect();
        s.noise.ratio = g("noise_ratio");
        s.motors.lag_s = g("motor_lag_s");
        s.initial.heading = g("initial_heading");
        s.initial.tilt = g("initial_tilt");
        s.initial.speed = g("initial_speed");
        s.pedals.clear();
        if this.pedals {
            let on = g("pedal_accel_t");
            let off = on + g("pedal_accel_s");
            let released = off + g("pedal_decel_s");
            let at = |t: f64, accel: f64, decel: f64| PedalPoint {
                t,
                accel,
                decel,
                ..PedalPoint::IDLE
            };
            s.pedals = vec![
                at(on, g("pedal_accel"), 0.0),
                at(off, 0.0, g("pedal_decel")),
                at(released, 0.0, 0.0),
            ];
            s.pedals.retain(|p| p.t < s.duration_s);
        }
        s.fault.clear();
        let delay = g("bus_delay_s");
        if delay > 0.0 {
            for node in [Node::Imu, Node::WheelLeft, Node::WheelRight] {
                s.fault.push(Fault {
                    t: 0.0,
                    kind: FaultKind::FrameDelay,
                    duration: s.duration_s,
                    node: Some(node),
                    delay_s: Some(delay),
                    jump: None,
                    bit: None,
                });
            }
        }
        if let Some(f) = this.fault {
            s.fault.push(Fault {
                t: f.t,
                kind: f.kind,
                duration: f.duration,
                node: Some(f.node),
                delay_s: f.delay_s,
                jump: None,
                bit: None,
            });
        }
        s.validated(&format!("sweep case {}", self.index))
    }
}

/// The position of parameter `name` in [`DISTRIBUTIONS`]. Only called with the module's own
/// names, which a test checks.
fn index_of(name: &str) -> usize {
    DISTRIBUTIONS
        .iter()
        .position(|d| d.name == name)
        .unwrap_or_else(|| unreachable!("no sweep parameter {name}"))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_case_is_the_same_whatever_else_is_drawn() {
        let a = CaseDraw::draw(7, 123, 0.0);
        let b = CaseDraw::draw(7, 123, 0.0);
        assert_eq!(a, b);
        assert_ne!(a.values, CaseDraw::draw(7, 124, 0.0).values);
        assert_ne!(a.values, CaseDraw::draw(8, 123, 0.0).values);
        // A fault rate changes whether the fault is used, nothing else.
        let f = CaseDraw::draw(7, 123, 1.0);
        assert_eq!(f.values, a.values);
        assert_eq!(f.noise_seed, a.noise_seed);
        assert!(f.fault.is_some() && a.fault.is_none());
    }

    #[test]
    fn draws_stay_in_their_ranges_and_make_valid_scenarios() {
        let base = Scenario::paper().unwrap();
        let mut pedals = 0;
        let mut faults = 0;
        for i in 0..300 {
            let c = CaseDraw::draw(1, i, 0.5);
            for (v, d) in c.values.iter().zip(DISTRIBUTIONS) {
                assert!((d.low..d.high).contains(v), "{} = {v}", d.name);
            }
            let s = c.scenario(&base).unwrap();
            assert_eq!(s.vehicle.payload_mass, c.get("payload_mass"));
            assert_eq!(s.disturbance.len(), 3);
            pedals += usize::from(c.pedals);
            faults += usize::from(c.fault.is_some());
            assert_eq!(s.pedals.is_empty(), !c.pedals);
        }
        // Half the cases have pedals; half have a fault at rate 0.5 (binomial, 300 draws:
        // outside 110..190 has a probability below 1e-6).
        assert!((110..190).contains(&pedals), "{pedals}");
        assert!((110..190).contains(&faults), "{faults}");
    }

    #[test]
    fn every_name_the_module_uses_is_a_distribution() {
        for name in [
            "payload_mass",
            "com_length",
            "wheel_radius",
            "noise_ratio",
            "motor_lag_s",
            "bus_delay_s",
            "initial_heading",
            "initial_tilt",
            "initial_speed",
            "pedal_accel",
            "pedal_accel_t",
            "pedal_accel_s",
            "pedal_decel",
            "pedal_decel_s",
            "fault_t",
        ] {
            assert_eq!(DISTRIBUTIONS[index_of(name)].name, name);
        }
        for row in ["heading", "forward", "tilt"] {
            for part in ["amplitude", "frequency", "phase"] {
                let name = format!("dist_{row}_{part}");
                assert_eq!(DISTRIBUTIONS[index_of(&name)].name, name);
            }
        }
    }
}
