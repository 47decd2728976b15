//! The emulated WIP-car as a steppable, deterministic library type: the plant (RK4 of
//! [`crate::dynamics`] at its own fixed rate), the two wheel-motor ECUs, the IMU node and the
//! pedal node, with the scenario's noise, pedal profile and faults.
//!
//! [`Vehicle`] does no I/O and reads no clock. A driver feeds it the frames it receives
//! ([`Vehicle::receive`], with their timestamps) and advances it to a time
//! ([`Vehicle::advance_to`]), which returns the frames due by then, each with its due time. The
//! same type runs under the wall-clock driver ([`crate::wall_clock`]) and the virtual-time
//! lock-step driver ([`crate::lockstep`]); given the same inputs at the same times it produces
//! the same frames, bit for bit.
//!
//! ```
//! use std::time::Duration;
//! use wipcar_dbc::Database;
//! use wipcar_sim_ecu::{scenario::Scenario, vehicle::Vehicle};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let db = Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc"))?;
//! let mut v = Vehicle::new(&db, &Scenario::paper()?)?;
//! let mut out = Vec::new();
//! v.advance_to(Duration::from_millis(2), &mut out)?;
//! // Slot 0: all five messages; slot 2 ms: all but PEDALS (20 ms). IMU_TILT ends each slot.
//! assert_eq!(out.len(), 5 + 4);
//! assert_eq!(db.message_by_id(out[8].frame.id()).map(|m| m.name()), Some("IMU_TILT"));
//! assert_eq!(v.next_due(), Duration::from_millis(4));
//! assert_eq!(v.truth().t, 0.002);
//! # Ok(()) }
//! ```
//!
//! # Frames
//! The messages and signals are those a gateway's mapping names ([`Vehicle::with_mapping`];
//! [`Vehicle::new`] takes wipcar.dbc's, the names used below); a message named by several parts
//! of the map (both wheels' status) is one frame carrying them all.
//! Every frame is encoded with the DBC's codecs (ids, lengths, scalings, ranges: nothing is
//! written here) and protected with [`E2eSender`](wipcar_dbc::E2eSender); each message goes out every
//! `GenMsgCycleTime`, all phases starting at t = 0. Within one time slot the order is fixed:
//! `WHEEL_L_STATUS`, `WHEEL_R_STATUS`, `PEDALS`, `IMU_YAW`, `IMU_TILT`: the IMU_TILT frame, which
//! triggers the gateway's control cycle, is the last of its slot, so every other measurement of
//! that instant is already on the bus when it arrives. Each frame's content is taken from the
//! plant at its due time. Values are saturated to the signal's DBC range (a sensor saturates).
//!
//! # Measurements
//! - IMU_TILT: TILT = alpha, TILT_RATE = alpha_dot, LONG_ACCEL = v_dot (the forward acceleration
//!   of the axle, without gravity), each with noise; IMU_STATUS = OK.
//! - IMU_YAW: HEADING = theta + noise wrapped to [0, 2 pi), YAW_RATE = omega + noise.
//! - WHEEL_x_STATUS: WHEEL_SPEED from v and omega (+ noise), WHEEL_POS = the wheel's angle since
//!   t = 0, wrapped to one revolution and quantised down to the DBC's encoder step (4096 counts per
//!   revolution in wipcar.dbc; no noise: an encoder counts exactly), MEAS_TORQUE = applied
//!   torque, TEMPERATURE, MOTOR_STATE and the fault bits of [`crate::motor`].
//! - PEDALS: the scenario's pedal profile.
//!
//! Noise: [`crate::scenario::Noise`], drawn from one ChaCha8 stream seeded by the scenario's
//! seed, in a fixed order.
//!
//! # Commands
//! `WHEEL_L_CMD` / `WHEEL_R_CMD` are E2E checked on receipt ([`E2eReceiver`](wipcar_dbc::E2eReceiver)); only frames
//! whose check is `Ok` reach the motor, at the first plant step at or after their timestamp.
//!
//! # Faults
//! See [`crate::scenario::FaultKind`]. `frame_delay` holds a node's frames back by `delay_s`
//! and keeps each message's frames in order (a transmit queue): frames due just after the window
//! wait behind the delayed ones and leave together with the last of them.
//!
//! # The plant
//! Torques and disturbances are held over each plant step (the motors' mean torque over the
//! step). When |tilt| reaches pi/2 the body lies on the ground: the vehicle is marked fallen and
//! its state frozen.

