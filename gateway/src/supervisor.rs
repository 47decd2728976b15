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

mod faults;
mod health;

pub use faults::{FaultAction, FaultCause, FaultRecord};
pub use health::{Freshness, Health};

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
mod tests;
