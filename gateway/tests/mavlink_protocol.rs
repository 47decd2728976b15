//! The sans-IO protocol core: properties (every COMMAND_LONG gets exactly one COMMAND_ACK, every
//! PARAM_SET of a known name gets a PARAM_VALUE with the value in force, also when the gateway
//! saves the change for its next start) and the flows the
//! gateway relies on (verdict reasons, link loss, remote driving).
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use mavlink::MAVLinkMessageRaw;
use mavlink::dialects::common::*;
use proptest::prelude::*;
use wipcar_gateway::mavlink::frame::decode;
use wipcar_gateway::mavlink::*;

fn table() -> ParamTable {
    ParamTable::new(vec![
        ParamSpec::new("CTL_K_TILT", 900.0, 0.0, 10_000.0, ArmedRule::DisarmedOnly),
        ParamSpec::new("LIM_SPEED", 3.0, 0.0, 5.0, ArmedRule::Anytime),
        ParamSpec::new("CTL_RATE_HZ", 500.0, 50.0, 1000.0, ArmedRule::DisarmedOnly).integer(),
    ])
    .unwrap()
}

fn raw(msg: &MavMessage) -> MAVLinkMessageRaw {
    let mut c = FrameCodec::new(255, None);
    let mut p = FrameParser::default();
    p.push(&c.encode(msg));
    p.next_frame().unwrap()
}

/// Sent messages among the effects; asks answered with `verdict`, repeatedly, until none is left.
fn run(
    core: &mut Core,
    fx: Vec<Effect>,
    verdict: &Verdict,
) -> (Vec<MavMessage>, Vec<Request>, Vec<GroundCommand>) {
    let (mut sent, mut asked, mut told) = (Vec::new(), Vec::new(), Vec::new());
    let mut todo = fx;
    while !todo.is_empty() {
        let mut next = Vec::new();
        for e in todo {
            match e {
                Effect::Send(bytes) => {
                    let mut p = FrameParser::default();
                    p.push(&bytes);
                    let f = p.next_frame().expect("a valid frame");
                    assert!(p.next_frame().is_none(), "one frame per Send");
                    match decode(&f) {
                        Ok(m) => sent.push(m),
                        // Only the ACK of a command id the dialect does not know is built raw.
                        Err(e) => assert_eq!(f.message_id(), 77, "undecodable frame sent: {e:?}"),
                    }
                }
                Effect::Ask { token, request } => {
                    asked.push(request);
                    core.complete(token, verdict, &mut next);
                }
                Effect::Tell(c) => told.push(c),
            }
        }
        todo = next;
    }
    (sent, asked, told)
}

fn snap(state: SupState) -> TelemetrySnapshot {
    TelemetrySnapshot {
        state,
        ..TelemetrySnapshot::default()
    }
}

/// A core that has seen one snapshot, Armed or Standby, and no effects pending.
fn started(armed: bool) -> (Core, Vec<Effect>) {
    let mut core = Core::new(CoreConfig::default(), table(), None);
    let mut fx = Vec::new();
    let state = if armed {
        SupState::Armed
    } else {
        SupState::Standby
    };
    core.tick(Duration::ZERO, &snap(state), &mut fx);
    fx.clear();
    (core, fx)
}

