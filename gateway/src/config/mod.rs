//! The gateway's configuration file (TOML).
//!
//! Every section denies unknown keys, and every error names the file, the key (as a dotted path
//! such as `limits.torque_nm`) and the reason, on one line. Parsing (`serde`) catches unknown keys,
//! wrong types and missing required keys; [`GatewayConfig::validate`] then checks ranges and the
//! relations between values (for example that the arming window lies inside the fall limit).
//!
//! The commented example is `config/gateway.example.toml`; `GatewayConfig::default()` equals what
//! that file sets, so a config file only needs the keys it changes (plus `bus` and `dbc`).

//!
//! One job per file: [`sections`] (the tables and their defaults), [`mapping`] (the
//! `[dbc.mapping]` keys onto the node drivers' signal map), `validate` (ranges and relations,
//! one function per section) and the TOML error locator.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub mod mapping;
mod merge;
pub mod sections;
mod toml_error;
mod validate;

pub use merge::merge_toml;
pub use sections::{
    ArmingConfig, BusConfig, ClockConfig, ClockSource, ControlConfig, ControllerConfig,
    ControllerKind, DbcConfig, E2eSetting, LimitsConfig, LinkLossAction, LogConfig, RealtimeConfig,
    TelemetryConfig, TimeoutsConfig,
};

use toml_error::toml_error;

/// An error in a configuration file: which file, which key, and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: cannot read: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema (unknown key, wrong type, missing
    /// key).
    #[error("config {path}: key `{key}`: {reason}{}", line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The dotted key path (`.` for the document itself).
        key: String,
        /// What is wrong.
        reason: String,
        /// The line of the problem, when known.
        line: Option<usize>,
    },
    /// A value is out of range or inconsistent with another value.
    #[error("config {path}: key `{key}`: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The dotted key path.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// A `telemetry.key_file` starting with this names a systemd credential: the unit's
/// `LoadCredential=NAME:/etc/wipcar/mavlink.key` has systemd (as root) read the root-owned 0600
/// key and hand a copy to the service, which runs as a dynamic user that could not read the
/// original, in the directory `$CREDENTIALS_DIRECTORY`; `key_file =
/// "$CREDENTIALS_DIRECTORY/NAME"` reads it there (deploy/wipcar-gateway.service).
pub const CREDENTIALS_PREFIX: &str = "$CREDENTIALS_DIRECTORY/";

