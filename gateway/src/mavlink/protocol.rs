//! The MAVLink protocol logic with no I/O and no clock of its own ("sans-IO"): it takes received
//! frames, the latest snapshot and supervisor events with the time they happen, and returns
//! [`Effect`]s (frames to send, requests for the supervisor, notices for the gateway). The tokio
//! service ([`super::MavlinkService`]) drives it in real time; a virtual-time run can drive it
//! directly (e.g. to write `telemetry.tlog` of a `--fast` demo).

// REQUEST_DATA_STREAM, GET_MESSAGE_INTERVAL, the BODY_NED frames and
// REQUEST_AUTOPILOT_CAPABILITIES are deprecated in the XML but still sent by MAVProxy and
// older ground stations: supporting them is the point.
#![allow(deprecated)]

use std::collections::HashMap;
use std::time::Duration;

use mavlink::MAVLinkMessageRaw;
use mavlink::dialects::common::*;

use super::frame::{self, FrameCodec, Signature, SigningKey};
use super::interface::*;
use super::messages::{self, LinkHealth};
use super::params::{ArmedRule, ParamSpec, ParamTable};
use super::streams::{Stream, StreamTable};

#[cfg(test)]
mod connect_tests;
mod mission;
mod requests;
mod setpoints;

/// MAV_CMD_COMPONENT_ARM_DISARM param2 value that forces a disarm.
pub const FORCE_DISARM_MAGIC: f32 = 21196.0;

/// The protocol settings (the part of [`super::MavlinkConfig`] the core needs).
#[derive(Debug, Clone)]
pub struct CoreConfig {
    /// Our MAVLink system id (component is always 1, the autopilot).
    pub system_id: u8,
    /// AUTOPILOT_VERSION.uid: distinct per gateway (ground stations key a vehicle's settings on
    /// it); see [`messages::vehicle_uid`].
    pub uid: u64,
    /// Forward MANUAL_CONTROL / SET_POSITION_TARGET_LOCAL_NED setpoints to the gateway.
    pub allow_remote_driving: bool,
    /// Speed for a full MANUAL_CONTROL stick and clamp for SET_POSITION_TARGET, m/s.
    pub remote_max_speed: f64,
    /// Heading rate for a full MANUAL_CONTROL yaw stick, rad/s.
    pub remote_max_yaw_rate: f64,
    /// Remote setpoints older than this are released.
    pub setpoint_timeout: Duration,
    /// Default GCS heartbeat timeout (parameter `GCS_TIMEOUT`).
    pub gcs_timeout: Duration,
    /// Default link-loss action (parameter `GCS_LOSS_ACT`).
    pub link_loss_action: LinkLossAction,
}

impl Default for CoreConfig {
    fn default() -> Self {
        CoreConfig {
            system_id: 1,
            uid: messages::vehicle_uid(1, b""),
            allow_remote_driving: false,
            remote_max_speed: 1.0,
            remote_max_yaw_rate: 0.5,
            setpoint_timeout: Duration::from_secs(1),
            gcs_timeout: Duration::from_secs(3),
            link_loss_action: LinkLossAction::ZeroSpeed,
        }
    }
}

/// What the core asks its driver to do.
#[derive(Debug)]
pub enum Effect {
    /// Send this frame on every link (and to the tlog).
    Send(Vec<u8>),
    /// Ask the supervisor; feed the verdict back with [`Core::complete`].
    Ask {
        /// Identifies the request in [`Core::complete`].
        token: u64,
        /// The request.
        request: Request,
    },
    /// Tell the gateway (never a [`GroundCommand::Request`]).
    Tell(GroundCommand),
}

