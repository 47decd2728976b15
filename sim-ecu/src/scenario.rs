//! Scenario files: the TOML format of `shared/notes/interfaces.md`, parsed with serde (unknown keys
//! are errors) and checked for physical ranges.
//!
//! Every error names the file, the key and the reason, e.g.
//! `scenarios/x.toml: vehicle.payload_mass: must be > 0, got -3`; nothing is returned on a bad
//! file, so nothing can start on one.
//!
//! Required keys: `name` and `duration_s`; in each `[[disturbance]]` `row`, `amplitude` and
//! `frequency`; in each `[[pedals]]` `t`; in each `[[fault]]` `t`, `kind` and `duration` (and
//! `node` where the kind does not imply it, `delay_s` for `frame_delay`). Everything else has the
//! defaults documented on each field (the paper's values where the paper gives one).
//!
//! Beyond the interfaces note (extensions, all optional): `[reference] speed`, `[noise]` absolute
//! standard deviations per signal, `[[pedals]]` seat position and switches, `[[fault]]` `delay_s`,
//! `jump` and `bit`, `[motors]` (the wheel-motor ECUs' rating, lag, watchdog and thermal model)
//! and `[sim]` (the plant's integration rate).

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::dynamics::{State, VehicleParams};

/// The scenario embedded in the binary: `scenarios/paper.toml`, the paper's Sec. IV set-up.
pub const PAPER_TOML: &str = include_str!("../../scenarios/paper.toml");

/// A scenario file could not be used. Displays as `FILE: KEY: REASON` (plus the line where the
/// parser knows it).
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Read {
        /// The file, as given.
        file: String,
        /// The operating system's reason.
        reason: String,
    },
    /// The file is not valid TOML, has an unknown or missing key, or a value of the wrong type or
    /// out of its physical range.
    #[error("{file}: {key}: {reason}{}", line_suffix(*.line))]
    Invalid {
        /// The file, as given.
        file: String,
        /// The dotted key (`vehicle.payload_mass`, `fault[1].kind`); `(document)` for syntax
        /// errors that belong to no key.
        key: String,
        /// What is wrong.
        reason: String,
        /// 1-based line in the file, when the parser knows it.
        line: Option<usize>,
    },
}

fn line_suffix(line: Option<usize>) -> String {
    line.map(|l| format!(" (line {l})")).unwrap_or_default()
}

impl ScenarioError {
    /// The dotted key the error is about (`None` for read errors).
    pub fn key(&self) -> Option<&str> {
        match self {
            ScenarioError::Read { .. } => None,
            ScenarioError::Invalid { key, .. } => Some(key),
        }
    }
}

/// One scenario: vehicle, initial state, references, disturbances, noise, pedal profile, faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, reported in summaries (required).
    pub name: String,
    /// Length of the run, s (required, > 0).
    pub duration_s: f64,
    /// Seed of every random draw (noise); default 1.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Metrics are taken over `t >= settle_s`; default 5 s, must be < `duration_s`.
    #[serde(default = "default_settle")]
    pub settle_s: f64,
    /// The vehicle's physical parameters (`[vehicle]`; the paper's values by default).
    #[serde(default)]
    pub vehicle: VehicleParams,
    /// zeta(0) and zeta_dot(0) (`[initial]`; every key defaults to 0).
    #[serde(default, deserialize_with = "de_initial")]
    pub initial: State,
    /// The references (`[reference]`).
    #[serde(default)]
    pub reference: Reference,
    /// Sinusoidal disturbances on the rows of the dynamics (`[[disturbance]]`).
    #[serde(default)]
    pub disturbance: Vec<Disturbance>,
    /// Measurement noise (`[noise]`; none by default).
    #[serde(default)]
    pub noise: Noise,
    /// The pedal profile (`[[pedals]]`), in increasing `t`.
    #[serde(default)]
    pub pedals: Vec<PedalPoint>,
    /// Faults the simulated vehicle injects (`[[fault]]`).
    #[serde(default)]
    pub fault: Vec<Fault>,
    /// The wheel-motor ECUs (`[motors]`).
    #[serde(default)]
    pub motors: MotorConfig,
    /// Simulation settings (`[sim]`).
    #[serde(default)]
    pub sim: SimConfig,
}

