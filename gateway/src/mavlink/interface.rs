//! The types the gateway and the MAVLink service exchange: the telemetry snapshot the control
//! loop publishes, the supervisor events, and the ground commands (with their verdicts) that the
//! service hands to the gateway.
//!
//! The control loop only ever touches [`TelemetryTap::publish`] (a `try_lock` and a copy: it
//! never waits, never allocates) and the non-blocking `try_recv` of the ground-command channel.

use std::borrow::Cow;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, TryLockError};
use std::time::Duration;

use tokio::sync::oneshot;

/// The supervisor's state and fault code are the DBC vocabulary's (`SUP_STATE`, `FAULT_CODE`
/// of GW_STATE): MAVLink shows their value-table labels.
pub use wipcar_dbc::vocab::{FaultCode, SupState};

/// Health of one CAN node as the gateway's node driver sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeHealth {
    /// At least one valid frame was received since start.
    pub seen: bool,
    /// The latest valid value is younger than the node's timeout.
    pub fresh: bool,
    /// The E2E receiver state is valid (counter and CRC checks pass).
    pub e2e_ok: bool,
}

impl NodeHealth {
    /// Seen, fresh and E2E-valid.
    pub fn healthy(self) -> bool {
        self.seen && self.fresh && self.e2e_ok
    }
}

/// The four nodes on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeSet {
    /// IMU (tilt and yaw frames).
    pub imu: NodeHealth,
    /// Left wheel motor status.
    pub wheel_left: NodeHealth,
    /// Right wheel motor status.
    pub wheel_right: NodeHealth,
    /// Pedals and switches.
    pub pedals: NodeHealth,
}

/// The controller's internals sent as NAMED_VALUE_FLOAT (run.csv has the same quantities).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerInternals {
    /// Heading tracking error (reference - measured), rad.
    pub heading_error: f64,
    /// Tilt tracking error, rad.
    pub tilt_error: f64,
    /// Speed tracking error, m/s.
    pub speed_error: f64,
    /// Norm of the heading network's weights (0 for controllers without one).
    pub weight_norm_heading: f64,
    /// Norm of the tilt network's weights (0 for controllers without one).
    pub weight_norm_tilt: f64,
}

/// Control-loop timing figures.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopStats {
    /// Fraction of the period the cycle used (0..1, over the last status window).
    pub load: f64,
    /// Measured loop rate, Hz.
    pub rate_hz: f64,
    /// Cycles run since start.
    pub cycles: u64,
    /// Overruns (a cycle that missed its deadline) since start.
    pub overruns: u64,
}

/// Everything the ground station sees, published by the control loop (all SI units, the
/// vehicle's own conventions: heading positive counter-clockwise, tilt as the controller's
/// state `alpha`). `Copy`, fixed size: publishing it allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TelemetrySnapshot {
    /// Gateway time (its clock: real or virtual) of the cycle.
    pub time: Duration,
    /// Supervisor state.
    pub state: SupState,
    /// Latest fault code (`None` when no fault is active).
    pub fault: FaultCode,
    /// Node freshness and E2E health.
    pub nodes: NodeSet,
    /// The CAN bus is bus-off.
    pub bus_off: bool,
    /// The CAN controller is error-passive (an error counter at 128 or more: still on the
    /// bus, but its errors are no longer flagged actively; reported, not a fault).
    pub bus_error_passive: bool,
    /// Every arming check passes right now (nodes healthy, tilt inside the arming window).
    pub arming_checks_ok: bool,
    /// Tilt `alpha`, rad.
    pub tilt: f64,
    /// Tilt rate, rad/s.
    pub tilt_rate: f64,
    /// Heading `theta`, rad, unwrapped, positive counter-clockwise.
    pub heading: f64,
    /// Heading rate `omega`, rad/s.
    pub yaw_rate: f64,
    /// Forward speed, m/s.
    pub speed: f64,
    /// Odometry: position along the start heading, m.
    pub odom_x: f64,
    /// Odometry: position to the left of the start heading, m.
    pub odom_y: f64,
    /// Commanded torque, left wheel, N m.
    pub torque_left: f64,
    /// Commanded torque, right wheel, N m.
    pub torque_right: f64,
    /// Acceleration pedal, 0..1.
    pub accel_pedal: f64,
    /// Deceleration pedal, 0..1.
    pub decel_pedal: f64,
    /// Speed reference in use, m/s.
    pub speed_ref: f64,
    /// Heading reference in use, rad.
    pub heading_ref: f64,
    /// Controller internals.
    pub controller: ControllerInternals,
    /// Loop timing.
    pub loop_stats: LoopStats,
}

