#![allow(clippy::unwrap_used)]
use super::*;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn healthy() -> Health {
    Health {
        imu: Freshness::Fresh,
        wheel_left: Freshness::Fresh,
        wheel_right: Freshness::Fresh,
        pedals: Freshness::Fresh,
        tilt: Some(0.05),
        seat_occupied: true,
        ..Health::default()
    }
}

fn armed() -> Supervisor {
    let mut s = Supervisor::new(SupervisorConfig::default());
    let d = s.update(ms(0), &healthy());
    assert_eq!(d.state, SupState::Standby);
    assert_eq!(
        s.request(ms(1), Request::Arm, &healthy()).0,
        Ok(SupState::Armed)
    );
    s
}

#[test]
fn init_waits_for_every_node() {
    let mut s = Supervisor::new(SupervisorConfig::default());
    let mut h = Health::default();
    assert_eq!(s.update(ms(0), &h).state, SupState::Init);
    assert!(!s.update(ms(0), &h).motors_enabled);
    h.imu = Freshness::Fresh;
    h.wheel_left = Freshness::Fresh;
    h.wheel_right = Freshness::Fresh;
    assert_eq!(s.update(ms(2), &h).state, SupState::Init, "pedals missing");
    h.pedals = Freshness::Fresh;
    let d = s.update(ms(4), &h);
    assert_eq!(d.state, SupState::Standby);
    assert_eq!(d.transition, Some((SupState::Init, SupState::Standby)));
    assert!(d.new_fault.is_none());
}

#[test]
fn init_bus_off_is_a_fault() {
    let mut s = Supervisor::new(SupervisorConfig::default());
    let h = Health {
        bus_off: true,
        ..Health::default()
    };
    let d = s.update(ms(3), &h);
    assert_eq!(d.state, SupState::Fault);
    assert_eq!(d.fault_code, FaultCode::BusOff);
    assert_eq!(d.new_fault.unwrap().cause, FaultCause::BusOff);
}

/// The healthy state with one change.
fn with(change: fn(&mut Health)) -> Health {
    let mut h = healthy();
    change(&mut h);
    h
}

/// One unhealthy condition each, with the refusal it gives an arm request.
fn arm_refusals() -> Vec<(Health, Refusal)> {
    vec![
        (
            with(|h| h.imu = Freshness::Stale),
            Refusal::NodeNotReady("IMU", Freshness::Stale),
        ),
        (
            with(|h| h.wheel_left = Freshness::E2eInvalid),
            Refusal::NodeNotReady("left wheel", Freshness::E2eInvalid),
        ),
        (
            with(|h| h.wheel_right = Freshness::Missing),
            Refusal::NodeNotReady("right wheel", Freshness::Missing),
        ),
        (
            with(|h| h.pedals = Freshness::Stale),
            Refusal::NodeNotReady("pedals", Freshness::Stale),
        ),
        (
            with(|h| h.motor_fault_right = true),
            Refusal::MotorFault("right"),
        ),
        (with(|h| h.bus_off = true), Refusal::BusOff),
        (
            with(|h| h.tilt = Some(-0.25)),
            Refusal::TiltOutsideWindow(-0.25, 0.2),
        ),
        (with(|h| h.tilt = None), Refusal::NoTilt),
        (with(|h| h.estop_switch = true), Refusal::EstopActive),
        (with(|h| h.seat_occupied = false), Refusal::SeatEmpty),
        (with(|h| h.imu_stuck = true), Refusal::ImuUnhealthy),
    ]
}

#[test]
fn arm_checks_each_condition() {
    let mut s = Supervisor::new(SupervisorConfig {
        require_seat_occupied: true,
        ..SupervisorConfig::default()
    });
    assert_eq!(
        s.arm_check(&healthy()),
        Err(Refusal::WrongState(SupState::Init))
    );
    s.update(ms(0), &healthy());
    let cases = arm_refusals();
    for (h, why) in cases {
        let (res, rec) = s.request(ms(5), Request::Arm, &h);
        assert_eq!(res, Err(why), "{h:?}");
        assert!(rec.is_none());
        assert_eq!(s.state(), SupState::Standby);
        assert!(!why.to_string().is_empty());
    }
    assert_eq!(
        s.request(ms(6), Request::Arm, &healthy()).0,
        Ok(SupState::Armed)
    );
}