mod frame_faults;
mod measure;
mod messages;

use std::collections::BTreeMap;
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wipcar_dbc::vocab::MotorState;
use wipcar_dbc::{CanFrame, Database, E2eCheck, E2eConfig, LookupError};
use wipcar_drivers::nodes::SignalMap;

use crate::dynamics::{self, State, VehicleParams, WheelTorques};
use crate::motor::{MotorCommand, WheelMotor};
use crate::scenario::{FaultKind, Node, PedalPoint, Scenario};
use frame_faults::ScheduledFault;
use messages::{RxCommand, TxMessage, idx, value_of};

/// The emulated vehicle could not be built or stepped.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    /// A message, signal or E2E layout the emulation needs is missing from the DBC.
    #[error("DBC: {0}")]
    Lookup(#[from] LookupError),
    /// A value-table entry the emulation needs is missing.
    #[error("DBC: signal {message}.{signal} has no value-table entry {entry:?}")]
    MissingValue {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The entry name.
        entry: String,
    },
    /// A sent message has no usable cycle time.
    #[error(
        "DBC: message {message} needs a GenMsgCycleTime that is a whole multiple of the plant step ({step_us} us), got {cycle:?}"
    )]
    CycleTime {
        /// The message.
        message: String,
        /// Its cycle time from the DBC, if any.
        cycle: Option<Duration>,
        /// The plant step, us.
        step_us: u64,
    },
    /// The scenario's vehicle parameters are not physical.
    #[error("scenario: vehicle.{0}: not a physical value")]
    Params(&'static str),
    /// Encoding or protecting a frame failed (a DBC whose layout the emulation cannot fill).
    #[error("encoding {message}: {reason}")]
    Encode {
        /// The message.
        message: String,
        /// What went wrong.
        reason: String,
    },
}

/// Options beyond the scenario.
#[derive(Debug, Clone, Copy, Default)]
pub struct VehicleOptions {
    /// Overrides the scenario's seed.
    pub seed: Option<u64>,
    /// E2E receiver tuning for the motors' command check (default: [`E2eConfig::default`]).
    pub e2e: Option<E2eConfig>,
    /// Hold the vehicle on its stand until a motor is enabled: the plant is frozen at the
    /// initial state and the scenario's clock (disturbances, faults, pedals) stands at 0 until
    /// the first valid TORQUE command; frames go out as usual meanwhile. For real-time runs
    /// where the gateway starts after the vehicle. Off by default (lock-step runs start together).
    pub hold_until_enabled: bool,
}

/// A frame the vehicle puts on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmittedFrame {
    /// When it is due on the bus (its slot time, plus any injected delay).
    pub at: Duration,
    /// The frame.
    pub frame: CanFrame,
    /// The node that sends it.
    pub node: Node,
}

/// The vehicle's ground truth at its current time, for logging beside the bus traffic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Scenario time, s (the bus time minus the time spent on the stand, see
    /// [`VehicleOptions::hold_until_enabled`]).
    pub t: f64,
    /// Bus time (the frames' time base), s.
    pub bus_t: f64,
    /// Still held on the stand.
    pub held: bool,
    /// The true state (heading not wrapped).
    pub state: State,
    /// Mean wheel torques applied over the last plant step, N m.
    pub applied: WheelTorques,
    /// The last valid commanded torques (TORQUE_REQ, before saturation), N m.
    pub commanded: WheelTorques,
    /// The disturbances' generalised forces over the last plant step [N m, N, N m].
    pub disturbance: [f64; 3],
    /// The motors' states [left, right].
    pub motor_state: [MotorState; 2],
    /// The motors' winding temperatures [left, right], degC.
    pub temperature_c: [f64; 2],
    /// The pedal point in force.
    pub pedals: PedalPoint,
    /// True once |tilt| reached pi/2.
    pub fallen: bool,
}

