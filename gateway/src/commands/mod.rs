//! The service's commands, one function each: [`run()`] (the gateway on a vehicle) and
//! [`check()`] (the pre-flight check). They are the binary's top level: their errors are
//! `anyhow` chains, printed as one line by `main`.

mod check;
mod run;
mod run_bus;

pub use check::check;
pub use run::{run, service_core};

use std::path::Path;

use anyhow::{Result, anyhow};

use crate::config::GatewayConfig;

/// The configuration file, its DBC, the signal mapping against that DBC and the MAVLink key
/// file: everything `run` and `check` read before touching the bus.
fn load_config(path: &Path) -> Result<(GatewayConfig, wipcar_dbc::Database)> {
    let cfg = GatewayConfig::load(path)?;
    let mut db = wipcar_dbc::Database::from_path(&cfg.dbc.path)
        .map_err(|e| anyhow!("dbc.path {}: {}", cfg.dbc.path.display(), e))?;
    crate::inputs::apply_e2e(&mut db, &cfg.dbc.e2e)?;
    crate::inputs::check_mapping(&db, &cfg.dbc.mapping)?;
    crate::telemetry_tap::check_key_file(&cfg).map_err(|e| anyhow!("telemetry.key_file: {e}"))?;
    Ok((cfg, db))
}

/// The configured controller.
fn build_controller(
    cfg: &GatewayConfig,
) -> Result<Box<dyn wipcar_controller::Controller + Send>, crate::controllers::GainsError> {
    crate::controllers::build(
        cfg.controller.kind,
        cfg.controller.preset,
        &cfg.controller.gains,
        cfg.vehicle,
        cfg.limits.torque_nm,
    )
}
/// Collapses a multi-line message to one line.
pub fn one_line(s: &str) -> String {
    s.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}