fn command_long(command: u16, p: [f32; 7], target: u8) -> Vec<u8> {
    // Raw payload so that command ids the dialect does not know can be sent too.
    let mut payload = Vec::new();
    for v in p {
        payload.extend_from_slice(&v.to_le_bytes());
    }
    payload.extend_from_slice(&command.to_le_bytes());
    payload.extend_from_slice(&[target, 1, 0]);
    while payload.last() == Some(&0) {
        payload.pop(); // MAVLink 2 trims trailing zeros
    }
    let mut f = vec![0xFD, payload.len() as u8, 0, 0, 7, 255, 190, 76, 0, 0];
    f.extend_from_slice(&payload);
    let crc = mavlink::calculate_crc(&f[1..], 152);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

const COMMANDS: [u16; 12] = [
    400, 185, 511, 510, 512, 520, 519, 21, 22, 176, 31_999, 65_535,
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn every_command_long_gets_exactly_one_ack(
        cmd in prop::sample::select(&COMMANDS[..]),
        p in prop::array::uniform7(prop_oneof![Just(0.0f32), Just(1.0f32), Just(21196.0f32), Just(30.0f32), Just(148.0f32), Just(f32::NAN), Just(f32::INFINITY), Just(-1.0f32), -1e6f32..1e6f32, any::<f32>()]),
        target in prop_oneof![Just(0u8), Just(1u8), Just(2u8)],
        accept in any::<bool>(),
        armed in any::<bool>(),
    ) {
        let (mut core, mut fx) = started(armed);
        let mut parser = FrameParser::default();
        parser.push(&command_long(cmd, p, target));
        let f = parser.next_frame().unwrap();
        core.on_frame(Duration::from_millis(1), &f, &mut fx);
        let verdict = if accept { Verdict::accepted() } else { Verdict::denied("no") };
        // Unknown command ids come back as raw ACK frames: count by message id.
        let mut acks = 0;
        let mut ack_cmd = None;
        for e in std::mem::take(&mut fx) {
            if let Effect::Send(b) = &e {
                let mut pp = FrameParser::default();
                pp.push(b);
                let r = pp.next_frame().unwrap();
                if r.message_id() == 77 {
                    acks += 1;
                    ack_cmd = Some(u16::from_le_bytes([r.payload()[0], r.payload()[1]]));
                }
                continue;
            }
            let (sent, _, _) = run(&mut core, vec![e], &verdict);
            for m in sent {
                if let MavMessage::COMMAND_ACK(a) = m {
                    acks += 1;
                    ack_cmd = Some(a.command as u16);
                }
            }
        }
        if target == 2 {
            prop_assert_eq!(acks, 0, "a command for another system is not ours to answer");
        } else {
            prop_assert_eq!(acks, 1);
            prop_assert_eq!(ack_cmd, Some(cmd));
        }
    }

    #[test]
    fn every_param_set_gets_the_value_in_force(
        name in prop::sample::select(vec!["CTL_K_TILT", "LIM_SPEED", "CTL_RATE_HZ", "GCS_TIMEOUT"]),
        value in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(2.5f32), Just(600.0f32), -1e5f32..1e5f32],
        armed in any::<bool>(),
        answer in 0u8..3,
    ) {
        let (mut core, mut fx) = started(armed);
        let before = core.params().value(name).unwrap();
        let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        core.on_frame(Duration::from_millis(1), &raw(&msg), &mut fx);
        // The gateway applies it now, refuses it, or saves it for its next start.
        let verdict = match answer {
            0 => Verdict::accepted(),
            1 => Verdict::denied("gateway says no"),
            _ => Verdict::pending("applies at the next start"),
        };
        let (sent, _, _) = run(&mut core, fx, &verdict);
        let values: Vec<_> = sent.iter().filter_map(|m| match m {
            MavMessage::PARAM_VALUE(v) => Some(v.clone()),
            _ => None,
        }).collect();
        let texts: Vec<String> = sent.iter().filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
            _ => None,
        }).collect();
        prop_assert_eq!(values.len(), 1);
        let after = core.params().value(name).unwrap();
        prop_assert_eq!(values[0].param_value.to_bits(), after.to_bits());
        prop_assert_eq!(values[0].param_id.to_str().unwrap(), name);
        let index = core.params().index_of(name).unwrap();
        let spec = core.params().get(index).unwrap().clone();
        let checks_pass = spec.check(value).is_ok() && !(armed && spec.rule == ArmedRule::DisarmedOnly);
        let gateway = spec.owner == ParamOwner::Gateway;
        if checks_pass && (!gateway || answer == 0) {
            prop_assert_eq!(after, value);
            prop_assert_eq!(core.params().pending(index), None);
        } else if checks_pass && answer == 2 {
            // Saved, not in force: the answer carries the old value and the text says so.
            prop_assert_eq!(after.to_bits(), before.to_bits());
            if value != before {
                prop_assert_eq!(core.params().pending(index), Some(value));
                prop_assert!(texts.iter().any(|t| t.contains("pending")), "{:?}", texts);
            }
            prop_assert_eq!(core.stats().params_pending, 1);
        } else {
            prop_assert_eq!(after.to_bits(), before.to_bits());
            prop_assert_eq!(core.params().pending(index), None);
            prop_assert!(!texts.is_empty(), "a refusal says why");
        }
    }

    #[test]
    fn random_frames_never_panic(
        id in prop_oneof![Just(75u32), Just(76u32), 0u32..400],
        payload in prop_oneof![
            prop::collection::vec(any::<u8>(), 0..40),
            prop::collection::vec(any::<u8>(), 0..255),
        ],
    ) {
        let mut core = Core::new(CoreConfig { allow_remote_driving: true, ..CoreConfig::default() }, table(), None);
        let mut f = vec![0xFD, payload.len() as u8, 0, 0, 0, 255, 190];
        f.extend_from_slice(&id.to_le_bytes()[..3]);
        f.extend_from_slice(&payload);
        let crc = mavlink::calculate_crc(&f[1..], <MavMessage as mavlink::Message>::extra_crc(id));
        f.extend_from_slice(&crc.to_le_bytes());
        let mut p = FrameParser::default();
        p.push(&f);
        let mut fx = Vec::new();
        while let Some(r) = p.next_frame() {
            core.on_frame(Duration::from_millis(5), &r, &mut fx);
        }
        // COMMAND_INT / COMMAND_LONG: command u16 at payload byte 28, target system 30,
        // component 31; MAVLink 2 trims trailing zeros, so missing bytes are zeros (an empty
        // payload is command 0, which the common dialect does not define).
        let mut full = [0u8; 33];
        let n = payload.len().min(33);
        full[..n].copy_from_slice(&payload[..n]);
        let command = u16::from_le_bytes([full[28], full[29]]);
        let for_us = matches!(id, 75 | 76) && full[30] <= 1 && full[31] <= 1;
        // Every frame sent is one CRC-valid frame; undecodable ones may only be the raw ACK of a
        // command id the dialect does not know, and carry that id and UNSUPPORTED.
        let mut acks = 0;
        let mut decoded = Vec::new();
        for e in fx {
            if let Effect::Send(bytes) = &e {
                let mut pp = FrameParser::default();
                pp.push(bytes);
                let r = pp.next_frame().expect("a CRC-valid frame");
                prop_assert!(pp.next_frame().is_none(), "one frame per Send");
                if decode(&r).is_err() {
                    prop_assert_eq!(r.message_id(), 77, "only a raw COMMAND_ACK may be undecodable");
                    prop_assert!(for_us, "an ACK only answers a command addressed to us");
                    prop_assert_eq!(u16::from_le_bytes([r.payload()[0], r.payload()[1]]), command);
                    prop_assert_eq!(r.payload()[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
                    acks += 1;
                    continue;
                }
            }
            decoded.push(e);
        }
        let (sent, _, _) = run(&mut core, decoded, &Verdict::accepted());
        for m in &sent {
            if let MavMessage::COMMAND_ACK(a) = m {
                prop_assert!(for_us, "an ACK only answers a command addressed to us");
                prop_assert_eq!(a.command as u16, command);
                acks += 1;
            }
        }
        prop_assert_eq!(acks, usize::from(for_us), "a command for us gets exactly one ACK");
    }
}

/// The case that made `random_frames_never_panic` flaky: a COMMAND_INT with an empty payload is
/// command 0 for system 0 (MAVLink 2 zero trimming), a command id the dialect lacks. The core
/// answers it (UNSUPPORTED) with a raw ACK that the Rust dialect cannot decode back
/// (`InvalidEnum MavCmd 0`) but that is a valid frame for any ground station.
#[test]
fn command_int_with_an_empty_payload_gets_an_unsupported_ack() {
    for id in [75u32, 76] {
        let mut core = Core::new(CoreConfig::default(), table(), None);
        let mut f = vec![0xFD, 0, 0, 0, 0, 255, 190];
        f.extend_from_slice(&id.to_le_bytes()[..3]);
        let crc = mavlink::calculate_crc(&f[1..], <MavMessage as mavlink::Message>::extra_crc(id));
        f.extend_from_slice(&crc.to_le_bytes());
        let mut p = FrameParser::default();
        p.push(&f);
        let mut fx = Vec::new();
        core.on_frame(Duration::ZERO, &p.next_frame().unwrap(), &mut fx);
        let frames: Vec<_> = fx
            .iter()
            .filter_map(|e| match e {
                Effect::Send(b) => {
                    let mut pp = FrameParser::default();
                    pp.push(b);
                    pp.next_frame()
                }
                _ => None,
            })
            .collect();
        assert_eq!(frames.len(), 1, "{id}: exactly one answer");
        let r = &frames[0];
        assert_eq!(r.message_id(), 77);
        assert_eq!(
            &r.payload()[..3],
            &[0, 0, MavResult::MAV_RESULT_UNSUPPORTED as u8]
        );
        assert!(decode(r).is_err(), "command 0 has no MavCmd variant");
        assert_eq!(core.stats().acks, 1);
    }
}

/// SET_POSITION_TARGET_LOCAL_NED in the body frame: forward speed `vx` and NED yaw `yaw`.
fn body_target(vx: f32, yaw: f32) -> MAVLinkMessageRaw {
    raw(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx,
            yaw,
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_BODY_FRD,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
        },
    ))
}

