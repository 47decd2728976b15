//! JSON-lines codec service for cross-checking wipcar-dbc against other tools
//! (tests/python/dbc_crosscheck.py drives it against cantools).
//!
//! One request per stdin line, one response per stdout line:
//! - `{"op":"encode","dbc":PATH,"message":NAME,"values":{SIGNAL:VALUE,...}}` ->
//!   `{"ok":true,"data":"HEX"}`; signals not given take `MessageCodec::initial_values`.
//! - `{"op":"decode","dbc":PATH,"message":NAME,"data":"HEX"}` ->
//!   `{"ok":true,"values":{SIGNAL:VALUE,...}}`; inactive multiplexed signals are `null`.
//! - `{"op":"protect",...as encode...,"counter":N}` -> the encoded frame with COUNTER = N and
//!   CHECKSUM filled by `E2eSender`; optional `"profile"` (an `E2eProfile` name, default
//!   `wipcar`) and `"data_id"` (default: the message's E2EDataID).
//! - `{"op":"protect_raw","dbc":PATH,"message":NAME,"data":"HEX","counter":N,...}` -> the
//!   given bytes with COUNTER = N and the CRC filled (the other bytes as they are), same options.
//! - `{"op":"verify","dbc":PATH,"message":NAME,"data":"HEX",...}` -> `{"ok":true,"valid":B}`:
//!   whether the receiver's layout accepts the frame's CRC (and 1C's Data ID nibble).
//!
//! Values in requests are JSON numbers, the strings "nan", "inf", "-inf", or `"b:HEX"` with
//! the 16 hex digits of the IEEE 754 double's bits (exact); responses always use `"b:HEX"`.
//! Errors answer `{"ok":false,"error":"..."}` and the service goes on.

use std::collections::HashMap;
use std::io::{BufRead, Write};

use serde_json::{Map, Value, json};
use wipcar_dbc::{Database, E2eLayout, E2eProfile, E2eSender, MessageCodec};

fn number(v: &Value) -> Result<f64, String> {
    match v {
        Value::Number(n) => n.as_f64().ok_or_else(|| format!("bad number {n}")),
        Value::String(s) => match s.as_str() {
            "nan" => Ok(f64::NAN),
            "inf" => Ok(f64::INFINITY),
            "-inf" => Ok(f64::NEG_INFINITY),
            other => other
                .strip_prefix("b:")
                .and_then(|h| u64::from_str_radix(h, 16).ok())
                .map(f64::from_bits)
                .ok_or_else(|| format!("bad value {other:?}")),
        },
        other => Err(format!("bad value {other}")),
    }
}

/// Exact: the IEEE bits (JSON decimal floats need not round-trip through every parser).
fn to_json(v: f64) -> Value {
    json!(format!("b:{:016X}", v.to_bits()))
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02X}")).collect()
}

fn unhex(s: &str) -> Result<Vec<u8>, String> {
    if !s.len().is_multiple_of(2) {
        return Err(format!("odd hex length in {s:?}"));
    }
    (0..s.len())
        .step_by(2)
        .map(|i| {
            s.get(i..i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("bad hex {s:?}"))
        })
        .collect()
}

fn field<'a>(req: &'a Value, key: &str) -> Result<&'a str, String> {
    req.get(key)
        .and_then(Value::as_str)
        .ok_or_else(|| format!("missing string field {key:?}"))
}

/// The request's E2E layout: `"profile"` (default wipcar) and `"data_id"` (default the DBC's).
fn layout(req: &Value, codec: &MessageCodec) -> Result<E2eLayout, String> {
    let profile: E2eProfile = match req.get("profile").and_then(Value::as_str) {
        Some(p) => p
            .parse()
            .map_err(|e: wipcar_dbc::e2e::UnknownProfile| e.to_string())?,
        None => E2eProfile::Wipcar,
    };
    let data_id = match req.get("data_id") {
        None | Some(Value::Null) => None,
        Some(v) => Some(
            v.as_u64()
                .and_then(|d| u16::try_from(d).ok())
                .ok_or_else(|| format!("bad data_id {v}"))?,
        ),
    };
    E2eLayout::with_profile(codec, profile, data_id).map_err(|e| e.to_string())
}