/// Counts for summaries and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VehicleStats {
    /// Frames emitted (released to the bus).
    pub frames_tx: u64,
    /// Frames suppressed by a silence fault.
    pub frames_silenced: u64,
    /// Wheel commands accepted (E2E `Ok`).
    pub commands_ok: u64,
    /// Wheel commands refused by the E2E check (wrong CRC, repeated, wrong sequence).
    pub commands_refused: u64,
    /// Wheel command frames that did not decode.
    pub commands_undecodable: u64,
    /// Received frames of other ids (ignored).
    pub frames_ignored: u64,
}

const SIDES: [Node; 2] = [Node::WheelLeft, Node::WheelRight];

/// The emulated WIP-car. See the module documentation.
#[derive(Debug)]
pub struct Vehicle {
    params: VehicleParams,
    scenario: Scenario,
    step_ns: u64,
    plant_ns: u64,
    /// Bus time at which the scenario's clock started (0 unless held on the stand).
    offset_ns: u64,
    holding: bool,
    state: State,
    encoder_offset: [f64; 2],
    motors: [WheelMotor; 2],
    applied: WheelTorques,
    disturbance: [f64; 3],
    fallen: bool,
    tx: Vec<TxMessage>,
    rx: Vec<RxCommand>,
    pending_cmds: Vec<(u64, usize, MotorCommand)>,
    pending_frames: BTreeMap<(u64, u64), EmittedFrame>,
    seq: u64,
    faults: Vec<ScheduledFault>,
    rng: ChaCha8Rng,
    /// The DBC code of each [`MotorState`], in `MotorState::ALL` order, per wheel.
    motor_state_value: [[f64; MotorState::ALL.len()]; 2],
    stats: VehicleStats,
}

fn secs_to_ns(s: f64) -> u64 {
    (s * 1e9).round().max(0.0) as u64
}

fn ns_to_secs(ns: u64) -> f64 {
    ns as f64 / 1e9
}

impl Vehicle {
    /// The vehicle of a scenario, on the messages of `db`.
    pub fn new(db: &Database, scenario: &Scenario) -> Result<Vehicle, VehicleError> {
        Vehicle::with_options(db, scenario, VehicleOptions::default())
    }

    /// [`Vehicle::new`] with options (seed override, E2E tuning).
    pub fn with_options(
        db: &Database,
        scenario: &Scenario,
        options: VehicleOptions,
    ) -> Result<Vehicle, VehicleError> {
        Vehicle::with_mapping(db, scenario, options, &SignalMap::default())
    }

    /// [`Vehicle::with_options`] on a DBC whose messages and signals `map` names (the
    /// gateway's `[dbc.mapping]`): the nodes send and the motors read what the gateway
    /// expects, in whatever layout the DBC has (both wheels in one message included).
    pub fn with_mapping(
        db: &Database,
        scenario: &Scenario,
        options: VehicleOptions,
        map: &SignalMap,
    ) -> Result<Vehicle, VehicleError> {
        scenario.vehicle.validate().map_err(VehicleError::Params)?;
        let step_ns = scenario.sim.plant_step_ns();
        let tx = messages::senders(db, map, step_ns)?;
        let rx = messages::receivers(db, map, options.e2e.unwrap_or_default())?;
        // Each wheel's state signal has its own value table.
        let mut motor_state_value = [[0.0; MotorState::ALL.len()]; 2];
        for (codes, names) in motor_state_value
            .iter_mut()
            .zip([&map.wheel_left, &map.wheel_right])
        {
            let status = db.message(&names.status_message)?;
            let st = idx(status, &names.motor_state)?;
            for (v, state) in codes.iter_mut().zip(MotorState::ALL) {
                *v = value_of(status, st, state.label())?;
            }
        }
        let p = scenario.vehicle;
        let s0 = scenario.initial;
        let (d, r) = (p.track_width, p.wheel_radius);
        let encoder_offset = [
            (s0.distance - 0.5 * d * s0.heading) / r,
            (s0.distance + 0.5 * d * s0.heading) / r,
        ];
        let faults = scenario
            .fault
            .iter()
            .map(|f| ScheduledFault {
                fault: *f,
                start_ns: secs_to_ns(f.t),
                end_ns: secs_to_ns(f.end()),
                hit: false,
            })
            .collect();
        Ok(Vehicle {
            params: p,
            scenario: scenario.clone(),
            step_ns,
            plant_ns: 0,
            offset_ns: 0,
            holding: options.hold_until_enabled,
            state: s0,
            encoder_offset,
            motors: [
                WheelMotor::new(scenario.motors),
                WheelMotor::new(scenario.motors),
            ],
            applied: WheelTorques::default(),
            disturbance: scenario.disturbance_at(0.0),
            fallen: false,
            tx,
            rx,
            pending_cmds: Vec::new(),
            pending_frames: BTreeMap::new(),
            seq: 0,
            faults,
            rng: ChaCha8Rng::seed_from_u64(options.seed.unwrap_or(scenario.seed)),
            motor_state_value,
            stats: VehicleStats::default(),
        })
    }