/// Protocol counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CoreStats {
    /// CRC-valid frames received.
    pub rx_frames: u64,
    /// Frames with an unknown message id or invalid field values.
    pub rx_undecodable: u64,
    /// Frames refused because signing is required and they were unsigned.
    pub rx_unsigned_refused: u64,
    /// Frames with a wrong signature (other key or replayed timestamp).
    pub rx_bad_signature: u64,
    /// Setpoints ignored because remote driving is not allowed.
    pub rx_setpoints_ignored: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// COMMAND_ACKs sent.
    pub acks: u64,
    /// PARAM_SETs accepted and in force.
    pub params_set: u64,
    /// PARAM_SETs saved for the gateway's next start (not in force yet).
    pub params_pending: u64,
    /// PARAM_SETs refused (range, armed rule, signing, gateway's verdict).
    pub params_refused: u64,
    /// Mission-protocol answers sent (MISSION_COUNT, MISSION_ACK).
    pub mission_answers: u64,
}

enum Pending {
    Command(MavCmd),
    Param { index: usize, value: f32 },
}

/// The protocol state machine.
pub struct Core {
    cfg: CoreConfig,
    codec: FrameCodec,
    streams: StreamTable,
    params: ParamTable,
    snap: TelemetrySnapshot,
    pending: HashMap<u64, Pending>,
    next_token: u64,
    last_gcs: Option<Duration>,
    gcs_lost: bool,
    last_setpoint: Option<Duration>,
    last_ignored_note: Option<Duration>,
    link: LinkHealth,
    stats: CoreStats,
    due: Vec<Stream>,
}

/// Name of the GCS heartbeat timeout parameter (s).
pub const PARAM_GCS_TIMEOUT: &str = "GCS_TIMEOUT";
/// Name of the link-loss action parameter (0 report, 1 zero speed, 2 disarm).
pub const PARAM_GCS_LOSS_ACT: &str = "GCS_LOSS_ACT";

impl Core {
    /// A core over the gateway's parameter table (the core appends its own `GCS_TIMEOUT` and
    /// `GCS_LOSS_ACT`, taking their values from the table's file when it has them).
    pub fn new(cfg: CoreConfig, mut params: ParamTable, key: Option<&SigningKey>) -> Core {
        let own = [
            ParamSpec::new(
                PARAM_GCS_TIMEOUT,
                cfg.gcs_timeout.as_secs_f32(),
                0.5,
                60.0,
                ArmedRule::Anytime,
            )
            .describe("GCS heartbeat timeout before the link-loss action, s"),
            ParamSpec::new(
                PARAM_GCS_LOSS_ACT,
                f32::from(cfg.link_loss_action.code()),
                0.0,
                2.0,
                ArmedRule::Anytime,
            )
            .integer()
            .describe("link-loss action: 0 report, 1 zero speed (balancing), 2 disarm"),
        ];
        for spec in own {
            if params.index_of(&spec.name).is_none()
                && let Err(e) = params.adopt(spec.mavlink_owned())
            {
                tracing::warn!(error = %e, "MAVLink parameter not added");
            }
        }
        Core {
            codec: FrameCodec::new(cfg.system_id, key),
            cfg,
            streams: StreamTable::default(),
            params,
            snap: TelemetrySnapshot::default(),
            pending: HashMap::new(),
            next_token: 1,
            last_gcs: None,
            gcs_lost: false,
            last_setpoint: None,
            last_ignored_note: None,
            link: LinkHealth::default(),
            stats: CoreStats::default(),
            due: Vec::with_capacity(8),
        }
    }

    /// Counters.
    pub fn stats(&self) -> CoreStats {
        self.stats
    }

    /// The parameter table.
    pub fn params(&self) -> &ParamTable {
        &self.params
    }

    /// The stream table.
    pub fn streams(&self) -> &StreamTable {
        &self.streams
    }

    /// Whether outgoing frames are signed.
    pub fn signing(&self) -> bool {
        self.codec.signing()
    }

    /// Link figures for SYS_STATUS (the driver knows the drops).
    pub fn set_link_health(&mut self, link: LinkHealth) {
        self.link = link;
    }

    /// When [`Core::tick`] next has something to do.
    pub fn next_due(&self) -> Option<Duration> {
        self.streams.next_due()
    }

    fn send(&mut self, msg: &MavMessage, out: &mut Vec<Effect>) {
        self.stats.tx_frames += 1;
        out.push(Effect::Send(self.codec.encode(msg)));
    }

