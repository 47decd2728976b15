//! The JSON Schemas of run.mcap's channels (draft 2020-12, as Foxglove reads them). The CAN
//! messages' schemas come from the DBC: each signal a number with its unit, its DBC range as
//! the annotations `dbc_minimum`/`dbc_maximum` (not constraints: what the bits carry beyond it
//! still validates) and its value table in the description, so that nothing about a frame is
//! written here but read from the one source.

use serde_json::{Map, Value, json};
use wipcar_dbc::codec::{MessageCodec, Multiplex};

/// A number field with a description (units in it).
fn number(desc: &str) -> Value {
    json!({"type": "number", "description": desc})
}

/// A number field that is `null` when the value is missing (not finite).
fn number_or_null(desc: &str) -> Value {
    json!({"type": ["number", "null"], "description": desc})
}

fn object(title: &str, desc: &str, props: Vec<(&str, Value)>) -> Value {
    let required: Vec<Value> = props.iter().map(|(k, _)| json!(k)).collect();
    let mut p = Map::new();
    for (k, v) in props {
        p.insert(k.to_string(), v);
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": desc,
        "type": "object",
        "properties": p,
        "required": required,
        "additionalProperties": false,
    })
}

/// `/can/raw`: every frame on the bus, as in can.log.
pub fn can_raw() -> Value {
    object(
        "wipcar.CanFrame",
        "One CAN frame on the bus (both directions), as in can.log",
        vec![
            (
                "id",
                json!({"type": "integer", "minimum": 0, "maximum": 0x1FFF_FFFF, "description": "frame id"}),
            ),
            (
                "extended",
                json!({"type": "boolean", "description": "29-bit id"}),
            ),
            (
                "fd",
                json!({"type": "boolean", "description": "CAN FD frame"}),
            ),
            (
                "brs",
                json!({"type": "boolean", "description": "CAN FD bit rate switch (false for a classic frame)"}),
            ),
            (
                "dlc",
                json!({"type": "integer", "minimum": 0, "maximum": 64, "description": "data length, bytes (classic CAN at most 8)"}),
            ),
            (
                "data",
                json!({"type": "string", "pattern": "^([0-9a-f]{2}){0,64}$", "description": "payload bytes in hex, as in can.log"}),
            ),
            (
                "message",
                json!({"type": ["string", "null"], "description": "DBC message name (null: not in the DBC)"}),
            ),
        ],
    )
}

/// `/can/<MESSAGE>`: the decoded signals of one DBC message.
pub fn can_message(m: &MessageCodec) -> Value {
    let mut props = Map::new();
    let mut required = Vec::new();
    for s in m.signals() {
        let mut desc = String::new();
        if !s.unit().is_empty() {
            desc.push_str(&format!("unit: {}", s.unit()));
        }
        if !s.value_table().is_empty() {
            if !desc.is_empty() {
                desc.push_str("; ");
            }
            let names: Vec<String> = s
                .value_table()
                .iter()
                .map(|(v, n)| format!("{v}={n}"))
                .collect();
            desc.push_str(&format!("values: {}", names.join(", ")));
        }
        if let Some(c) = s.comment() {
            if !desc.is_empty() {
                desc.push_str("; ");
            }
            desc.push_str(c);
        }
        let mut f = Map::new();
        f.insert("type".into(), json!("number"));
        // The DBC range is an annotation, not a constraint: a frame from a faulty node can
        // carry any raw value its bits hold (a counter of 15, a tilt past the range), and its
        // message must still validate.
        if let Some(min) = s.minimum() {
            f.insert("dbc_minimum".into(), json!(min));
        }
        if let Some(max) = s.maximum() {
            f.insert("dbc_maximum".into(), json!(max));
        }
        if !s.unit().is_empty() {
            f.insert("unit".into(), json!(s.unit()));
        }
        f.insert("description".into(), json!(desc));
        props.insert(s.name().to_string(), Value::Object(f));
        if !matches!(s.multiplex(), Multiplex::Multiplexed(_)) {
            required.push(json!(s.name()));
        }
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": format!("wipcar.dbc.{}", m.name()),
        "description": format!(
            "DBC message {} (id 0x{:X}){}",
            m.name(),
            m.id().raw(),
            m.comment().map(|c| format!(": {c}")).unwrap_or_default()
        ),
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": false,
    })
}

/// `/truth`: the simulated vehicle's ground truth, one per run.csv row.
pub fn truth() -> Value {
    object(
        "wipcar.Truth",
        "The simulated vehicle's ground truth at a control cycle (run.csv's true_*, applied_*, disturbance_*)",
        vec![
            ("heading", number("true heading theta, rad")),
            ("distance", number("true distance travelled, m")),
            ("tilt", number("true tilt alpha, rad")),
            ("heading_rate", number("true heading rate, rad/s")),
            ("speed", number("true forward speed, m/s")),
            ("tilt_rate", number("true tilt rate, rad/s")),
            (
                "applied_torque_left",
                number("torque the left motor applies, N m"),
            ),
            (
                "applied_torque_right",
                number("torque the right motor applies, N m"),
            ),
            (
                "disturbance_heading",
                number("disturbance on the heading row, N m"),
            ),
            (
                "disturbance_forward",
                number("disturbance on the forward row, N"),
            ),
            (
                "disturbance_tilt",
                number("disturbance on the tilt row, N m"),
            ),
        ],
    )
}

/// `/controller`: one per control cycle.
pub fn controller() -> Value {
    let mut props = controller_signals();
    props.extend(controller_internals());
    object(
        "wipcar.Controller",
        "One control cycle: references, measurements, errors, the controller's internals, torques",
        props,
    )
}

