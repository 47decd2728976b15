//! Node drivers on dbc/wipcar.dbc: typed values, freshness, E2E, command frames, mapping.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use wipcar_dbc::{CanFrame, Database, E2eCheck, E2eConfig, E2eSender, E2eState, MessageCodec};
use wipcar_drivers::nodes::{
    FaultCode, FrameCheck, GatewayState, GatewayStateTx, ImuNode, ImuStatus, MotorState, PedalNode,
    PedalStatus, SignalMap, SupState, WheelMode, WheelNode,
};
use wipcar_drivers::{CanBus, Clock, InprocBus, RxFrame, VirtualClock};

const DBC: &str = include_str!("../../dbc/wipcar.dbc");

fn db() -> Database {
    Database::from_str_with_origin(DBC, "wipcar.dbc").unwrap()
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// An ECU-side sender of one message for the tests.
struct Ecu {
    codec: MessageCodec,
    e2e: E2eSender,
    values: Vec<f64>,
}

impl Ecu {
    fn new(db: &Database, name: &str) -> Self {
        let codec = db.message(name).unwrap().clone();
        let e2e = E2eSender::new(&codec).unwrap();
        let values = codec.initial_values();
        Ecu { codec, e2e, values }
    }
    fn set(&mut self, signal: &str, v: f64) -> &mut Self {
        let i = self.codec.signal_index(signal).unwrap();
        self.values[i] = v;
        self
    }
    fn frame(&mut self) -> CanFrame {
        let mut f = self.codec.encode(&self.values).unwrap();
        self.e2e.protect(&mut f).unwrap();
        f
    }
}

fn at(frame: CanFrame, t: Duration) -> RxFrame {
    RxFrame::new(frame, t)
}

#[test]
fn imu_node_tracks_value_age_and_e2e() {
    let db = db();
    let map = SignalMap::default();
    let mut imu = ImuNode::new(&db, &map.imu, E2eConfig::default()).unwrap();
    let mut tilt = Ecu::new(&db, "IMU_TILT");
    let mut yaw = Ecu::new(&db, "IMU_YAW");
    assert!(imu.tilt(ms(0)).is_none(), "nothing before the first frame");

    tilt.set("TILT", 0.1234)
        .set("TILT_RATE", -1.5)
        .set("LONG_ACCEL", 0.25);
    assert_eq!(
        imu.handle(&at(tilt.frame(), ms(2))),
        FrameCheck::Checked(E2eCheck::Ok)
    );
    let l = imu.tilt(ms(3)).unwrap();
    assert!((l.value.tilt - 0.1234).abs() < 1e-9);
    assert!((l.value.tilt_rate + 1.5).abs() < 1e-9);
    assert_eq!(l.value.status, ImuStatus::Ok);
    assert_eq!(l.age, ms(1));
    assert!(!l.valid, "one frame is not enough for E2E Valid");
    assert_eq!(
        imu.handle(&at(tilt.frame(), ms(4))),
        FrameCheck::Checked(E2eCheck::Ok)
    );
    assert!(imu.tilt(ms(4)).unwrap().valid);
    assert_eq!(imu.tilt_health().state, E2eState::Valid);

    // a corrupted frame is refused and does not change the value
    tilt.set("TILT", 0.5);
    let mut bad = tilt.frame();
    bad.data_mut()[3] ^= 0x01;
    assert_eq!(
        imu.handle(&at(bad, ms(6))),
        FrameCheck::Checked(E2eCheck::WrongCrc)
    );
    assert!((imu.tilt(ms(6)).unwrap().value.tilt - 0.1234).abs() < 1e-9);
    assert_eq!(imu.tilt_health().stats.wrong_crc, 1);

    // yaw, with status DEGRADED (2 in the value table)
    yaw.set("HEADING", 6.0)
        .set("YAW_RATE", 0.5)
        .set("IMU_STATUS", 2.0);
    assert_eq!(
        imu.handle(&at(yaw.frame(), ms(6))),
        FrameCheck::Checked(E2eCheck::Ok)
    );
    let y = imu.yaw(ms(6)).unwrap().value;
    assert_eq!(y.status, ImuStatus::Degraded);
    assert!((y.heading - 6.0).abs() < 1e-9);

    // silence: after the timeout (5 cycles of 2 ms) the value stays, marked invalid and old
    imu.poll(ms(40));
    let l = imu.tilt(ms(40)).unwrap();
    assert!(!l.valid);
    assert_eq!(l.age, ms(36));
    assert_eq!(imu.tilt_health().state, E2eState::Invalid);
    assert_eq!(imu.tilt_health().stats.timeouts, 1);

    // frames of other messages are not the IMU's
    let mut pedals = Ecu::new(&db, "PEDALS");
    assert_eq!(imu.handle(&at(pedals.frame(), ms(41))), FrameCheck::NotMine);
}

#[test]
fn wheel_node_decodes_status_and_builds_commands() {
    let db = db();
    let map = SignalMap::default();
    let mut right = WheelNode::new(&db, &map.wheel_right, E2eConfig::default()).unwrap();
    let mut ecu = Ecu::new(&db, "WHEEL_R_STATUS");
    ecu.set("MOTOR_STATE", 2.0)
        .set("WHEEL_SPEED", 12.5)
        .set("WHEEL_POS", 3.0 * 0.0015339807878856412)
        .set("MEAS_TORQUE", -4.5)
        .set("TEMPERATURE", 40.0)
        .set("FAULT_OVERTEMP", 1.0);
    assert_eq!(
        right.handle(&at(ecu.frame(), ms(2))),
        FrameCheck::Checked(E2eCheck::Ok)
    );
    let s = right.status(ms(2)).unwrap().value;
    assert_eq!(s.state, MotorState::Enabled);
    assert!((s.speed - 12.5).abs() < 1e-9);
    assert!((s.measured_torque + 4.5).abs() < 1e-9);
    assert!((s.temperature - 40.0).abs() < 1e-9);
    assert!(s.faults.overtemp && !s.faults.overcurrent && s.faults.any());
    // the left wheel's status is not the right wheel's
    let mut left_ecu = Ecu::new(&db, "WHEEL_L_STATUS");
    assert_eq!(
        right.handle(&at(left_ecu.frame(), ms(2))),
        FrameCheck::NotMine
    );

    // commands: decodable by the DBC, counter advancing, range-checked
    let cmd_codec = db.message("WHEEL_R_CMD").unwrap();
    let i_t = cmd_codec.signal_index("TORQUE_REQ").unwrap();
    let i_m = cmd_codec.signal_index("MODE").unwrap();
    let i_c = cmd_codec.signal_index("COUNTER").unwrap();
    let mut out = vec![0.0; cmd_codec.signal_count()];
    let f1 = right.command(WheelMode::Torque, 12.34).unwrap();
    cmd_codec.decode(&f1, &mut out).unwrap();
    assert!((out[i_t] - 12.34).abs() < 1e-9);
    assert_eq!(out[i_m], 1.0);
    let c1 = out[i_c];
    let f2 = right.command(WheelMode::Disabled, 0.0).unwrap();
    cmd_codec.decode(&f2, &mut out).unwrap();
    assert_eq!(out[i_m], 0.0);
    assert_eq!(out[i_c], (c1 + 1.0) % 15.0);
    let e = right
        .command(WheelMode::Torque, 301.0)
        .expect_err("beyond 300 N.m");
    assert!(e.to_string().contains("TORQUE_REQ"), "{e}");
    // a motor-side receiver accepts the commands
    let mut rx = wipcar_dbc::E2eReceiver::new(cmd_codec, E2eConfig::default()).unwrap();
    assert_eq!(rx.check(&f1, ms(2)), E2eCheck::Ok);
    assert_eq!(rx.check(&f2, ms(4)), E2eCheck::Ok);
}

#[test]
fn pedals_and_gateway_state_over_the_inproc_bus() {
    let db = db();
    let map = SignalMap::default();
    let clock = VirtualClock::new();
    let bus = InprocBus::new(clock.shared());
    let gw = bus.handle();
    let ecu = bus.handle();
    let mut pedals = PedalNode::new(&db, &map.pedals, E2eConfig::default()).unwrap();
    gw.set_filters(&pedals.filters()).unwrap();
    let mut p = Ecu::new(&db, "PEDALS");
    p.set("ACCEL_PEDAL", 0.25)
        .set("DECEL_PEDAL", 0.5)
        .set("SEAT_POS", -0.01)
        .set("SW_ARM", 1.0);
    clock.advance(ms(20));
    ecu.try_send(p.frame()).unwrap();
    let mut gws = GatewayStateTx::new(&db, &map.gateway_state).unwrap();
    ecu.try_send(
        gws.frame(&GatewayState {
            sup_state: SupState::Armed,
            fault_code: FaultCode::None,
            estop: false,
            speed_ref: 0.0,
            heading_ref: 0.0,
        })
        .unwrap(),
    )
    .unwrap();
    let rx = gw.try_recv().unwrap().unwrap();
    assert_eq!(gw.try_recv().unwrap(), None, "the filter kept GW_STATE out");
    assert_eq!(pedals.handle(&rx), FrameCheck::Checked(E2eCheck::Ok));
    let v = pedals.pedals(clock.now()).unwrap().value;
    assert_eq!(v.status, PedalStatus::Ok);
    assert!((v.accel - 0.25).abs() < 1e-9 && (v.decel - 0.5).abs() < 1e-9);
    assert!((v.seat_pos + 0.01).abs() < 1e-9);
    assert!(v.arm && !v.estop && !v.seat_occupied);

    let codec = gws.codec().clone();
    let f = gws
        .frame(&GatewayState {
            sup_state: SupState::Fault,
            fault_code: FaultCode::BusOff,
            estop: true,
            speed_ref: -1.25,
            heading_ref: 3.0,
        })
        .unwrap();
    let mut out = vec![0.0; codec.signal_count()];
    codec.decode(&f, &mut out).unwrap();
    let get = |n: &str| out[codec.signal_index(n).unwrap()];
    assert_eq!(get("SUP_STATE"), 3.0);
    assert_eq!(get("FAULT_CODE"), 9.0);
    assert_eq!(get("ESTOP"), 1.0);
    assert!((get("SPEED_REF") + 1.25).abs() < 1e-9);
    assert!((get("HEADING_REF") - 3.0).abs() < 1e-9);
}

#[test]
fn mapping_deserialises_with_defaults_and_names_bad_entries() {
    let map: SignalMap = toml::from_str(
        r#"
        [imu]
        tilt = "PITCH"
        [wheel_left]
        status_message = "MOTOR_A_STATUS"
        "#,
    )
    .unwrap();
    assert_eq!(map.imu.tilt, "PITCH");
    assert_eq!(
        map.imu.tilt_message, "IMU_TILT",
        "untouched fields keep the defaults"
    );
    assert_eq!(map.wheel_left.status_message, "MOTOR_A_STATUS");
    assert_eq!(map.wheel_right, SignalMap::default().wheel_right);
    let e = toml::from_str::<SignalMap>("[imu]\ntlit = \"X\"\n").expect_err("typo");
    assert!(e.to_string().contains("tlit"), "{e}");

    let db = db();
    let e = ImuNode::new(&db, &map.imu, E2eConfig::default()).expect_err("no PITCH signal");
    assert!(
        e.to_string().contains("PITCH") && e.to_string().contains("IMU_TILT"),
        "{e}"
    );
    let e =
        WheelNode::new(&db, &map.wheel_left, E2eConfig::default()).expect_err("no such message");
    assert!(e.to_string().contains("MOTOR_A_STATUS"), "{e}");
}

#[test]
fn saturating_encoders_clamp_into_the_dbc_range_and_never_refuse() {
    let db = db();
    let map = SignalMap::default();
    let mut left = WheelNode::new(&db, &map.wheel_left, E2eConfig::default()).unwrap();
    let codec = db.message("WHEEL_L_CMD").unwrap();
    let i_t = codec.signal_index("TORQUE_REQ").unwrap();
    let i_m = codec.signal_index("MODE").unwrap();
    let mut out = vec![0.0; codec.signal_count()];
    let mut rx = wipcar_dbc::E2eReceiver::new(codec, E2eConfig::default()).unwrap();
    for (k, (asked, sent)) in [
        (301.0, 300.0),
        (-1e9, -300.0),
        (f64::NAN, 0.0),
        (f64::INFINITY, 0.0),
        (12.5, 12.5),
    ]
    .into_iter()
    .enumerate()
    {
        let f = left.command_saturating(WheelMode::Torque, asked).unwrap();
        codec.decode(&f, &mut out).unwrap();
        assert!((out[i_t] - sent).abs() < 1e-9, "{asked} -> {}", out[i_t]);
        assert_eq!(out[i_m], 1.0);
        assert_eq!(
            rx.check(&f, ms(2 * k as u64 + 2)),
            E2eCheck::Ok,
            "frame {k}"
        );
    }
    // The refusing encoder still refuses.
    assert!(left.command(WheelMode::Torque, 301.0).is_err());

    let mut gws = GatewayStateTx::new(&db, &map.gateway_state).unwrap();
    let gcodec = gws.codec().clone();
    let i_v = gcodec.signal_index("SPEED_REF").unwrap();
    let i_h = gcodec.signal_index("HEADING_REF").unwrap();
    let i_s = gcodec.signal_index("SUP_STATE").unwrap();
    let mut g = vec![0.0; gcodec.signal_count()];
    let f = gws
        .frame_saturating(&GatewayState {
            sup_state: SupState::EStop,
            fault_code: FaultCode::WheelLTimeout,
            estop: true,
            speed_ref: 100.0,
            heading_ref: f64::NAN,
        })
        .unwrap();
    gcodec.decode(&f, &mut g).unwrap();
    assert!((g[i_v] - 32.767).abs() < 1e-9, "{}", g[i_v]);
    assert_eq!(g[i_h], 0.0);
    assert_eq!(
        gcodec.signal(i_s).unwrap().value_of("ESTOP"),
        Some(g[i_s]),
        "the state goes out by its value-table label"
    );
    assert!(
        gws.frame(&GatewayState {
            sup_state: SupState::Armed,
            fault_code: FaultCode::None,
            estop: false,
            speed_ref: 100.0,
            heading_ref: 0.0,
        })
        .is_err(),
        "the refusing encoder still refuses"
    );
}
