//! The safety supervisor: a pure state machine between the measurements and the motors.
//!
//! ```text
//!            all nodes fresh            arm request + checks            critical condition
//!   Init ──────────────────────▶ Standby ─────────────────────▶ Armed ───────────────────▶ Fault
//!     │ bus-off                   ▲  ▲   ◀───── disarm ───────   │                         │
//!     └──────────▶ Fault          │  └──────────── cause gone for recovery_hold_s ──────────┘
//!                                 │
//!   any state ── e-stop (switch or command) ──▶ EStop ── switch released + reset ──▶ Standby
//! ```
//!
//! - Arming only from Standby, only when every node is fresh and E2E-valid, no motor reports a
//!   fault, the bus is not bus-off, no e-stop is active and |tilt| is inside the arming window.
//! - A critical condition while Armed (stale or E2E-invalid IMU or wheel status, an IMU that
//!   reports FAULT or is stuck, a motor fault, bus-off, |tilt| past the fall limit, repeated
//!   overruns) switches to Fault in the same update: the caller writes zero torque and
//!   disabled motors in that cycle. The fault is recorded with its cause and time.
//! - The same conditions in Standby (a node lost while disarmed) also go to Fault, so a
//!   vehicle never arms on a node that just came back; |tilt| in Standby only refuses arming.
//! - Recovery: Fault -> Standby once the cause has been gone for `recovery_hold_s`; never
//!   straight back to Armed: that takes a new, explicit arm request.
//! - Pedals lost while Armed is not a reason to drop a balancing vehicle: the supervisor stays
//!   Armed, reports PEDALS_TIMEOUT and asks for the speed reference to go to zero.
//!
//! Nothing here reads a clock: time comes in with every call.

use std::fmt;
use std::time::Duration;

/// The supervisor's state and the fault code on the bus: the DBC vocabulary's `SUP_STATE` and
/// `FAULT_CODE` (lower-case names in logs, run.csv and summary.json; labels on the bus).
pub use wipcar_dbc::vocab::{FaultCode, SupState};

/// What the supervisor saw: finer than [`FaultCode`] (which is what the bus carries).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultCause {
    /// No valid IMU frame within the timeout.
    ImuTimeout,
    /// IMU frames failing the E2E check (CRC or counter).
    ImuE2e,
    /// The IMU reports IMU_STATUS = FAULT.
    ImuStatus,
    /// IMU values bit-identical for too many frames while the counter runs.
    ImuStuck,
    /// No valid left wheel status within the timeout.
    WheelLeftTimeout,
    /// No valid right wheel status within the timeout.
    WheelRightTimeout,
    /// Left wheel status failing E2E.
    WheelLeftE2e,
    /// Right wheel status failing E2E.
    WheelRightE2e,
    /// Left motor reports a fault (state FAULT/WATCHDOG or a fault bit).
    MotorLeft,
    /// Right motor reports a fault.
    MotorRight,
    /// The CAN controller is bus-off.
    BusOff,
    /// |tilt| past the fall limit.
    TiltLimit,
    /// No valid pedal frame within the timeout (or pedal status FAULT).
    PedalsTimeout,
    /// Emergency stop switch or command.
    EstopRequest,
    /// Too many consecutive control-cycle overruns.
    Overrun,
}

impl FaultCause {
    /// The code on the bus.
    pub fn code(self) -> FaultCode {
        match self {
            FaultCause::ImuTimeout | FaultCause::ImuStuck => FaultCode::ImuTimeout,
            FaultCause::ImuE2e | FaultCause::ImuStatus => FaultCode::ImuE2e,
            FaultCause::WheelLeftTimeout => FaultCode::WheelLTimeout,
            FaultCause::WheelRightTimeout => FaultCode::WheelRTimeout,
            FaultCause::WheelLeftE2e => FaultCode::WheelLE2e,
            FaultCause::WheelRightE2e => FaultCode::WheelRE2e,
            FaultCause::MotorLeft => FaultCode::MotorFaultL,
            FaultCause::MotorRight => FaultCode::MotorFaultR,
            FaultCause::BusOff => FaultCode::BusOff,
            FaultCause::TiltLimit => FaultCode::TiltLimit,
            FaultCause::PedalsTimeout => FaultCode::PedalsTimeout,
            FaultCause::EstopRequest => FaultCode::EstopRequest,
            FaultCause::Overrun => FaultCode::Overrun,
        }
    }

