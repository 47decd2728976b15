//! JSON-lines codec service for cross-checking wipcar-dbc against other tools
//! (tests/python/dbc_crosscheck.py drives it against cantools).
//!
//! One request per stdin line, one response per stdout line:
//! - `{"op":"encode","dbc":PATH,"message":NAME,"values":{SIGNAL:VALUE,...}}` ->
//!   `{"ok":true,"data":"HEX"}`; signals not given take `MessageCodec::initial_values`.
//! - `{"op":"decode","dbc":PATH,"message":NAME,"data":"HEX"}` ->
//!   `{"ok":true,"values":{SIGNAL:VALUE,...}}`; inactive multiplexed signals are `null`.
//! - `{"op":"protect",...as encode...,"counter":N}` -> the encoded frame with COUNTER = N and
//!   CHECKSUM filled by `E2eSender`.
//!
//! Values in requests are JSON numbers, the strings "nan", "inf", "-inf", or `"b:HEX"` with
//! the 16 hex digits of the IEEE 754 double's bits (exact); responses always use `"b:HEX"`.
//! Errors answer `{"ok":false,"error":"..."}` and the service goes on.

use std::collections::HashMap;
use std::io::{BufRead, Write};

use serde_json::{Map, Value, json};
use wipcar_dbc::{CanFrame, Database, E2eSender};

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
    match field(req, "op")? {
        "decode" => {
            let data = unhex(field(req, "data")?)?;
            let frame = CanFrame::new(codec.id(), &data).map_err(|e| e.to_string())?;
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
                let counter = req
                    .get("counter")
                    .and_then(Value::as_u64)
                    .ok_or("missing integer field \"counter\"")?;
                let mut tx = E2eSender::new(codec).map_err(|e| e.to_string())?;
                tx.set_next_counter((counter % 15) as u8);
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