fn default_seed() -> u64 {
    1
}
fn default_settle() -> f64 {
    5.0
}

/// `[initial]` as written in the file: same keys as [`State`], each defaulting to 0, unknown keys
/// refused.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct InitialKeys {
    heading: f64,
    distance: f64,
    tilt: f64,
    heading_rate: f64,
    speed: f64,
    tilt_rate: f64,
}

fn de_initial<'de, D: serde::Deserializer<'de>>(d: D) -> Result<State, D::Error> {
    let k = InitialKeys::deserialize(d)?;
    Ok(State {
        heading: k.heading,
        distance: k.distance,
        tilt: k.tilt,
        heading_rate: k.heading_rate,
        speed: k.speed,
        tilt_rate: k.tilt_rate,
    })
}

/// The references: theta_d(t) = heading_rate t + heading_amplitude sin(heading_frequency t)
/// (+ `heading_offset`), alpha_d = tilt (constant).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reference {
    /// Constant heading rate of the reference, rad/s (paper: 0.2).
    pub heading_rate: f64,
    /// Amplitude of the sinusoidal part of the heading reference, rad.
    pub heading_amplitude: f64,
    /// Angular frequency of the sinusoidal part, rad/s (>= 0).
    pub heading_frequency: f64,
    /// theta_d(0), rad (extension; default 0).
    pub heading_offset: f64,
    /// alpha_d, rad (paper: 0).
    pub tilt: f64,
    /// Forward speed reference, m/s (extension). Absent: the paper's setting, the velocity is
    /// internal dynamics (or the pedals set it, through the gateway's outer loop).
    pub speed: Option<f64>,
}

impl Default for Reference {
    fn default() -> Self {
        Reference {
            heading_rate: 0.0,
            heading_amplitude: 0.0,
            heading_frequency: 0.0,
            heading_offset: 0.0,
            tilt: 0.0,
            speed: None,
        }
    }
}

impl Reference {
    /// theta_d(t), rad (not wrapped).
    pub fn heading(&self, t: f64) -> f64 {
        self.heading_offset
            + self.heading_rate * t
            + self.heading_amplitude * (self.heading_frequency * t).sin()
    }

    /// d theta_d / dt, rad/s.
    pub fn heading_dot(&self, t: f64) -> f64 {
        self.heading_rate
            + self.heading_amplitude * self.heading_frequency * (self.heading_frequency * t).cos()
    }

    /// d^2 theta_d / dt^2, rad/s^2.
    pub fn heading_ddot(&self, t: f64) -> f64 {
        -self.heading_amplitude
            * self.heading_frequency
            * self.heading_frequency
            * (self.heading_frequency * t).sin()
    }

    /// alpha_d(t), rad (constant).
    pub fn tilt_at(&self, _t: f64) -> f64 {
        self.tilt
    }

    /// d alpha_d / dt (0: the tilt reference is constant).
    pub fn tilt_dot(&self, _t: f64) -> f64 {
        0.0
    }

    /// d^2 alpha_d / dt^2 (0).
    pub fn tilt_ddot(&self, _t: f64) -> f64 {
        0.0
    }
}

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

