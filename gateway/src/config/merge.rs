//! The one TOML merge of the gateway: a table laid over another (gains over a controller's
//! defaults, the demo's `--config` over its configuration).

/// Lays `over` onto `base`: tables merge key by key, any other value replaces.
pub fn merge_toml(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_toml(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}
