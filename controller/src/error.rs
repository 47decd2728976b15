//! The crate's error type.

/// A controller configuration is not usable; the message names the parameter and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A parameter is out of its range.
    #[error("controller parameter `{name}`: {reason} (got {value})")]
    Invalid {
        /// The parameter's name (dotted path, e.g. `tilt.kp`).
        name: String,
        /// Why it is rejected.
        reason: &'static str,
        /// The value given.
        value: f64,
    },
    /// The Lyapunov equation has no symmetric positive-definite solution (A is not Hurwitz).
    #[error("controller `{channel}`: error dynamics matrix is not Hurwitz, no Lyapunov solution")]
    NotHurwitz {
        /// Which channel (heading / tilt).
        channel: &'static str,
    },
    /// An unknown controller name.
    #[error("unknown controller `{0}` (expected neural-adaptive, pd or computed-torque)")]
    UnknownController(String),
}

/// Checks `value` is finite and > 0.
pub(crate) fn positive(name: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            name: name.to_string(),
            reason: "must be finite and > 0",
            value,
        })
    }
}

/// Checks `value` is finite and >= 0.
pub(crate) fn non_negative(name: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            name: name.to_string(),
            reason: "must be finite and >= 0",
            value,
        })
    }
}