/// Measurement noise: zero-mean Gaussian, independent per signal and sample, with standard
/// deviation `sqrt((ratio * |x|)^2 + std^2)` for a true value x (`ratio` is the paper's
/// noise-to-signal ratio, the `*_std` keys an absolute floor per signal).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Noise-to-signal ratio on every measured state, 0..1 (paper: 0.05).
    pub ratio: f64,
    /// Absolute noise on the tilt, rad.
    pub tilt_std: f64,
    /// Absolute noise on the tilt rate, rad/s.
    pub tilt_rate_std: f64,
    /// Absolute noise on the heading, rad.
    pub heading_std: f64,
    /// Absolute noise on the yaw rate, rad/s.
    pub yaw_rate_std: f64,
    /// Absolute noise on each wheel speed, rad/s.
    pub wheel_speed_std: f64,
}

impl Noise {
    /// The standard deviation for a true value `x` with absolute floor `floor`.
    pub fn std_dev(&self, x: f64, floor: f64) -> f64 {
        ((self.ratio * x).powi(2) + floor * floor).sqrt()
    }

    /// True when no noise at all is configured.
    pub fn is_zero(&self) -> bool {
        self.ratio == 0.0
            && self.tilt_std == 0.0
            && self.tilt_rate_std == 0.0
            && self.heading_std == 0.0
            && self.yaw_rate_std == 0.0
            && self.wheel_speed_std == 0.0
    }
}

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
/// `profile` must be sorted by `t`, which [`Scenario`] validation guarantees.
pub fn pedals_at(profile: &[PedalPoint], t: f64) -> PedalPoint {
    let n = profile.partition_point(|p| p.t <= t);
    if n == 0 {
        PedalPoint::IDLE
    } else {
        profile[n - 1]
    }
}

/// The kinds of fault the simulated vehicle injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The IMU sends nothing (IMU_TILT and IMU_YAW).
    ImuSilence,
    /// A wheel-motor ECU sends no status (the motor itself keeps working).
    WheelSilence,
    /// The node's frames carry a wrong CHECKSUM.
    BadCrc,
    /// The node's COUNTER advances by `jump` instead of 1 on each frame in the window.
    CounterJump,
    /// The IMU's values freeze at their value at `t`; counter and CRC stay valid.
    StuckImu,
    /// A wheel motor reports a fault bit and MOTOR_STATE FAULT and applies no torque.
    MotorFault,
    /// The node's frames are held back by `delay_s`.
    FrameDelay,
}

impl FaultKind {
    /// The name used in scenario files and summaries.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::ImuSilence => "imu_silence",
            FaultKind::WheelSilence => "wheel_silence",
            FaultKind::BadCrc => "bad_crc",
            FaultKind::CounterJump => "counter_jump",
            FaultKind::StuckImu => "stuck_imu",
            FaultKind::MotorFault => "motor_fault",
            FaultKind::FrameDelay => "frame_delay",
        }
    }

    /// The nodes this kind can be injected on.
    pub fn allowed_nodes(self) -> &'static [Node] {
        match self {
            FaultKind::ImuSilence | FaultKind::StuckImu => &[Node::Imu],
            FaultKind::WheelSilence | FaultKind::MotorFault => &[Node::WheelLeft, Node::WheelRight],
            FaultKind::BadCrc | FaultKind::CounterJump | FaultKind::FrameDelay => &Node::ALL,
        }
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An emulated node of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Node {
    /// The IMU (IMU_TILT, IMU_YAW).
    Imu,
    /// The left wheel-motor ECU (WHEEL_L_STATUS).
    WheelLeft,
    /// The right wheel-motor ECU (WHEEL_R_STATUS).
    WheelRight,
    /// The pedal node (PEDALS).
    Pedals,
}

impl Node {
    /// Every node.
    pub const ALL: [Node; 4] = [Node::Imu, Node::WheelLeft, Node::WheelRight, Node::Pedals];

    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Node::Imu => "imu",
            Node::WheelLeft => "wheel_left",
            Node::WheelRight => "wheel_right",
            Node::Pedals => "pedals",
        }
    }
}

