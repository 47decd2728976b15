//! The gateway's receiving side: one E2E-checked, freshness-tracked receiver per node message,
//! built from the DBC by the names of the configuration's signal mapping.
//!
//! Each frame goes through the message's [`E2eReceiver`]; only `Ok` frames are decoded (into a
//! buffer allocated once) and become the node's "latest valid value", stamped with the frame's
//! arrival time. At each cycle [`Inputs::snapshot`] turns ages and E2E states into
//! [`Freshness`] per node, the [`Health`] the supervisor judges and the [`Measurement`] the
//! controller uses. Nothing here allocates after construction.

use std::f64::consts::{PI, TAU};
use std::time::Duration;

use wipcar_controller::Measurement;
use wipcar_dbc::{
    CanFrame, CanId, Database, E2eCheck, E2eConfig, E2eReceiver, E2eState, MessageCodec,
};

use crate::config::{SignalMapping, TimeoutsConfig};
use crate::supervisor::{Freshness, Health};

/// A DBC that does not fit the configuration's mapping.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    /// A mapped message is missing.
    #[error("DBC {dbc}: no message {message} (dbc.mapping.{key}.message)")]
    Message {
        /// DBC origin.
        dbc: String,
        /// Mapping key.
        key: String,
        /// Message name.
        message: String,
    },
    /// A mapped signal is missing.
    #[error(
        "DBC {dbc}: message {message} has no signal {signal} (dbc.mapping.{key}.signals.{skey})"
    )]
    Signal {
        /// DBC origin.
        dbc: String,
        /// Mapping key.
        key: String,
        /// Signal key.
        skey: String,
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
    },
    /// A value-table entry the gateway needs is missing.
    #[error("DBC {dbc}: signal {message}.{signal} has no value {value:?} in its value table")]
    Value {
        /// DBC origin.
        dbc: String,
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// Entry name.
        value: String,
    },
    /// A message lacks the E2E layout (CHECKSUM, COUNTER, E2EDataID) or a cycle time.
    #[error("DBC {dbc}: message {message}: {reason}")]
    E2e {
        /// DBC origin.
        dbc: String,
        /// Message name.
        message: String,
        /// What is missing.
        reason: String,
    },
}

/// Checks a DBC against a mapping (every message and signal present, E2E layouts usable).
pub fn check_mapping(db: &Database, mapping: &SignalMapping) -> Result<(), MappingError> {
    for (key, message, signals) in mapping.messages() {
        let codec = lookup(db, key, message)?;
        for (skey, signal) in signals {
            if codec.signal_index(signal).is_err() {
                return Err(MappingError::Signal {
                    dbc: db.origin().to_string(),
                    key: key.to_string(),
                    skey: skey.to_string(),
                    message: message.to_string(),
                    signal: signal.to_string(),
                });
            }
        }
        wipcar_dbc::E2eLayout::from_codec(codec).map_err(|e| MappingError::E2e {
            dbc: db.origin().to_string(),
            message: message.to_string(),
            reason: e.to_string(),
        })?;
    }
    Ok(())
}

pub(crate) fn lookup<'a>(
    db: &'a Database,
    key: &str,
    message: &str,
) -> Result<&'a MessageCodec, MappingError> {
    db.message(message).map_err(|_| MappingError::Message {
        dbc: db.origin().to_string(),
        key: key.to_string(),
        message: message.to_string(),
    })
}

pub(crate) fn index(
    db: &Database,
    codec: &MessageCodec,
    key: &str,
    skey: &str,
    signal: &str,
) -> Result<usize, MappingError> {
    codec
        .signal_index(signal)
        .map_err(|_| MappingError::Signal {
            dbc: db.origin().to_string(),
            key: key.to_string(),
            skey: skey.to_string(),
            message: codec.name().to_string(),
            signal: signal.to_string(),
        })
}

pub(crate) fn value_of(
    db: &Database,
    codec: &MessageCodec,
    idx: usize,
    name: &str,
) -> Result<f64, MappingError> {
    codec
        .signal(idx)
        .and_then(|s| s.value_of(name))
        .ok_or_else(|| MappingError::Value {
            dbc: db.origin().to_string(),
            message: codec.name().to_string(),
            signal: codec
                .signal(idx)
                .map(|s| s.name().to_string())
                .unwrap_or_default(),
            value: name.to_string(),
        })
}

/// One received message: E2E receiver, latest valid values, their arrival time.
#[derive(Debug)]
struct MessageRx {
    codec: MessageCodec,
    e2e: E2eReceiver,
    values: Vec<f64>,
    last_ok: Option<Duration>,
    last_any: Option<Duration>,
    ok_frames: u64,
    e2e_errors: u64,
    decode_errors: u64,
    was_stale: bool,
}

