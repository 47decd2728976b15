//! Builds the configured controller: `[controller] kind` and `[controller.gains]` merged over the
//! controller crate's defaults (so a config file names only the gains it changes, and a key the
//! controller does not know is an error naming it), the geometry and model from `[vehicle]`,
//! and the torque limit from `[limits]`.

use wipcar_controller::{
    ComputedTorque, ComputedTorqueConfig, Controller, ControllerKind, ModelParams, NeuralAdaptive,
    NeuralAdaptiveConfig, Pd, PdConfig,
};

/// The gains table does not fit the controller.
#[derive(Debug, thiserror::Error)]
#[error("controller.gains{key}: {reason}")]
pub struct GainsError {
    /// Dotted key below `controller.gains` (empty for the table itself).
    pub key: String,
    /// Why.
    pub reason: String,
}

fn with_gains<T>(default: &T, gains: &toml::Table) -> Result<T, GainsError>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let mut v = toml::Table::try_from(default).map_err(|e| GainsError {
        key: String::new(),
        reason: e.to_string(),
    })?;
    crate::config::merge_toml(&mut v, gains);
    let text = toml::to_string(&v).map_err(|e| GainsError {
        key: String::new(),
        reason: e.to_string(),
    })?;
    let de = toml::Deserializer::parse(&text).map_err(|e| GainsError {
        key: String::new(),
        reason: e.message().to_string(),
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| GainsError {
        key: format!(".{}", e.path()),
        reason: e.inner().message().to_string(),
    })
}

/// Builds `kind` with `gains` over its defaults, for the vehicle `model`, clamped at
/// `torque_limit` per wheel.
pub fn build(
    kind: ControllerKind,
    gains: &toml::Table,
    model: ModelParams,
    torque_limit: f64,
) -> Result<Box<dyn Controller + Send>, GainsError> {
    let bad = |e: wipcar_controller::ConfigError| GainsError {
        key: String::new(),
        reason: e.to_string(),
    };
    Ok(match kind {
        ControllerKind::NeuralAdaptive => {
            let mut c = with_gains(&NeuralAdaptiveConfig::default(), gains)?;
            c.geometry = model.geometry();
            c.torque_limit = torque_limit;
            Box::new(NeuralAdaptive::new(c).map_err(bad)?)
        }
        ControllerKind::Pd => {
            let mut c = with_gains(&PdConfig::default(), gains)?;
            c.geometry = model.geometry();
            c.torque_limit = torque_limit;
            Box::new(Pd::new(c).map_err(bad)?)
        }
        ControllerKind::ComputedTorque => {
            let mut c = with_gains(&ComputedTorqueConfig::default(), gains)?;
            c.model = model;
            c.torque_limit = torque_limit;
            Box::new(ComputedTorque::new(c).map_err(bad)?)
        }
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn gains_override_defaults_and_unknown_keys_are_named() {
        let gains: toml::Table = toml::from_str("heading_kp = 150.0").unwrap();
        let c = build(ControllerKind::Pd, &gains, ModelParams::default(), 100.0).unwrap();
        assert_eq!(c.name(), "pd");
        let gains: toml::Table = toml::from_str("heading_kpp = 150.0").unwrap();
        let err = build(ControllerKind::Pd, &gains, ModelParams::default(), 100.0)
            .err()
            .unwrap()
            .to_string();
        assert!(err.starts_with("controller.gains"), "{err}");
        assert!(err.contains("heading_kpp"), "{err}");
        let gains: toml::Table = toml::from_str("[tilt]\nkp = \"x\"").unwrap();
        let err = build(
            ControllerKind::NeuralAdaptive,
            &gains,
            ModelParams::default(),
            100.0,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("controller.gains.tilt.kp"), "{err}");
        for k in [
            ControllerKind::NeuralAdaptive,
            ControllerKind::ComputedTorque,
        ] {
            assert!(build(k, &toml::Table::new(), ModelParams::default(), 200.0).is_ok());
        }
    }
}
