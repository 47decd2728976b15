//! The checks of a parsed scenario: physical ranges and cross-key rules. The first failure is
//! reported, naming its key.

use super::{Fault, FaultKind, Node, Scenario, ScenarioError};

/// The fastest plant rate, Hz (a 1 us step). Far beyond what the dynamics need (1 kHz is the
/// default); a faster one (up to 1 GHz divides 1 ms too) makes one simulated second take
/// minutes to hours of computing, which looks like a hang.
const MAX_PLANT_RATE_HZ: u32 = 1_000_000;

/// Collects the first failure of the checks of one file.
pub(super) struct Validator<'a> {
    file: &'a str,
    errors: Option<ScenarioError>,
}

impl<'a> Validator<'a> {
    /// Checks `s`, read from `file`; the first failure, if any.
    pub(super) fn check(file: &'a str, s: &Scenario) -> Option<ScenarioError> {
        let mut v = Validator { file, errors: None };
        v.check_all(s);
        v.errors
    }

    fn fail(&mut self, key: String, reason: String) {
        if self.errors.is_none() {
            self.errors = Some(ScenarioError::Invalid {
                file: self.file.to_string(),
                key,
                reason,
                line: None,
            });
        }
    }

    fn finite(&mut self, key: &str, x: f64) -> bool {
        if x.is_finite() {
            true
        } else {
            self.fail(key.to_string(), format!("must be a finite number, got {x}"));
            false
        }
    }

    fn positive(&mut self, key: &str, x: f64) {
        if self.finite(key, x) && x <= 0.0 {
            self.fail(key.to_string(), format!("must be > 0, got {x}"));
        }
    }

    fn non_negative(&mut self, key: &str, x: f64) {
        if self.finite(key, x) && x < 0.0 {
            self.fail(key.to_string(), format!("must be >= 0, got {x}"));
        }
    }

    fn within(&mut self, key: &str, x: f64, lo: f64, hi: f64, unit: &str) {
        if self.finite(key, x) && !(lo..=hi).contains(&x) {
            self.fail(
                key.to_string(),
                format!("must be within [{lo}, {hi}]{unit}, got {x}"),
            );
        }
    }

    fn check_all(&mut self, s: &Scenario) {
        self.check_run(s);
        self.check_vehicle(s);
        self.check_initial(s);
        self.check_reference(s);
        self.check_disturbances(s);
        self.check_noise(s);
        self.check_pedals(s);
        for (n, f) in s.fault.iter().enumerate() {
            self.check_fault(n, f, s.duration_s);
        }
        self.check_motors(s);
        self.check_sim(s);
    }

    /// `name`, `duration_s`, `settle_s`.
    fn check_run(&mut self, s: &Scenario) {
        if s.name.trim().is_empty() {
            self.fail("name".into(), "must not be empty".into());
        }
        self.positive("duration_s", s.duration_s);
        if s.duration_s.is_finite() && s.duration_s > 86_400.0 {
            self.fail(
                "duration_s".into(),
                format!("must be at most 86400 s, got {}", s.duration_s),
            );
        }
        self.non_negative("settle_s", s.settle_s);
        if s.settle_s.is_finite() && s.duration_s.is_finite() && s.settle_s >= s.duration_s {
            self.fail(
                "settle_s".into(),
                format!(
                    "must be less than duration_s ({}), got {}",
                    s.duration_s, s.settle_s
                ),
            );
        }
    }

    /// `[vehicle]`: positive, physical parameters.
    fn check_vehicle(&mut self, s: &Scenario) {
        let v = &s.vehicle;
        for (k, x) in [
            ("vehicle.wheel_inertia", v.wheel_inertia),
            ("vehicle.wheel_mass", v.wheel_mass),
            ("vehicle.body_inertia", v.body_inertia),
            ("vehicle.payload_mass", v.payload_mass),
            ("vehicle.pendulum_mass", v.pendulum_mass),
            ("vehicle.com_length", v.com_length),
            ("vehicle.track_width", v.track_width),
            ("vehicle.wheel_radius", v.wheel_radius),
        ] {
            self.positive(k, x);
        }
        self.within("vehicle.payload_mass", v.payload_mass, 0.0, 1000.0, " kg");
        self.within("vehicle.com_length", v.com_length, 0.0, 10.0, " m");
        self.within("vehicle.wheel_radius", v.wheel_radius, 0.0, 5.0, " m");
        self.within("vehicle.track_width", v.track_width, 0.0, 10.0, " m");
        self.within("vehicle.gravity", v.gravity, 0.0, 100.0, " m/s^2");
    }

