//! The gateway's receiving side, on the node drivers of `wipcar-drivers`
//! ([`ImuNode`], [`WheelNode`], [`PedalNode`]): they do the DBC-driven decode, the E2E check and
//! keep each message's latest valid value with its arrival time, configured by the drivers'
//! [`SignalMap`] (the configuration's `[dbc.mapping]`).
//!
//! What is the gateway's own judgement stays here: at each cycle [`Inputs::snapshot`] turns the
//! nodes' ages, E2E states and counts into [`Freshness`] per node, the [`Health`] the supervisor
//! judges (IMU status, stuck IMU, motor faults, pedal status) and the [`Measurement`] the
//! controller uses, with the heading and the wheel encoders unwrapped ([`AngleUnwrap`]) as
//! values arrive. Nothing here allocates after construction.

use std::time::Duration;

use wipcar_controller::Measurement;
use wipcar_dbc::{CanFrame, CanId, Database, E2eConfig, E2eState};
use wipcar_drivers::RxFrame;
use wipcar_drivers::nodes::{
    AngleUnwrap, FrameCheck, ImuNode, ImuStatus, ImuTilt, ImuYaw, Latest, MessageHealth,
    MotorState, PedalNode, PedalStatus, Pedals, SignalMap, WheelNode, WheelStatus,
};

use crate::config::TimeoutsConfig;
use crate::supervisor::{Freshness, Health};

mod dbc_fit;

pub use dbc_fit::{MappingError, apply_e2e, check_mapping};