impl MessageRx {
    fn new(db: &Database, codec: &MessageCodec, cfg: E2eConfig) -> Result<Self, MappingError> {
        let e2e = E2eReceiver::new(codec, cfg).map_err(|e| MappingError::E2e {
            dbc: db.origin().to_string(),
            message: codec.name().to_string(),
            reason: e.to_string(),
        })?;
        Ok(MessageRx {
            codec: codec.clone(),
            e2e,
            values: vec![0.0; codec.signal_count()],
            last_ok: None,
            last_any: None,
            ok_frames: 0,
            e2e_errors: 0,
            decode_errors: 0,
            was_stale: false,
        })
    }

    /// Returns true when the frame was accepted as the latest valid value.
    fn accept(&mut self, frame: &CanFrame, at: Duration) -> bool {
        self.last_any = Some(at);
        match self.e2e.check(frame, at) {
            E2eCheck::Ok => {}
            E2eCheck::Repeated => return false,
            _ => {
                self.e2e_errors += 1;
                return false;
            }
        }
        if self.codec.decode(frame, &mut self.values).is_err() {
            self.decode_errors += 1;
            return false;
        }
        self.last_ok = Some(at);
        self.ok_frames += 1;
        true
    }

    /// Freshness at `now` for a timeout; counts a transition to stale once.
    fn freshness(&mut self, now: Duration, timeout: Duration, timeouts: &mut u64) -> Freshness {
        let state = self.e2e.poll(now);
        let f = match self.last_ok {
            None if self.last_any.is_some() && self.e2e_errors > 0 => Freshness::E2eInvalid,
            None => Freshness::Missing,
            Some(t) => {
                let frames_coming = self
                    .last_any
                    .is_some_and(|a| now.saturating_sub(a) <= timeout);
                if state == E2eState::Invalid && frames_coming && self.e2e_errors > 0 {
                    Freshness::E2eInvalid
                } else if now.saturating_sub(t) > timeout {
                    Freshness::Stale
                } else if state == E2eState::Invalid {
                    // Timed out and restarting: not trusted until Init/Valid again.
                    Freshness::Stale
                } else {
                    Freshness::Fresh
                }
            }
        };
        let stale = matches!(f, Freshness::Stale | Freshness::E2eInvalid);
        if stale && !self.was_stale {
            *timeouts += 1;
        }
        self.was_stale = stale;
        f
    }

    fn age(&self, now: Duration) -> Option<Duration> {
        self.last_ok.map(|t| now.saturating_sub(t))
    }
}

fn worse(a: Freshness, b: Freshness) -> Freshness {
    let rank = |f: Freshness| match f {
        Freshness::Fresh => 0,
        Freshness::Stale => 1,
        Freshness::Missing => 2,
        Freshness::E2eInvalid => 3,
    };
    if rank(b) > rank(a) { b } else { a }
}

#[derive(Debug, Clone, Copy)]
struct WheelIdx {
    state: usize,
    speed: usize,
    position: usize,
    torque: usize,
    faults: [usize; 4],
}

/// What arrived: whether it starts a control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// The IMU tilt frame, accepted: run a cycle now.
    Trigger,
    /// Another node frame (or a rejected trigger frame).
    Node,
    /// Not one of ours.
    Foreign,
}

/// Pedal and switch values.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PedalValues {
    /// Acceleration pedal 0..1.
    pub accel: f64,
    /// Deceleration pedal 0..1.
    pub decel: f64,
    /// Seat position, m.
    pub seat: f64,
    /// Seat occupied.
    pub seat_occupied: bool,
    /// E-stop switch.
    pub estop: bool,
    /// Arm switch.
    pub arm: bool,
}

/// Everything read at one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InputSnapshot {
    /// What the supervisor judges.
    pub health: Health,
    /// What the controller uses (latest valid values).
    pub meas: Measurement,
    /// Pedals (zero when stale).
    pub pedals: PedalValues,
    /// Odometry distance from the wheel encoders, m.
    pub distance: f64,
    /// Wheel speeds [left, right], rad/s.
    pub wheel_speed: [f64; 2],
    /// Measured motor torques [left, right], N m.
    pub wheel_torque: [f64; 2],
    /// Longitudinal acceleration, m/s^2.
    pub long_accel: f64,
    /// Age of the IMU tilt value.
    pub imu_age: Option<Duration>,
}

