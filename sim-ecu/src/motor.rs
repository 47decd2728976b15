//! One wheel-motor ECU: command acceptance, watchdog, saturation, first-order torque lag,
//! temperature, state and fault bits. Pure: no bus, no clock; the [`crate::vehicle::Vehicle`]
//! feeds it decoded, E2E-checked commands and steps it with the plant.
//!
//! Behaviour (what the gateway can rely on):
//! - Power-up state READY, torque 0. A valid `MODE = TORQUE` command enables the motor (ENABLED)
//!   and sets the torque target, saturated at +-`rated_torque`; `MODE = DISABLED` returns it to
//!   READY with target 0.
//! - Watchdog: an ENABLED motor that has received no valid command for `watchdog_s` turns its
//!   torque off at once and reports WATCHDOG with FAULT_WATCHDOG set. The state is latched:
//!   TORQUE commands are ignored until a DISABLED command returns the motor to READY.
//! - A `motor_fault` window (scenario) reports FAULT with its fault bit and holds the torque at 0.
//!   After the window the bit clears, the FAULT state stays latched until a DISABLED command.
//! - The applied torque follows the target with a first-order lag of time constant `lag_s`
//!   (exact discretisation per plant step); WATCHDOG and FAULT switch the power stage off
//!   (torque 0 immediately).
//! - Winding temperature: first order towards `ambient + thermal_gain * torque^2`.

use crate::scenario::{MotorConfig, MotorFaultBit};

pub use wipcar_dbc::vocab::MotorState;

/// The fault bits of the status frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultBits {
    /// FAULT_OVERCURRENT.
    pub overcurrent: bool,
    /// FAULT_OVERTEMP.
    pub overtemp: bool,
    /// FAULT_ENCODER.
    pub encoder: bool,
    /// FAULT_WATCHDOG.
    pub watchdog: bool,
}

/// A command as the motor sees it (already decoded and E2E checked).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorCommand {
    /// MODE = TORQUE (true) or DISABLED (false).
    pub torque_mode: bool,
    /// TORQUE_REQ, N m.
    pub torque: f64,
}

/// One wheel-motor ECU.
#[derive(Debug, Clone)]
pub struct WheelMotor {
    config: MotorConfig,
    state: MotorState,
    target: f64,
    commanded: f64,
    applied: f64,
    temperature: f64,
    faults: FaultBits,
    /// Time of the last valid command, ns (None before the first one).
    last_command_ns: Option<u64>,
    injected: Option<MotorFaultBit>,
}

impl WheelMotor {
    /// A powered motor in READY with the given characteristics.
    pub fn new(config: MotorConfig) -> Self {
        WheelMotor {
            config,
            state: MotorState::Ready,
            target: 0.0,
            commanded: 0.0,
            applied: 0.0,
            temperature: config.ambient_c,
            faults: FaultBits::default(),
            last_command_ns: None,
            injected: None,
        }
    }

    /// A valid command received at time `t_ns`.
    pub fn command(&mut self, cmd: MotorCommand, t_ns: u64) {
        self.last_command_ns = Some(t_ns);
        self.commanded = if cmd.torque_mode { cmd.torque } else { 0.0 };
        match (self.state, cmd.torque_mode) {
            (MotorState::Fault, false) if self.injected.is_none() => {
                self.faults = FaultBits::default();
                self.state = MotorState::Ready;
            }
            (MotorState::Watchdog, false) => {
                self.faults.watchdog = false;
                self.state = MotorState::Ready;
            }
            (MotorState::Fault | MotorState::Watchdog, _) => {}
            (_, false) => {
                self.state = MotorState::Ready;
                self.target = 0.0;
            }
            (_, true) => {
                self.state = MotorState::Enabled;
                let r = self.config.rated_torque;
                self.target = if cmd.torque.is_finite() {
                    cmd.torque.clamp(-r, r)
                } else {
                    0.0
                };
            }
        }
    }

    /// Sets or clears the scenario's injected fault (`None` = no fault window active).
    pub fn set_injected_fault(&mut self, fault: Option<MotorFaultBit>) {
        if fault == self.injected {
            return;
        }
        self.injected = fault;
        match fault {
            Some(bit) => {
                match bit {
                    MotorFaultBit::Overcurrent => self.faults.overcurrent = true,
                    MotorFaultBit::Overtemp => self.faults.overtemp = true,
                    MotorFaultBit::Encoder => self.faults.encoder = true,
                }
                self.trip(MotorState::Fault);
            }
            None => {
                // The condition has gone: its bit clears, the FAULT state stays latched.
                let watchdog = self.faults.watchdog;
                self.faults = FaultBits {
                    watchdog,
                    ..FaultBits::default()
                };
            }
        }
    }

    fn trip(&mut self, state: MotorState) {
        self.state = state;
        self.target = 0.0;
        self.applied = 0.0;
    }