impl fmt::Display for Node {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Which fault bit a `motor_fault` sets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorFaultBit {
    /// FAULT_OVERCURRENT (the default).
    #[default]
    Overcurrent,
    /// FAULT_OVERTEMP.
    Overtemp,
    /// FAULT_ENCODER.
    Encoder,
}

/// One injected fault, active on `[t, t + duration)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Start, s (required).
    pub t: f64,
    /// What happens (required).
    pub kind: FaultKind,
    /// How long, s (required, >= 0). With 0, `bad_crc`, `counter_jump` and `frame_delay` hit
    /// exactly one frame (the first one due at or after `t`); the other kinds need > 0.
    pub duration: f64,
    /// The node it hits. Required, except for `imu_silence` and `stuck_imu` (always the IMU);
    /// filled in by validation.
    #[serde(default)]
    pub node: Option<Node>,
    /// `frame_delay` only (required there): how long each frame is held back, s (> 0, <= 1).
    #[serde(default)]
    pub delay_s: Option<f64>,
    /// `counter_jump` only: the COUNTER step on each frame in the window, 2..=14 (default 4).
    #[serde(default)]
    pub jump: Option<u8>,
    /// `motor_fault` only: the fault bit set (default overcurrent).
    #[serde(default)]
    pub bit: Option<MotorFaultBit>,
}

impl Fault {
    /// The node (always set on a validated scenario).
    pub fn node(&self) -> Node {
        self.node.unwrap_or(Node::Imu)
    }

    /// End of the window, s.
    pub fn end(&self) -> f64 {
        self.t + self.duration
    }

    /// True when t is inside `[t, t + duration)`.
    pub fn active(&self, t: f64) -> bool {
        t >= self.t && t < self.end()
    }
}

/// The wheel-motor ECUs' characteristics (`[motors]`, an extension of the interfaces note).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorConfig {
    /// Rated torque: commands saturate at +-this, N m (default 200; at most 255, the largest
    /// MEAS_TORQUE the status frame can report).
    pub rated_torque: f64,
    /// Time constant of the first-order torque lag, s (default 0.005; 0 = none).
    pub lag_s: f64,
    /// A motor that receives no valid command for this long turns its torque off and reports
    /// WATCHDOG + FAULT_WATCHDOG, s (default 0.02 = 10 command cycles).
    pub watchdog_s: f64,
    /// Ambient and initial winding temperature, degC (default 25).
    pub ambient_c: f64,
    /// Steady-state temperature rise per (N m)^2 of applied torque, degC (default 0.0005:
    /// +20 degC at 200 N m).
    pub thermal_gain: f64,
    /// Thermal time constant, s (default 60).
    pub thermal_time_s: f64,
}

impl Default for MotorConfig {
    fn default() -> Self {
        MotorConfig {
            rated_torque: 200.0,
            lag_s: 0.005,
            watchdog_s: 0.02,
            ambient_c: 25.0,
            thermal_gain: 0.0005,
            thermal_time_s: 60.0,
        }
    }
}

/// Simulation settings (`[sim]`, an extension of the interfaces note).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The plant's fixed RK4 rate, Hz (default 1000). Its period must divide 1 ms exactly (1000,
    /// 2000, 4000, 5000, 8000, 10000, ... Hz) so every bus slot falls on a plant step.
    pub plant_rate_hz: u32,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            plant_rate_hz: 1000,
        }
    }
}

impl SimConfig {
    /// The plant period in nanoseconds (at least 1: a rate above 1 GHz in a `SimConfig` built
    /// in code, which file validation refuses, must not become a zero step).
    pub fn plant_step_ns(&self) -> u64 {
        (1_000_000_000 / u64::from(self.plant_rate_hz.max(1))).max(1)
    }
}

