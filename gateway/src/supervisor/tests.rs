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
        motor_enabled_left: true,
        motor_enabled_right: true,
        speed: Some(0.8),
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

const DISARM: Request = Request::Disarm { force: false };
const FORCED_DISARM: Request = Request::Disarm { force: true };

#[test]
fn a_disarm_while_balancing_is_refused_unless_forced() {
    let mut s = armed();
    assert_eq!(
        s.request(ms(5), DISARM, &healthy()).0,
        Err(Refusal::Balancing)
    );
    assert!(Refusal::Balancing.to_string().contains("21196"));
    assert_eq!(s.update(ms(6), &healthy()).state, SupState::Armed);
    assert_eq!(
        s.request(ms(7), FORCED_DISARM, &healthy()).0,
        Ok(SupState::Standby)
    );
    let d = s.update(ms(8), &healthy());
    assert_eq!(d.state, SupState::Standby);
    assert!(!d.motors_enabled);
}

#[test]
fn disarm_only_from_armed_or_standby() {
    let mut s = armed();
    assert_eq!(
        s.request(ms(5), FORCED_DISARM, &healthy()).0,
        Ok(SupState::Standby)
    );
    assert_eq!(
        s.request(ms(6), DISARM, &healthy()).0,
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
        f.request(ms(8), FORCED_DISARM, &healthy()).0,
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

/// Pedals lost, at `speed` m/s.
fn lost_at(speed: f64) -> Health {
    Health {
        pedals: Freshness::Stale,
        speed: Some(speed),
        ..healthy()
    }
}

#[test]
fn pedal_loss_ends_in_a_controlled_stop_at_standstill() {
    let mut s = armed();
    // Lost at 100 ms while moving; the speed comes down; standstill from 2.0 s.
    assert!(s.update(ms(100), &lost_at(1.5)).speed_to_zero);
    assert_eq!(s.update(ms(1500), &lost_at(0.4)).state, SupState::Armed);
    assert_eq!(s.update(ms(2000), &lost_at(0.03)).state, SupState::Armed);
    let d = s.update(ms(2999), &lost_at(-0.02));
    assert_eq!(d.state, SupState::Armed, "standstill not yet held for 1 s");
    let d = s.update(ms(3000), &lost_at(0.01));
    assert_eq!(d.state, SupState::Fault, "standstill held 1 s: torque off");
    assert!(!d.motors_enabled);
    assert_eq!(d.fault_code, FaultCode::PedalsTimeout);
    let rec = d.new_fault.unwrap();
    assert_eq!(
        (rec.cause, rec.action),
        (FaultCause::PedalsTimeout, FaultAction::TorqueOff)
    );
    // Moving again in between restarts the standstill hold.
    let mut s = armed();
    s.update(ms(100), &lost_at(0.0));
    s.update(ms(900), &lost_at(0.3));
    assert_eq!(s.update(ms(1500), &lost_at(0.0)).state, SupState::Armed);
    assert_eq!(s.update(ms(2499), &lost_at(0.0)).state, SupState::Armed);
    assert_eq!(s.update(ms(2500), &lost_at(0.0)).state, SupState::Fault);
}

#[test]
fn pedal_loss_ends_at_the_latest_after_its_limit() {
    let mut s = armed();
    s.update(ms(100), &lost_at(2.0));
    let limit = PEDAL_LOSS_LIMIT.as_millis() as u64;
    assert_eq!(
        s.update(ms(99 + limit), &lost_at(2.0)).state,
        SupState::Armed
    );
    assert_eq!(
        s.update(ms(100 + limit), &lost_at(2.0)).state,
        SupState::Fault,
        "still moving, but the limit has passed"
    );
}

#[test]
fn a_lost_ground_link_is_reported_and_zeroes_the_speed() {
    let mut s = armed();
    let lost = Health {
        gcs_link_lost: true,
        ..healthy()
    };
    let d = s.update(ms(10), &lost);
    assert_eq!(d.state, SupState::Armed);
    assert!(d.speed_to_zero && d.motors_enabled);
    assert_eq!(d.fault_code, FaultCode::GcsLinkLoss);
    let rec = d.new_fault.unwrap();
    assert_eq!(
        (rec.cause, rec.action),
        (FaultCause::GcsLinkLoss, FaultAction::SpeedToZero)
    );
    assert!(s.update(ms(12), &lost).new_fault.is_none(), "recorded once");
    let back = s.update(ms(20), &healthy());
    assert!(!back.speed_to_zero);
    assert_eq!(back.fault_code, FaultCode::None);
}

#[test]
fn a_motor_that_does_not_report_enabled_after_arming_is_a_fault() {
    let grace = MOTOR_ENABLE_GRACE.as_millis() as u64;
    for (side, cause) in [(0, FaultCause::MotorLeft), (1, FaultCause::MotorRight)] {
        let ready = with(if side == 0 {
            |h: &mut Health| h.motor_enabled_left = false
        } else {
            |h: &mut Health| h.motor_enabled_right = false
        });
        let mut s = armed(); // armed at 1 ms
        assert_eq!(s.update(ms(1 + grace), &ready).state, SupState::Armed);
        let d = s.update(ms(2 + grace), &ready);
        assert_eq!(d.state, SupState::Fault, "side {side}");
        assert_eq!(d.new_fault.unwrap().cause, cause);
    }
    // Disarmed, a motor that is READY is what it should be.
    let mut s = Supervisor::new(SupervisorConfig::default());
    let ready = with(|h| {
        h.motor_enabled_left = false;
        h.motor_enabled_right = false;
    });
    assert_eq!(s.update(ms(0), &ready).state, SupState::Standby);
    assert_eq!(s.update(ms(500), &ready).state, SupState::Standby);
}

/// The pedals' switches: e-stop, arm.
fn switches(estop: bool, arm: bool) -> Health {
    Health {
        estop_switch: estop,
        arm_switch: arm,
        ..healthy()
    }
}

#[test]
fn the_pedals_reset_an_estop_only_by_the_documented_sequence() {
    let hold = RESET_HOLD.as_millis() as u64;
    let mut s = armed();
    // E-stop pressed while the arm switch is on.
    assert_eq!(
        s.update(ms(10), &switches(true, true)).state,
        SupState::EStop
    );
    // Released, arm switch still on: held for long, no reset (it was never off).
    for t in (20..20 + 2 * hold).step_by(100) {
        assert_eq!(
            s.update(ms(t), &switches(false, true)).state,
            SupState::EStop
        );
    }
    // Arm switch off, then on: held just short of the hold, released: nothing.
    let t0 = 20 + 2 * hold;
    s.update(ms(t0), &switches(false, false));
    s.update(ms(t0 + 10), &switches(false, true));
    assert_eq!(
        s.update(ms(t0 + 9 + hold), &switches(false, true)).state,
        SupState::EStop
    );
    // E-stop pressed during the hold: the sequence starts again.
    s.update(ms(t0 + 9 + hold), &switches(true, true));
    let t1 = t0 + 2 * hold;
    s.update(ms(t1), &switches(false, false));
    s.update(ms(t1 + 10), &switches(false, true));
    assert_eq!(
        s.update(ms(t1 + 9 + hold), &switches(false, true)).state,
        SupState::EStop
    );
    let d = s.update(ms(t1 + 10 + hold), &switches(false, true));
    assert_eq!(d.state, SupState::Standby, "off, then on for the hold");
    assert!(!d.motors_enabled, "a reset never arms");
    assert_eq!(d.fault_code, FaultCode::None);
}

#[test]
fn pedals_and_link_lost_together_report_what_holds_now() {
    let mut s = armed();
    let both = Health {
        pedals: Freshness::Stale,
        gcs_link_lost: true,
        ..healthy()
    };
    let d = s.update(ms(10), &both);
    assert_eq!(d.new_fault.unwrap().cause, FaultCause::PedalsTimeout);
    assert_eq!(d.fault_code, FaultCode::PedalsTimeout);
    let d = s.update(ms(12), &both);
    assert_eq!(
        d.new_fault.unwrap().cause,
        FaultCause::GcsLinkLoss,
        "the link's record in the next update"
    );
    assert_eq!(d.fault_code, FaultCode::PedalsTimeout, "the pedals first");
    // Pedals back, link still lost: GCS_LINK_LOSS, speed still to zero.
    let link_only = Health {
        gcs_link_lost: true,
        ..healthy()
    };
    let d = s.update(ms(14), &link_only);
    assert_eq!(d.fault_code, FaultCode::GcsLinkLoss);
    assert!(d.speed_to_zero && d.new_fault.is_none());
    // Link back too: nothing left.
    let d = s.update(ms(16), &healthy());
    assert_eq!(d.fault_code, FaultCode::None);
    assert!(!d.speed_to_zero);
}

#[test]
fn a_ground_estop_is_not_cleared_from_the_pedals() {
    let hold = RESET_HOLD.as_millis() as u64;
    let mut s = armed();
    assert_eq!(
        s.request(ms(10), Request::EStop, &healthy()).0,
        Ok(SupState::EStop)
    );
    s.update(ms(20), &switches(false, false));
    s.update(ms(30), &switches(false, true));
    assert_eq!(
        s.update(ms(40 + 2 * hold), &switches(false, true)).state,
        SupState::EStop,
        "the pedals' sequence does not clear a ground e-stop"
    );
    assert_eq!(
        s.request(ms(50 + 2 * hold), Request::Reset, &healthy()).0,
        Ok(SupState::Standby),
        "a ground reset does"
    );
}

#[test]
fn an_estop_pressed_during_the_reset_hold_restarts_the_sequence() {
    let hold = RESET_HOLD.as_millis() as u64;
    let mut s = armed();
    s.update(ms(10), &switches(true, false));
    s.update(ms(20), &switches(false, false));
    s.update(ms(30), &switches(false, true));
    // Pressed and released again while the arm switch stays on: the hold must start over
    // from an off, so holding on does not reset.
    s.update(ms(40), &switches(true, true));
    for t in (50..60 + 2 * hold).step_by(50) {
        assert_eq!(
            s.update(ms(t), &switches(false, true)).state,
            SupState::EStop,
            "at {t} ms"
        );
    }
}

#[test]
fn an_internal_fault_turns_torque_off_at_once() {
    let mut s = armed();
    let rec = s.internal_fault(ms(5)).unwrap();
    assert_eq!(
        (rec.cause, rec.action, rec.from),
        (
            FaultCause::Internal,
            FaultAction::TorqueOff,
            SupState::Armed
        )
    );
    assert_eq!(s.state(), SupState::Fault);
    assert_eq!(s.fault_code(), FaultCode::Internal);
    assert!(s.internal_fault(ms(6)).is_none(), "once");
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