#[test]
fn non_finite_setpoints_never_reach_the_gateway() {
    let cfg = CoreConfig {
        allow_remote_driving: true,
        ..CoreConfig::default()
    };
    let mut core = Core::new(cfg, table(), None);
    for (vx, yaw) in [(f32::NAN, 0.0), (1.0, f32::NAN), (f32::INFINITY, 0.0)] {
        let mut fx = Vec::new();
        core.on_frame(Duration::ZERO, &body_target(vx, yaw), &mut fx);
        let (_, _, told) = run(&mut core, fx, &Verdict::accepted());
        assert!(told.is_empty(), "{vx} {yaw}: {told:?}");
    }
    assert_eq!(core.stats().rx_setpoints_ignored, 3);
    let mut fx = Vec::new();
    core.on_frame(Duration::ZERO, &body_target(0.5, 0.25), &mut fx);
    let (speed, heading) = one_setpoint(&mut core, fx);
    let HeadingSetpoint::Absolute(h) = heading else {
        panic!("{heading:?}")
    };
    assert!((speed - 0.5).abs() < 1e-6);
    assert!(
        (h + 0.25).abs() < 1e-6,
        "NED yaw 0.25 = heading -0.25 (counter-clockwise positive)"
    );
}

/// MAV_CMD_COMPONENT_ARM_DISARM to us with `param1` (1 arm, 0 disarm) and `param2`.
fn arm_disarm(param1: f32, param2: f32) -> MAVLinkMessageRaw {
    raw(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1,
        param2,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    }))
}

