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

mod disturbances;
mod faults;
mod noise;
mod pedals;
mod references;
mod validator;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::dynamics::{State, VehicleParams};
pub use disturbances::{Disturbance, Row, disturbance_forces};
pub use faults::{Fault, FaultKind, MotorFaultBit, Node};
pub use noise::Noise;
pub use pedals::{PedalPoint, pedals_at};
pub use references::{Reference, ReferenceSample};
use validator::Validator;

/// The scenario embedded in the binary: `scenarios/paper.toml`, the paper's Sec. IV set-up.
pub const PAPER_TOML: &str = include_str!("../../../scenarios/paper.toml");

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

    /// Checks a scenario built in code (a sweep's drawn case) as a file's is checked: physical
    /// ranges and cross-key rules, with errors naming `origin` and the key; fills in each
    /// fault's implied node.
    pub fn validated(self, origin: &str) -> Result<Scenario, ScenarioError> {
        self.validate(origin)
    }

    /// Checks physical ranges and cross-key rules; fills in each fault's implied node.
    fn validate(mut self, file: &str) -> Result<Scenario, ScenarioError> {
        if let Some(e) = Validator::check(file, &self) {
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

#[cfg(test)]
mod tests;