    /// `[initial]`: finite, the body above the axle.
    fn check_initial(&mut self, s: &Scenario) {
        use std::f64::consts::FRAC_PI_2;
        let i = &s.initial;
        for (k, x) in [
            ("initial.heading", i.heading),
            ("initial.distance", i.distance),
            ("initial.heading_rate", i.heading_rate),
            ("initial.speed", i.speed),
            ("initial.tilt_rate", i.tilt_rate),
        ] {
            self.finite(k, x);
        }
        if self.finite("initial.tilt", i.tilt) && i.tilt.abs() >= FRAC_PI_2 {
            self.fail(
                "initial.tilt".into(),
                format!(
                    "must be within (-pi/2, pi/2) rad (the body above the axle), got {}",
                    i.tilt
                ),
            );
        }
    }

    /// `[reference]`.
    fn check_reference(&mut self, s: &Scenario) {
        let r = &s.reference;
        self.finite("reference.heading_rate", r.heading_rate);
        self.finite("reference.heading_amplitude", r.heading_amplitude);
        self.finite("reference.heading_offset", r.heading_offset);
        self.non_negative("reference.heading_frequency", r.heading_frequency);
        self.within("reference.tilt", r.tilt, -0.5, 0.5, " rad");
        if let Some(speed) = r.speed {
            self.within("reference.speed", speed, -30.0, 30.0, " m/s");
        }
    }

    /// `[[disturbance]]`.
    fn check_disturbances(&mut self, s: &Scenario) {
        for (n, d) in s.disturbance.iter().enumerate() {
            self.non_negative(&format!("disturbance[{n}].amplitude"), d.amplitude);
            self.non_negative(&format!("disturbance[{n}].frequency"), d.frequency);
            self.finite(&format!("disturbance[{n}].phase"), d.phase);
        }
    }

    /// `[noise]`.
    fn check_noise(&mut self, s: &Scenario) {
        let z = &s.noise;
        self.within("noise.ratio", z.ratio, 0.0, 1.0, "");
        for (k, x) in [
            ("noise.tilt_std", z.tilt_std),
            ("noise.tilt_rate_std", z.tilt_rate_std),
            ("noise.heading_std", z.heading_std),
            ("noise.yaw_rate_std", z.yaw_rate_std),
            ("noise.wheel_speed_std", z.wheel_speed_std),
        ] {
            self.non_negative(k, x);
        }
    }

    /// `[[pedals]]`: ranges, increasing t.
    fn check_pedals(&mut self, s: &Scenario) {
        let mut last_t = f64::NEG_INFINITY;
        for (n, p) in s.pedals.iter().enumerate() {
            let key = |k: &str| format!("pedals[{n}].{k}");
            self.non_negative(&key("t"), p.t);
            if p.t.is_finite() && p.t <= last_t {
                self.fail(
                    key("t"),
                    format!(
                        "pedal points must be in increasing t, got {} after {last_t}",
                        p.t
                    ),
                );
            }
            last_t = p.t;
            self.within(&key("accel"), p.accel, 0.0, 1.0, "");
            self.within(&key("decel"), p.decel, 0.0, 1.0, "");
            self.within(&key("seat"), p.seat, -0.2, 0.2, " m");
        }
    }