/// `/controller`'s references, measurements and errors.
fn controller_signals() -> Vec<(&'static str, Value)> {
    vec![
        (
            "state",
            json!({"type": "string", "description": "supervisor state"}),
        ),
        ("ref_time", number("the references' time, s")),
        (
            "ref_heading",
            number_or_null("heading reference theta_d, rad"),
        ),
        (
            "ref_tilt",
            number_or_null("tilt reference alpha_d (outer speed loop), rad"),
        ),
        ("ref_speed", number_or_null("speed reference (pedals), m/s")),
        (
            "meas_heading",
            number_or_null("measured (unwrapped) heading, rad"),
        ),
        ("meas_tilt", number_or_null("measured tilt, rad")),
        (
            "meas_heading_rate",
            number_or_null("measured heading rate, rad/s"),
        ),
        (
            "meas_tilt_rate",
            number_or_null("measured tilt rate, rad/s"),
        ),
        (
            "meas_speed",
            number_or_null("speed from the wheel speeds, m/s"),
        ),
        (
            "error_heading",
            number_or_null("ref_heading - meas_heading, rad"),
        ),
        ("error_tilt", number_or_null("ref_tilt - meas_tilt, rad")),
        ("error_speed", number_or_null("ref_speed - meas_speed, m/s")),
    ]
}

/// `/controller`'s internals of the law and its torques.
fn controller_internals() -> Vec<(&'static str, Value)> {
    vec![
        (
            "filtered_error_heading",
            number_or_null("r1 = e1_dot + Lambda1 e1, rad/s"),
        ),
        (
            "filtered_error_tilt",
            number_or_null("r3 = e3_dot + Lambda2 e3, rad/s"),
        ),
        ("network_output_heading", number_or_null("W1^T S1(Z1), N m")),
        (
            "network_output_tilt",
            number_or_null("W3^T S3(Z3), control units"),
        ),
        ("weight_norm_heading", number_or_null("||W1||")),
        ("weight_norm_tilt", number_or_null("||W3||")),
        (
            "robust_heading",
            number_or_null("smoothed robust term, heading"),
        ),
        ("robust_tilt", number_or_null("smoothed robust term, tilt")),
        (
            "tau_heading",
            number_or_null("tau1 on the heading row before wheel clamping, N m"),
        ),
        (
            "tau_forward",
            number_or_null("tau2 on the forward row before wheel clamping, N"),
        ),
        (
            "torque_commanded_left",
            number_or_null("controller's left wheel torque before the limits, N m"),
        ),
        (
            "torque_commanded_right",
            number_or_null("controller's right wheel torque before the limits, N m"),
        ),
        (
            "torque_limited_left",
            number_or_null("left wheel torque sent (after the limits), N m"),
        ),
        (
            "torque_limited_right",
            number_or_null("right wheel torque sent (after the limits), N m"),
        ),
        (
            "saturated",
            json!({"type": "boolean", "description": "a wheel command was clamped at the torque limit"}),
        ),
        (
            "triggered",
            json!({"type": "boolean", "description": "an IMU frame started the cycle (else the fallback deadline)"}),
        ),
        (
            "overran",
            json!({"type": "boolean", "description": "the cycle overran its period"}),
        ),
        (
            "latency_us",
            number("IMU frame to last torque frame, us (compute time in lockstep)"),
        ),
    ]
}

/// `/supervisor`: the first cycle's state, then every transition and fault.
pub fn supervisor() -> Value {
    let nullable_str = |d: &str| json!({"type": ["string", "null"], "description": d});
    object(
        "wipcar.Supervisor",
        "The supervisor's state at the first cycle and at every transition or fault",
        vec![
            (
                "state",
                json!({"type": "string", "description": "state after the update"}),
            ),
            (
                "fault_code",
                json!({"type": "string", "description": "GW_STATE fault code in force"}),
            ),
            (
                "motors_enabled",
                json!({"type": "boolean", "description": "torque applied (Armed only)"}),
            ),
            (
                "speed_to_zero",
                json!({"type": "boolean", "description": "speed reference ramps to zero (degraded)"}),
            ),
            (
                "transition_from",
                nullable_str("state before a transition in this update"),
            ),
            (
                "transition_to",
                nullable_str("state after a transition in this update"),
            ),
            (
                "fault_cause",
                nullable_str("cause of a fault recorded in this update"),
            ),
            ("fault_action", nullable_str("what was done about it")),
            ("fault_from", nullable_str("the state it was detected in")),
        ],
    )
}

/// `/log`: Foxglove's `foxglove.Log` in its JSON form, so Foxglove's Log panel shows it.
pub fn foxglove_log() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "title": "time",
                "properties": {
                    "sec": {"type": "integer", "minimum": 0},
                    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
                },
                "required": ["sec", "nsec"],
                "description": "Timestamp of log message"
            },
            "level": {
                "title": "foxglove.LogLevel",
                "description": "Log level",
                "oneOf": [
                    {"title": "UNKNOWN", "const": 0},
                    {"title": "DEBUG", "const": 1},
                    {"title": "INFO", "const": 2},
                    {"title": "WARNING", "const": 3},
                    {"title": "ERROR", "const": 4},
                    {"title": "FATAL", "const": 5}
                ]
            },
            "message": {"type": "string", "description": "Log message"},
            "name": {"type": "string", "description": "Process or node name"},
            "file": {"type": "string", "description": "Filename"},
            "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}
        },
        "required": ["timestamp", "level", "message", "name", "file", "line"]
    })
}