/// Counters for summary.json's `bus` block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InputCounters {
    /// Frames of our messages received.
    pub frames_rx: u64,
    /// Frames of other ids received (filters let them through).
    pub foreign: u64,
    /// Frames that failed to decode.
    pub decode_errors: u64,
    /// Frames failing E2E.
    pub e2e_errors: u64,
    /// Transitions of a node to stale / E2E-invalid.
    pub timeouts: u64,
}

/// The receiving side of the gateway.
#[derive(Debug)]
pub struct Inputs {
    tilt: MessageRx,
    yaw: MessageRx,
    wheels: [MessageRx; 2],
    pedals: MessageRx,
    tilt_idx: [usize; 4], // status, tilt, rate, accel
    yaw_idx: [usize; 3],  // status, heading, rate
    wheel_idx: [WheelIdx; 2],
    pedal_idx: [usize; 7], // status, accel, decel, seat, occupied, estop, arm
    imu_fault_value: f64,
    pedal_fault_value: f64,
    motor_bad_states: [f64; 2],
    wheel_radius: f64,
    timeouts_cfg: TimeoutsConfig,
    heading_unwrapped: Option<f64>,
    heading_raw_last: f64,
    wheel_pos: [Option<(f64, f64)>; 2], // (last raw, unwrapped)
    stuck_last: [u64; 4],
    stuck_count: u32,
    frames_rx: u64,
    foreign: u64,
    timeouts: u64,
}

impl Inputs {
    /// Builds every receiver from the DBC and the mapping. `wheel_radius` turns wheel speeds
    /// into forward speed.
    pub fn new(
        db: &Database,
        mapping: &SignalMapping,
        timeouts: TimeoutsConfig,
        wheel_radius: f64,
    ) -> Result<Self, MappingError> {
        check_mapping(db, mapping)?;
        let m = mapping;
        let e2e = |t_ms: f64| E2eConfig {
            timeout: Some(Duration::from_secs_f64(t_ms / 1000.0)),
            ..E2eConfig::default()
        };
        let tilt_c = lookup(db, "imu_tilt", &m.imu_tilt.message)?;
        let yaw_c = lookup(db, "imu_yaw", &m.imu_yaw.message)?;
        let wl_c = lookup(db, "wheel_left_status", &m.wheel_left_status.message)?;
        let wr_c = lookup(db, "wheel_right_status", &m.wheel_right_status.message)?;
        let ped_c = lookup(db, "pedals", &m.pedals.message)?;
        let s = &m.imu_tilt.signals;
        let tilt_idx = [
            index(db, tilt_c, "imu_tilt", "status", &s.status)?,
            index(db, tilt_c, "imu_tilt", "tilt", &s.tilt)?,
            index(db, tilt_c, "imu_tilt", "tilt_rate", &s.tilt_rate)?,
            index(db, tilt_c, "imu_tilt", "long_accel", &s.long_accel)?,
        ];
        let s = &m.imu_yaw.signals;
        let yaw_idx = [
            index(db, yaw_c, "imu_yaw", "status", &s.status)?,
            index(db, yaw_c, "imu_yaw", "heading", &s.heading)?,
            index(db, yaw_c, "imu_yaw", "yaw_rate", &s.yaw_rate)?,
        ];
        let wheel = |codec: &MessageCodec, key: &str, s: &crate::config::WheelStatusSignals| {
            Ok::<_, MappingError>(WheelIdx {
                state: index(db, codec, key, "state", &s.state)?,
                speed: index(db, codec, key, "speed", &s.speed)?,
                position: index(db, codec, key, "position", &s.position)?,
                torque: index(db, codec, key, "torque", &s.torque)?,
                faults: [
                    index(db, codec, key, "fault_overcurrent", &s.fault_overcurrent)?,
                    index(db, codec, key, "fault_overtemp", &s.fault_overtemp)?,
                    index(db, codec, key, "fault_encoder", &s.fault_encoder)?,
                    index(db, codec, key, "fault_watchdog", &s.fault_watchdog)?,
                ],
            })
        };
        let wl = wheel(wl_c, "wheel_left_status", &m.wheel_left_status.signals)?;
        let wr = wheel(wr_c, "wheel_right_status", &m.wheel_right_status.signals)?;
        let s = &m.pedals.signals;
        let pedal_idx = [
            index(db, ped_c, "pedals", "status", &s.status)?,
            index(db, ped_c, "pedals", "accel", &s.accel)?,
            index(db, ped_c, "pedals", "decel", &s.decel)?,
            index(db, ped_c, "pedals", "seat", &s.seat)?,
            index(db, ped_c, "pedals", "seat_occupied", &s.seat_occupied)?,
            index(db, ped_c, "pedals", "estop", &s.estop)?,
            index(db, ped_c, "pedals", "arm", &s.arm)?,
        ];
        let imu_fault_value = value_of(db, tilt_c, tilt_idx[0], "FAULT")?;
        let pedal_fault_value = value_of(db, ped_c, pedal_idx[0], "FAULT")?;
        let motor_bad_states = [
            value_of(db, wl_c, wl.state, "FAULT")?,
            value_of(db, wl_c, wl.state, "WATCHDOG")?,
        ];
        Ok(Inputs {
            tilt: MessageRx::new(db, tilt_c, e2e(timeouts.imu_ms))?,
            yaw: MessageRx::new(db, yaw_c, e2e(timeouts.imu_ms))?,
            wheels: [
                MessageRx::new(db, wl_c, e2e(timeouts.wheel_ms))?,
                MessageRx::new(db, wr_c, e2e(timeouts.wheel_ms))?,
            ],
            pedals: MessageRx::new(db, ped_c, e2e(timeouts.pedals_ms))?,
            tilt_idx,
            yaw_idx,
            wheel_idx: [wl, wr],
            pedal_idx,
            imu_fault_value,
            pedal_fault_value,
            motor_bad_states,
            wheel_radius,
            timeouts_cfg: timeouts,
            heading_unwrapped: None,
            heading_raw_last: 0.0,
            wheel_pos: [None, None],
            stuck_last: [u64::MAX; 4],
            stuck_count: 0,
            frames_rx: 0,
            foreign: 0,
            timeouts: 0,
        })
    }