    /// `[motors]`.
    fn check_motors(&mut self, s: &Scenario) {
        let m = &s.motors;
        self.within("motors.rated_torque", m.rated_torque, 0.0, 255.0, " N m");
        self.positive("motors.rated_torque", m.rated_torque);
        self.within("motors.lag_s", m.lag_s, 0.0, 1.0, " s");
        self.positive("motors.watchdog_s", m.watchdog_s);
        self.within("motors.watchdog_s", m.watchdog_s, 0.0, 10.0, " s");
        self.within("motors.ambient_c", m.ambient_c, -20.0, 80.0, " degC");
        self.within(
            "motors.thermal_gain",
            m.thermal_gain,
            0.0,
            1.0,
            " degC/(N m)^2",
        );
        self.positive("motors.thermal_time_s", m.thermal_time_s);
    }

    /// `[sim]`: a plant rate whose period divides 1 ms, at most [`MAX_PLANT_RATE_HZ`].
    fn check_sim(&mut self, s: &Scenario) {
        let rate = s.sim.plant_rate_hz;
        if !(1000..=MAX_PLANT_RATE_HZ).contains(&rate)
            || 1_000_000_000 % rate != 0
            || 1_000_000 % (1_000_000_000 / rate) != 0
        {
            self.fail(
                "sim.plant_rate_hz".into(),
                format!(
                    "must be from 1000 to {MAX_PLANT_RATE_HZ} Hz with a period that divides 1 ms \
                     exactly (1000, 2000, 4000, 5000, 8000, 10000, ...), got {rate}"
                ),
            );
        }
    }

    /// `[[fault]]` number `n` against the run's duration.
    fn check_fault(&mut self, n: usize, f: &Fault, duration_s: f64) {
        let key = |k: &str| format!("fault[{n}].{k}");
        self.non_negative(&key("t"), f.t);
        if f.t.is_finite() && duration_s.is_finite() && f.t >= duration_s {
            self.fail(
                key("t"),
                format!(
                    "starts at {} s, at or after the end of the run ({duration_s} s)",
                    f.t
                ),
            );
        }
        self.non_negative(&key("duration"), f.duration);
        let one_frame_ok = matches!(
            f.kind,
            FaultKind::BadCrc | FaultKind::CounterJump | FaultKind::FrameDelay
        );
        if f.duration == 0.0 && !one_frame_ok {
            self.fail(
                key("duration"),
                format!("must be > 0 for {}, got 0", f.kind),
            );
        }
        let allowed = f.kind.allowed_nodes();
        match f.node {
            None if allowed.len() > 1 => self.fail(
                key("node"),
                format!(
                    "missing required key for {}: one of {}",
                    f.kind,
                    names(allowed)
                ),
            ),
            Some(node) if !allowed.contains(&node) => self.fail(
                key("node"),
                format!(
                    "{} cannot be injected on {node}: must be one of {}",
                    f.kind,
                    names(allowed)
                ),
            ),
            _ => {}
        }
        match (f.kind, f.delay_s) {
            (FaultKind::FrameDelay, None) => self.fail(
                key("delay_s"),
                "missing required key for frame_delay".into(),
            ),
            (FaultKind::FrameDelay, Some(d)) => {
                self.positive(&key("delay_s"), d);
                self.within(&key("delay_s"), d, 0.0, 1.0, " s");
            }
            (kind, Some(_)) => self.fail(
                key("delay_s"),
                format!("only frame_delay takes delay_s, not {kind}"),
            ),
            (_, None) => {}
        }
        match (f.kind, f.jump) {
            (FaultKind::CounterJump, Some(j)) if !(2..=14).contains(&j) => {
                self.fail(key("jump"), format!("must be within [2, 14], got {j}"));
            }
            (FaultKind::CounterJump, _) | (_, None) => {}
            (kind, Some(_)) => self.fail(
                key("jump"),
                format!("only counter_jump takes jump, not {kind}"),
            ),
        }
        if f.bit.is_some() && f.kind != FaultKind::MotorFault {
            self.fail(
                key("bit"),
                format!("only motor_fault takes bit, not {}", f.kind),
            );
        }
    }
}

/// The nodes' names, comma separated.
fn names(nodes: &[Node]) -> String {
    nodes
        .iter()
        .map(|n| n.name())
        .collect::<Vec<_>>()
        .join(", ")
}