    /// STATUSTEXT; a text longer than 50 bytes goes out as several (at most 4), cut at spaces.
    fn text(&mut self, sev: MavSeverity, text: &str, out: &mut Vec<Effect>) {
        tracing::info!(target: "wipcar_gateway::mavlink", severity = ?sev, "{text}");
        for chunk in messages::split_text(text, 4) {
            self.send(&messages::status_text(sev, chunk), out);
        }
    }

    fn ack(&mut self, cmd: MavCmd, result: MavResult, out: &mut Vec<Effect>) {
        self.stats.acks += 1;
        self.send(
            &MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: cmd,
                result,
            }),
            out,
        );
    }

    fn param_value(&mut self, index: usize, out: &mut Vec<Effect>) {
        let Some(p) = self.params.get(index) else {
            return;
        };
        let msg = MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: p.value,
            param_count: self.params.len() as u16,
            param_index: index as u16,
            param_id: p.name.as_str().into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        self.send(&msg, out);
    }

    /// Advance to `now` with the latest snapshot: periodic streams that are due, link-loss and
    /// setpoint timeouts.
    pub fn tick(&mut self, now: Duration, snap: &TelemetrySnapshot, out: &mut Vec<Effect>) {
        self.snap = *snap;
        let mut due = std::mem::take(&mut self.due);
        due.clear();
        self.streams.due(now, &mut due);
        for s in &due {
            self.send_stream(*s, out);
        }
        self.due = due;
        let timeout = Duration::from_secs_f32(
            self.params
                .value(PARAM_GCS_TIMEOUT)
                .unwrap_or(3.0)
                .clamp(0.5, 60.0),
        );
        if let Some(t) = self.last_gcs
            && !self.gcs_lost
            && now.saturating_sub(t) > timeout
        {
            self.gcs_lost = true;
            let action = self
                .params
                .value(PARAM_GCS_LOSS_ACT)
                .and_then(|v| LinkLossAction::from_code(v as u8))
                .unwrap_or_default();
            let what = match action {
                LinkLossAction::Report => "no action",
                LinkLossAction::ZeroSpeed => "speed to zero, balancing",
                LinkLossAction::Disarm => "disarming",
            };
            self.text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!("GCS link lost ({:.1} s): {what}", timeout.as_secs_f32()),
                out,
            );
            out.push(Effect::Tell(GroundCommand::GcsLinkLost { action }));
        }
        if let Some(t) = self.last_setpoint
            && now.saturating_sub(t) > self.cfg.setpoint_timeout
        {
            self.last_setpoint = None;
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "remote setpoints stopped: local references",
                out,
            );
            out.push(Effect::Tell(GroundCommand::SetpointReleased));
        }
    }

    fn send_stream(&mut self, s: Stream, out: &mut Vec<Effect>) {
        let snap = self.snap;
        match s {
            Stream::Heartbeat => {
                let m = messages::heartbeat(&snap, self.cfg.allow_remote_driving);
                self.send(&m, out);
            }
            Stream::SysStatus => self.send(&messages::sys_status(&snap, self.link), out),
            Stream::SystemTime => self.send(&messages::system_time(&snap), out),
            Stream::Attitude => self.send(&messages::attitude(&snap), out),
            Stream::LocalPositionNed => self.send(&messages::local_position(&snap), out),
            Stream::VfrHud => self.send(&messages::vfr_hud(&snap), out),
            Stream::ActuatorOutputStatus => self.send(&messages::actuator_output(&snap), out),
            Stream::NamedValueFloat => {
                for m in messages::named_values(&snap) {
                    self.send(&m, out);
                }
            }
        }
    }

    /// A supervisor transition: one STATUSTEXT.
    pub fn on_event(&mut self, ev: &SupervisorEvent, out: &mut Vec<Effect>) {
        let sev = match ev.to {
            SupState::EStop => MavSeverity::MAV_SEVERITY_EMERGENCY,
            SupState::Fault => MavSeverity::MAV_SEVERITY_CRITICAL,
            _ if ev.fault != FaultCode::None => MavSeverity::MAV_SEVERITY_WARNING,
            _ => MavSeverity::MAV_SEVERITY_NOTICE,
        };
        let text = if ev.fault == FaultCode::None {
            format!("{} -> {}", ev.from.label(), ev.to.label())
        } else {
            format!(
                "{} -> {}: fault {}",
                ev.from.label(),
                ev.to.label(),
                ev.fault.label()
            )
        };
        self.text(sev, &text, out);
    }

    fn for_us(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.cfg.system_id) && (component == 0 || component == 1)
    }

    /// A received, CRC-valid frame.
    pub fn on_frame(&mut self, now: Duration, raw: &MAVLinkMessageRaw, out: &mut Vec<Effect>) {
        self.stats.rx_frames += 1;
        if raw.system_id() == u32::from(self.cfg.system_id) && raw.component_id() == 1 {
            return; // our own frame echoed back by a link
        }
        let sig = self.codec.verify(raw);
        if sig == Signature::Invalid {
            self.stats.rx_bad_signature += 1;
        }
        let authentic = !self.codec.signing() || sig == Signature::Valid;
        if mission::is_mission_message(raw.message_id()) {
            self.mission(raw, authentic, out);
            return;
        }
        let msg = match frame::decode(raw) {
            Ok(m) => m,
            Err(_) => {
                self.stats.rx_undecodable += 1;
                self.undecodable(raw, authentic, out);
                return;
            }
        };
        match msg {
            MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_GCS && authentic => {
                self.last_gcs = Some(now);
                if self.gcs_lost {
                    self.gcs_lost = false;
                    self.text(MavSeverity::MAV_SEVERITY_NOTICE, "GCS link regained", out);
                    out.push(Effect::Tell(GroundCommand::GcsLinkRegained));
                }
            }
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                for i in 0..self.params.len() {
                    self.param_value(i, out);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|i| *i < self.params.len())
                } else {
                    self.params
                        .index_of(r.param_id.to_str().unwrap_or("").trim())
                };
                if let Some(i) = index {
                    self.param_value(i, out);
                }
            }
            MavMessage::PARAM_SET(p) if self.for_us(p.target_system, p.target_component) => {
                let name = p.param_id.to_str().unwrap_or("").trim().to_string();
                self.param_set(&name, p.param_value, authentic, sig, out);
            }
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system, c.target_component) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(c.command, p, authentic, out);
            }
            MavMessage::COMMAND_INT(c) if self.for_us(c.target_system, c.target_component) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(c.command, p, authentic, out);
            }
            MavMessage::REQUEST_DATA_STREAM(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                if !authentic {
                    self.stats.rx_unsigned_refused += 1;
                    return;
                }
                self.streams.request_data_stream(
                    r.req_stream_id as u8,
                    r.req_message_rate,
                    r.start_stop != 0,
                    now,
                );
            }
            MavMessage::MANUAL_CONTROL(m) => self.manual_control(now, &m, authentic, out),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                self.position_target(now, &t, authentic, out);
            }
            _ => {}
        }
    }

    /// A frame the dialect cannot decode; a COMMAND_LONG / COMMAND_INT with an unknown command
    /// id still gets its COMMAND_ACK (UNSUPPORTED).
    fn undecodable(&mut self, raw: &MAVLinkMessageRaw, authentic: bool, out: &mut Vec<Effect>) {
        if !matches!(raw.message_id(), 75 | 76) {
            return;
        }
        // Both messages: command u16 at byte 28, target system 30, component 31 (MAVLink 2
        // trims trailing zero bytes: missing bytes are zeros).
        let mut p = [0u8; 33];
        let n = raw.payload().len().min(33);
        p[..n].copy_from_slice(&raw.payload()[..n]);
        if !self.for_us(p[30], p[31]) {
            return;
        }
        let command = u16::from_le_bytes([p[28], p[29]]);
        let result = if authentic {
            MavResult::MAV_RESULT_UNSUPPORTED
        } else {
            self.stats.rx_unsigned_refused += 1;
            MavResult::MAV_RESULT_DENIED
        };
        self.stats.acks += 1;
        self.stats.tx_frames += 1;
        out.push(Effect::Send(
            self.codec.encode_unknown_command_ack(command, result as u8),
        ));
    }
}