#[test]
fn arm_denial_carries_the_supervisors_reason() {
    let mut core = Core::new(CoreConfig::default(), table(), None);
    let mut fx = Vec::new();
    core.on_frame(Duration::ZERO, &arm_disarm(1.0, 0.0), &mut fx);
    let (sent, asked, _) = run(
        &mut core,
        fx,
        &Verdict::denied("tilt 0.31 rad outside the arming window"),
    );
    assert_eq!(asked, vec![Request::Arm]);
    let texts: Vec<String> = sent
        .iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap().to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(
        texts,
        ["arm/disarm: tilt 0.31 rad outside the arming", "window"],
        "long reasons are split, not cut"
    );
    assert!(sent.iter().any(
        |m| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_DENIED)
    ));
    // Forced disarm is recognised by the magic number.
    let mut fx = Vec::new();
    core.on_frame(Duration::ZERO, &arm_disarm(0.0, 21196.0), &mut fx);
    let (_, asked, _) = run(&mut core, fx, &Verdict::accepted());
    assert_eq!(asked, vec![Request::Disarm { force: true }]);
}

fn flight_termination(param1: f32) -> MAVLinkMessageRaw {
    raw(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1,
        command: MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    }))
}

#[test]
fn flight_termination_stops_and_its_zero_resets_the_estop() {
    let mut core = Core::new(CoreConfig::default(), table(), None);
    for (p1, expected) in [
        (1.0, vec![Request::EmergencyStop]),
        (0.0, vec![Request::ResetEstop]),
        (0.3, vec![]),
    ] {
        let mut fx = Vec::new();
        core.on_frame(Duration::ZERO, &flight_termination(p1), &mut fx);
        let (sent, asked, _) = run(&mut core, fx, &Verdict::accepted());
        assert_eq!(asked, expected, "param1 {p1}");
        let result = sent.iter().find_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        });
        let want = if expected.is_empty() {
            MavResult::MAV_RESULT_DENIED
        } else {
            MavResult::MAV_RESULT_ACCEPTED
        };
        assert_eq!(result, Some(want), "param1 {p1}");
    }
}

/// Runs the effects; they must tell the gateway exactly one setpoint: (speed, heading).
fn one_setpoint(core: &mut Core, fx: Vec<Effect>) -> (f64, HeadingSetpoint) {
    let (_, _, told) = run(core, fx, &Verdict::accepted());
    match &told[..] {
        [GroundCommand::Setpoint(RemoteSetpoint { speed, heading })] => (*speed, *heading),
        other => panic!("one setpoint expected: {other:?}"),
    }
}

fn gcs_heartbeat() -> MAVLinkMessageRaw {
    raw(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..HEARTBEAT_DATA::default()
    }))
}