impl Scenario {
    /// Reads and validates a scenario file. The error names the file as given.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Read {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        Scenario::from_toml(&text, &file)
    }

    /// Parses and validates scenario text; `file` is the name errors carry.
    pub fn from_toml(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let de = toml::Deserializer::parse(text).map_err(|e| toml_error(file, text, "", &e))?;
        let scenario: Scenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            toml_error(file, text, &path, e.inner())
        })?;
        scenario.validate(file)
    }

    /// The paper's scenario (`scenarios/paper.toml`, embedded at build time).
    pub fn paper() -> Result<Scenario, ScenarioError> {
        Scenario::from_toml(PAPER_TOML, "scenarios/paper.toml")
    }

    /// The reference heading, tilt and their derivatives at time t: see [`Reference`].
    pub fn reference_at(&self, t: f64) -> ReferenceSample {
        let r = &self.reference;
        ReferenceSample {
            heading: r.heading(t),
            heading_dot: r.heading_dot(t),
            heading_ddot: r.heading_ddot(t),
            tilt: r.tilt_at(t),
            tilt_dot: r.tilt_dot(t),
            tilt_ddot: r.tilt_ddot(t),
        }
    }

    /// The disturbances' generalised forces at time t: [heading N m, forward N, tilt N m].
    pub fn disturbance_at(&self, t: f64) -> [f64; 3] {
        disturbance_forces(&self.disturbance, t)
    }

    /// The pedal point in force at time t.
    pub fn pedals_at(&self, t: f64) -> PedalPoint {
        pedals_at(&self.pedals, t)
    }

    /// Checks physical ranges and cross-key rules; fills in each fault's implied node.
    fn validate(mut self, file: &str) -> Result<Scenario, ScenarioError> {
        let mut v = Validator { file, errors: None };
        v.check_all(&self);
        if let Some(e) = v.errors {
            return Err(e);
        }
        for f in &mut self.fault {
            if f.node.is_none() {
                f.node = f.kind.allowed_nodes().first().copied();
            }
        }
        Ok(self)
    }
}

/// The references and their derivatives at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReferenceSample {
    /// theta_d, rad.
    pub heading: f64,
    /// theta_d dot, rad/s.
    pub heading_dot: f64,
    /// theta_d ddot, rad/s^2.
    pub heading_ddot: f64,
    /// alpha_d, rad.
    pub tilt: f64,
    /// alpha_d dot, rad/s.
    pub tilt_dot: f64,
    /// alpha_d ddot, rad/s^2.
    pub tilt_ddot: f64,
}

/// Turns a toml / serde error into one that names the key and the line.
fn toml_error(file: &str, text: &str, path: &str, e: &toml::de::Error) -> ScenarioError {
    let message = e.message().trim().to_string();
    let line = e
        .span()
        .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
    let path = if path == "." { "" } else { path };
    // serde reports a missing or unknown key at its table: append the key's name itself.
    let named = ["missing field `", "unknown field `"]
        .iter()
        .find_map(|p| message.strip_prefix(p))
        .and_then(|rest| rest.split('`').next());
    let key = match named {
        Some(name) if !path.ends_with(name) => {
            if path.is_empty() {
                name.to_string()
            } else {
                format!("{path}.{name}")
            }
        }
        _ if path.is_empty() => "(document)".to_string(),
        _ => path.to_string(),
    };
    let reason = message
        .replace("missing field", "missing required key")
        .replace("unknown field", "unknown key");
    ScenarioError::Invalid {
        file: file.to_string(),
        key,
        reason,
        line,
    }
}

struct Validator<'a> {
    file: &'a str,
    errors: Option<ScenarioError>,
}

