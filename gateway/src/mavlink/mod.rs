//! MAVLink telemetry, parameters and commands for ground-station software.
//!
//! To QGroundControl, MAVProxy, Mission Planner or a pymavlink script the gateway looks like an
//! autopilot: system `system_id`, component 1, a `MAV_TYPE_GROUND_ROVER` with
//! `MAV_AUTOPILOT_GENERIC`, MAVLink 2 (signed when a key file is configured).
//!
//! # Shape
//! - [`interface`]: the types the gateway and this module exchange.
//! - [`protocol`]: the protocol logic, sans-IO (frames, snapshots, events and the time in; frames,
//!   requests and notices out). Testable alone, drivable in virtual time.
//! - [`service`]: the tokio driver ([`MavlinkService`]) with the [`link`]s (udpout, udpin,
//!   tcpin with fan-out to many clients, serial) and the [`tlog`] writer.
//! - [`bridge`]: the mapping to the gateway's supervisor and control core (ready-made glue).
//! - [`params`], [`streams`], [`messages`] (the telemetry messages), [`frame`], [`endpoint`]: one concept each.
//!
//! # Integration points (for the gateway)
//! 1. **Parameters.** Build a [`ParamTable`] from the configuration (gains, limits, timeouts,
//!    rates: one [`ParamSpec`] each with range and [`ArmedRule`]), call
//!    [`ParamTable::load_file`] with the parameter file *before* configuring the controller
//!    (the stored values win over the configured defaults), read the values back with
//!    [`ParamTable::value`], then give the table to [`MavlinkService::start`].
//! 2. **Telemetry.** `let (tap, feed) = telemetry_channel();` — the control loop owns the
//!    [`TelemetryTap`] and calls [`TelemetryTap::publish`] with a [`TelemetrySnapshot`] every
//!    cycle (or every N-th): a `try_lock` and a copy, no waiting, no allocation. State or fault
//!    changes between two published snapshots become STATUSTEXT automatically.
//! 3. **Commands.** `let (cmd_tx, mut cmd_rx) = ground_channel();` — pass `cmd_tx` to the
//!    service; the loop (or a task beside it) drains `cmd_rx.try_recv()`:
//!    - [`GroundCommand::Request`] with [`Request::Arm`], [`Request::Disarm`],
//!      [`Request::EmergencyStop`], [`Request::SetParam`]: run the supervisor's checks and
//!      answer `reply.send(Verdict::accepted())` or `Verdict::denied("tilt 0.3 rad outside the
//!      arming window")`. The COMMAND_ACK result comes from [`Outcome`], the text goes out as
//!      STATUSTEXT. An unanswered request times out after `command_timeout_s` (FAILED).
//!      `SetParam` takes effect only when accepted (then it is persisted); a gateway that
//!      applies parameters only at start answers [`Verdict::pending`] (persisted, the value in
//!      force is still the one reported).
//!    - [`GroundCommand::Setpoint`] / [`GroundCommand::SetpointReleased`] (only when
//!      `allow_remote_driving`), [`GroundCommand::GcsLinkLost`] /
//!      [`GroundCommand::GcsLinkRegained`] (apply the [`LinkLossAction`]; default: speed
//!      reference to zero with the normal deceleration bound, still balancing).
//! 4. **Start/stop.** `MavlinkService::start(&cfg, table, feed, cmd_tx).await?` inside the
//!    tokio runtime; [`MavlinkService::warnings`] for the terminal; [`MavlinkService::stats`]
//!    for summary.json; [`MavlinkService::shutdown`] flushes the tlog.
//! 5. **Virtual time** (`demo --fast`): [`offline::TlogRecorder`] — `cycle(&snapshot)` each
//!    cycle, `write(out/telemetry.tlog)` at the end: the default streams and STATUSTEXTs at the
//!    virtual time (it drives a [`Core`] directly, no links).
//!
//! `examples/mavlink_fake_vehicle.rs` is a complete, small integration (synthetic 500 Hz loop,
//! toy supervisor) the pymavlink and MAVProxy tests run against.
//!
//! # Rules (see docs/mavlink.md)
//! - Every COMMAND_LONG / COMMAND_INT addressed to us gets one COMMAND_ACK (unknown command
//!   ids: UNSUPPORTED). Emergency stop = MAV_CMD_DO_FLIGHTTERMINATION param1 = 1;
//!   MAV_CMD_COMPONENT_ARM_DISARM param1 = 0 with param2 = 21196 is a *forced* disarm.
//! - Every PARAM_SET of a known name is answered by PARAM_VALUE with the value in force
//!   (the old one when refused, with a STATUSTEXT saying why, and when pending, with a
//!   STATUSTEXT saying it applies at the next start).
//! - With a key: unsigned or wrongly signed COMMAND_*, PARAM_SET, REQUEST_DATA_STREAM,
//!   MANUAL_CONTROL and SET_POSITION_TARGET_LOCAL_NED are refused and counted; only signed GCS
//!   heartbeats keep the link alive. Reads (parameter lists, heartbeats) stay open.

pub mod bridge;
pub mod endpoint;
pub mod frame;
pub mod interface;
pub mod link;
pub mod messages;
pub mod offline;
pub mod packet_tap;
pub mod params;
pub mod protocol;
pub mod service;
pub mod streams;
pub mod tlog;

pub use endpoint::{DEFAULT_ENDPOINT, Endpoint, EndpointError};
pub use frame::{FrameCodec, FrameParser, SigningKey};
pub use interface::*;
pub use params::{ArmedRule, ParamError, ParamOwner, ParamSpec, ParamTable};
pub use protocol::{Core, CoreConfig, CoreStats, Effect};
pub use service::{MavlinkConfig, MavlinkError, MavlinkService, MavlinkStats, ground_channel};
pub use streams::Stream;
