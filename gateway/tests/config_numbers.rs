//! Every numeric key of the gateway's configuration, given any number (huge, tiny, negative,
//! zero, NaN, infinite, or an ordinary one): the configuration is refused with a one-line error
//! that names the key, or the service's control core builds from it and runs its cycles. Never
//! a panic (a property test over the keys of the default configuration, as `run` reads them).
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::time::Duration;

use proptest::prelude::*;
use wipcar_gateway::config::GatewayConfig;

/// The dotted paths of every number in the default configuration, with whether it is an integer.
fn numeric_keys() -> Vec<(Vec<String>, bool)> {
    fn walk(v: &toml::Value, path: &mut Vec<String>, out: &mut Vec<(Vec<String>, bool)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    path.push(k.clone());
                    walk(v, path, out);
                    path.pop();
                }
            }
            toml::Value::Float(_) => out.push((path.clone(), false)),
            toml::Value::Integer(_) => out.push((path.clone(), true)),
            _ => {}
        }
    }
    let v = toml::Value::try_from(GatewayConfig::new("can0", "wipcar.dbc")).unwrap();
    let mut out = Vec::new();
    walk(&v, &mut Vec::new(), &mut out);
    out
}

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(-1.0),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e300),
        Just(-1e300),
        Just(1e-300),
        Just(f64::MAX),
        -1e6..1e6f64,
        any::<f64>(),
    ]
}

fn integer() -> impl Strategy<Value = i64> {
    prop_oneof![
        Just(0),
        Just(-1),
        Just(i64::MAX),
        Just(i64::MIN),
        -1000..1000i64,
        any::<i64>()
    ]
}

/// The configuration with `path` set to `value`, through `parse` and the service's core: `Err`
/// names a broken promise (an error of more than one line or without the key; a panic shows
/// itself).
fn try_value(path: &[String], value: toml::Value) -> Result<(), String> {
    let mut v = toml::Value::try_from(GatewayConfig::new("inproc", "wipcar.dbc")).unwrap();
    let mut t = &mut v;
    for k in &path[..path.len() - 1] {
        t = t.get_mut(k).unwrap();
    }
    *t.get_mut(path.last().unwrap()).unwrap() = value;
    let text = toml::to_string(&v).unwrap();
    let dotted = path.join(".");
    match GatewayConfig::parse(&text, Path::new("prop.toml")) {
        Err(e) => {
            let msg = e.to_string();
            if msg.contains('\n') {
                return Err(format!("{dotted}: not one line: {msg}"));
            }
            if !msg.contains(path.last().unwrap().as_str()) {
                return Err(format!("{dotted}: the error does not name the key: {msg}"));
            }
        }
        Ok(mut cfg) => {
            cfg.dbc.path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../dbc/wipcar.dbc");
            let db = wipcar_dbc::Database::from_path(&cfg.dbc.path).unwrap();
            // The core may refuse the value (a controller gain, say); it must not panic.
            if let Ok(mut core) = wipcar_gateway::commands::service_core(&cfg, &db) {
                let period = cfg.period();
                let mut now = Duration::from_secs(1);
                core.start(now);
                for _ in 0..50 {
                    now += period;
                    let _ = core.cycle(now, None, &mut |_| true);
                }
                let _ = core.deadline();
            }
        }
    }
    Ok(())
}

#[test]
fn every_key_with_every_special_number_is_refused_or_runs() {
    let floats = [
        0.0,
        -1.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e300,
        -1e300,
        1e-300,
        f64::MAX,
    ];
    let ints = [0, -1, i64::MAX, i64::MIN];
    let mut broken = Vec::new();
    for (path, is_int) in numeric_keys() {
        let values: Vec<toml::Value> = if is_int {
            ints.iter().map(|&i| toml::Value::Integer(i)).collect()
        } else {
            floats.iter().map(|&f| toml::Value::Float(f)).collect()
        };
        for value in values {
            let shown = value.to_string();
            match std::panic::catch_unwind(|| try_value(&path, value)) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => broken.push(e),
                Err(_) => broken.push(format!("{} = {shown}: panicked", path.join("."))),
            }
        }
    }
    assert!(
        broken.is_empty(),
        "{} broken:\n{}",
        broken.len(),
        broken.join("\n")
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    #[test]
    fn any_number_in_any_key_is_refused_or_runs(
        key in any::<prop::sample::Index>(),
        f in number(),
        i in integer(),
    ) {
        let keys = numeric_keys();
        prop_assert!(keys.len() >= 34, "{} numeric keys", keys.len());
        let (path, is_int) = &keys[key.index(keys.len())];
        let value = if *is_int { toml::Value::Integer(i) } else { toml::Value::Float(f) };
        let r = try_value(path, value);
        prop_assert!(r.is_ok(), "{}", r.unwrap_err());
    }
}