    /// snake_case name (summary.json).
    pub fn name(self) -> &'static str {
        match self {
            FaultCause::ImuTimeout => "imu_timeout",
            FaultCause::ImuE2e => "imu_e2e",
            FaultCause::ImuStatus => "imu_status_fault",
            FaultCause::ImuStuck => "imu_stuck",
            FaultCause::WheelLeftTimeout => "wheel_left_timeout",
            FaultCause::WheelRightTimeout => "wheel_right_timeout",
            FaultCause::WheelLeftE2e => "wheel_left_e2e",
            FaultCause::WheelRightE2e => "wheel_right_e2e",
            FaultCause::MotorLeft => "motor_fault_left",
            FaultCause::MotorRight => "motor_fault_right",
            FaultCause::BusOff => "bus_off",
            FaultCause::TiltLimit => "tilt_limit",
            FaultCause::PedalsTimeout => "pedals_timeout",
            FaultCause::EstopRequest => "estop_request",
            FaultCause::Overrun => "overrun",
        }
    }
}

impl fmt::Display for FaultCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What the supervisor did about a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultAction {
    /// Zero torque and motors disabled (Fault state).
    TorqueOff,
    /// Zero torque and motors disabled (EStop state).
    Estop,
    /// Still balancing; the speed reference ramps to zero.
    SpeedToZero,
}

impl FaultAction {
    /// snake_case name (summary.json).
    pub fn name(self) -> &'static str {
        match self {
            FaultAction::TorqueOff => "torque_off",
            FaultAction::Estop => "estop",
            FaultAction::SpeedToZero => "speed_to_zero",
        }
    }
}

/// One recorded fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRecord {
    /// Detection time (the caller's clock).
    pub t: Duration,
    /// What was seen.
    pub cause: FaultCause,
    /// What was done.
    pub action: FaultAction,
    /// The state it was detected in.
    pub from: SupState,
}

/// Freshness and E2E state of one node's messages, as the node driver reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Freshness {
    /// Never heard (or not yet E2E-valid since start).
    #[default]
    Missing,
    /// Latest valid value younger than the timeout.
    Fresh,
    /// Latest valid value older than the timeout.
    Stale,
    /// Frames arrive but fail the E2E check.
    E2eInvalid,
}

impl Freshness {
    fn ok(self) -> bool {
        self == Freshness::Fresh
    }
}

/// Everything the supervisor judges, gathered by the control loop each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Health {
    /// IMU (tilt and heading messages, the worse of the two).
    pub imu: Freshness,
    /// IMU_STATUS = FAULT.
    pub imu_status_fault: bool,
    /// IMU values frozen.
    pub imu_stuck: bool,
    /// Left wheel status.
    pub wheel_left: Freshness,
    /// Right wheel status.
    pub wheel_right: Freshness,
    /// Left motor reports a fault.
    pub motor_fault_left: bool,
    /// Right motor reports a fault.
    pub motor_fault_right: bool,
    /// Pedals (status FAULT counts as stale).
    pub pedals: Freshness,
    /// Bus-off.
    pub bus_off: bool,
    /// Latest valid tilt, rad.
    pub tilt: Option<f64>,
    /// The pedal node's e-stop switch.
    pub estop_switch: bool,
    /// The seat-occupied switch.
    pub seat_occupied: bool,
    /// The overrun counter passed its fault threshold.
    pub overrun_fault: bool,
}

/// Supervisor parameters (from the configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorConfig {
    /// |tilt| past this while Armed: fault TILT_LIMIT, rad.
    pub fall_tilt_rad: f64,
    /// Arming only inside |tilt| < this, rad.
    pub tilt_window_rad: f64,
    /// Fault -> Standby after the cause has been gone this long.
    pub recovery_hold: Duration,
    /// Require the seat switch for arming.
    pub require_seat_occupied: bool,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            fall_tilt_rad: 0.6,
            tilt_window_rad: 0.2,
            recovery_hold: Duration::from_secs(1),
            require_seat_occupied: false,
        }
    }
}