    /// The scenario this vehicle runs.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The plant's time (a whole number of plant steps).
    pub fn time(&self) -> Duration {
        Duration::from_nanos(self.plant_ns)
    }

    /// The scenario time that bus time `bus` corresponds to (0 while held on the stand; equal
    /// to `bus` unless the vehicle was held).
    pub fn scenario_time_at(&self, bus: Duration) -> Duration {
        if self.holding {
            Duration::ZERO
        } else {
            Duration::from_nanos(self.scenario_ns(bus.as_nanos() as u64))
        }
    }

    /// True while the vehicle waits on its stand ([`VehicleOptions::hold_until_enabled`]).
    pub fn is_held(&self) -> bool {
        self.holding
    }

    /// The plant step.
    pub fn plant_step(&self) -> Duration {
        Duration::from_nanos(self.step_ns)
    }

    /// Counters.
    pub fn stats(&self) -> VehicleStats {
        self.stats
    }

    /// When the next frame is due: the earliest of the next slot and any held-back frame.
    pub fn next_due(&self) -> Duration {
        let slot = self.tx.iter().map(|m| m.next_ns).min().unwrap_or(u64::MAX);
        let held = self
            .pending_frames
            .keys()
            .next()
            .map(|k| k.0)
            .unwrap_or(u64::MAX);
        Duration::from_nanos(slot.min(held))
    }

    /// A frame received from the bus at time `at`. Wheel commands are E2E checked now and act
    /// from the first plant step at or after `at`; frames of other ids are ignored.
    pub fn receive(&mut self, frame: &CanFrame, at: Duration) {
        let Some(k) = self.rx.iter().position(|r| r.codec.id() == frame.id()) else {
            self.stats.frames_ignored += 1;
            return;
        };
        let rx = &mut self.rx[k];
        match rx.receiver.check(frame, at) {
            E2eCheck::Ok => {}
            check => {
                tracing::debug!(message = rx.codec.name(), ?check, "wheel command refused");
                self.stats.commands_refused += 1;
                return;
            }
        }
        if rx.codec.decode(frame, &mut rx.values).is_err() {
            self.stats.commands_undecodable += 1;
            return;
        }
        self.stats.commands_ok += 1;
        let at_ns = at.as_nanos() as u64;
        for t in &rx.targets {
            let cmd = MotorCommand {
                torque_mode: rx.values[t.mode] == t.torque_value,
                torque: rx.values[t.torque],
            };
            self.pending_cmds.push((at_ns, t.side, cmd));
        }
    }

    /// Advances to time `t` (the plant by whole steps up to t) and appends to `out` every frame
    /// due by t, in order of due time (ties: slot order). Frames are built from the plant at
    /// their due time.
    pub fn advance_to(
        &mut self,
        t: Duration,
        out: &mut Vec<EmittedFrame>,
    ) -> Result<(), VehicleError> {
        let target = t.as_nanos() as u64;
        loop {
            let slot = self.tx.iter().map(|m| m.next_ns).min().unwrap_or(u64::MAX);
            if slot > target {
                break;
            }
            self.integrate_to(slot);
            self.update_motor_faults(self.scenario_ns(slot));
            for i in 0..self.tx.len() {
                if self.tx[i].next_ns == slot {
                    self.emit(i, slot)?;
                    self.tx[i].next_ns += self.tx[i].period_ns;
                }
            }
        }
        self.integrate_to(target - target % self.step_ns);
        while let Some(entry) = self.pending_frames.first_entry() {
            if entry.key().0 > target {
                break;
            }
            out.push(entry.remove());
            self.stats.frames_tx += 1;
        }
        Ok(())
    }

