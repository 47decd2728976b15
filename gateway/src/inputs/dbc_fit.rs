//! Whether a DBC fits the configuration: the `[dbc.mapping]` names present in it, each mapped
//! message usable (no load warning, an E2E layout or `none`), and `[dbc.e2e]` laid over its
//! attributes.

use wipcar_dbc::{Database, MessageCodec};
use wipcar_drivers::nodes::SignalMap;

use crate::config::mapping;

/// A DBC that does not fit the configuration's mapping.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    /// A mapped message is missing.
    #[error("DBC {dbc}: no message {message} (dbc.mapping.{key}.message)")]
    Message {
        /// DBC origin.
        dbc: String,
        /// Mapping key.
        key: String,
        /// Message name.
        message: String,
    },
    /// A mapped signal is missing.
    #[error(
        "DBC {dbc}: message {message} has no signal {signal} (dbc.mapping.{key}.signals.{skey})"
    )]
    Signal {
        /// DBC origin.
        dbc: String,
        /// Mapping key.
        key: String,
        /// Signal key.
        skey: String,
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
    },
    /// A message lacks the E2E layout (CHECKSUM, COUNTER, E2EDataID) or a cycle time.
    #[error("DBC {dbc}: message {message}: {reason}")]
    E2e {
        /// DBC origin.
        dbc: String,
        /// Message name.
        message: String,
        /// What is missing.
        reason: String,
    },
    /// A mapped message has a load warning (overlapping signals, a signal past the frame, CAN
    /// FD, extended multiplexing): tolerated in messages nobody maps, an error in a mapped one.
    #[error("DBC {dbc}:{}: mapped message {}{} (dbc.mapping.{key}): {}", warning.line.unwrap_or(0), warning.message, warning.signal.as_ref().map(|s| format!(", signal {s}")).unwrap_or_default(), warning.reason)]
    Warned {
        /// DBC origin.
        dbc: String,
        /// Mapping key.
        key: String,
        /// The warning: line, message, signal, reason.
        warning: Box<wipcar_dbc::LoadWarning>,
    },
    /// A `[dbc.e2e.MESSAGE]` setting does not fit the DBC (no such message, or its signals do
    /// not fit the profile).
    #[error("DBC {dbc}: dbc.e2e.{message}: {reason}")]
    E2eSetting {
        /// DBC origin.
        dbc: String,
        /// The table's message name.
        message: String,
        /// Why.
        reason: String,
    },
    /// Two parts of the mapping name one message in a way the drivers cannot share it: other
    /// than the two wheels' status, the two wheels' commands, or the IMU's two parts, or
    /// one signal for both wheels.
    #[error("DBC {dbc}: message {message}: {detail}")]
    Shared {
        /// DBC origin.
        dbc: String,
        /// The message.
        message: String,
        /// The two keys and why they cannot share it.
        detail: String,
    },
    /// A node driver does not fit the DBC (e.g. a value-table label it needs is missing).
    #[error("DBC {dbc}: {source}")]
    Node {
        /// DBC origin.
        dbc: String,
        /// The node driver's error.
        source: wipcar_drivers::Error,
    },
}

/// Lays the configuration's `[dbc.e2e]` over the database's E2E attributes
/// ([`Database::set_e2e_with`]: profile, Data ID, the signals of the fields), so that every sender and receiver built from `db` afterwards uses
/// it. The first setting that does not fit stops it, named.
pub fn apply_e2e(
    db: &mut Database,
    settings: &std::collections::BTreeMap<String, crate::config::E2eSetting>,
) -> Result<(), MappingError> {
    for (message, s) in settings {
        db.set_e2e_with(message, &s.profile, s.data_id, s.fields())
            .map_err(|e| MappingError::E2eSetting {
                dbc: db.origin().to_string(),
                message: message.clone(),
                reason: e.to_string(),
            })?;
    }
    Ok(())
}

/// Checks a DBC against a mapping (every message and signal present, E2E layouts usable, or
/// the message unprotected by `none`).
pub fn check_mapping(db: &Database, names: &SignalMap) -> Result<(), MappingError> {
    let parts = mapping::messages(names);
    for mapping::MappedMessage {
        key,
        message,
        signals,
    } in &parts
    {
        let codec = lookup(db, key, message)?;
        if let Some(w) = codec.warnings().first() {
            return Err(MappingError::Warned {
                dbc: db.origin().to_string(),
                key: key.to_string(),
                warning: Box::new(w.clone()),
            });
        }
        for (skey, signal) in signals {
            if codec.signal_index(signal).is_err() {
                return Err(MappingError::Signal {
                    dbc: db.origin().to_string(),
                    key: key.to_string(),
                    skey: skey.to_string(),
                    message: message.clone(),
                    signal: signal.clone(),
                });
            }
        }
        wipcar_dbc::E2eLayout::protection(codec).map_err(|e| MappingError::E2e {
            dbc: db.origin().to_string(),
            message: message.clone(),
            reason: e.to_string(),
        })?;
    }
    check_sharing(db, &parts)
}

/// The parts of a mapping that may name one message: the IMU's two messages, the two wheels'
/// status, the two wheels' commands (each driver then reads, or the one sender writes, its own
/// signals of the shared frame).
const SHAREABLE: [(&str, &str); 3] = [
    ("imu_tilt", "imu_yaw"),
    ("wheel_left_status", "wheel_right_status"),
    ("wheel_left_cmd", "wheel_right_cmd"),
];

/// Refuses a message named by two parts that cannot share it (a wheel status that is also the
/// pedals' message: the pedals would never see it; a command that is also GW_STATE: two E2E
/// senders on one id), and, in a shared wheel message, a signal named for both wheels (the
/// right wheel would read, or overwrite, the left's). Both wheels may share the MODE signal.
fn check_sharing(db: &Database, parts: &[mapping::MappedMessage]) -> Result<(), MappingError> {
    for (i, a) in parts.iter().enumerate() {
        for b in &parts[i + 1..] {
            if a.message != b.message {
                continue;
            }
            let err = |reason: String| MappingError::Shared {
                dbc: db.origin().to_string(),
                message: a.message.clone(),
                detail: format!(
                    "named by dbc.mapping.{} and dbc.mapping.{}: {reason}",
                    a.key, b.key
                ),
            };
            if !SHAREABLE.contains(&(a.key, b.key)) {
                return Err(err(
                    "only the IMU's two parts, the two wheels' status or the two wheels' \
                     commands can share a message"
                        .into(),
                ));
            }
            if a.key == "imu_tilt" {
                continue;
            }
            for ((skey, sa), (_, sb)) in a.signals.iter().zip(&b.signals) {
                if sa == sb && *skey != "mode" {
                    return Err(err(format!(
                        "signal {sa} is named for both wheels (signals.{skey}): each wheel \
                         needs its own"
                    )));
                }
            }
        }
    }
    Ok(())
}

fn lookup<'a>(
    db: &'a Database,
    key: &str,
    message: &str,
) -> Result<&'a MessageCodec, MappingError> {
    db.message(message).map_err(|_| MappingError::Message {
        dbc: db.origin().to_string(),
        key: key.to_string(),
        message: message.to_string(),
    })
}