/// A supervisor transition, detected by the [`TelemetryTap`] between two published snapshots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SupervisorEvent {
    /// Gateway time of the snapshot that showed the change.
    pub time: Duration,
    /// State before.
    pub from: SupState,
    /// State after.
    pub to: SupState,
    /// Fault code after the change.
    pub fault: FaultCode,
}

struct Slot {
    latest: Mutex<(u64, TelemetrySnapshot)>,
    published: AtomicU64,
    skipped: AtomicU64,
    events_dropped: AtomicU64,
}

/// The control loop's end of the telemetry channel. `publish` never blocks and never allocates:
/// when the service is reading the slot at that instant, the snapshot is skipped (counted) and
/// the next one goes through.
pub struct TelemetryTap {
    slot: Arc<Slot>,
    events: SyncSender<SupervisorEvent>,
    last: (SupState, FaultCode),
}

/// The MAVLink service's end of the telemetry channel.
pub struct TelemetryFeed {
    slot: Arc<Slot>,
    events: Receiver<SupervisorEvent>,
}

/// Counters of the telemetry channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TapStats {
    /// Snapshots stored.
    pub published: u64,
    /// Snapshots skipped because the service held the slot.
    pub skipped: u64,
    /// Supervisor events lost because the event queue was full.
    pub events_dropped: u64,
}

/// Capacity of the supervisor-event queue.
pub const EVENT_QUEUE: usize = 64;

/// A connected tap (for the control loop) and feed (for the MAVLink service).
pub fn telemetry_channel() -> (TelemetryTap, TelemetryFeed) {
    let slot = Arc::new(Slot {
        latest: Mutex::new((0, TelemetrySnapshot::default())),
        published: AtomicU64::new(0),
        skipped: AtomicU64::new(0),
        events_dropped: AtomicU64::new(0),
    });
    let (tx, rx) = sync_channel(EVENT_QUEUE);
    (
        TelemetryTap {
            slot: slot.clone(),
            events: tx,
            last: (SupState::Init, FaultCode::None),
        },
        TelemetryFeed { slot, events: rx },
    )
}

