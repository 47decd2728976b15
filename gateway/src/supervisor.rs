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
//! - A motor that does not report ENABLED within `[arming] motor_enable_grace_ms` of arming (OFF or
//!   READY while armed: it does not apply the torque the controller counts on) is a motor
//!   fault.
//! - Pedals lost while Armed (the driver's e-stop switch is gone with them): a balancing car is
//!   not dropped at speed; the supervisor reports PEDALS_TIMEOUT, the speed reference ramps to
//!   zero, and once the car has stood still ([`STANDSTILL_SPEED`]) for [`STANDSTILL_HOLD`],
//!   or at the latest [`PEDAL_LOSS_LIMIT`] after the loss, it goes to Fault (torque off at
//!   standstill: a controlled stop). Pedals back before that: normal driving again.
//! - Ground link lost while Armed (when `telemetry.link_loss_action` asks for zero speed or a
//!   disarm): GCS_LINK_LOSS reported, speed reference to zero; back: cleared.
//! - Disarm from a ground station while Armed is refused (it would drop a balancing car and
//!   its driver) unless forced (MAV_CMD_COMPONENT_ARM_DISARM param2 = 21196).
//! - E-stop (switch or command) latches. It clears only by a deliberate sequence: the e-stop
//!   switch released, then either a reset from a ground station (MAV_CMD_DO_FLIGHTTERMINATION
//!   param1 = 0) or, on the pedals, the arm switch turned off and then held on for
//!   [`RESET_HOLD`]. Either goes to Standby, never to Armed: arming then takes a new rising
//!   edge of the arm switch or an arm command.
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

/// The default of [`SupervisorConfig::motor_enable_grace`] (`[arming] motor_enable_grace_ms`).
pub const MOTOR_ENABLE_GRACE: Duration = Duration::from_millis(50);
/// The arm switch held on this long (after the e-stop switch was released and the arm switch
/// off) resets an e-stop from the pedals.
pub const RESET_HOLD: Duration = Duration::from_secs(2);
/// |speed| below this, m/s, is standstill (the controlled stop after a pedal loss).
pub const STANDSTILL_SPEED: f64 = 0.05;
/// Standstill held this long after a pedal loss: torque off (Fault PEDALS_TIMEOUT).
pub const STANDSTILL_HOLD: Duration = Duration::from_secs(1);
/// A pedal loss while armed ends in Fault this long after it at the latest, moving or not.
pub const PEDAL_LOSS_LIMIT: Duration = Duration::from_secs(15);

/// Supervisor parameters (from the configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorConfig {
    /// |tilt| past this while Armed: fault TILT_LIMIT, rad.
    pub fall_tilt_rad: f64,
    /// Arming only inside |tilt| < this, rad.
    pub tilt_window_rad: f64,
    /// Fault -> Standby after the cause has been gone this long.
    pub recovery_hold: Duration,
    /// A motor must report ENABLED this long after arming at the latest.
    pub motor_enable_grace: Duration,
    /// Require the seat switch for arming.
    pub require_seat_occupied: bool,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            fall_tilt_rad: 0.6,
            tilt_window_rad: 0.2,
            recovery_hold: Duration::from_secs(1),
            motor_enable_grace: MOTOR_ENABLE_GRACE,
            require_seat_occupied: false,
        }
    }
}