    /// The ids of every message received (for acceptance filters).
    pub fn ids(&self) -> [CanId; 5] {
        [
            self.tilt.codec.id(),
            self.yaw.codec.id(),
            self.wheels[0].codec.id(),
            self.wheels[1].codec.id(),
            self.pedals.codec.id(),
        ]
    }

    /// The trigger message's nominal cycle time (from the DBC).
    pub fn trigger_cycle(&self) -> Option<Duration> {
        self.tilt.codec.cycle_time()
    }

    /// Feeds one received frame (arrival time `at`, heading reference `heading_ref` to pick the
    /// first heading's branch).
    pub fn on_frame(&mut self, frame: &CanFrame, at: Duration, heading_ref: f64) -> FrameKind {
        let id = frame.id();
        if id == self.tilt.codec.id() {
            self.frames_rx += 1;
            if self.tilt.accept(frame, at) {
                self.track_stuck();
                return FrameKind::Trigger;
            }
            return FrameKind::Node;
        }
        if id == self.yaw.codec.id() {
            self.frames_rx += 1;
            if self.yaw.accept(frame, at) {
                let raw = self.yaw.values[self.yaw_idx[1]];
                self.heading_unwrapped = Some(match self.heading_unwrapped {
                    None => raw - TAU * ((raw - heading_ref) / TAU).round(),
                    Some(h) => {
                        let mut d = raw - self.heading_raw_last;
                        if d > PI {
                            d -= TAU;
                        } else if d < -PI {
                            d += TAU;
                        }
                        h + d
                    }
                });
                self.heading_raw_last = raw;
            }
            return FrameKind::Node;
        }
        for side in 0..2 {
            if id == self.wheels[side].codec.id() {
                self.frames_rx += 1;
                if self.wheels[side].accept(frame, at) {
                    let raw = self.wheels[side].values[self.wheel_idx[side].position];
                    self.wheel_pos[side] = Some(match self.wheel_pos[side] {
                        None => (raw, 0.0),
                        Some((last, acc)) => {
                            let mut d = raw - last;
                            if d > PI {
                                d -= TAU;
                            } else if d < -PI {
                                d += TAU;
                            }
                            (raw, acc + d)
                        }
                    });
                }
                return FrameKind::Node;
            }
        }
        if id == self.pedals.codec.id() {
            self.frames_rx += 1;
            self.pedals.accept(frame, at);
            return FrameKind::Node;
        }
        self.foreign += 1;
        FrameKind::Foreign
    }

    fn track_stuck(&mut self) {
        let bits = [
            self.tilt.values[self.tilt_idx[1]].to_bits(),
            self.tilt.values[self.tilt_idx[2]].to_bits(),
            self.tilt.values[self.tilt_idx[3]].to_bits(),
            self.yaw.values[self.yaw_idx[2]].to_bits(),
        ];
        if bits == self.stuck_last {
            self.stuck_count = self.stuck_count.saturating_add(1);
        } else {
            self.stuck_count = 0;
            self.stuck_last = bits;
        }
    }