impl TelemetryTap {
    /// Publish one cycle's snapshot. Never waits; detects state/fault changes and queues a
    /// [`SupervisorEvent`] for each (the tap starts from `Init` without a fault).
    pub fn publish(&mut self, snap: &TelemetrySnapshot) {
        let now = (snap.state, snap.fault);
        if self.last != now {
            let from = self.last.0;
            self.last = now;
            let ev = SupervisorEvent {
                time: snap.time,
                from,
                to: snap.state,
                fault: snap.fault,
            };
            if let Err(TrySendError::Full(_)) = self.events.try_send(ev) {
                self.slot.events_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        match self.slot.latest.try_lock() {
            Ok(mut g) => {
                g.0 = g.0.wrapping_add(1);
                g.1 = *snap;
                self.slot.published.fetch_add(1, Ordering::Relaxed);
            }
            Err(TryLockError::WouldBlock) | Err(TryLockError::Poisoned(_)) => {
                self.slot.skipped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> TapStats {
        stats(&self.slot)
    }
}

fn stats(slot: &Slot) -> TapStats {
    TapStats {
        published: slot.published.load(Ordering::Relaxed),
        skipped: slot.skipped.load(Ordering::Relaxed),
        events_dropped: slot.events_dropped.load(Ordering::Relaxed),
    }
}

impl TelemetryFeed {
    /// The latest snapshot and its sequence number (0 = nothing published yet).
    pub fn latest(&self) -> (u64, TelemetrySnapshot) {
        match self.slot.latest.lock() {
            Ok(g) => *g,
            Err(p) => *p.into_inner(),
        }
    }

    /// The next queued supervisor event, if any.
    pub fn next_event(&self) -> Option<SupervisorEvent> {
        self.events.try_recv().ok()
    }

    /// Counters so far.
    pub fn stats(&self) -> TapStats {
        stats(&self.slot)
    }
}

/// What the supervisor answered to a ground request; carried to the GCS in COMMAND_ACK (and a
/// STATUSTEXT with `reason` unless it is empty).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verdict {
    /// The outcome.
    pub outcome: Outcome,
    /// Why (shown to the operator); `Cow` so a supervisor can answer with static text and
    /// allocate nothing.
    pub reason: Cow<'static, str>,
}

impl Verdict {
    /// Accepted, no text.
    pub fn accepted() -> Verdict {
        Verdict {
            outcome: Outcome::Accepted,
            reason: Cow::Borrowed(""),
        }
    }

    /// Denied with a reason.
    pub fn denied(reason: impl Into<Cow<'static, str>>) -> Verdict {
        Verdict {
            outcome: Outcome::Denied,
            reason: reason.into(),
        }
    }

    /// Temporarily rejected (retrying later may work) with a reason.
    pub fn temporarily_rejected(reason: impl Into<Cow<'static, str>>) -> Verdict {
        Verdict {
            outcome: Outcome::TemporarilyRejected,
            reason: reason.into(),
        }
    }

    /// Saved for later (a PARAM_SET the gateway applies at its next start), with when.
    pub fn pending(reason: impl Into<Cow<'static, str>>) -> Verdict {
        Verdict {
            outcome: Outcome::Pending,
            reason: reason.into(),
        }
    }

    /// Failed with a reason.
    pub fn failed(reason: impl Into<Cow<'static, str>>) -> Verdict {
        Verdict {
            outcome: Outcome::Failed,
            reason: reason.into(),
        }
    }
}

/// The outcome of a ground request, mapped 1:1 to MAV_RESULT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// MAV_RESULT_ACCEPTED.
    Accepted,
    /// MAV_RESULT_TEMPORARILY_REJECTED: cannot now, may later (e.g. node not fresh yet).
    TemporarilyRejected,
    /// MAV_RESULT_DENIED: not allowed (e.g. faulted, tilt outside the arming window).
    Denied,
    /// MAV_RESULT_FAILED: tried and failed.
    Failed,
    /// For a PARAM_SET only: the value is valid and saved to the parameter file, but the gateway
    /// applies it at its next start, not now. The PARAM_VALUE answer carries the value still in
    /// force, and a STATUSTEXT says the new one is pending. A command answered so is acked
    /// MAV_RESULT_FAILED (a command cannot wait for a restart).
    Pending,
}

/// The supervisor's answer channel for one request. Answer it once; dropping it unanswered makes
/// the GCS see MAV_RESULT_FAILED ("gateway dropped the request").
pub type Reply = oneshot::Sender<Verdict>;

/// A request that needs the supervisor's verdict (the service turns each into a
/// [`GroundCommand`] with a [`Reply`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// MAV_CMD_COMPONENT_ARM_DISARM param1 = 1: run the arming checks and arm.
    Arm,
    /// MAV_CMD_COMPONENT_ARM_DISARM param1 = 0. `force` = param2 21196 (the MAVLink "force"
    /// magic): the supervisor must disarm even when it would otherwise refuse (e.g. moving).
    Disarm {
        /// Force the disarm.
        force: bool,
    },
    /// MAV_CMD_DO_FLIGHTTERMINATION param1 = 1: emergency stop (torque off, motors disabled,
    /// state EStop). The supervisor should always accept.
    EmergencyStop,
    /// MAV_CMD_DO_FLIGHTTERMINATION param1 = 0 (as ArduPlane clears a termination): leave a
    /// latched e-stop for Standby, accepted only once the e-stop switch is released; never
    /// arms.
    ResetEstop,
    /// PARAM_SET of a gateway-owned parameter that passed the range and armed checks.
    SetParam {
        /// Index in the [`ParamTable`](super::ParamTable).
        index: usize,
        /// Parameter name.
        name: String,
        /// New value (already range-checked).
        value: f32,
    },
}

/// How the remote driver asks to steer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeadingSetpoint {
    /// Hold this heading, rad, vehicle convention (counter-clockwise positive).
    Absolute(f64),
    /// Turn at this rate, rad/s (counter-clockwise positive).
    Rate(f64),
}

/// A remote-driving setpoint (only emitted when the configuration allows remote driving).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RemoteSetpoint {
    /// Forward speed reference, m/s, already clamped to the configured remote maximum.
    pub speed: f64,
    /// Heading reference.
    pub heading: HeadingSetpoint,
}