/// Requests from outside the loop (arm switch, ground station, signals).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Start balancing (Standby -> Armed, after the checks).
    Arm,
    /// Stop balancing (Armed -> Standby).
    Disarm,
    /// Emergency stop (any state -> EStop).
    EStop,
    /// Leave EStop (-> Standby), once the e-stop switch is released.
    Reset,
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    /// The request makes no sense in this state.
    WrongState(SupState),
    /// A node is not fresh and E2E-valid.
    NodeNotReady(&'static str, Freshness),
    /// A motor reports a fault.
    MotorFault(&'static str),
    /// The bus is bus-off.
    BusOff,
    /// |tilt| outside the arming window (value, window).
    TiltOutsideWindow(f64, f64),
    /// No tilt measured yet.
    NoTilt,
    /// The e-stop switch is pressed.
    EstopActive,
    /// The seat is not occupied.
    SeatEmpty,
    /// The IMU reports a fault or is stuck.
    ImuUnhealthy,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::WrongState(s) => write!(f, "not possible in state {s}"),
            Refusal::NodeNotReady(n, fr) => write!(f, "{n} is not ready ({fr:?})"),
            Refusal::MotorFault(m) => write!(f, "{m} motor reports a fault"),
            Refusal::BusOff => f.write_str("CAN bus is bus-off"),
            Refusal::TiltOutsideWindow(t, w) => {
                write!(
                    f,
                    "|tilt| {:.3} rad outside the arming window {w:.3} rad",
                    t.abs()
                )
            }
            Refusal::NoTilt => f.write_str("no tilt measurement yet"),
            Refusal::EstopActive => f.write_str("e-stop switch is pressed"),
            Refusal::SeatEmpty => f.write_str("seat is not occupied"),
            Refusal::ImuUnhealthy => f.write_str("IMU reports a fault or is stuck"),
        }
    }
}

/// The result of one update: what the loop must do this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// State after the update.
    pub state: SupState,
    /// Fault code to send in GW_STATE.
    pub fault_code: FaultCode,
    /// Motors enabled and torque applied (only in Armed).
    pub motors_enabled: bool,
    /// Speed reference must ramp to zero (pedals lost).
    pub speed_to_zero: bool,
    /// A fault recorded in this update.
    pub new_fault: Option<FaultRecord>,
    /// The state changed in this update (from, to).
    pub transition: Option<(SupState, SupState)>,
}

impl Decision {
    /// Logs the update's fault and transition, if any. The control core calls this once the
    /// cycle's frames are on the bus, so formatting and writing a log line never delays the
    /// torque-off frames of the cycle that detected a fault.
    pub fn log(&self, t: Duration) {
        if let Some(f) = &self.new_fault {
            match f.action {
                FaultAction::TorqueOff | FaultAction::Estop => {
                    tracing::warn!(t = f.t.as_secs_f64(), cause = f.cause.name(), from = %f.from, action = f.action.name(), "fault");
                }
                FaultAction::SpeedToZero => {
                    tracing::warn!(
                        t = f.t.as_secs_f64(),
                        cause = f.cause.name(),
                        "degraded: speed reference to zero"
                    );
                }
            }
        }
        if let Some((SupState::Fault, SupState::Standby)) = self.transition {
            tracing::info!(t = t.as_secs_f64(), "fault cleared: standby");
        }
    }
}

/// The supervisor state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    state: SupState,
    fault_code: FaultCode,
    /// Since when every critical condition has been clear (in Fault).
    clear_since: Option<Duration>,
    /// Pedal loss already recorded for the current episode.
    pedals_lost: bool,
    /// Estop latched by a command (released only by Reset).
    estop_commanded: bool,
}

impl Supervisor {
    /// A supervisor in Init.
    pub fn new(cfg: SupervisorConfig) -> Self {
        Supervisor {
            cfg,
            state: SupState::Init,
            fault_code: FaultCode::None,
            clear_since: None,
            pedals_lost: false,
            estop_commanded: false,
        }
    }

    /// The current state.
    pub fn state(&self) -> SupState {
        self.state
    }

    /// The fault code currently reported.
    pub fn fault_code(&self) -> FaultCode {
        self.fault_code
    }

