//! Builds the configured controller: `[controller] kind` and `[controller.gains]` merged over the
//! controller crate's defaults (so a config file names only the gains it changes, and a key the
//! controller does not know is an error naming it), the geometry and model from `[vehicle]`,
//! and the torque limit from `[limits]`.

use wipcar_controller::{
    ComputedTorque, ComputedTorqueConfig, Controller, ControllerKind, ModelParams, NeuralAdaptive,
    NeuralAdaptiveConfig, Pd, PdConfig,
};

/// The gains a controller starts from, before `[controller.gains]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The tuned defaults for the sampled, delayed, saturated 500 Hz loop.
    #[default]
    Default,
    /// What the paper prints (`NeuralAdaptiveConfig::paper_for` the vehicle, `PdConfig::paper`):
    /// continuous-time gains that need a fine step and no bus delay (docs/controller.md).
    Paper,
}

impl Preset {
    /// The name in configurations, on the command line and in summary.json.
    pub fn label(self) -> &'static str {
        match self {
            Preset::Default => "default",
            Preset::Paper => "paper",
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "default" => Ok(Preset::Default),
            "paper" => Ok(Preset::Paper),
            _ => Err(format!("{s}: expected default or paper")),
        }
    }
}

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

/// Builds `kind` with `gains` over its `preset`, for the vehicle `model`, clamped at
/// `torque_limit` per wheel. Computed torque has no paper preset (the paper prints no gains
/// for it): asking for one is an error.
pub fn build(
    kind: ControllerKind,
    preset: Preset,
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
            let base = match preset {
                Preset::Default => NeuralAdaptiveConfig::default(),
                Preset::Paper => NeuralAdaptiveConfig::paper_for(&model),
            };
            let mut c = with_gains(&base, gains)?;
            c.geometry = model.geometry();
            c.torque_limit = torque_limit;
            Box::new(NeuralAdaptive::new(c).map_err(bad)?)
        }
        ControllerKind::Pd => {
            let base = match preset {
                Preset::Default => PdConfig::default(),
                Preset::Paper => PdConfig::paper(),
            };
            let mut c = with_gains(&base, gains)?;
            c.geometry = model.geometry();
            c.torque_limit = torque_limit;
            Box::new(Pd::new(c).map_err(bad)?)
        }
        ControllerKind::ComputedTorque if preset == Preset::Paper => {
            return Err(GainsError {
                key: String::new(),
                reason: "preset paper: the paper prints no computed-torque gains (use \
                         neural-adaptive or pd)"
                    .into(),
            });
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
    fn the_paper_preset_is_the_printed_gains_and_gains_still_apply_over_it() {
        let m = ModelParams::default();
        let na = |preset| {
            let base = match preset {
                Preset::Default => NeuralAdaptiveConfig::default(),
                Preset::Paper => NeuralAdaptiveConfig::paper_for(&m),
            };
            with_gains(&base, &toml::Table::new()).unwrap()
        };
        assert_eq!(na(Preset::Paper).tilt.kp, 6000.0);
        assert!(na(Preset::Paper).tilt.feedforward);
        assert_eq!(na(Preset::Default).tilt.kp, 1000.0);
        assert!(!na(Preset::Default).tilt.feedforward);
        let gains: toml::Table = toml::from_str("[tilt]\nkp = 2000.0").unwrap();
        let c = with_gains(&NeuralAdaptiveConfig::paper_for(&m), &gains).unwrap();
        assert_eq!((c.tilt.kp, c.tilt.lambda), (2000.0, 10.0));
        for k in [ControllerKind::NeuralAdaptive, ControllerKind::Pd] {
            assert!(build(k, Preset::Paper, &toml::Table::new(), m, 200.0).is_ok());
        }
        let err = build(
            ControllerKind::ComputedTorque,
            Preset::Paper,
            &toml::Table::new(),
            m,
            200.0,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("preset paper"), "{err}");
        assert_eq!("paper".parse::<Preset>(), Ok(Preset::Paper));
        assert!(
            "papr"
                .parse::<Preset>()
                .unwrap_err()
                .contains("default or paper")
        );
    }

    #[test]
    fn gains_override_defaults_and_unknown_keys_are_named() {
        let gains: toml::Table = toml::from_str("heading_kp = 150.0").unwrap();
        let c = build(
            ControllerKind::Pd,
            Preset::Default,
            &gains,
            ModelParams::default(),
            100.0,
        )
        .unwrap();
        assert_eq!(c.name(), "pd");
        let gains: toml::Table = toml::from_str("heading_kpp = 150.0").unwrap();
        let err = build(
            ControllerKind::Pd,
            Preset::Default,
            &gains,
            ModelParams::default(),
            100.0,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.starts_with("controller.gains"), "{err}");
        assert!(err.contains("heading_kpp"), "{err}");
        let gains: toml::Table = toml::from_str("[tilt]\nkp = \"x\"").unwrap();
        let err = build(
            ControllerKind::NeuralAdaptive,
            Preset::Default,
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
            assert!(
                build(
                    k,
                    Preset::Default,
                    &toml::Table::new(),
                    ModelParams::default(),
                    200.0
                )
                .is_ok()
            );
        }
    }
}