/// The path of the systemd credential `name` (see [`CREDENTIALS_PREFIX`]).
fn credential(name: &str, config: &Path) -> Result<PathBuf, ConfigError> {
    let bad = |reason: String| ConfigError::Invalid {
        path: config.to_path_buf(),
        key: "telemetry.key_file".into(),
        reason,
    };
    if name.is_empty() || name.contains('/') {
        return Err(bad(format!(
            "`{CREDENTIALS_PREFIX}{name}`: name one credential, e.g. {CREDENTIALS_PREFIX}mavlink.key"
        )));
    }
    match std::env::var_os("CREDENTIALS_DIRECTORY") {
        Some(dir) if !dir.is_empty() => Ok(PathBuf::from(dir).join(name)),
        _ => Err(bad(format!(
            "`{CREDENTIALS_PREFIX}{name}` names a systemd credential, but CREDENTIALS_DIRECTORY \
             is not set (run under a unit with LoadCredential={name}:/path/to/key, or give the \
             key file's path)"
        ))),
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GatewayConfig {
    /// The CAN bus.
    pub bus: BusConfig,
    /// The DBC file and the mapping of the gateway's inputs/outputs onto its names.
    pub dbc: DbcConfig,
    /// The controller and its gains.
    #[serde(default)]
    pub controller: ControllerConfig,
    /// The vehicle's geometry and model (`[vehicle]`, the scenario's keys; wheel radius and track
    /// width are used by every controller, the rest by computed torque only).
    #[serde(default)]
    pub vehicle: wipcar_controller::ModelParams,
    /// Loop timing and references.
    #[serde(default)]
    pub control: ControlConfig,
    /// Torque, slew, tilt and speed limits.
    #[serde(default)]
    pub limits: LimitsConfig,
    /// Freshness timeouts per node.
    #[serde(default)]
    pub timeouts: TimeoutsConfig,
    /// When arming is allowed and how a fault is cleared.
    #[serde(default)]
    pub arming: ArmingConfig,
    /// Telemetry endpoints (MAVLink).
    #[serde(default)]
    pub telemetry: TelemetryConfig,
    /// Where run.csv and can.log go.
    #[serde(default)]
    pub log: LogConfig,
    /// Optional real-time scheduling and locked memory.
    #[serde(default)]
    pub realtime: RealtimeConfig,
    /// Where time comes from (monotonic on a vehicle, the bus in lockstep simulation).
    #[serde(default)]
    pub clock: ClockConfig,
}

impl GatewayConfig {
    /// A configuration with every default, on the given bus and DBC.
    pub fn new(interface: &str, dbc: impl Into<PathBuf>) -> Self {
        GatewayConfig {
            bus: BusConfig {
                interface: interface.to_string(),
            },
            dbc: DbcConfig {
                path: dbc.into(),
                mapping: wipcar_drivers::nodes::SignalMap::default(),
                e2e: Default::default(),
            },
            controller: ControllerConfig::default(),
            vehicle: wipcar_controller::ModelParams::default(),
            control: ControlConfig::default(),
            limits: LimitsConfig::default(),
            timeouts: TimeoutsConfig::default(),
            arming: ArmingConfig::default(),
            telemetry: TelemetryConfig::default(),
            log: LogConfig::default(),
            realtime: RealtimeConfig::default(),
            clock: ClockConfig::default(),
        }
    }

    /// Reads, parses and validates a file; a relative `dbc.path` or `log.dir` is made relative
    /// to the file's directory.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg = Self::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        if cfg.dbc.path.is_relative() {
            cfg.dbc.path = base.join(&cfg.dbc.path);
        }
        if let Some(dir) = cfg.log.dir.as_mut()
            && dir.is_relative()
        {
            *dir = base.join(&*dir);
        }
        if let Some(f) = cfg.telemetry.params_file.as_mut()
            && f.is_relative()
        {
            *f = base.join(&*f);
        }
        if let Some(f) = cfg.telemetry.key_file.as_mut() {
            if let Some(name) = f.to_str().and_then(|s| s.strip_prefix(CREDENTIALS_PREFIX)) {
                *f = credential(name, path)?;
            } else if f.is_relative() {
                *f = base.join(&*f);
            }
        }
        Ok(cfg)
    }

    /// Parses and validates TOML text; `path` only names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let de = toml::Deserializer::parse(text).map_err(|e| toml_error(path, text, &e, "."))?;
        Self::deserialize_checked(de, text, path)
    }

    /// Checks a partial configuration (a demo's `--config`) against the schema, alone:
    /// `bus.interface` and `dbc.path`, which such a file does not set, get placeholders in the
    /// parsed document (not in the text, where a second `[dbc]` would clash with the file's
    /// own), so unknown keys, wrong types and ranges are reported with the file's own line
    /// numbers. The configuration it parses holds those placeholders, so it is not returned.
    pub fn check_partial(text: &str, path: &Path) -> Result<(), ConfigError> {
        use std::borrow::Cow;
        use toml::Spanned;
        use toml::de::{DeTable, DeValue};
        let mut doc = DeTable::parse(text).map_err(|e| toml_error(path, text, &e, "."))?;
        let key = |k: &'static str| Spanned::new(0..0, Cow::Borrowed(k));
        for (table, field, value) in [("bus", "interface", "inproc"), ("dbc", "path", "demo.dbc")] {
            let t = doc
                .get_mut()
                .entry(key(table))
                .or_insert_with(|| Spanned::new(0..0, DeValue::Table(DeTable::new())));
            // A `bus` or `dbc` that is not a table is left for the schema to refuse.
            if let DeValue::Table(t) = t.get_mut() {
                t.entry(key(field))
                    .or_insert_with(|| Spanned::new(0..0, DeValue::String(Cow::Borrowed(value))));
            }
        }
        Self::deserialize_checked(toml::Deserializer::from(doc), text, path).map(|_| ())
    }

    fn deserialize_checked(
        de: toml::Deserializer<'_>,
        text: &str,
        path: &Path,
    ) -> Result<Self, ConfigError> {
        let cfg: GatewayConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            toml_error(path, text, e.inner(), &key)
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// The nominal control period.
    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(1.0 / self.control.rate_hz)
    }
}

#[cfg(test)]
mod tests;
