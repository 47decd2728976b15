//! `[dbc.mapping]`: the configuration's keys for the node drivers' [`SignalMap`].
//!
//! The file names each message the gateway reads or sends by a key (`imu_tilt`, `imu_yaw`,
//! `wheel_left_cmd`, `wheel_right_cmd`, `wheel_left_status`, `wheel_right_status`, `pedals`,
//! `gateway_state`), with its DBC `message` name and a `signals` table of the signals it
//! changes:
//! ```toml
//! [dbc.mapping.imu_tilt]
//! message = "IMU1"
//! signals = { tilt = "PITCH" }
//! ```
//! Every name not given keeps the drivers' default ([`SignalMap::default`], the names of
//! `dbc/wipcar.dbc`). [`KEYS`] is the one table from those keys to the fields of the
//! [`SignalMap`]; this module holds no names of its own. Two keys that name one field of the
//! drivers (the IMU status signal of both IMU messages) must name the same signal.

use std::collections::BTreeMap;

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use wipcar_drivers::nodes::SignalMap;

/// Where one name lives in the [`SignalMap`].
pub type Field = fn(&mut SignalMap) -> &mut String;

/// One message of `[dbc.mapping]`: its key, its message name's field and its signals' keys.
#[derive(Debug, Clone, Copy)]
pub struct MessageKeys {
    /// The key under `[dbc.mapping]`.
    pub key: &'static str,
    /// The field of its DBC message name.
    pub message: Field,
    /// `(signal key, field)` of each of its signals.
    pub signals: &'static [(&'static str, Field)],
}

macro_rules! message_keys {
    ($key:literal: $($msg:ident).+ { $($skey:ident: $($sig:ident).+),* $(,)? }) => {
        MessageKeys {
            key: $key,
            message: |m| &mut m.$($msg).+,
            signals: &[$((stringify!($skey), |m| &mut m.$($sig).+)),*],
        }
    };
}

/// A wheel command message's keys, for one side of the map.
macro_rules! wheel_cmd_keys {
    ($key:literal, $side:ident) => {
        message_keys!($key: $side.command_message { mode: $side.mode, torque: $side.torque_req })
    };
}

/// A wheel status message's keys, for one side of the map.
macro_rules! wheel_status_keys {
    ($key:literal, $side:ident) => {
        message_keys!($key: $side.status_message {
            state: $side.motor_state, speed: $side.wheel_speed, position: $side.wheel_pos,
            torque: $side.meas_torque, temperature: $side.temperature,
            fault_overcurrent: $side.fault_overcurrent, fault_overtemp: $side.fault_overtemp,
            fault_encoder: $side.fault_encoder, fault_watchdog: $side.fault_watchdog,
        })
    };
}

/// The keys of `[dbc.mapping]` and the fields they set, in the file's order.
pub const KEYS: [MessageKeys; 8] = [
    message_keys!("imu_tilt": imu.tilt_message {
        status: imu.status, tilt: imu.tilt, tilt_rate: imu.tilt_rate, long_accel: imu.long_accel,
    }),
    message_keys!("imu_yaw": imu.yaw_message {
        status: imu.status, heading: imu.heading, yaw_rate: imu.yaw_rate,
    }),
    wheel_cmd_keys!("wheel_left_cmd", wheel_left),
    wheel_cmd_keys!("wheel_right_cmd", wheel_right),
    wheel_status_keys!("wheel_left_status", wheel_left),
    wheel_status_keys!("wheel_right_status", wheel_right),
    message_keys!("pedals": pedals.message {
        status: pedals.status, accel: pedals.accel_pedal, decel: pedals.decel_pedal,
        seat: pedals.seat_pos, seat_occupied: pedals.seat_occupied, estop: pedals.estop,
        arm: pedals.arm,
    }),
    message_keys!("gateway_state": gateway_state.message {
        state: gateway_state.sup_state, fault_code: gateway_state.fault_code,
        estop: gateway_state.estop, speed_ref: gateway_state.speed_ref,
        heading_ref: gateway_state.heading_ref,
    }),
];