    /// Advances the motor by one plant step of `h` seconds ending at `t_ns` (watchdog, lag,
    /// temperature). Returns the mean torque applied over the step, N m.
    pub fn step(&mut self, t_ns: u64, h: f64) -> f64 {
        if self.state == MotorState::Enabled {
            let watchdog_ns = (self.config.watchdog_s * 1e9) as u64;
            let last = self.last_command_ns.unwrap_or(0);
            if t_ns.saturating_sub(last) > watchdog_ns {
                self.faults.watchdog = true;
                self.trip(MotorState::Watchdog);
            }
        }
        // The lag is exact over the step; the plant sees the step's mean torque (zero-order
        // hold equivalent of the exponential).
        let start = self.applied;
        let applied_over_step = if self.config.lag_s > 0.0 {
            let a = (-h / self.config.lag_s).exp();
            self.applied = self.target + (start - self.target) * a;
            self.target + (start - self.target) * (1.0 - a) * self.config.lag_s / h
        } else {
            self.applied = self.target;
            self.target
        };
        let c = &self.config;
        let steady = c.ambient_c + c.thermal_gain * applied_over_step * applied_over_step;
        self.temperature += (steady - self.temperature) * (1.0 - (-h / c.thermal_time_s).exp());
        applied_over_step
    }

    /// The torque applied now, N m.
    pub fn applied(&self) -> f64 {
        self.applied
    }

    /// The last commanded torque (TORQUE_REQ of the last valid TORQUE command; 0 after a
    /// DISABLED one), N m.
    pub fn commanded(&self) -> f64 {
        self.commanded
    }

    /// The torque target after saturation and state logic, N m.
    pub fn target(&self) -> f64 {
        self.target
    }

    /// The state.
    pub fn state(&self) -> MotorState {
        self.state
    }

    /// The fault bits.
    pub fn faults(&self) -> FaultBits {
        self.faults
    }

    /// Winding temperature, degC.
    pub fn temperature(&self) -> f64 {
        self.temperature
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn torque(t: f64) -> MotorCommand {
        MotorCommand {
            torque_mode: true,
            torque: t,
        }
    }
    const DISABLE: MotorCommand = MotorCommand {
        torque_mode: false,
        torque: 0.0,
    };

    #[test]
    fn enables_saturates_and_lags() {
        let mut m = WheelMotor::new(MotorConfig::default());
        assert_eq!(m.state(), MotorState::Ready);
        m.command(torque(500.0), 0);
        assert_eq!(m.state(), MotorState::Enabled);
        assert_eq!(m.target(), 200.0);
        // After one time constant (5 ms at 1 kHz) the lag has covered 1 - 1/e.
        let mut t = 0;
        for _ in 0..5 {
            t += MS;
            m.command(torque(500.0), t);
            m.step(t, 1e-3);
        }
        let expect = 200.0 * (1.0 - (-1.0f64).exp());
        assert!((m.applied() - expect).abs() < 1e-9, "{}", m.applied());
    }

    #[test]
    fn watchdog_trips_latches_and_clears_on_disable() {
        let mut m = WheelMotor::new(MotorConfig::default());
        m.command(torque(50.0), 0);
        let mut t = 0;
        // 20 ms without a command is still within the watchdog ...
        while t < 20 * MS {
            t += MS;
            m.step(t, 1e-3);
        }
        assert_eq!(m.state(), MotorState::Enabled);
        // ... 21 ms is not.
        t += MS;
        m.step(t, 1e-3);
        assert_eq!(m.state(), MotorState::Watchdog);
        assert!(m.faults().watchdog);
        assert_eq!(m.applied(), 0.0);
        m.command(torque(50.0), t);
        assert_eq!(m.state(), MotorState::Watchdog, "latched");
        assert_eq!(m.target(), 0.0);
        m.command(DISABLE, t);
        assert_eq!(m.state(), MotorState::Ready);
        assert!(!m.faults().watchdog);
        m.command(torque(10.0), t);
        assert_eq!(m.state(), MotorState::Enabled);
    }

    #[test]
    fn injected_fault_holds_torque_off_until_cleared_and_disabled() {
        let mut m = WheelMotor::new(MotorConfig::default());
        m.command(torque(80.0), 0);
        m.step(MS, 1e-3);
        m.set_injected_fault(Some(MotorFaultBit::Encoder));
        assert_eq!(m.state(), MotorState::Fault);
        assert!(m.faults().encoder && !m.faults().overcurrent);
        assert_eq!(m.applied(), 0.0);
        m.command(DISABLE, 2 * MS);
        assert_eq!(m.state(), MotorState::Fault, "still faulty");
        m.set_injected_fault(None);
        assert!(!m.faults().encoder);
        assert_eq!(m.state(), MotorState::Fault, "latched");
        m.command(torque(80.0), 3 * MS);
        assert_eq!(m.state(), MotorState::Fault);
        m.command(DISABLE, 4 * MS);
        assert_eq!(m.state(), MotorState::Ready);
    }

    #[test]
    fn temperature_rises_towards_the_steady_state() {
        let cfg = MotorConfig {
            lag_s: 0.0,
            thermal_time_s: 1.0,
            ..MotorConfig::default()
        };
        let mut m = WheelMotor::new(cfg);
        let mut t = 0;
        for _ in 0..10_000 {
            t += MS;
            m.command(torque(200.0), t);
            m.step(t, 1e-3);
        }
        // 10 time constants: within 0.01 % of 25 + 0.0005 * 200^2 = 45 degC.
        assert!((m.temperature() - 45.0).abs() < 0.01, "{}", m.temperature());
    }
}