/// One critical condition each, with the cause it is recorded as and the code on the bus.
fn critical_conditions() -> Vec<(Health, FaultCause, FaultCode)> {
    vec![
        (
            with(|h| h.imu = Freshness::Stale),
            FaultCause::ImuTimeout,
            FaultCode::ImuTimeout,
        ),
        (
            with(|h| h.imu = Freshness::E2eInvalid),
            FaultCause::ImuE2e,
            FaultCode::ImuE2e,
        ),
        (
            with(|h| h.imu_status_fault = true),
            FaultCause::ImuStatus,
            FaultCode::ImuE2e,
        ),
        (
            with(|h| h.imu_stuck = true),
            FaultCause::ImuStuck,
            FaultCode::ImuTimeout,
        ),
        (
            with(|h| h.wheel_left = Freshness::Stale),
            FaultCause::WheelLeftTimeout,
            FaultCode::WheelLTimeout,
        ),
        (
            with(|h| h.wheel_right = Freshness::Stale),
            FaultCause::WheelRightTimeout,
            FaultCode::WheelRTimeout,
        ),
        (
            with(|h| h.wheel_left = Freshness::E2eInvalid),
            FaultCause::WheelLeftE2e,
            FaultCode::WheelLE2e,
        ),
        (
            with(|h| h.wheel_right = Freshness::E2eInvalid),
            FaultCause::WheelRightE2e,
            FaultCode::WheelRE2e,
        ),
        (
            with(|h| h.motor_fault_left = true),
            FaultCause::MotorLeft,
            FaultCode::MotorFaultL,
        ),
        (
            with(|h| h.motor_fault_right = true),
            FaultCause::MotorRight,
            FaultCode::MotorFaultR,
        ),
        (
            with(|h| h.bus_off = true),
            FaultCause::BusOff,
            FaultCode::BusOff,
        ),
        (
            with(|h| h.tilt = Some(0.61)),
            FaultCause::TiltLimit,
            FaultCode::TiltLimit,
        ),
        (
            with(|h| h.overrun_fault = true),
            FaultCause::Overrun,
            FaultCode::Overrun,
        ),
    ]
}

#[test]
fn each_critical_condition_trips_armed_to_fault_in_the_same_update() {
    let cases = critical_conditions();
    for (h, cause, code) in cases {
        let mut s = armed();
        let d = s.update(ms(100), &h);
        assert_eq!(d.state, SupState::Fault, "{cause:?}");
        assert!(!d.motors_enabled, "{cause:?}");
        assert_eq!(d.fault_code, code, "{cause:?}");
        assert_eq!(
            d.new_fault,
            Some(FaultRecord {
                t: ms(100),
                cause,
                action: FaultAction::TorqueOff,
                from: SupState::Armed
            })
        );
        assert_eq!(d.transition, Some((SupState::Armed, SupState::Fault)));
        // The fault is recorded once, not every cycle.
        let d2 = s.update(ms(102), &h);
        assert!(d2.new_fault.is_none());
        assert_eq!(d2.fault_code, code);
    }
}

#[test]
fn tilt_only_trips_when_armed() {
    let mut s = Supervisor::new(SupervisorConfig::default());
    let lying = Health {
        tilt: Some(1.2),
        ..healthy()
    };
    assert_eq!(s.update(ms(0), &lying).state, SupState::Standby);
    assert_eq!(s.update(ms(2), &lying).state, SupState::Standby);
    assert!(matches!(
        s.request(ms(3), Request::Arm, &lying).0,
        Err(Refusal::TiltOutsideWindow(..))
    ));
}

#[test]
fn standby_node_loss_is_a_fault_too() {
    let mut s = Supervisor::new(SupervisorConfig::default());
    s.update(ms(0), &healthy());
    let d = s.update(
        ms(10),
        &Health {
            wheel_left: Freshness::Stale,
            ..healthy()
        },
    );
    assert_eq!(d.state, SupState::Fault);
    assert_eq!(d.new_fault.unwrap().from, SupState::Standby);
}

#[test]
fn recovery_goes_through_standby_and_needs_a_new_arm() {
    let mut s = armed();
    let bad = Health {
        imu: Freshness::Stale,
        ..healthy()
    };
    assert_eq!(s.update(ms(100), &bad).state, SupState::Fault);
    // Arm is refused in Fault.
    assert_eq!(
        s.request(ms(101), Request::Arm, &healthy()).0,
        Err(Refusal::WrongState(SupState::Fault))
    );
    // The cause goes, but not for long enough.
    assert_eq!(s.update(ms(200), &healthy()).state, SupState::Fault);
    assert_eq!(s.update(ms(900), &bad).state, SupState::Fault, "came back");
    assert_eq!(s.update(ms(1000), &healthy()).state, SupState::Fault);
    assert_eq!(s.update(ms(1999), &healthy()).state, SupState::Fault);
    let d = s.update(ms(2000), &healthy());
    assert_eq!(d.state, SupState::Standby, "clear for recovery_hold");
    assert_eq!(d.fault_code, FaultCode::None);
    assert!(!d.motors_enabled);
    // It stays in Standby until asked.
    assert_eq!(s.update(ms(3000), &healthy()).state, SupState::Standby);
    assert_eq!(
        s.request(ms(3001), Request::Arm, &healthy()).0,
        Ok(SupState::Armed)
    );
}