#[test]
fn gcs_link_loss_and_recovery() {
    let mut core = Core::new(CoreConfig::default(), table(), None);
    let s = snap(SupState::Armed);
    let mut fx = Vec::new();
    core.tick(Duration::ZERO, &s, &mut fx);
    let (_, _, told) = run(&mut core, std::mem::take(&mut fx), &Verdict::accepted());
    assert!(told.is_empty(), "no GCS seen yet: no link-loss action");
    core.tick(Duration::from_secs(10), &s, &mut fx);
    let (_, _, told) = run(&mut core, std::mem::take(&mut fx), &Verdict::accepted());
    assert!(told.is_empty(), "a vehicle without a GCS never loses it");
    core.on_frame(Duration::from_secs(10), &gcs_heartbeat(), &mut fx);
    core.tick(Duration::from_millis(12_900), &s, &mut fx);
    let (_, _, told) = run(&mut core, std::mem::take(&mut fx), &Verdict::accepted());
    assert!(told.is_empty(), "2.9 s is inside the 3 s timeout");
    core.tick(Duration::from_millis(13_100), &s, &mut fx);
    let (sent, _, told) = run(&mut core, std::mem::take(&mut fx), &Verdict::accepted());
    assert!(
        matches!(
            told[..],
            [GroundCommand::GcsLinkLost {
                action: LinkLossAction::ZeroSpeed
            }]
        ),
        "{told:?}"
    );
    assert!(sent.iter().any(|m| matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap().contains("GCS link lost"))));
    core.tick(Duration::from_millis(14_000), &s, &mut fx);
    let (_, _, told) = run(&mut core, std::mem::take(&mut fx), &Verdict::accepted());
    assert!(told.is_empty(), "reported once");
    core.on_frame(Duration::from_secs(15), &gcs_heartbeat(), &mut fx);
    let (_, _, told) = run(&mut core, std::mem::take(&mut fx), &Verdict::accepted());
    assert!(matches!(told[..], [GroundCommand::GcsLinkRegained]));
}

#[test]
fn remote_setpoints_only_when_allowed() {
    let stick = raw(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 500,
        r: -1000,
        target: 1,
        ..MANUAL_CONTROL_DATA::default()
    }));
    let mut core = Core::new(CoreConfig::default(), table(), None);
    let mut fx = Vec::new();
    core.on_frame(Duration::ZERO, &stick, &mut fx);
    let (sent, _, told) = run(&mut core, fx, &Verdict::accepted());
    assert!(told.is_empty());
    assert!(sent.iter().any(|m| matches!(m, MavMessage::STATUSTEXT(_))));
    assert_eq!(core.stats().rx_setpoints_ignored, 1);

    let cfg = CoreConfig {
        allow_remote_driving: true,
        remote_max_speed: 2.0,
        remote_max_yaw_rate: 0.5,
        ..CoreConfig::default()
    };
    let mut core = Core::new(cfg, table(), None);
    let mut fx = Vec::new();
    core.on_frame(Duration::ZERO, &stick, &mut fx);
    let (speed, heading) = one_setpoint(&mut core, std::mem::take(&mut fx));
    let HeadingSetpoint::Rate(r) = heading else {
        panic!("{heading:?}")
    };
    assert!((speed - 1.0).abs() < 1e-9);
    assert!(
        (r - 0.5).abs() < 1e-9,
        "yaw stick left = counter-clockwise = positive"
    );
    core.tick(
        Duration::from_millis(1500),
        &TelemetrySnapshot::default(),
        &mut fx,
    );
    let (_, _, told) = run(&mut core, fx, &Verdict::accepted());
    assert!(
        matches!(told[..], [GroundCommand::SetpointReleased]),
        "{told:?}"
    );
}

#[test]
fn signed_core_refuses_unsigned_commands() {
    let key = SigningKey::from_bytes([3; 32]);
    let mut core = Core::new(CoreConfig::default(), table(), Some(&key));
    let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    });
    let mut fx = Vec::new();
    core.on_frame(Duration::ZERO, &raw(&msg), &mut fx);
    let (sent, asked, _) = run(&mut core, std::mem::take(&mut fx), &Verdict::accepted());
    assert!(asked.is_empty(), "never reaches the supervisor");
    assert!(sent.iter().any(
        |m| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_DENIED)
    ));
    assert_eq!(core.stats().rx_unsigned_refused, 1);
    // Signed with the key: accepted.
    let mut c = FrameCodec::new(255, Some(&key));
    let mut p = FrameParser::default();
    p.push(&c.encode(&msg));
    core.on_frame(Duration::ZERO, &p.next_frame().unwrap(), &mut fx);
    let (_, asked, _) = run(&mut core, fx, &Verdict::accepted());
    assert_eq!(asked, vec![Request::Arm]);
}
