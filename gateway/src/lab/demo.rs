//! What every demo mode shares: the built-in scenario and DBC, the gateway configuration a
//! scenario implies (and a `--config` file laid over it), the core's references for a scenario,
//! and the figures drawn from run.csv. The modes: [`super::lockstep_demo`] (virtual time, lock step)
//! and [`super::live_demo`] (real time, in-process or two processes).

use std::path::{Path, PathBuf};

use wipcar_controller::ControllerKind;
use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;

use crate::commands::one_line;
use crate::config::{ConfigError, GatewayConfig};
use crate::control_cycle::{ControlCore, CoreOptions, HeadingRef, SpeedSource};

/// The paper's scenario, built in (so `demo` runs from any directory).
pub const PAPER_SCENARIO: &str = wipcar_sim_ecu::scenario::PAPER_TOML;
/// The team's DBC, built in (the demo's default; `--dbc` would override it).
pub const WIPCAR_DBC: &str = include_str!("../../../dbc/wipcar.dbc");

/// A demo could not run: bad input or an I/O failure, with a one-line reason.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The scenario file is missing or malformed.
    #[error("{0}")]
    Scenario(String),
    /// The DBC is missing, malformed or lacks what the gateway needs.
    #[error("{0}")]
    Dbc(String),
    /// The gateway could not be configured.
    #[error("{0}")]
    Config(String),
    /// Writing an output failed.
    #[error("{path}: {reason}")]
    Output {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The simulated vehicle or the bus failed.
    #[error("run: {0}")]
    Run(String),
}

/// Loads a scenario file, or the built-in paper scenario.
pub fn load_scenario(path: Option<&Path>) -> Result<Scenario, DemoError> {
    match path {
        Some(p) => {
            Scenario::from_path(p).map_err(|e| DemoError::Scenario(one_line(&e.to_string())))
        }
        None => Scenario::from_toml(PAPER_SCENARIO, "scenarios/paper.toml (built in)")
            .map_err(|e| DemoError::Scenario(one_line(&e.to_string()))),
    }
}

/// Loads a DBC file, or the built-in wipcar.dbc.
pub fn load_dbc(path: Option<&Path>) -> Result<Database, DemoError> {
    match path {
        Some(p) => Database::from_path(p).map_err(|e| DemoError::Dbc(one_line(&e.to_string()))),
        None => Database::from_str_with_origin(WIPCAR_DBC, "dbc/wipcar.dbc (built in)")
            .map_err(|e| DemoError::Dbc(one_line(&e.to_string()))),
    }
}

/// The gateway configuration for a scenario: defaults, auto-arm (nobody presses the arm
/// switch in a simulation), the scenario's vehicle as the model, the motors' rating as the
/// torque limit.
pub fn demo_config(scenario: &Scenario, bus: &str, controller: ControllerKind) -> GatewayConfig {
    let mut cfg = GatewayConfig::new(bus, "dbc/wipcar.dbc");
    cfg.arming.auto_arm = true;
    cfg.controller.kind = controller;
    cfg.vehicle = super::model_params(&scenario.vehicle);
    cfg.limits.torque_nm = cfg.limits.torque_nm.min(scenario.motors.rated_torque);
    cfg.telemetry.mavlink.clear();
    // Real-time demos ask for SCHED_FIFO for the control thread (best effort: without the
    // permission the thread runs at normal priority, with a warning).
    cfg.realtime.fifo_priority = Some(10);
    cfg
}

/// Keys of the gateway configuration that a demo's `--config` file may not set, because the
/// command line or the scenario sets them (or the demo does not use them), with the reason.
const OVERLAY_REFUSED: &[(&str, &str)] = &[
    ("bus", "the demo's bus is set by --bus"),
    ("dbc.path", "the demo's DBC is set by --dbc"),
    ("vehicle", "the demo's vehicle model comes from --scenario"),
    ("log", "the demo writes its files to --out"),
    (
        "clock",
        "the demo's clock is set by --clock (lockstep, the default, or wall)",
    ),
    (
        "controller.kind",
        "the demo's controller is set by --controller",
    ),
    (
        "telemetry.mavlink",
        "the demo's MAVLink endpoints are set by --mavlink",
    ),
    (
        "control.heading_ref_rad",
        "the demo's references come from --scenario",
    ),
    (
        "control.heading_ref_rate",
        "the demo's references come from --scenario",
    ),
    (
        "control.status_period_s",
        "the demo prints its status once a second",
    ),
];

