//! QGroundControl's connect sequence against the core, in its order (`InitialConnectStateMachine`:
//! AUTOPILOT_VERSION, PROTOCOL_VERSION, component metadata, standard modes, the parameter list,
//! the mission, geofence and rally lists), and the mission protocol's other answers. Every answer
//! is among the effects of the very frame that asked: none waits for a tick.
#![allow(clippy::unwrap_used, clippy::expect_used, deprecated)]

use mavlink::MAVLinkMessageRaw;
use mavlink::dialects::common::*;

use super::super::frame::{self, FrameCodec, FrameParser, SigningKey};
use super::super::messages;
use super::super::params::{ArmedRule, ParamSpec, ParamTable};
use super::*;

/// The ground station's system and component (the test codec sends as component 1).
const GCS: (u8, u8) = (255, 1);

fn parse(bytes: &[u8]) -> MAVLinkMessageRaw {
    let mut p = FrameParser::default();
    p.push(bytes);
    let f = p.next_frame().expect("a CRC-valid frame");
    assert!(p.next_frame().is_none(), "one frame per Send");
    f
}

fn from_gcs(msg: &MavMessage) -> MAVLinkMessageRaw {
    let mut c = FrameCodec::new(GCS.0, None);
    parse(&c.encode(msg))
}

/// A raw payload from the ground station (mission messages carry extension fields).
fn raw_from_gcs(id: u32, payload: &[u8], key: Option<&SigningKey>) -> MAVLinkMessageRaw {
    let mut c = FrameCodec::new(GCS.0, key);
    parse(&c.encode_payload(id, payload))
}

fn core(cfg: CoreConfig) -> Core {
    let table = ParamTable::new(vec![
        ParamSpec::new("CTL_K_TILT", 900.0, 0.0, 10_000.0, ArmedRule::DisarmedOnly),
        ParamSpec::new("LIM_SPEED", 3.0, 0.0, 5.0, ArmedRule::Anytime),
    ])
    .unwrap();
    Core::new(cfg, table, None)
}

/// The frames sent in answer to `raw` (as raw frames: mission answers do not decode into the
/// crate's structs with their extension fields).
fn answer(core: &mut Core, raw: &MAVLinkMessageRaw) -> Vec<MAVLinkMessageRaw> {
    let mut fx = Vec::new();
    core.on_frame(Duration::from_secs(1), raw, &mut fx);
    fx.iter()
        .map(|e| match e {
            Effect::Send(b) => parse(b),
            other => panic!("only frames expected, got {other:?}"),
        })
        .collect()
}

fn decoded(frames: &[MAVLinkMessageRaw]) -> Vec<MavMessage> {
    frames.iter().map(|f| frame::decode(f).unwrap()).collect()
}

fn request_message(id: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        confirmation: 0,
        param1: id,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
    })
}

fn ack_of(msgs: &[MavMessage]) -> Option<MavResult> {
    msgs.iter().find_map(|m| match m {
        MavMessage::COMMAND_ACK(a) => Some(a.result),
        _ => None,
    })
}

/// (count, target system, target component, mission_type) of a MISSION_COUNT frame.
fn mission_count(f: &MAVLinkMessageRaw) -> (u16, u8, u8, u8) {
    assert_eq!(f.message_id(), 44, "MISSION_COUNT");
    let mut p = [0u8; 9];
    p[..f.payload().len()].copy_from_slice(f.payload());
    (u16::from_le_bytes([p[0], p[1]]), p[2], p[3], p[4])
}

/// (target system, target component, result, mission_type) of a MISSION_ACK frame.
fn mission_ack(f: &MAVLinkMessageRaw) -> (u8, u8, u8, u8) {
    assert_eq!(f.message_id(), 47, "MISSION_ACK");
    let mut p = [0u8; 8];
    p[..f.payload().len()].copy_from_slice(f.payload());
    (p[0], p[1], p[2], p[3])
}