    /// The ground truth now.
    pub fn truth(&self) -> GroundTruth {
        let t = ns_to_secs(self.scenario_ns(self.plant_ns));
        GroundTruth {
            t,
            bus_t: ns_to_secs(self.plant_ns),
            held: self.holding,
            state: self.state,
            applied: self.applied,
            commanded: WheelTorques {
                left: self.motors[0].commanded(),
                right: self.motors[1].commanded(),
            },
            disturbance: self.disturbance,
            motor_state: [self.motors[0].state(), self.motors[1].state()],
            temperature_c: [self.motors[0].temperature(), self.motors[1].temperature()],
            pedals: self.scenario.pedals_at(t),
            fallen: self.fallen,
        }
    }

    fn integrate_to(&mut self, t_ns: u64) {
        while self.plant_ns + self.step_ns <= t_ns {
            self.step_plant();
        }
    }

    /// Scenario time of a bus time.
    fn scenario_ns(&self, bus_ns: u64) -> u64 {
        bus_ns.saturating_sub(self.offset_ns)
    }

    /// Applies the scenario's motor_fault windows at scenario time `t_ns`.
    fn update_motor_faults(&mut self, t_ns: u64) {
        if self.holding {
            return;
        }
        for (side, node) in SIDES.iter().enumerate() {
            let injected = self
                .faults
                .iter()
                .find(|f| {
                    f.fault.kind == FaultKind::MotorFault
                        && f.fault.node() == *node
                        && f.applies(t_ns)
                })
                .map(|f| f.fault.bit.unwrap_or_default());
            self.motors[side].set_injected_fault(injected);
        }
    }

    fn step_plant(&mut self) {
        let now = self.plant_ns;
        // Commands due by now, in arrival order.
        if !self.pending_cmds.is_empty() {
            let mut i = 0;
            while i < self.pending_cmds.len() {
                let (at, side, cmd) = self.pending_cmds[i];
                if at <= now {
                    self.motors[side].command(cmd, at);
                    self.pending_cmds.remove(i);
                } else {
                    i += 1;
                }
            }
        }
        if self.holding && self.motors.iter().any(|m| m.state() == MotorState::Enabled) {
            self.holding = false;
            self.offset_ns = now;
            tracing::info!(
                bus_t = ns_to_secs(now),
                "released from the stand: scenario time starts"
            );
        }
        if self.holding {
            // On the stand: motors run (watchdog, state), the plant and the scenario clock stand.
            let h = ns_to_secs(self.step_ns);
            self.motors[0].step(now, h);
            self.motors[1].step(now, h);
            self.plant_ns += self.step_ns;
            self.offset_ns = self.plant_ns;
            return;
        }
        let ts = self.scenario_ns(now);
        self.update_motor_faults(ts);
        let h = ns_to_secs(self.step_ns);
        let left = self.motors[0].step(now, h);
        let right = self.motors[1].step(now, h);
        self.applied = WheelTorques { left, right };
        self.disturbance = self.scenario.disturbance_at(ns_to_secs(ts));
        if !self.fallen {
            let next =
                dynamics::rk4_step(&self.params, &self.state, self.applied, self.disturbance, h);
            if !next.is_finite() || next.tilt.abs() >= std::f64::consts::FRAC_PI_2 {
                self.fallen = true;
                self.state.tilt = std::f64::consts::FRAC_PI_2.copysign(next.tilt);
                self.state.tilt_rate = 0.0;
                self.state.speed = 0.0;
                self.state.heading_rate = 0.0;
                tracing::info!(t = ns_to_secs(now), "the simulated vehicle fell");
            } else {
                self.state = next;
            }
        }
        self.plant_ns += self.step_ns;
    }
}