    /// Reads every node at `now`.
    pub fn snapshot(&mut self, now: Duration) -> InputSnapshot {
        let t = &self.timeouts_cfg;
        let imu_to = Duration::from_secs_f64(t.imu_ms / 1000.0);
        let wheel_to = Duration::from_secs_f64(t.wheel_ms / 1000.0);
        let ped_to = Duration::from_secs_f64(t.pedals_ms / 1000.0);
        let mut timeouts = self.timeouts;
        let imu = worse(
            self.tilt.freshness(now, imu_to, &mut timeouts),
            self.yaw.freshness(now, imu_to, &mut timeouts),
        );
        let wl = self.wheels[0].freshness(now, wheel_to, &mut timeouts);
        let wr = self.wheels[1].freshness(now, wheel_to, &mut timeouts);
        let mut ped = self.pedals.freshness(now, ped_to, &mut timeouts);
        self.timeouts = timeouts;

        let tv = &self.tilt.values;
        let imu_status_fault = self.tilt.last_ok.is_some()
            && (tv[self.tilt_idx[0]] == self.imu_fault_value
                || self.yaw.values[self.yaw_idx[0]] == self.imu_fault_value);
        let pv = &self.pedals.values;
        if ped == Freshness::Fresh && pv[self.pedal_idx[0]] == self.pedal_fault_value {
            ped = Freshness::Stale;
        }
        let motor_fault = |side: usize| {
            let v = &self.wheels[side].values;
            let ix = &self.wheel_idx[side];
            self.wheels[side].last_ok.is_some()
                && (self.motor_bad_states.contains(&v[ix.state])
                    || ix.faults.iter().any(|&i| v[i] != 0.0))
        };
        let pedals = if ped == Freshness::Fresh {
            PedalValues {
                accel: pv[self.pedal_idx[1]],
                decel: pv[self.pedal_idx[2]],
                seat: pv[self.pedal_idx[3]],
                seat_occupied: pv[self.pedal_idx[4]] != 0.0,
                estop: pv[self.pedal_idx[5]] != 0.0,
                arm: pv[self.pedal_idx[6]] != 0.0,
            }
        } else {
            // Stale pedals keep an e-stop that was pressed (fail safe), nothing else.
            PedalValues {
                estop: self.pedals.last_ok.is_some() && pv[self.pedal_idx[5]] != 0.0,
                ..PedalValues::default()
            }
        };
        let ws = [
            self.wheels[0].values[self.wheel_idx[0].speed],
            self.wheels[1].values[self.wheel_idx[1].speed],
        ];
        let tilt = self.tilt.last_ok.map(|_| tv[self.tilt_idx[1]]);
        let health = Health {
            imu,
            imu_status_fault,
            imu_stuck: t.imu_stuck_frames > 0 && self.stuck_count >= t.imu_stuck_frames,
            wheel_left: wl,
            wheel_right: wr,
            motor_fault_left: motor_fault(0),
            motor_fault_right: motor_fault(1),
            pedals: ped,
            bus_off: false,
            tilt,
            estop_switch: pedals.estop,
            seat_occupied: pedals.seat_occupied,
            overrun_fault: false,
        };
        let r = self.wheel_radius;
        let meas = Measurement {
            heading: self.heading_unwrapped.unwrap_or(0.0),
            heading_rate: self.yaw.values[self.yaw_idx[2]],
            tilt: tilt.unwrap_or(0.0),
            tilt_rate: tv[self.tilt_idx[2]],
            speed: r * (ws[0] + ws[1]) / 2.0,
        };
        let distance = match self.wheel_pos {
            [Some((_, l)), Some((_, rr))] => r * (l + rr) / 2.0,
            _ => 0.0,
        };
        InputSnapshot {
            health,
            meas,
            pedals,
            distance,
            wheel_speed: ws,
            wheel_torque: [
                self.wheels[0].values[self.wheel_idx[0].torque],
                self.wheels[1].values[self.wheel_idx[1].torque],
            ],
            long_accel: tv[self.tilt_idx[3]],
            imu_age: self.tilt.age(now),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> InputCounters {
        let all = [
            &self.tilt,
            &self.yaw,
            &self.wheels[0],
            &self.wheels[1],
            &self.pedals,
        ];
        InputCounters {
            frames_rx: self.frames_rx,
            foreign: self.foreign,
            decode_errors: all.iter().map(|m| m.decode_errors).sum(),
            e2e_errors: all.iter().map(|m| m.e2e_errors).sum(),
            timeouts: self.timeouts,
        }
    }
}