fn counter(req: &Value) -> Result<u8, String> {
    req.get("counter")
        .and_then(Value::as_u64)
        .and_then(|c| u8::try_from(c).ok())
        .ok_or_else(|| "missing integer field \"counter\" (0..=255)".to_owned())
}

fn handle(req: &Value, dbs: &mut HashMap<String, Database>) -> Result<Value, String> {
    let path = field(req, "dbc")?;
    if !dbs.contains_key(path) {
        let db = Database::from_path(path).map_err(|e| e.to_string())?;
        dbs.insert(path.to_owned(), db);
    }
    let db = &dbs[path];
    let codec = db
        .message(field(req, "message")?)
        .map_err(|e| e.to_string())?;
    // A frame of the message's kind: CAN FD for an FD message (as a bus would carry it).
    let frame_of = |data: &[u8]| codec.frame(data).map_err(|e| e.to_string());
    match field(req, "op")? {
        "protect_raw" => {
            let data = unhex(field(req, "data")?)?;
            let mut frame = frame_of(&data)?;
            let mut tx = E2eSender::with_layout(layout(req, codec)?);
            tx.set_next_counter(counter(req)?);
            tx.protect(&mut frame).map_err(|e| e.to_string())?;
            Ok(json!({"ok": true, "data": hex(frame.data())}))
        }
        "verify" => {
            let data = unhex(field(req, "data")?)?;
            let frame = frame_of(&data)?;
            Ok(json!({"ok": true, "valid": layout(req, codec)?.verify(&frame)}))
        }
        "decode" => {
            let data = unhex(field(req, "data")?)?;
            let frame = frame_of(&data)?;
            let mut out = vec![0.0; codec.signal_count()];
            codec.decode(&frame, &mut out).map_err(|e| e.to_string())?;
            let mut values = Map::new();
            for (i, s) in codec.signals().iter().enumerate() {
                let v = if codec.signal_is_active(i, &out) {
                    to_json(out[i])
                } else {
                    Value::Null
                };
                values.insert(s.name().to_owned(), v);
            }
            Ok(json!({"ok": true, "values": values}))
        }
        op @ ("encode" | "protect") => {
            let mut values = codec.initial_values();
            let given = req
                .get("values")
                .and_then(Value::as_object)
                .ok_or("missing object field \"values\"")?;
            for (name, v) in given {
                let i = codec.signal_index(name).map_err(|e| e.to_string())?;
                values[i] = number(v)?;
            }
            let mut frame = codec.encode(&values).map_err(|e| e.to_string())?;
            if op == "protect" {
                let mut tx = E2eSender::with_layout(layout(req, codec)?);
                tx.set_next_counter(counter(req)?);
                tx.protect(&mut frame).map_err(|e| e.to_string())?;
            }
            Ok(json!({"ok": true, "data": hex(frame.data())}))
        }
        other => Err(format!("unknown op {other:?}")),
    }
}

fn main() -> std::process::ExitCode {
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout().lock();
    let mut dbs = HashMap::new();
    for line in stdin.lock().lines() {
        let Ok(line) = line else {
            return std::process::ExitCode::FAILURE;
        };
        if line.trim().is_empty() {
            continue;
        }
        let resp = match serde_json::from_str::<Value>(&line) {
            Ok(req) => handle(&req, &mut dbs).unwrap_or_else(|e| json!({"ok": false, "error": e})),
            Err(e) => json!({"ok": false, "error": format!("bad JSON: {e}")}),
        };
        if writeln!(stdout, "{resp}")
            .and_then(|_| stdout.flush())
            .is_err()
        {
            return std::process::ExitCode::FAILURE;
        }
    }
    std::process::ExitCode::SUCCESS
}