/// One mapped message as the configuration names it: key, DBC message name and
/// `(signal key, DBC signal name)` pairs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MappedMessage {
    /// The key under `[dbc.mapping]`.
    pub key: &'static str,
    /// The DBC message name.
    pub message: String,
    /// `(signal key, DBC signal name)`.
    pub signals: Vec<(&'static str, String)>,
}

/// Every message of a map under its configuration keys (for checks against a DBC and for
/// errors that name the key to change).
pub fn messages(map: &SignalMap) -> Vec<MappedMessage> {
    let mut m = map.clone();
    KEYS.iter()
        .map(|k| MappedMessage {
            key: k.key,
            message: (k.message)(&mut m).clone(),
            signals: k
                .signals
                .iter()
                .map(|(skey, field)| (*skey, field(&mut m).clone()))
                .collect(),
        })
        .collect()
}

/// One `[dbc.mapping.KEY]` table as written.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MessageTable {
    message: String,
    #[serde(default)]
    signals: BTreeMap<String, String>,
}

/// Serialises the map under the configuration's keys (every name, defaults included).
pub fn serialize<S: Serializer>(map: &SignalMap, s: S) -> Result<S::Ok, S::Error> {
    messages(map)
        .into_iter()
        .map(|m| {
            let table = MessageTable {
                message: m.message,
                signals: m
                    .signals
                    .into_iter()
                    .map(|(k, v)| (k.to_string(), v))
                    .collect(),
            };
            (m.key, table)
        })
        .collect::<BTreeMap<_, _>>()
        .serialize(s)
}

/// Reads `[dbc.mapping]` onto the drivers' defaults; unknown keys and two keys that give one
/// driver field different names are errors that name the keys.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<SignalMap, D::Error> {
    let tables = BTreeMap::<String, MessageTable>::deserialize(d)?;
    let mut map = SignalMap::default();
    // `(signal key, name)` of every signal the file names.
    let mut given: Vec<(String, String)> = Vec::new();
    for (key, table) in &tables {
        let keys = KEYS.iter().find(|k| k.key == key).ok_or_else(|| {
            let known: Vec<&str> = KEYS.iter().map(|k| k.key).collect();
            D::Error::custom(format!(
                "unknown field `{key}`, expected one of {}",
                known.join(", ")
            ))
        })?;
        *(keys.message)(&mut map) = table.message.clone();
        for (skey, name) in &table.signals {
            let (_, field) = keys
                .signals
                .iter()
                .find(|(k, _)| k == skey)
                .ok_or_else(|| {
                    let known: Vec<&str> = keys.signals.iter().map(|(k, _)| *k).collect();
                    D::Error::custom(format!(
                        "dbc.mapping.{key}.signals: unknown field `{skey}`, expected one of {}",
                        known.join(", ")
                    ))
                })?;
            *field(&mut map) = name.clone();
            given.push((format!("{key}.signals.{skey}"), name.clone()));
        }
    }
    check_shared_fields(&mut map, &given).map_err(D::Error::custom)?;
    Ok(map)
}

/// Keys that share one driver field must end up naming the same signal, whether given or not.
fn check_shared_fields(map: &mut SignalMap, given: &[(String, String)]) -> Result<(), String> {
    let defaults = messages(&SignalMap::default());
    let mut fields: Vec<(*const String, String, String)> = Vec::new();
    for (keys, default) in KEYS.iter().zip(&defaults) {
        for ((skey, field), (_, default_name)) in keys.signals.iter().zip(&default.signals) {
            let at = std::ptr::from_ref(field(map));
            let key = format!("{}.signals.{skey}", keys.key);
            let name = given
                .iter()
                .find(|(k, _)| *k == key)
                .map_or_else(|| default_name.clone(), |(_, n)| n.clone());
            if let Some((_, other, other_name)) = fields.iter().find(|(p, _, _)| *p == at)
                && *other_name != name
            {
                return Err(format!(
                    "dbc.mapping.{other} ({other_name}) and dbc.mapping.{key} ({name}) must name \
                     the same signal (the node driver reads one)"
                ));
            }
            fields.push((at, key, name));
        }
    }
    Ok(())
}
