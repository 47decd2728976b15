//! The glue between this module's types and the gateway's supervisor and control core, so the
//! integration is a few lines in the runtime:
//!
//! ```ignore
//! let (tap, feed) = mavlink::telemetry_channel();
//! let (cmd_tx, cmd_rx) = mavlink::ground_channel();
//! let svc = MavlinkService::start(&cfg, table, feed, cmd_tx).await?;
//! // GroundCommand -> the control loop's inbox (requests queued, link state and setpoints
//! // in its latest-value cell; see crate::inbox and live_run::mavlink_start):
//! bridge::spawn(cmd_rx, move |m| match m {
//!     ToGateway::Request(r, reply) => outbox.request(ControlEvent::Request(r, Some(reply))),
//!     ToGateway::Remote(sp) => { outbox.set_remote(sp); true }
//!     ToGateway::LinkLost { lost, disarm } => { outbox.set_link_lost(lost, disarm); true }
//! }, bridge::params_at_next_start());
//! // in on_cycle (control thread): every cycle or every N-th
//! tap.publish(&snapshots.build(report, core.arm_check().is_ok(), loop_stats));
//! ```

use std::time::Duration;

use tokio::sync::{mpsc, oneshot};

use super::interface::*;
use crate::control_cycle::{CycleReport, RemoteDrive, RemoteHeading};
use crate::supervisor::{self, Freshness, Refusal};

impl From<Freshness> for NodeHealth {
    fn from(f: Freshness) -> Self {
        NodeHealth {
            seen: f != Freshness::Missing,
            fresh: f == Freshness::Fresh,
            e2e_ok: f != Freshness::E2eInvalid && f != Freshness::Missing,
        }
    }
}

/// The supervisor's answer as a [`Verdict`]: accepted, or refused with the refusal's text
/// (a node not ready yet is TEMPORARILY_REJECTED, everything else DENIED).
pub fn verdict(result: &Result<SupState, Refusal>) -> Verdict {
    match result {
        Ok(_) => Verdict::accepted(),
        Err(r @ Refusal::NodeNotReady(..)) | Err(r @ Refusal::NoTilt) => {
            Verdict::temporarily_rejected(r.to_string())
        }
        Err(r) => Verdict::denied(r.to_string()),
    }
}

/// What the bridge hands to the gateway (the shapes of the control thread's `ControlEvent`).
#[derive(Debug)]
pub enum ToGateway {
    /// A supervisor request and where its answer goes.
    Request(
        supervisor::Request,
        oneshot::Sender<Result<SupState, Refusal>>,
    ),
    /// A remote setpoint, or its release.
    Remote(Option<RemoteDrive>),
    /// The ground link was lost / regained; `disarm`: the link-loss action is a (forced)
    /// disarm.
    LinkLost {
        /// Lost (true) or regained.
        lost: bool,
        /// Disarm, forced, on the loss.
        disarm: bool,
    },
}

/// Decides a gateway-owned PARAM_SET (name, checked value) -> verdict.
pub type ParamHook = Box<dyn FnMut(&str, f32) -> Verdict + Send>;

/// A [`ParamHook`] for a gateway that reads parameters only at start: every checked change is
/// saved to the parameter file and answered [`Outcome::Pending`], so the ground station sees
/// the value still in force (PARAM_VALUE) and a STATUSTEXT that the new one applies at the next
/// start; nothing claims a value is in force before it is.
pub fn params_at_next_start() -> ParamHook {
    Box::new(|_, _| Verdict::pending("applies at the next start"))
}

/// How long the bridge waits for the supervisor (the service's own timeout is the bound the
/// GCS sees; this only frees the task).
const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);

/// Run the bridge: every [`GroundCommand`] becomes a [`ToGateway`] given to `forward` (which
/// must not block, e.g. a `try_send`; `false` = not taken: requests are then answered
/// TEMPORARILY_REJECTED). Link loss: `ZeroSpeed` -> `LinkLost(true)`; `Disarm` -> a disarm
/// request and `LinkLost(true)`; `Report` -> nothing beyond the STATUSTEXT.
pub fn spawn(
    mut rx: mpsc::Receiver<GroundCommand>,
    mut forward: impl FnMut(ToGateway) -> bool + Send + 'static,
    mut params: ParamHook,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        while let Some(cmd) = rx.recv().await {
            match cmd {
                GroundCommand::Request { request, reply } => {
                    let req = match request {
                        Request::Arm => supervisor::Request::Arm,
                        Request::Disarm { force } => supervisor::Request::Disarm { force },
                        Request::EmergencyStop => supervisor::Request::EStop,
                        Request::ResetEstop => supervisor::Request::Reset,
                        Request::SetParam { name, value, .. } => {
                            let _ = reply.send(params(&name, value));
                            continue;
                        }
                    };
                    let (tx, answer) = oneshot::channel();
                    if !forward(ToGateway::Request(req, tx)) {
                        let _ =
                            reply.send(Verdict::temporarily_rejected("control loop busy, retry"));
                        continue;
                    }
                    tokio::spawn(async move {
                        let v = match tokio::time::timeout(ANSWER_TIMEOUT, answer).await {
                            Ok(Ok(r)) => verdict(&r),
                            Ok(Err(_)) => Verdict::failed("control loop dropped the request"),
                            Err(_) => Verdict::failed("control loop did not answer"),
                        };
                        let _ = reply.send(v);
                    });
                }
                GroundCommand::Setpoint(sp) => {
                    let heading = match sp.heading {
                        HeadingSetpoint::Absolute(h) => RemoteHeading::Absolute(h),
                        HeadingSetpoint::Rate(r) => RemoteHeading::Rate(r),
                    };
                    forward(ToGateway::Remote(Some(RemoteDrive {
                        speed: sp.speed,
                        heading,
                    })));
                }
                GroundCommand::SetpointReleased => {
                    forward(ToGateway::Remote(None));
                }
                GroundCommand::GcsLinkLost { action } => match action {
                    LinkLossAction::Report => {}
                    LinkLossAction::ZeroSpeed => {
                        forward(ToGateway::LinkLost {
                            lost: true,
                            disarm: false,
                        });
                    }
                    LinkLossAction::Disarm => {
                        // Configured as the link-loss action (bench use): forced.
                        forward(ToGateway::LinkLost {
                            lost: true,
                            disarm: true,
                        });
                    }
                },
                GroundCommand::GcsLinkRegained => {
                    forward(ToGateway::LinkLost {
                        lost: false,
                        disarm: false,
                    });
                }
            }
        }
    })
}

