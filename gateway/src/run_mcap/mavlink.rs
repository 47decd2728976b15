//! `/mavlink/<MSG>`: what went to and came from ground stations (telemetry.tlog's packets), one
//! channel per MAVLink message name, each message the packet's header (direction, system and
//! component ids, sequence), its payload in hex, and the message decoded by the `mavlink`
//! crate (its serde form). Each channel's JSON Schema is derived from the crate's message struct
//! for that id (its fields and their types), not from what was seen. A packet whose message the
//! common dialect does not know goes to `/mavlink/UNKNOWN_<id>` (pymavlink's name for it).
//!
//! Parsing and formatting happen on the recorder's thread, never on the service's.

use std::collections::HashMap;
use std::sync::Arc;

use foxglove::{Context, RawChannel};
use mavlink::Message;
use mavlink::dialects::common::MavMessage;
use serde_json::{Map, Value, json};

use crate::mavlink::frame::{FrameParser, decode, raw_bytes};
use crate::mavlink::packet_tap::Packet;

/// The schema of one JSON value as the crate's serde writes it (a default message's value).
fn schema_of(v: &Value) -> Value {
    match v {
        Value::Null => json!({}),
        Value::Bool(_) => json!({"type": "boolean"}),
        // serde_json writes a non-finite float as null.
        Value::Number(n) if n.is_f64() => json!({"type": ["number", "null"]}),
        Value::Number(_) => json!({"type": "integer"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Array(a) => json!({
            "type": "array",
            "items": a.first().map_or(json!({}), schema_of),
            "minItems": a.len(),
            "maxItems": a.len(),
        }),
        Value::Object(o) => {
            let mut props = Map::new();
            for (k, x) in o {
                props.insert(k.clone(), schema_of(x));
            }
            let required: Vec<&String> = o.keys().collect();
            json!({
                "type": "object",
                "properties": props,
                "required": required,
                "additionalProperties": false,
            })
        }
    }
}

/// The schema of `/mavlink/<name>`, with `message` the decoded message's schema.
fn envelope(name: &str, id: u32, message: Value) -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": format!("mavlink.common.{name}"),
        "description": format!(
            "MAVLink message {name} (id {id}) sent to or received from a ground station, as in telemetry.tlog"
        ),
        "type": "object",
        "properties": {
            "direction": {"enum": ["to_gcs", "from_gcs"], "description": "to_gcs: sent by the gateway; from_gcs: received from a ground station"},
            "system_id": {"type": "integer", "minimum": 0, "maximum": 255, "description": "sender's MAVLink system id"},
            "component_id": {"type": "integer", "minimum": 0, "maximum": 255, "description": "sender's MAVLink component id"},
            "sequence": {"type": "integer", "minimum": 0, "maximum": 255},
            "msg_id": {"const": id},
            "mavlink_version": {"enum": [1, 2]},
            "signed": {"type": "boolean", "description": "a MAVLink 2 signature follows the packet"},
            "payload": {"type": "string", "pattern": "^([0-9a-f]{2})*$", "description": "the payload bytes in hex"},
            "message": {"anyOf": [message, {"type": "null"}], "description": "the decoded message (null: the payload did not decode)"},
        },
        "required": ["direction", "system_id", "component_id", "sequence", "msg_id", "mavlink_version", "signed", "payload", "message"],
        "additionalProperties": false,
    })
}

/// The decoded message's fields (the crate's serde form without its `type` tag).
fn fields(msg: &MavMessage) -> Value {
    match serde_json::to_value(msg) {
        Ok(Value::Object(mut o)) => {
            o.remove("type");
            Value::Object(o)
        }
        _ => Value::Null,
    }
}

/// The `/mavlink/<MSG>` channels of a run, made as each message first appears.
#[derive(Default)]
pub struct MavlinkChannels {
    by_id: HashMap<u32, Arc<RawChannel>>,
}