#[test]
fn estop_from_any_state_and_reset_only_when_released() {
    for start in ["init", "standby", "armed", "fault"] {
        let mut s = Supervisor::new(SupervisorConfig::default());
        match start {
            "init" => {}
            "standby" => {
                s.update(ms(0), &healthy());
            }
            "armed" => s = armed(),
            _ => {
                s.update(
                    ms(0),
                    &Health {
                        bus_off: true,
                        ..Health::default()
                    },
                );
            }
        }
        let pressed = Health {
            estop_switch: true,
            ..healthy()
        };
        let d = s.update(ms(50), &pressed);
        assert_eq!(d.state, SupState::EStop, "from {start}");
        assert_eq!(d.fault_code, FaultCode::EstopRequest);
        assert!(!d.motors_enabled);
        assert_eq!(d.new_fault.unwrap().action, FaultAction::Estop);
        // Released but not reset: stays.
        assert_eq!(s.update(ms(60), &healthy()).state, SupState::EStop);
        assert_eq!(
            s.request(ms(61), Request::Reset, &pressed).0,
            Err(Refusal::EstopActive)
        );
        assert_eq!(
            s.request(ms(62), Request::Reset, &healthy()).0,
            Ok(SupState::Standby)
        );
        assert_eq!(s.update(ms(64), &healthy()).state, SupState::Standby);
    }
}

#[test]
fn estop_command_latches_until_reset() {
    let mut s = armed();
    let (res, rec) = s.request(ms(10), Request::EStop, &healthy());
    assert_eq!(res, Ok(SupState::EStop));
    assert_eq!(rec.unwrap().cause, FaultCause::EstopRequest);
    assert_eq!(s.update(ms(12), &healthy()).state, SupState::EStop);
    assert!(s.update(ms(12), &healthy()).new_fault.is_none());
    assert_eq!(
        s.request(ms(13), Request::Reset, &healthy()).0,
        Ok(SupState::Standby)
    );
    assert_eq!(s.update(ms(14), &healthy()).state, SupState::Standby);
}

#[test]
fn disarm_only_from_armed_or_standby() {
    let mut s = armed();
    assert_eq!(
        s.request(ms(5), Request::Disarm, &healthy()).0,
        Ok(SupState::Standby)
    );
    assert_eq!(
        s.request(ms(6), Request::Disarm, &healthy()).0,
        Ok(SupState::Standby)
    );
    let mut f = armed();
    f.update(
        ms(7),
        &Health {
            bus_off: true,
            ..healthy()
        },
    );
    assert_eq!(
        f.request(ms(8), Request::Disarm, &healthy()).0,
        Err(Refusal::WrongState(SupState::Fault))
    );
    assert_eq!(
        f.request(ms(8), Request::Reset, &healthy()).0,
        Err(Refusal::WrongState(SupState::Fault))
    );
}

#[test]
fn pedal_loss_keeps_balancing_and_ramps_speed_to_zero() {
    let mut s = armed();
    let lost = Health {
        pedals: Freshness::Stale,
        ..healthy()
    };
    let d = s.update(ms(100), &lost);
    assert_eq!(d.state, SupState::Armed);
    assert!(d.motors_enabled);
    assert!(d.speed_to_zero);
    assert_eq!(d.fault_code, FaultCode::PedalsTimeout);
    let rec = d.new_fault.unwrap();
    assert_eq!(rec.cause, FaultCause::PedalsTimeout);
    assert_eq!(rec.action, FaultAction::SpeedToZero);
    assert!(
        s.update(ms(102), &lost).new_fault.is_none(),
        "recorded once"
    );
    let back = s.update(ms(200), &healthy());
    assert!(!back.speed_to_zero);
    assert_eq!(back.fault_code, FaultCode::None);
    assert!(back.motors_enabled);
}

#[test]
fn priority_bus_before_imu_before_wheels() {
    let mut s = armed();
    let d = s.update(
        ms(1),
        &Health {
            bus_off: true,
            imu: Freshness::Stale,
            wheel_left: Freshness::Stale,
            ..healthy()
        },
    );
    assert_eq!(d.new_fault.unwrap().cause, FaultCause::BusOff);
    let mut s = armed();
    let d = s.update(
        ms(1),
        &Health {
            imu: Freshness::Stale,
            wheel_left: Freshness::Stale,
            ..healthy()
        },
    );
    assert_eq!(d.new_fault.unwrap().cause, FaultCause::ImuTimeout);
}

#[test]
fn codes_match_the_dbc_value_table() {
    for (i, c) in FaultCode::ALL.iter().enumerate() {
        assert_eq!(usize::from(c.raw()), i);
    }
    assert_eq!(FaultCode::Internal.label(), "INTERNAL");
    assert_eq!(SupState::EStop.raw(), 4);
    assert_eq!(SupState::Armed.name(), "armed");
}