    /// The first critical condition in `h`, in priority order (bus first, then IMU, wheels,
    /// motors, tilt, overrun). `armed` enables the tilt check.
    fn critical(&self, h: &Health, armed: bool) -> Option<FaultCause> {
        if h.bus_off {
            return Some(FaultCause::BusOff);
        }
        match h.imu {
            Freshness::E2eInvalid => return Some(FaultCause::ImuE2e),
            Freshness::Stale | Freshness::Missing => return Some(FaultCause::ImuTimeout),
            Freshness::Fresh => {}
        }
        if h.imu_status_fault {
            return Some(FaultCause::ImuStatus);
        }
        if h.imu_stuck {
            return Some(FaultCause::ImuStuck);
        }
        match h.wheel_left {
            Freshness::E2eInvalid => return Some(FaultCause::WheelLeftE2e),
            Freshness::Stale | Freshness::Missing => return Some(FaultCause::WheelLeftTimeout),
            Freshness::Fresh => {}
        }
        match h.wheel_right {
            Freshness::E2eInvalid => return Some(FaultCause::WheelRightE2e),
            Freshness::Stale | Freshness::Missing => return Some(FaultCause::WheelRightTimeout),
            Freshness::Fresh => {}
        }
        if h.motor_fault_left {
            return Some(FaultCause::MotorLeft);
        }
        if h.motor_fault_right {
            return Some(FaultCause::MotorRight);
        }
        if armed {
            match h.tilt {
                Some(t) if t.abs() > self.cfg.fall_tilt_rad => return Some(FaultCause::TiltLimit),
                None => return Some(FaultCause::ImuTimeout),
                _ => {}
            }
        }
        if h.overrun_fault {
            return Some(FaultCause::Overrun);
        }
        None
    }

    fn estop_active(&self, h: &Health) -> bool {
        h.estop_switch || self.estop_commanded
    }

    fn record(&mut self, t: Duration, cause: FaultCause, action: FaultAction) -> FaultRecord {
        let rec = FaultRecord {
            t,
            cause,
            action,
            from: self.state,
        };
        self.fault_code = cause.code();
        rec
    }

    /// One update per control cycle, at time `t`, with the cycle's health.
    pub fn update(&mut self, t: Duration, h: &Health) -> Decision {
        let before = self.state;
        let mut new_fault = None;
        if self.estop_active(h) && self.state != SupState::EStop {
            new_fault = Some(self.record(t, FaultCause::EstopRequest, FaultAction::Estop));
            self.state = SupState::EStop;
        }
        match self.state {
            SupState::Init => {
                if h.bus_off {
                    new_fault = Some(self.record(t, FaultCause::BusOff, FaultAction::TorqueOff));
                    self.state = SupState::Fault;
                    self.clear_since = None;
                } else if self.critical(h, false).is_none() && h.pedals.ok() {
                    self.state = SupState::Standby;
                    self.fault_code = FaultCode::None;
                }
            }
            SupState::Standby | SupState::Armed => {
                let armed = self.state == SupState::Armed;
                if let Some(cause) = self.critical(h, armed) {
                    new_fault = Some(self.record(t, cause, FaultAction::TorqueOff));
                    self.state = SupState::Fault;
                    self.clear_since = None;
                    self.pedals_lost = false;
                } else if armed && !h.pedals.ok() {
                    if !self.pedals_lost {
                        self.pedals_lost = true;
                        new_fault = Some(self.record(
                            t,
                            FaultCause::PedalsTimeout,
                            FaultAction::SpeedToZero,
                        ));
                    }
                } else if self.pedals_lost && h.pedals.ok() {
                    self.pedals_lost = false;
                    self.fault_code = FaultCode::None;
                } else if !armed && !h.pedals.ok() {
                    // Disarmed: pedals only matter for arming.
                    self.fault_code = FaultCode::PedalsTimeout;
                } else if !armed {
                    self.fault_code = FaultCode::None;
                }
            }
            SupState::Fault => {
                if self.critical(h, false).is_none() && h.pedals.ok() {
                    let since = *self.clear_since.get_or_insert(t);
                    if t.saturating_sub(since) >= self.cfg.recovery_hold {
                        self.state = SupState::Standby;
                        self.fault_code = FaultCode::None;
                        self.clear_since = None;
                    }
                } else {
                    self.clear_since = None;
                }
            }
            SupState::EStop => {}
        }
        let state = self.state;
        Decision {
            state,
            fault_code: self.fault_code,
            motors_enabled: state == SupState::Armed,
            speed_to_zero: state == SupState::Armed && self.pedals_lost,
            new_fault,
            transition: (before != state).then_some((before, state)),
        }
    }