impl Validator<'_> {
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
        use std::f64::consts::FRAC_PI_2;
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

        let r = &s.reference;
        self.finite("reference.heading_rate", r.heading_rate);
        self.finite("reference.heading_amplitude", r.heading_amplitude);
        self.finite("reference.heading_offset", r.heading_offset);
        self.non_negative("reference.heading_frequency", r.heading_frequency);
        self.within("reference.tilt", r.tilt, -0.5, 0.5, " rad");
        if let Some(speed) = r.speed {
            self.within("reference.speed", speed, -30.0, 30.0, " m/s");
        }

        for (n, d) in s.disturbance.iter().enumerate() {
            self.non_negative(&format!("disturbance[{n}].amplitude"), d.amplitude);
            self.non_negative(&format!("disturbance[{n}].frequency"), d.frequency);
            self.finite(&format!("disturbance[{n}].phase"), d.phase);
        }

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

        for (n, f) in s.fault.iter().enumerate() {
            self.check_fault(n, f, s.duration_s);
        }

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

        let rate = s.sim.plant_rate_hz;
        if rate < 1000 || 1_000_000_000 % rate != 0 || 1_000_000 % (1_000_000_000 / rate) != 0 {
            self.fail(
                "sim.plant_rate_hz".into(),
                format!(
                    "must be >= 1000 Hz with a period that divides 1 ms exactly \
                     (1000, 2000, 4000, 5000, 8000, 10000, ...), got {rate}"
                ),
            );
        }
    }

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

fn names(nodes: &[Node]) -> String {
    nodes
        .iter()
        .map(|n| n.name())
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn reference_derivatives_agree_with_finite_differences() {
        let r = Reference {
            heading_rate: 0.2,
            heading_amplitude: 0.3,
            heading_frequency: 1.5,
            heading_offset: 0.1,
            tilt: 0.0,
            speed: None,
        };
        let h = 1e-5;
        for t in [0.0, 0.7, 3.3, 12.0] {
            let fd = (r.heading(t + h) - r.heading(t - h)) / (2.0 * h);
            assert!((fd - r.heading_dot(t)).abs() < 1e-8, "t={t}");
            let fd2 = (r.heading_dot(t + h) - r.heading_dot(t - h)) / (2.0 * h);
            assert!((fd2 - r.heading_ddot(t)).abs() < 1e-7, "t={t}");
        }
        assert!((r.heading(0.0) - 0.1).abs() < 1e-15);
    }

    #[test]
    fn disturbances_sum_per_row() {
        let d = [
            Disturbance {
                row: Row::Heading,
                amplitude: 1.0,
                frequency: 1.0,
                phase: 0.0,
            },
            Disturbance {
                row: Row::Forward,
                amplitude: 2.0,
                frequency: 1.0,
                phase: std::f64::consts::FRAC_PI_2,
            },
            Disturbance {
                row: Row::Forward,
                amplitude: 1.0,
                frequency: 0.0,
                phase: std::f64::consts::FRAC_PI_2,
            },
        ];
        let f = disturbance_forces(&d, 0.5);
        assert!((f[0] - 0.5f64.sin()).abs() < 1e-15);
        assert!((f[1] - (2.0 * 0.5f64.cos() + 1.0)).abs() < 1e-12);
        assert_eq!(f[2], 0.0);
    }

    #[test]
    fn pedals_hold_their_value_until_the_next_point() {
        let p = |t, accel| PedalPoint {
            t,
            accel,
            ..PedalPoint::IDLE
        };
        let profile = [p(1.0, 0.3), p(2.0, 0.0)];
        assert_eq!(pedals_at(&profile, 0.5), PedalPoint::IDLE);
        assert_eq!(pedals_at(&profile, 1.0).accel, 0.3);
        assert_eq!(pedals_at(&profile, 1.99).accel, 0.3);
        assert_eq!(pedals_at(&profile, 2.0).accel, 0.0);
        assert_eq!(pedals_at(&[], 5.0), PedalPoint::IDLE);
    }

    #[test]
    fn fault_window_is_half_open() {
        let f = Fault {
            t: 1.0,
            kind: FaultKind::ImuSilence,
            duration: 0.5,
            node: None,
            delay_s: None,
            jump: None,
            bit: None,
        };
        assert!(!f.active(0.999));
        assert!(f.active(1.0));
        assert!(f.active(1.499));
        assert!(!f.active(1.5));
        assert_eq!(f.node(), Node::Imu);
    }
}