/// What the gateway does when the GCS heartbeat times out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkLossAction {
    /// Only report (STATUSTEXT, and the gateway may log it).
    Report,
    /// Bring the speed reference to zero with the normal deceleration bound while still
    /// balancing (the safe action for a balancing vehicle; default).
    #[default]
    ZeroSpeed,
    /// Disarm (motors off: the vehicle falls unless on a stand; bench use only).
    Disarm,
}

impl LinkLossAction {
    /// Numeric value of the `GCS_LOSS_ACT` parameter.
    pub fn code(self) -> u8 {
        match self {
            LinkLossAction::Report => 0,
            LinkLossAction::ZeroSpeed => 1,
            LinkLossAction::Disarm => 2,
        }
    }

    /// From the `GCS_LOSS_ACT` parameter value.
    pub fn from_code(code: u8) -> Option<LinkLossAction> {
        match code {
            0 => Some(LinkLossAction::Report),
            1 => Some(LinkLossAction::ZeroSpeed),
            2 => Some(LinkLossAction::Disarm),
            _ => None,
        }
    }
}

/// What the MAVLink service tells the gateway. The gateway drains these with `try_recv` in its
/// control cycle (or a task beside it) and answers each [`Reply`] once.
#[derive(Debug)]
pub enum GroundCommand {
    /// A request that needs the supervisor's verdict.
    Request {
        /// What is asked.
        request: Request,
        /// Where the verdict goes (COMMAND_ACK / PARAM_VALUE to the GCS).
        reply: Reply,
    },
    /// New remote-driving setpoint (replaces the pedals' / configuration's references).
    Setpoint(RemoteSetpoint),
    /// Remote setpoints stopped coming (timeout): return to the local references.
    SetpointReleased,
    /// No GCS heartbeat for the configured timeout: apply `action`.
    GcsLinkLost {
        /// The configured action.
        action: LinkLossAction,
    },
    /// GCS heartbeats are back after a loss (the gateway may lift the action; recovering speed
    /// needs a new setpoint or the pedals).
    GcsLinkRegained,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tap_queues_one_event_per_change() {
        let (mut tap, feed) = telemetry_channel();
        let mut s = TelemetrySnapshot::default();
        tap.publish(&s);
        tap.publish(&s);
        s.state = SupState::Armed;
        tap.publish(&s);
        s.state = SupState::Fault;
        s.fault = FaultCode::TiltLimit;
        tap.publish(&s);
        let evs: Vec<_> = std::iter::from_fn(|| feed.next_event()).collect();
        assert_eq!(evs.len(), 2, "Init -> Init is no change: {evs:?}");
        assert_eq!(evs[0].to, SupState::Armed);
        assert_eq!(evs[1].from, SupState::Armed);
        assert_eq!(evs[1].to, SupState::Fault);
        assert_eq!(evs[1].fault, FaultCode::TiltLimit);
        let (seq, latest) = feed.latest();
        assert_eq!(seq, 4);
        assert_eq!(latest.fault, FaultCode::TiltLimit);
        assert_eq!(tap.stats().published, 4);
    }

    #[test]
    fn publish_skips_when_reader_holds_the_slot() {
        let (mut tap, feed) = telemetry_channel();
        let guard = feed.slot.latest.lock().expect("not poisoned");
        tap.publish(&TelemetrySnapshot::default());
        drop(guard);
        assert_eq!(tap.stats().skipped, 1);
        assert_eq!(tap.stats().published, 0);
    }

    #[test]
    fn fault_codes_round_trip() {
        for (i, c) in FaultCode::ALL.iter().enumerate() {
            assert_eq!(usize::from(c.raw()), i);
            assert_eq!(FaultCode::from_raw(i as u8), Some(*c));
        }
        assert_eq!(FaultCode::from_raw(16), None);
    }
}