/// Requests from outside the loop (arm switch, ground station, signals).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Start balancing (Standby -> Armed, after the checks).
    Arm,
    /// Stop balancing (Armed -> Standby). Refused while Armed unless `force` (a balancing
    /// car without torque falls with its driver).
    Disarm {
        /// Disarm even while balancing (MAVLink's force value 21196).
        force: bool,
    },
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
    /// A disarm while balancing, not forced.
    Balancing,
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
            Refusal::Balancing => f.write_str(
                "the vehicle is balancing: a disarm drops it with its driver (force with param2 = 21196)",
            ),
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
    /// Since when the pedals are lost in Armed (the episode recorded once).
    pedals_lost: Option<Duration>,
    /// Since when the car stands still during a pedal loss.
    standstill_since: Option<Duration>,
    /// Ground link loss recorded for the current episode.
    link_lost: bool,
    /// When the current arming began (the motors' enable grace).
    armed_at: Duration,
    /// The pedal reset of an e-stop: the arm switch seen off (with the e-stop switch
    /// released) since the e-stop, and since when it is held on after that.
    reset_off_seen: bool,
    reset_held_since: Option<Duration>,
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
            pedals_lost: None,
            standstill_since: None,
            link_lost: false,
            armed_at: Duration::ZERO,
            reset_off_seen: false,
            reset_held_since: None,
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
    fn critical(&self, t: Duration, h: &Health, armed: bool) -> Option<FaultCause> {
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
        if armed && t.saturating_sub(self.armed_at) > self.cfg.motor_enable_grace {
            if !h.motor_enabled_left {
                return Some(FaultCause::MotorLeft);
            }
            if !h.motor_enabled_right {
                return Some(FaultCause::MotorRight);
            }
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
            self.enter_estop();
        }
        match self.state {
            SupState::Init => {
                if h.bus_off {
                    new_fault = Some(self.record(t, FaultCause::BusOff, FaultAction::TorqueOff));
                    self.state = SupState::Fault;
                    self.clear_since = None;
                } else if self.critical(t, h, false).is_none() && h.pedals.ok() {
                    self.state = SupState::Standby;
                    self.fault_code = FaultCode::None;
                }
            }
            SupState::Standby | SupState::Armed => {
                let armed = self.state == SupState::Armed;
                if let Some(cause) = self.critical(t, h, armed) {
                    new_fault = Some(self.record(t, cause, FaultAction::TorqueOff));
                    self.enter_fault();
                } else if armed {
                    new_fault = self.degraded(t, h);
                } else if !h.pedals.ok() {
                    // Disarmed: pedals only matter for arming.
                    self.fault_code = FaultCode::PedalsTimeout;
                } else {
                    self.fault_code = FaultCode::None;
                }
            }
            SupState::Fault => {
                if self.critical(t, h, false).is_none() && h.pedals.ok() {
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
            SupState::EStop => self.pedal_reset(t, h),
        }
        let state = self.state;
        Decision {
            state,
            fault_code: self.fault_code,
            motors_enabled: state == SupState::Armed,
            speed_to_zero: state == SupState::Armed
                && (self.pedals_lost.is_some() || self.link_lost),
            new_fault,
            transition: (before != state).then_some((before, state)),
        }
    }

    fn enter_fault(&mut self) {
        self.state = SupState::Fault;
        self.clear_since = None;
        self.pedals_lost = None;
        self.standstill_since = None;
        self.link_lost = false;
    }

    /// Armed without a critical condition: the degraded modes (pedals lost, ground link lost),
    /// each recorded once per episode, and the controlled stop that ends a pedal loss.
    fn degraded(&mut self, t: Duration, h: &Health) -> Option<FaultRecord> {
        let mut rec = None;
        if !h.pedals.ok() {
            let since = match self.pedals_lost {
                Some(s) => s,
                None => {
                    rec = Some(self.record(t, FaultCause::PedalsTimeout, FaultAction::SpeedToZero));
                    *self.pedals_lost.insert(t)
                }
            };
            let still = h.speed.is_some_and(|v| v.abs() < STANDSTILL_SPEED);
            let still_since = if still {
                Some(*self.standstill_since.get_or_insert(t))
            } else {
                self.standstill_since = None;
                None
            };
            if still_since.is_some_and(|s| t.saturating_sub(s) >= STANDSTILL_HOLD)
                || t.saturating_sub(since) >= PEDAL_LOSS_LIMIT
            {
                tracing::warn!(
                    t = t.as_secs_f64(),
                    lost_s = t.saturating_sub(since).as_secs_f64(),
                    "pedals still lost: controlled stop, torque off (fault PEDALS_TIMEOUT)"
                );
                let r = self.record(t, FaultCause::PedalsTimeout, FaultAction::TorqueOff);
                self.enter_fault();
                return Some(r);
            }
        } else if self.pedals_lost.take().is_some() {
            self.standstill_since = None;
        }
        // A link loss is recorded in its own update (one record per update: when the pedals
        // were recorded in this one, the link's comes in the next).
        if h.gcs_link_lost && !self.link_lost && rec.is_none() {
            self.link_lost = true;
            rec = Some(self.record(t, FaultCause::GcsLinkLoss, FaultAction::SpeedToZero));
        } else if !h.gcs_link_lost {
            self.link_lost = false;
        }
        // The code says what holds now: the pedals' loss first (the driver's controls), then
        // the link's.
        self.fault_code = if self.pedals_lost.is_some() {
            FaultCode::PedalsTimeout
        } else if self.link_lost {
            FaultCode::GcsLinkLoss
        } else {
            FaultCode::None
        };
        rec
    }

    /// The pedals' e-stop reset (in EStop): the e-stop switch released, the arm switch off,
    /// then held on for [`RESET_HOLD`]: Standby. Only for an e-stop of the switch.
    fn pedal_reset(&mut self, t: Duration, h: &Health) {
        // An e-stop a ground station (or the end of a run) commanded is cleared only by a
        // ground station's reset: the pedals clear only the switch's.
        if self.estop_commanded || h.estop_switch || !h.pedals.ok() {
            self.reset_off_seen = false;
            self.reset_held_since = None;
            return;
        }
        if !h.arm_switch {
            self.reset_off_seen = true;
            self.reset_held_since = None;
            return;
        }
        if !self.reset_off_seen {
            return;
        }
        let since = *self.reset_held_since.get_or_insert(t);
        if t.saturating_sub(since) >= RESET_HOLD {
            tracing::info!(t = t.as_secs_f64(), "e-stop reset from the pedals: standby");
            self.leave_estop();
        }
    }

    fn enter_estop(&mut self) {
        self.state = SupState::EStop;
        self.reset_off_seen = false;
        self.reset_held_since = None;
        self.pedals_lost = None;
        self.standstill_since = None;
        self.link_lost = false;
    }

    fn leave_estop(&mut self) {
        self.estop_commanded = false;
        self.state = SupState::Standby;
        self.fault_code = FaultCode::None;
        self.reset_off_seen = false;
        self.reset_held_since = None;
    }

    /// A failure of the gateway itself (a non-finite torque from the controller): Fault
    /// INTERNAL at once, from any state but EStop. Returns the record.
    pub fn internal_fault(&mut self, t: Duration) -> Option<FaultRecord> {
        if matches!(self.state, SupState::EStop | SupState::Fault) {
            return None;
        }
        let r = self.record(t, FaultCause::Internal, FaultAction::TorqueOff);
        self.enter_fault();
        Some(r)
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
        self.enter_estop();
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
                    self.pedals_lost = None;
                    self.standstill_since = None;
                    self.link_lost = false;
                    self.armed_at = t;
                    (Ok(self.state), None)
                }
                Err(r) => {
                    tracing::info!(t = t.as_secs_f64(), reason = %r, "arm refused");
                    (Err(r), None)
                }
            },
            Request::Disarm { force } => match self.state {
                SupState::Armed if !force => {
                    tracing::warn!(
                        t = t.as_secs_f64(),
                        "disarm refused: balancing (not forced)"
                    );
                    (Err(Refusal::Balancing), None)
                }
                SupState::Armed => {
                    tracing::warn!(
                        t = t.as_secs_f64(),
                        "forced disarm: torque off while balancing"
                    );
                    self.state = SupState::Standby;
                    self.pedals_lost = None;
                    self.standstill_since = None;
                    self.link_lost = false;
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
                self.enter_estop();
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
                self.leave_estop();
                (Ok(self.state), None)
            }
        }
    }
}

#[cfg(test)]
mod tests;