#[test]
fn qgc_connect_sequence_is_answered_in_order_and_at_once() {
    let cfg = CoreConfig {
        system_id: 7,
        uid: 0x1234_5678_9abc_def0,
        ..CoreConfig::default()
    };
    let mut c = core(cfg);
    let req = |id: f32| {
        let mut m = request_message(id);
        if let MavMessage::COMMAND_LONG(l) = &mut m {
            l.target_system = 7;
        }
        m
    };
    // 1. AUTOPILOT_VERSION: acked and sent, the capabilities that are true, our uid.
    let a = decoded(&answer(&mut c, &from_gcs(&req(148.0))));
    assert_eq!(ack_of(&a), Some(MavResult::MAV_RESULT_ACCEPTED));
    let v = a
        .iter()
        .find_map(|m| match m {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.clone()),
            _ => None,
        })
        .expect("AUTOPILOT_VERSION");
    type C = MavProtocolCapability;
    assert_eq!(
        v.capabilities,
        C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION,
        "remote driving off: no SET_POSITION_TARGET_LOCAL_NED; no mission capabilities"
    );
    assert_eq!(v.uid, 0x1234_5678_9abc_def0);
    // 2. PROTOCOL_VERSION: MAVLink 2.
    let a = decoded(&answer(&mut c, &from_gcs(&req(300.0))));
    assert_eq!(ack_of(&a), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(
        a.iter().any(|m| matches!(m,
            MavMessage::PROTOCOL_VERSION(p) if p.version == 200 && p.max_version == 200)),
        "{a:?}"
    );
    // 3. Component metadata (COMPONENT_METADATA, then the deprecated COMPONENT_INFORMATION) and
    // 4. standard modes: UNSUPPORTED, one ACK each, no STATUSTEXT.
    for id in [397.0, 395.0, 435.0] {
        let a = decoded(&answer(&mut c, &from_gcs(&req(id))));
        assert_eq!(a.len(), 1, "{id}: only the ACK: {a:?}");
        assert_eq!(ack_of(&a), Some(MavResult::MAV_RESULT_UNSUPPORTED), "{id}");
    }
    // 5. The whole parameter list (core's own GCS_TIMEOUT and GCS_LOSS_ACT included).
    let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 7,
        target_component: 1,
    });
    let a = decoded(&answer(&mut c, &from_gcs(&list)));
    let idx: Vec<u16> = a
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) if p.param_count == 4 => Some(p.param_index),
            _ => None,
        })
        .collect();
    assert_eq!(idx, [0, 1, 2, 3]);
    // 6.-8. Mission, geofence, rally: MISSION_COUNT 0 of the asked type, to the asker.
    for t in [0u8, 1, 2] {
        let f = answer(&mut c, &raw_from_gcs(43, &[7, 1, t], None));
        assert_eq!(f.len(), 1);
        assert_eq!(mission_count(&f[0]), (0, GCS.0, GCS.1, t), "type {t}");
        assert_eq!((f[0].system_id(), f[0].component_id()), (7, 1));
        // The ground station's MISSION_ACK that ends the download gets no answer.
        assert!(answer(&mut c, &raw_from_gcs(47, &[7, 1, 0, t], None)).is_empty());
    }
    assert_eq!(c.stats().mission_answers, 3);
}

#[test]
fn the_old_capabilities_request_and_command_int_get_autopilot_version() {
    let mut c = core(CoreConfig {
        allow_remote_driving: true,
        ..CoreConfig::default()
    });
    let old = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        target_system: 1,
        target_component: 1,
        command: MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        param1: 1.0,
        ..COMMAND_INT_DATA::DEFAULT
    });
    let a = decoded(&answer(&mut c, &from_gcs(&old)));
    assert_eq!(ack_of(&a), Some(MavResult::MAV_RESULT_ACCEPTED));
    let caps = a.iter().find_map(|m| match m {
        MavMessage::AUTOPILOT_VERSION(v) => Some(v.capabilities),
        _ => None,
    });
    assert_eq!(caps, Some(messages::capabilities(true)));
    assert!(
        messages::capabilities(true)
            .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
    );
    let proto = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION,
        ..COMMAND_LONG_DATA::DEFAULT
    });
    let a = decoded(&answer(&mut c, &from_gcs(&proto)));
    assert_eq!(ack_of(&a), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(
        a.iter()
            .any(|m| matches!(m, MavMessage::PROTOCOL_VERSION(_)))
    );
    // A message nobody sends stays DENIED with its reason (only the services' are quiet).
    let a = decoded(&answer(&mut c, &from_gcs(&request_message(9999.0))));
    assert_eq!(ack_of(&a), Some(MavResult::MAV_RESULT_DENIED));
    assert!(a.iter().any(|m| matches!(m, MavMessage::STATUSTEXT(_))));
}