    /// Why arming would be refused now, if it would.
    pub fn arm_check(&self, h: &Health) -> Result<(), Refusal> {
        if self.state != SupState::Standby {
            return Err(Refusal::WrongState(self.state));
        }
        if self.estop_active(h) {
            return Err(Refusal::EstopActive);
        }
        if h.bus_off {
            return Err(Refusal::BusOff);
        }
        for (name, f) in [
            ("IMU", h.imu),
            ("left wheel", h.wheel_left),
            ("right wheel", h.wheel_right),
            ("pedals", h.pedals),
        ] {
            if !f.ok() {
                return Err(Refusal::NodeNotReady(name, f));
            }
        }
        if h.imu_status_fault || h.imu_stuck {
            return Err(Refusal::ImuUnhealthy);
        }
        if h.motor_fault_left {
            return Err(Refusal::MotorFault("left"));
        }
        if h.motor_fault_right {
            return Err(Refusal::MotorFault("right"));
        }
        if self.cfg.require_seat_occupied && !h.seat_occupied {
            return Err(Refusal::SeatEmpty);
        }
        match h.tilt {
            None => Err(Refusal::NoTilt),
            Some(t) if t.abs() >= self.cfg.tilt_window_rad => {
                Err(Refusal::TiltOutsideWindow(t, self.cfg.tilt_window_rad))
            }
            Some(_) => Ok(()),
        }
    }

    /// Shutdown (SIGINT/SIGTERM, end of a run): EStop at once, without recording a fault.
    pub fn shutdown(&mut self, t: Duration) {
        tracing::info!(t = t.as_secs_f64(), from = %self.state, "shutdown: e-stop, torque off");
        self.estop_commanded = true;
        self.state = SupState::EStop;
        self.fault_code = FaultCode::EstopRequest;
    }

    /// A request at time `t`; returns the new state or why it was refused. An accepted EStop
    /// records a fault (returned in the second element).
    pub fn request(
        &mut self,
        t: Duration,
        req: Request,
        h: &Health,
    ) -> (Result<SupState, Refusal>, Option<FaultRecord>) {
        match req {
            Request::Arm => match self.arm_check(h) {
                Ok(()) => {
                    tracing::info!(t = t.as_secs_f64(), "armed");
                    self.state = SupState::Armed;
                    self.fault_code = FaultCode::None;
                    self.pedals_lost = false;
                    (Ok(self.state), None)
                }
                Err(r) => {
                    tracing::info!(t = t.as_secs_f64(), reason = %r, "arm refused");
                    (Err(r), None)
                }
            },
            Request::Disarm => match self.state {
                SupState::Armed => {
                    tracing::info!(t = t.as_secs_f64(), "disarmed");
                    self.state = SupState::Standby;
                    self.pedals_lost = false;
                    self.fault_code = FaultCode::None;
                    (Ok(self.state), None)
                }
                SupState::Standby => (Ok(self.state), None),
                s => (Err(Refusal::WrongState(s)), None),
            },
            Request::EStop => {
                self.estop_commanded = true;
                if self.state == SupState::EStop {
                    return (Ok(self.state), None);
                }
                let rec = self.record(t, FaultCause::EstopRequest, FaultAction::Estop);
                tracing::warn!(t = t.as_secs_f64(), from = %rec.from, "e-stop commanded: torque off");
                self.state = SupState::EStop;
                (Ok(self.state), Some(rec))
            }
            Request::Reset => {
                if self.state != SupState::EStop {
                    return (Err(Refusal::WrongState(self.state)), None);
                }
                if h.estop_switch {
                    return (Err(Refusal::EstopActive), None);
                }
                tracing::info!(t = t.as_secs_f64(), "e-stop reset: standby");
                self.estop_commanded = false;
                self.state = SupState::Standby;
                self.fault_code = FaultCode::None;
                (Ok(self.state), None)
            }
        }
    }
}