fn worse(a: Freshness, b: Freshness) -> Freshness {
    let rank = |f: Freshness| match f {
        Freshness::Fresh => 0,
        Freshness::Stale => 1,
        Freshness::Missing => 2,
        Freshness::E2eInvalid => 3,
    };
    if rank(b) > rank(a) { b } else { a }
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

/// One wheel's readings.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelReading {
    /// Wheel speed, rad/s.
    pub speed: f64,
    /// Measured motor torque, N m.
    pub torque: f64,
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
    /// The wheels [left, right].
    pub wheels: [WheelReading; 2],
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

/// A message is stale once more than its timeout has passed since its last accepted frame
/// (strictly more): its expiry instant is that plus this.
const STALE_AFTER: Duration = Duration::from_micros(1);

/// A message's expiry instant (when it goes stale if no newer frame of it comes), while it is
/// fresh.
fn expiry_of(f: Freshness, last_ok: Option<Duration>, timeout: Duration) -> Option<Duration> {
    last_ok
        .filter(|_| f == Freshness::Fresh)
        .map(|t| t + timeout + STALE_AFTER)
}

fn received_at<T>(l: Option<Latest<T>>) -> Option<Duration> {
    l.map(|l| l.received_at)
}

/// Per received message, the one place its freshness is decided: its timeout (the same one its
/// node's E2E receiver uses), the arrival of its last frame (any check result), the node's count
/// of accepted values at the last look, and whether it was judged stale. The node driver
/// contributes the E2E verdict ([`MessageHealth`]) and the arrival of the latest accepted value.
#[derive(Debug, Clone, Copy)]
struct MessageFreshness {
    timeout: Duration,
    last_any: Option<Duration>,
    updates: u64,
    was_stale: bool,
}

impl MessageFreshness {
    fn new(timeout: Duration) -> Self {
        MessageFreshness {
            timeout,
            last_any: None,
            updates: 0,
            was_stale: false,
        }
    }

    /// Freshness of the message at `now`, from its node's latest value (`last_ok`) and E2E
    /// health; counts a transition to stale once in `timeouts`.
    fn judge(
        &mut self,
        last_ok: Option<Duration>,
        health: &MessageHealth,
        now: Duration,
        timeouts: &mut u64,
    ) -> Freshness {
        let timeout = self.timeout;
        let e2e_errors = health.e2e_errors();
        let f = match last_ok {
            None if self.last_any.is_some() && e2e_errors > 0 => Freshness::E2eInvalid,
            None => Freshness::Missing,
            Some(t) => {
                let frames_coming = self
                    .last_any
                    .is_some_and(|a| now.saturating_sub(a) <= timeout);
                if health.state == E2eState::Invalid && frames_coming && e2e_errors > 0 {
                    Freshness::E2eInvalid
                } else if now.saturating_sub(t) > timeout {
                    Freshness::Stale
                } else if health.state == E2eState::Invalid {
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

    /// When the message goes stale if no newer frame comes, while it is fresh.
    fn expiry(&self, f: Freshness, last_ok: Option<Duration>) -> Option<Duration> {
        expiry_of(f, last_ok, self.timeout)
    }

    /// A frame of this message arrived; true when the node took a new value from it.
    fn seen(&mut self, at: Duration, health: &MessageHealth) -> bool {
        self.last_any = Some(at);
        let u = health.updates();
        let new = u != self.updates;
        self.updates = u;
        new
    }
}

/// A stuck IMU: this many consecutive accepted tilt frames (0 = off) whose values, with the
/// latest yaw rate, are bit-identical.
#[derive(Debug, Clone, Copy)]
struct StuckImu {
    limit: u32,
    last: [u64; 4],
    repeats: u32,
}

impl StuckImu {
    fn new(limit: u32) -> Self {
        StuckImu {
            limit,
            last: [u64::MAX; 4],
            repeats: 0,
        }
    }

    /// An accepted tilt frame's values (as bits).
    fn see(&mut self, bits: [u64; 4]) {
        if bits == self.last {
            self.repeats = self.repeats.saturating_add(1);
        } else {
            self.repeats = 0;
            self.last = bits;
        }
    }

    fn stuck(&self) -> bool {
        self.limit > 0 && self.repeats >= self.limit
    }
}

/// Every node's latest accepted values at one instant.
struct NodeValues {
    tilt: Option<Latest<ImuTilt>>,
    yaw: Option<Latest<ImuYaw>>,
    wheels: [Option<Latest<WheelStatus>>; 2],
    pedals: Option<Latest<Pedals>>,
}

/// Every node's freshness at one instant (the IMU: the worse of its two messages).
#[derive(Debug, Clone, Copy)]
struct NodeFreshness {
    imu: Freshness,
    wheels: [Freshness; 2],
    pedals: Freshness,
}

/// The receiving side of the gateway.
#[derive(Debug)]
pub struct Inputs {
    imu: ImuNode,
    wheels: [WheelNode; 2],
    pedals: PedalNode,
    ids: [CanId; 5],
    trigger_cycle: Option<Duration>,
    tilt_fresh: MessageFreshness,
    yaw_fresh: MessageFreshness,
    wheel_fresh: [MessageFreshness; 2],
    pedal_fresh: MessageFreshness,
    wheel_radius: f64,
    heading: AngleUnwrap,
    wheel_pos: [AngleUnwrap; 2],
    stuck: StuckImu,
    frames_rx: u64,
    foreign: u64,
    timeouts: u64,
    next_expiry: Option<Duration>,
}

impl Inputs {
    /// Builds the receiving node drivers from the DBC and the mapping (which [`check_mapping`]
    /// checks first, naming the configuration key of a missing name). `wheel_radius` turns
    /// wheel speeds into forward speed.
    pub fn new(
        db: &Database,
        names: &SignalMap,
        timeouts: TimeoutsConfig,
        wheel_radius: f64,
    ) -> Result<Self, MappingError> {
        let imu_to = Duration::from_secs_f64(timeouts.imu_ms / 1000.0);
        let wheel_to = Duration::from_secs_f64(timeouts.wheel_ms / 1000.0);
        let pedals_to = Duration::from_secs_f64(timeouts.pedals_ms / 1000.0);
        let e2e = |timeout: Duration| E2eConfig {
            timeout: Some(timeout),
            ..E2eConfig::default()
        };
        let node = |source| MappingError::Node {
            dbc: db.origin().to_string(),
            source,
        };
        let imu = ImuNode::new(db, &names.imu, e2e(imu_to)).map_err(node)?;
        let wheels = [
            WheelNode::new(db, &names.wheel_left, e2e(wheel_to)).map_err(node)?,
            WheelNode::new(db, &names.wheel_right, e2e(wheel_to)).map_err(node)?,
        ];
        let pedals = PedalNode::new(db, &names.pedals, e2e(pedals_to)).map_err(node)?;
        let ids = [
            imu.tilt_codec().id(),
            imu.yaw_codec().id(),
            wheels[0].status_codec().id(),
            wheels[1].status_codec().id(),
            pedals.codec().id(),
        ];
        Ok(Inputs {
            trigger_cycle: imu.tilt_codec().cycle_time(),
            imu,
            wheels,
            pedals,
            ids,
            tilt_fresh: MessageFreshness::new(imu_to),
            yaw_fresh: MessageFreshness::new(imu_to),
            wheel_fresh: [MessageFreshness::new(wheel_to); 2],
            pedal_fresh: MessageFreshness::new(pedals_to),
            wheel_radius,
            heading: AngleUnwrap::new(),
            wheel_pos: [AngleUnwrap::new(); 2],
            stuck: StuckImu::new(timeouts.imu_stuck_frames),
            frames_rx: 0,
            foreign: 0,
            timeouts: 0,
            next_expiry: None,
        })
    }

    /// The ids of every message received (for acceptance filters).
    pub fn ids(&self) -> [CanId; 5] {
        self.ids
    }

    /// The trigger message's nominal cycle time (from the DBC).
    pub fn trigger_cycle(&self) -> Option<Duration> {
        self.trigger_cycle
    }

    /// Feeds one received frame (arrival time `at`, heading reference `heading_ref` to pick the
    /// first heading's branch).
    pub fn on_frame(&mut self, frame: &CanFrame, at: Duration, heading_ref: f64) -> FrameKind {
        let id = frame.id();
        let rx = RxFrame::new(*frame, at);
        if id == self.ids[0] || id == self.ids[1] {
            if self.imu.handle(&rx) == FrameCheck::NotMine {
                self.foreign += 1;
                return FrameKind::Foreign;
            }
            self.frames_rx += 1;
            // (One IMU message may carry both: the heading first, then the trigger.)
            if id == self.ids[1]
                && self.yaw_fresh.seen(at, &self.imu.yaw_health())
                && let Some(y) = self.imu.yaw(at)
            {
                let raw = y.value.heading;
                let start = raw
                    - std::f64::consts::TAU * ((raw - heading_ref) / std::f64::consts::TAU).round();
                self.heading.update(raw, start);
            }
            if id == self.ids[0] && self.tilt_fresh.seen(at, &self.imu.tilt_health()) {
                self.track_stuck(at);
                return FrameKind::Trigger;
            }
            return FrameKind::Node;
        }
        // A status message may carry both wheels (one frame, both sides' signals): each
        // wheel's driver reads it.
        let mut wheel_frame = false;
        for side in 0..2 {
            if id == self.ids[2 + side] {
                wheel_frame = true;
                self.wheels[side].handle(&rx);
                if self.wheel_fresh[side].seen(at, &self.wheels[side].status_health())
                    && let Some(st) = self.wheels[side].status(at)
                {
                    self.wheel_pos[side].update(st.value.position, 0.0);
                }
            }
        }
        if wheel_frame {
            self.frames_rx += 1;
            return FrameKind::Node;
        }
        if id == self.ids[4] {
            self.frames_rx += 1;
            self.pedals.handle(&rx);
            self.pedal_fresh.seen(at, &self.pedals.health());
            return FrameKind::Node;
        }
        self.foreign += 1;
        FrameKind::Foreign
    }

    /// Stuck IMU: consecutive accepted tilt frames whose values (with the latest yaw rate) are
    /// bit-identical.
    fn track_stuck(&mut self, now: Duration) {
        let (t, r, a) = self.imu.tilt(now).map_or((0.0, 0.0, 0.0), |l| {
            (l.value.tilt, l.value.tilt_rate, l.value.long_accel)
        });
        let yr = self.imu.yaw(now).map_or(0.0, |l| l.value.yaw_rate);
        let bits = [t.to_bits(), r.to_bits(), a.to_bits(), yr.to_bits()];
        self.stuck.see(bits);
    }

    /// Reads every node at `now`.
    pub fn snapshot(&mut self, now: Duration) -> InputSnapshot {
        let v = self.latest(now);
        let fresh = self.judge(now, &v);
        let pedals = match v.pedals {
            Some(l) if fresh.pedals == Freshness::Fresh => PedalValues {
                accel: l.value.accel,
                decel: l.value.decel,
                seat: l.value.seat_pos,
                seat_occupied: l.value.seat_occupied,
                estop: l.value.estop,
                arm: l.value.arm,
            },
            // Stale pedals keep an e-stop that was pressed (fail safe), nothing else.
            _ => PedalValues {
                estop: v.pedals.is_some_and(|l| l.value.estop),
                ..PedalValues::default()
            },
        };
        let wheel = |side: usize| {
            v.wheels[side].map_or(WheelReading::default(), |l| WheelReading {
                speed: l.value.speed,
                torque: l.value.measured_torque,
            })
        };
        let wheels = [wheel(0), wheel(1)];
        let r = self.wheel_radius;
        let meas = Measurement {
            heading: self.heading.value().unwrap_or(0.0),
            heading_rate: v.yaw.map_or(0.0, |l| l.value.yaw_rate),
            tilt: v.tilt.map_or(0.0, |l| l.value.tilt),
            tilt_rate: v.tilt.map_or(0.0, |l| l.value.tilt_rate),
            speed: r * (wheels[0].speed + wheels[1].speed) / 2.0,
        };
        let distance = match [self.wheel_pos[0].value(), self.wheel_pos[1].value()] {
            [Some(l), Some(rr)] => r * (l + rr) / 2.0,
            _ => 0.0,
        };
        InputSnapshot {
            health: self.health(&v, fresh, &pedals),
            meas,
            pedals,
            distance,
            wheels,
            long_accel: v.tilt.map_or(0.0, |l| l.value.long_accel),
            imu_age: v.tilt.map(|l| l.age),
        }
    }

    /// Every node's latest accepted values at `now`, after applying the E2E timeouts.
    fn latest(&mut self, now: Duration) -> NodeValues {
        self.imu.poll(now);
        self.wheels[0].poll(now);
        self.wheels[1].poll(now);
        self.pedals.poll(now);
        NodeValues {
            tilt: self.imu.tilt(now),
            yaw: self.imu.yaw(now),
            wheels: [self.wheels[0].status(now), self.wheels[1].status(now)],
            pedals: self.pedals.pedals(now),
        }
    }

    /// Every message's freshness at `now` (counting transitions to stale), and the instant the
    /// first fresh IMU or wheel message expires ([`Inputs::next_expiry`]). Pedals reporting
    /// FAULT count as stale.
    fn judge(&mut self, now: Duration, v: &NodeValues) -> NodeFreshness {
        let tilt_ok = received_at(v.tilt);
        let tilt_f =
            self.tilt_fresh
                .judge(tilt_ok, &self.imu.tilt_health(), now, &mut self.timeouts);
        let yaw_ok = received_at(v.yaw);
        let yaw_f = self
            .yaw_fresh
            .judge(yaw_ok, &self.imu.yaw_health(), now, &mut self.timeouts);
        let mut wheel_f = [Freshness::Missing; 2];
        let mut wheel_expiry = [None; 2];
        for side in 0..2 {
            let ok = received_at(v.wheels[side]);
            let health = self.wheels[side].status_health();
            wheel_f[side] = self.wheel_fresh[side].judge(ok, &health, now, &mut self.timeouts);
            wheel_expiry[side] = self.wheel_fresh[side].expiry(wheel_f[side], ok);
        }
        let mut pedals = self.pedal_fresh.judge(
            received_at(v.pedals),
            &self.pedals.health(),
            now,
            &mut self.timeouts,
        );
        // The earliest instant an IMU or wheel message fresh now goes stale, if no frame of it
        // comes: its timeout is a fault while armed, so the cycle then only turns torque off.
        // (Not the pedals: their loss while armed only ramps the speed reference to zero, so a
        // cycle at their timeout would be an extra control step; the next cycle sees it.)
        self.next_expiry = [
            self.tilt_fresh.expiry(tilt_f, tilt_ok),
            self.yaw_fresh.expiry(yaw_f, yaw_ok),
            wheel_expiry[0],
            wheel_expiry[1],
        ]
        .into_iter()
        .flatten()
        .min();
        if pedals == Freshness::Fresh
            && v.pedals
                .is_some_and(|l| l.value.status == PedalStatus::Fault)
        {
            pedals = Freshness::Stale;
        }
        NodeFreshness {
            imu: worse(tilt_f, yaw_f),
            wheels: wheel_f,
            pedals,
        }
    }

    /// What the supervisor judges, from the values and their freshness.
    fn health(&self, v: &NodeValues, fresh: NodeFreshness, pedals: &PedalValues) -> Health {
        // Only an IMU that says OK, with numbers in its frames, is used (the DBC: only OK
        // measurements are used): INITIALISING, DEGRADED, FAULT, or a non-finite value (a float
        // signal of another vehicle's DBC) make the measurement unusable: never armed on, a
        // fault while armed.
        let tilt_bad = v.tilt.is_some_and(|l| {
            l.value.status != ImuStatus::Ok
                || !(l.value.tilt.is_finite()
                    && l.value.tilt_rate.is_finite()
                    && l.value.long_accel.is_finite())
        });
        let yaw_bad = v.yaw.is_some_and(|l| {
            l.value.status != ImuStatus::Ok
                || !(l.value.heading.is_finite() && l.value.yaw_rate.is_finite())
        });
        let imu_status_fault = v.tilt.is_some() && (tilt_bad || yaw_bad);
        let motor_fault = |side: usize| {
            v.wheels[side].is_some_and(|l| {
                matches!(l.value.state, MotorState::Fault | MotorState::Watchdog)
                    || l.value.faults.any()
            })
        };
        let motor_enabled =
            |side: usize| v.wheels[side].is_some_and(|l| l.value.state == MotorState::Enabled);
        Health {
            imu: fresh.imu,
            imu_status_fault,
            imu_stuck: self.stuck.stuck(),
            wheel_left: fresh.wheels[0],
            wheel_right: fresh.wheels[1],
            motor_enabled_left: motor_enabled(0),
            motor_enabled_right: motor_enabled(1),
            motor_fault_left: motor_fault(0),
            motor_fault_right: motor_fault(1),
            pedals: fresh.pedals,
            bus_off: false,
            bus_error_passive: false,
            tilt: v.tilt.map(|l| l.value.tilt),
            estop_switch: pedals.estop,
            seat_occupied: pedals.seat_occupied,
            arm_switch: pedals.arm,
            speed: None,
            gcs_link_lost: false,
            overrun_fault: false,
        }
    }

    /// The earliest instant at which an IMU or wheel message that was fresh at the last
    /// [`Inputs::snapshot`] goes stale if no newer frame of it comes (its last accepted frame +
    /// its timeout + 1 us), so a cycle can run right then and see the timeout, rather than up to
    /// a period later. None when none is fresh. (Computed at the snapshot: a frame that comes
    /// after it moves the real instant later, and a cycle at the old one finds the node fresh
    /// and changes nothing. The pedals are left out: their loss is not a fault.)
    pub fn next_expiry(&self) -> Option<Duration> {
        self.next_expiry
    }

    /// Counters so far.
    pub fn counters(&self) -> InputCounters {
        let all = [
            self.imu.tilt_health(),
            self.imu.yaw_health(),
            self.wheels[0].status_health(),
            self.wheels[1].status_health(),
            self.pedals.health(),
        ];
        InputCounters {
            frames_rx: self.frames_rx,
            foreign: self.foreign,
            decode_errors: all.iter().map(|h| h.rejected).sum(),
            e2e_errors: all.iter().map(MessageHealth::e2e_errors).sum(),
            timeouts: self.timeouts,
        }
    }
}

#[cfg(test)]
mod tests;