#[test]
fn mission_uploads_are_refused_clears_accepted_items_do_not_exist() {
    let mut c = core(CoreConfig::default());
    let ack = |c: &mut Core, id: u32, payload: &[u8]| {
        let f = answer(c, &raw_from_gcs(id, payload, None));
        assert_eq!(f.len(), 1, "one answer to {id} {payload:?}");
        mission_ack(&f[0])
    };
    // MISSION_COUNT 3 of each type: UNSUPPORTED; MISSION_COUNT 0: ACCEPTED (the empty plan).
    for t in [0u8, 1, 2] {
        assert_eq!(ack(&mut c, 44, &[3, 0, 1, 1, t]), (GCS.0, GCS.1, 3, t));
        assert_eq!(ack(&mut c, 44, &[0, 0, 1, 1, t]), (GCS.0, GCS.1, 0, t));
        assert_eq!(ack(&mut c, 45, &[1, 1, t]), (GCS.0, GCS.1, 0, t), "clear");
        // MISSION_REQUEST_INT / MISSION_REQUEST of item 0: there is none.
        assert_eq!(ack(&mut c, 51, &[0, 0, 1, 1, t]), (GCS.0, GCS.1, 13, t));
        assert_eq!(ack(&mut c, 40, &[0, 0, 1, 1, t]), (GCS.0, GCS.1, 13, t));
    }
    assert_eq!(ack(&mut c, 45, &[1, 1, 255]).2, 0, "clear ALL");
    assert_eq!(
        ack(&mut c, 43, &[1, 1, 255]).2,
        3,
        "list of ALL: unsupported"
    );
    assert_eq!(ack(&mut c, 43, &[1, 1, 9]).2, 3, "unknown type");
    // MAVLink 1 style (no mission_type byte): the mission list.
    let f = answer(&mut c, &raw_from_gcs(43, &[1, 1], None));
    assert_eq!(mission_count(&f[0]), (0, GCS.0, GCS.1, 0));
    // Not for us: no answer (other system; broadcast system 0 is for us).
    assert!(answer(&mut c, &raw_from_gcs(43, &[9, 1, 0], None)).is_empty());
    assert!(answer(&mut c, &raw_from_gcs(43, &[1, 42, 0], None)).is_empty());
    assert_eq!(answer(&mut c, &raw_from_gcs(43, &[0, 0, 1], None)).len(), 1);
}

#[test]
fn with_a_key_unsigned_mission_changes_are_denied_reads_stay_open() {
    let key = SigningKey::from_bytes([7; 32]);
    let table = ParamTable::new(vec![]).unwrap();
    let mut c = Core::new(CoreConfig::default(), table, Some(&key));
    let f = answer(&mut c, &raw_from_gcs(45, &[1, 1, 0], None));
    assert_eq!(mission_ack(&f[0]).2, 14, "unsigned clear: DENIED");
    let f = answer(&mut c, &raw_from_gcs(45, &[1, 1, 0], Some(&key)));
    assert_eq!(mission_ack(&f[0]).2, 0, "signed clear: ACCEPTED");
    let f = answer(&mut c, &raw_from_gcs(43, &[1, 1, 2], None));
    assert_eq!(
        mission_count(&f[0]),
        (0, GCS.0, GCS.1, 2),
        "unsigned read answered"
    );
    assert_eq!(c.stats().rx_unsigned_refused, 1);
}