impl MavlinkChannels {
    fn channel(&mut self, ctx: &Arc<Context>, id: u32) -> Arc<RawChannel> {
        self.by_id
            .entry(id)
            .or_insert_with(|| match MavMessage::default_message_from_id(id) {
                Some(m) => {
                    let name = m.message_name();
                    super::channel(
                        ctx,
                        &format!("/mavlink/{name}"),
                        &envelope(name, id, schema_of(&fields(&m))),
                    )
                }
                None => {
                    let name = format!("UNKNOWN_{id}");
                    super::channel(
                        ctx,
                        &format!("/mavlink/{name}"),
                        &envelope(&name, id, json!({"not": {}})),
                    )
                }
            })
            .clone()
    }

    /// One packet as a message into `buf`; its channel. `None`: not a whole, CRC-valid frame
    /// (the tap only sees frames the service parsed or built, so this is not expected).
    pub fn format(
        &mut self,
        ctx: &Arc<Context>,
        p: &Packet,
        buf: &mut String,
    ) -> Option<Arc<RawChannel>> {
        // A parser per packet: nothing of one packet can run into the next.
        let mut parser = FrameParser::default();
        parser.push(p.bytes());
        let raw = parser.next_frame()?;
        let id = raw.message_id();
        let (version, signed) = match &raw {
            mavlink::MAVLinkMessageRaw::V1(_) => (1, false),
            mavlink::MAVLinkMessageRaw::V2(m) => (2, m.incompatibility_flags() & 1 != 0),
        };
        let message = decode(&raw).map_or(Value::Null, |m| fields(&m));
        let mut payload = String::with_capacity(raw.payload().len() * 2);
        for b in raw.payload() {
            payload.push_str(&format!("{b:02x}"));
        }
        let v = json!({
            "direction": p.dir.name(),
            "system_id": raw.system_id(),
            "component_id": raw.component_id(),
            "sequence": raw.sequence(),
            "msg_id": id,
            "mavlink_version": version,
            "signed": signed,
            "payload": payload,
            "message": message,
        });
        debug_assert_eq!(raw_bytes(&raw).len(), p.bytes().len());
        buf.clear();
        buf.push_str(&v.to_string());
        Some(self.channel(ctx, id))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::mavlink::FrameCodec;
    use crate::mavlink::packet_tap::{self, Direction};
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavType};
    use std::time::Duration;

    #[test]
    fn a_heartbeat_from_a_ground_station_is_its_header_and_fields() {
        let mut codec = FrameCodec::new(255, None);
        let bytes = codec.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..HEARTBEAT_DATA::default()
        }));
        let (tap, feed) = packet_tap::lockstep();
        tap.record_at(Duration::from_millis(3), Direction::FromGcs, &bytes);
        let p = feed.try_recv().unwrap();
        let ctx = Context::new();
        let mut ch = MavlinkChannels::default();
        let mut buf = String::new();
        let c = ch.format(&ctx, &p, &mut buf).unwrap();
        assert_eq!(c.topic(), "/mavlink/HEARTBEAT");
        let v: Value = serde_json::from_str(&buf).unwrap();
        assert_eq!(v["direction"], "from_gcs");
        assert_eq!(v["system_id"], 255);
        assert_eq!(v["msg_id"], 0);
        assert_eq!(v["message"]["mavtype"]["type"], "MAV_TYPE_GCS");
        // The schema from the crate's struct names every field the message has.
        let default = MavMessage::default_message_from_id(0).unwrap();
        let schema = envelope("HEARTBEAT", 0, schema_of(&fields(&default)));
        let fields_schema = &schema["properties"]["message"]["anyOf"][0];
        for k in v["message"].as_object().unwrap().keys() {
            assert!(fields_schema["properties"].get(k).is_some(), "{k}");
        }
        assert_eq!(
            fields_schema["properties"]["custom_mode"]["type"],
            "integer"
        );
        assert!(
            ch.format(&ctx, &p_with(&[1, 2, 3]), &mut buf).is_none(),
            "not a frame"
        );
    }

    fn p_with(bytes: &[u8]) -> Packet {
        let (tap, feed) = packet_tap::lockstep();
        tap.record_at(Duration::ZERO, Direction::ToGcs, bytes);
        feed.try_recv().unwrap()
    }
}