/// Builds [`TelemetrySnapshot`]s from the control core's [`CycleReport`]s, integrating the
/// odometry (distance along the measured heading). Allocation-free.
#[derive(Debug, Clone, Default)]
pub struct SnapshotBuilder {
    x: f64,
    y: f64,
    last_distance: Option<f64>,
}

impl SnapshotBuilder {
    /// The snapshot of one cycle. `arming_checks_ok`: whether an arm request would pass now.
    pub fn build(
        &mut self,
        report: &CycleReport,
        arming_checks_ok: bool,
        loop_stats: LoopStats,
    ) -> TelemetrySnapshot {
        let row = &report.row;
        let h = &report.inputs.health;
        let d = report.inputs.distance;
        if let Some(last) = self.last_distance {
            let step = d - last;
            if step.is_finite() {
                self.x += step * row.meas_heading.cos();
                self.y += step * row.meas_heading.sin();
            }
        }
        self.last_distance = Some(d);
        let imu = NodeHealth {
            fresh: NodeHealth::from(h.imu).fresh && !h.imu_status_fault && !h.imu_stuck,
            ..NodeHealth::from(h.imu)
        };
        let wheel = |f: Freshness, motor_fault: bool| NodeHealth {
            fresh: NodeHealth::from(f).fresh && !motor_fault,
            ..NodeHealth::from(f)
        };
        TelemetrySnapshot {
            time: Duration::try_from_secs_f64(row.t).unwrap_or_default(),
            state: report.decision.state,
            fault: report.decision.fault_code,
            nodes: NodeSet {
                imu,
                wheel_left: wheel(h.wheel_left, h.motor_fault_left),
                wheel_right: wheel(h.wheel_right, h.motor_fault_right),
                pedals: h.pedals.into(),
            },
            bus_off: h.bus_off,
            bus_error_passive: h.bus_error_passive,
            arming_checks_ok,
            tilt: row.meas_tilt,
            tilt_rate: row.meas_tilt_rate,
            heading: row.meas_heading,
            yaw_rate: row.meas_heading_rate,
            speed: row.meas_speed,
            odom_x: self.x,
            odom_y: self.y,
            torque_left: row.cmd_torque[0],
            torque_right: row.cmd_torque[1],
            accel_pedal: report.inputs.pedals.accel,
            decel_pedal: report.inputs.pedals.decel,
            speed_ref: row.ref_speed,
            heading_ref: row.ref_heading,
            controller: ControllerInternals {
                heading_error: row.ref_heading - row.meas_heading,
                tilt_error: row.ref_tilt - row.meas_tilt,
                speed_error: row.ref_speed - row.meas_speed,
                weight_norm_heading: row.weight_norm_heading,
                weight_norm_tilt: row.weight_norm_tilt,
            },
            loop_stats,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn freshness_maps_to_node_health() {
        assert!(NodeHealth::from(Freshness::Fresh).healthy());
        assert!(!NodeHealth::from(Freshness::Stale).healthy());
        assert!(!NodeHealth::from(Freshness::E2eInvalid).e2e_ok);
        assert!(!NodeHealth::from(Freshness::Missing).seen);
    }

    #[test]
    fn refusals_become_denials_with_their_text() {
        let v = verdict(&Err(Refusal::TiltOutsideWindow(0.31, 0.2)));
        assert_eq!(v.outcome, Outcome::Denied);
        assert!(v.reason.contains("0.310"), "{}", v.reason);
        assert_eq!(
            verdict(&Err(Refusal::NoTilt)).outcome,
            Outcome::TemporarilyRejected
        );
        assert_eq!(verdict(&Ok(SupState::Armed)), Verdict::accepted());
    }
}