/// Overlays a gateway configuration file on a demo's configuration (`demo --config FILE`):
/// the file holds only the keys it changes, in the sections of the gateway's config file
/// (`[timeouts]`, `[control]`, `[limits]`, `[arming]`, `[controller]` gains and speed loop,
/// `[telemetry]`, `[realtime]`, and `[dbc.mapping]` / `[dbc.e2e]` for a DBC of another
/// layout, which the in-process simulated vehicle then speaks too); every other value stays the demo's. Keys the command line or
/// the scenario sets (see `OVERLAY_REFUSED`) are refused. Errors name the file, the key and,
/// where known, the line. Returns `key = value` for every value the file set, sorted by key.
pub fn overlay_config(cfg: &mut GatewayConfig, path: &Path) -> Result<Vec<String>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let parse_err = |key: &str, e: &toml::de::Error, text: &str| ConfigError::Parse {
        path: path.to_path_buf(),
        key: key.to_string(),
        reason: one_line(e.message()),
        line: e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1),
    };
    let over: toml::Table = text.parse().map_err(|e| parse_err(".", &e, &text))?;
    let mut keys = Vec::new();
    leaf_keys(&over, "", &mut keys);
    for (key, _) in &keys {
        if let Some((refused, why)) = OVERLAY_REFUSED
            .iter()
            .find(|(r, _)| key == r || key.starts_with(&format!("{r}.")))
        {
            return Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                key: key.clone(),
                reason: format!("`{refused}` cannot be set by the demo's --config: {why}"),
            });
        }
    }
    // The file against the schema, alone (unknown keys, wrong types, ranges: with the file's own
    // line numbers) ...
    GatewayConfig::check_partial(&text, path)?;
    // ... then laid over the demo's values, table by table, and the result validated as a whole.
    let mut base = toml::Table::try_from(&*cfg).map_err(|e| ConfigError::Invalid {
        path: path.to_path_buf(),
        key: ".".to_string(),
        reason: format!("the demo's configuration does not serialise: {e}"),
    })?;
    crate::config::merge_toml(&mut base, &over);
    let merged: GatewayConfig = serde_path_to_error::deserialize(toml::Value::Table(base))
        .map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            key: e.path().to_string(),
            reason: one_line(&e.inner().to_string()),
            line: None,
        })?;
    merged.validate(path)?;
    *cfg = merged;
    Ok(keys
        .into_iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect())
}

/// The dotted path and value of every non-table value of `t` (arrays count as values).
fn leaf_keys(t: &toml::Table, prefix: &str, out: &mut Vec<(String, String)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => leaf_keys(sub, &key, out),
            _ => out.push((key, v.to_string())),
        }
    }
}

/// The core's references for a scenario: its heading reference; its speed reference if it
/// has one, the pedals if it has a pedal profile, else no outer loop (the paper's setting).
pub fn demo_core_options(scenario: &Scenario, cfg: &GatewayConfig) -> CoreOptions {
    let r = &scenario.reference;
    let speed_source = if let Some(v) = r.speed {
        SpeedSource::Fixed(v)
    } else if !scenario.pedals.is_empty() {
        SpeedSource::Pedals
    } else {
        SpeedSource::Off { tilt_ref: r.tilt }
    };
    CoreOptions {
        speed_source,
        heading_ref: HeadingRef {
            offset: r.heading_offset,
            rate: r.heading_rate,
            amplitude: r.heading_amplitude,
            frequency: r.heading_frequency,
            from_arming: false,
        },
        wheel_radius: cfg.vehicle.wheel_radius,
        speed_loop: cfg.controller.speed_loop,
        ref_time_from_arming: false,
    }
}

/// The core for a configuration.
pub fn build_core(
    cfg: &GatewayConfig,
    db: &Database,
    opts: CoreOptions,
) -> Result<ControlCore, DemoError> {
    let ctrl = crate::controllers::build(
        cfg.controller.kind,
        cfg.controller.preset,
        &cfg.controller.gains,
        cfg.vehicle,
        cfg.limits.torque_nm,
    )
    .map_err(|e| DemoError::Config(e.to_string()))?;
    ControlCore::new(cfg, db, ctrl, opts).map_err(|e| DemoError::Dbc(e.to_string()))
}

/// Draws the four figures from run.csv with the simulator's plot functions.
pub fn figures(dir: &Path, label: &str) -> Result<Vec<PathBuf>, DemoError> {
    use super::plot;
    let csv = dir.join("run.csv");
    let series = plot::RunSeries::from_csv(label, &csv).map_err(|e| DemoError::Output {
        path: csv.clone(),
        reason: e.to_string(),
    })?;
    plot::paper_figures(dir, &[series]).map_err(|e| DemoError::Output {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })
}