#[cfg(test)]
mod tests {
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
        let cases: Vec<(Health, Refusal)> = vec![
            (
                Health {
                    imu: Freshness::Stale,
                    ..healthy()
                },
                Refusal::NodeNotReady("IMU", Freshness::Stale),
            ),
            (
                Health {
                    wheel_left: Freshness::E2eInvalid,
                    ..healthy()
                },
                Refusal::NodeNotReady("left wheel", Freshness::E2eInvalid),
            ),
            (
                Health {
                    wheel_right: Freshness::Missing,
                    ..healthy()
                },
                Refusal::NodeNotReady("right wheel", Freshness::Missing),
            ),
            (
                Health {
                    pedals: Freshness::Stale,
                    ..healthy()
                },
                Refusal::NodeNotReady("pedals", Freshness::Stale),
            ),
            (
                Health {
                    motor_fault_right: true,
                    ..healthy()
                },
                Refusal::MotorFault("right"),
            ),
            (
                Health {
                    bus_off: true,
                    ..healthy()
                },
                Refusal::BusOff,
            ),
            (
                Health {
                    tilt: Some(-0.25),
                    ..healthy()
                },
                Refusal::TiltOutsideWindow(-0.25, 0.2),
            ),
            (
                Health {
                    tilt: None,
                    ..healthy()
                },
                Refusal::NoTilt,
            ),
            (
                Health {
                    estop_switch: true,
                    ..healthy()
                },
                Refusal::EstopActive,
            ),
            (
                Health {
                    seat_occupied: false,
                    ..healthy()
                },
                Refusal::SeatEmpty,
            ),
            (
                Health {
                    imu_stuck: true,
                    ..healthy()
                },
                Refusal::ImuUnhealthy,
            ),
        ];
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

    #[test]
    fn each_critical_condition_trips_armed_to_fault_in_the_same_update() {
        let cases: Vec<(Health, FaultCause, FaultCode)> = vec![
            (
                Health {
                    imu: Freshness::Stale,
                    ..healthy()
                },
                FaultCause::ImuTimeout,
                FaultCode::ImuTimeout,
            ),
            (
                Health {
                    imu: Freshness::E2eInvalid,
                    ..healthy()
                },
                FaultCause::ImuE2e,
                FaultCode::ImuE2e,
            ),
            (
                Health {
                    imu_status_fault: true,
                    ..healthy()
                },
                FaultCause::ImuStatus,
                FaultCode::ImuE2e,
            ),
            (
                Health {
                    imu_stuck: true,
                    ..healthy()
                },
                FaultCause::ImuStuck,
                FaultCode::ImuTimeout,
            ),
            (
                Health {
                    wheel_left: Freshness::Stale,
                    ..healthy()
                },
                FaultCause::WheelLeftTimeout,
                FaultCode::WheelLTimeout,
            ),
            (
                Health {
                    wheel_right: Freshness::Stale,
                    ..healthy()
                },
                FaultCause::WheelRightTimeout,
                FaultCode::WheelRTimeout,
            ),
            (
                Health {
                    wheel_left: Freshness::E2eInvalid,
                    ..healthy()
                },
                FaultCause::WheelLeftE2e,
                FaultCode::WheelLE2e,
            ),
            (
                Health {
                    wheel_right: Freshness::E2eInvalid,
                    ..healthy()
                },
                FaultCause::WheelRightE2e,
                FaultCode::WheelRE2e,
            ),
            (
                Health {
                    motor_fault_left: true,
                    ..healthy()
                },
                FaultCause::MotorLeft,
                FaultCode::MotorFaultL,
            ),
            (
                Health {
                    motor_fault_right: true,
                    ..healthy()
                },
                FaultCause::MotorRight,
                FaultCode::MotorFaultR,
            ),
            (
                Health {
                    bus_off: true,
                    ..healthy()
                },
                FaultCause::BusOff,
                FaultCode::BusOff,
            ),
            (
                Health {
                    tilt: Some(0.61),
                    ..healthy()
                },
                FaultCause::TiltLimit,
                FaultCode::TiltLimit,
            ),
            (
                Health {
                    overrun_fault: true,
                    ..healthy()
                },
                FaultCause::Overrun,
                FaultCode::Overrun,
            ),
        ];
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
}
