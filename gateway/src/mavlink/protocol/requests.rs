//! Commands and parameter sets: COMMAND_LONG / COMMAND_INT and PARAM_SET, answered at once or
//! handed to the gateway as requests ([`Effect::Ask`]) and answered on its verdict
//! ([`Core::complete`]).

// REQUEST_AUTOPILOT_CAPABILITIES and GET_MESSAGE_INTERVAL are deprecated in the XML but still
// sent by MAVProxy and older ground stations.
#![allow(deprecated)]

use std::time::Duration;

use mavlink::dialects::common::*;

use super::super::frame::Signature;
use super::super::interface::*;
use super::super::messages;
use super::super::params::{ArmedRule, ParamOwner};
use super::super::streams::Stream;
use super::{Core, Effect, FORCE_DISARM_MAGIC, Pending};

impl Core {
    pub(super) fn param_set(
        &mut self,
        name: &str,
        value: f32,
        authentic: bool,
        sig: Signature,
        out: &mut Vec<Effect>,
    ) {
        let Some(index) = self.params.index_of(name) else {
            self.stats.params_refused += 1;
            let t: String = name.chars().take(16).collect();
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("unknown parameter {t}"),
                out,
            );
            return;
        };
        let refuse = |core: &mut Core, why: String, out: &mut Vec<Effect>| {
            core.stats.params_refused += 1;
            core.text(MavSeverity::MAV_SEVERITY_WARNING, &why, out);
            core.param_value(index, out);
        };
        if !authentic {
            self.stats.rx_unsigned_refused += u64::from(sig != Signature::Invalid);
            let what = if sig == Signature::Invalid {
                "bad signature"
            } else {
                "unsigned"
            };
            return refuse(self, format!("PARAM_SET {name} refused: {what}"), out);
        }
        let Some(spec) = self.params.get(index).cloned() else {
            return;
        };
        if let Err(why) = spec.check(value) {
            return refuse(self, why, out);
        }
        if spec.rule == ArmedRule::DisarmedOnly && self.snap.state == SupState::Armed {
            return refuse(self, format!("{name}: change only when disarmed"), out);
        }
        match spec.owner {
            ParamOwner::Mavlink => self.param_applied(index, value, out),
            ParamOwner::Gateway => {
                let token = self.token(Pending::Param { index, value });
                out.push(Effect::Ask {
                    token,
                    request: Request::SetParam {
                        index,
                        name: spec.name,
                        value,
                    },
                });
            }
        }
    }

    fn param_applied(&mut self, index: usize, value: f32, out: &mut Vec<Effect>) {
        self.stats.params_set += 1;
        self.params.set_value(index, value);
        if let Err(e) = self.params.save() {
            tracing::error!(error = %e, "parameter file not written");
            self.text(
                MavSeverity::MAV_SEVERITY_ERROR,
                "parameter file not written",
                out,
            );
        }
        self.param_value(index, out);
    }

    /// A change the gateway saved for its next start: the file gets the new value, the table and
    /// the PARAM_VALUE answer keep the value in force, and a STATUSTEXT says what is pending.
    fn param_pending(&mut self, index: usize, value: f32, when: &str, out: &mut Vec<Effect>) {
        let Some(p) = self.params.get(index) else {
            return;
        };
        let (name, in_force) = (p.name.clone(), p.value);
        self.stats.params_pending += 1;
        self.params.set_pending(index, value);
        let text = if value == in_force {
            format!("{name} {in_force} is in force; nothing pending")
        } else {
            format!("{name} {value} pending: {when}; {in_force} in force until then")
        };
        self.text(MavSeverity::MAV_SEVERITY_NOTICE, &text, out);
        if let Err(e) = self.params.save() {
            tracing::error!(error = %e, "parameter file not written");
            self.text(
                MavSeverity::MAV_SEVERITY_ERROR,
                "parameter file not written",
                out,
            );
        }
        self.param_value(index, out);
    }

    fn token(&mut self, p: Pending) -> u64 {
        let t = self.next_token;
        self.next_token += 1;
        self.pending.insert(t, p);
        t
    }

    pub(super) fn command(
        &mut self,
        cmd: MavCmd,
        p: [f32; 7],
        authentic: bool,
        out: &mut Vec<Effect>,
    ) {
        use MavCmd::*;
        if !authentic {
            self.stats.rx_unsigned_refused += 1;
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "command refused: signing required",
                out,
            );
            return self.ack(cmd, MavResult::MAV_RESULT_DENIED, out);
        }
        match cmd {
            MAV_CMD_COMPONENT_ARM_DISARM => {
                let request = if p[0] == 1.0 {
                    Request::Arm
                } else if p[0] == 0.0 {
                    Request::Disarm {
                        force: p[1] == FORCE_DISARM_MAGIC,
                    }
                } else {
                    self.text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "arm/disarm: param1 must be 0 or 1",
                        out,
                    );
                    return self.ack(cmd, MavResult::MAV_RESULT_DENIED, out);
                };
                let token = self.token(Pending::Command(cmd));
                out.push(Effect::Ask { token, request });
            }
            MAV_CMD_DO_FLIGHTTERMINATION => {
                let request = if p[0] >= 0.5 {
                    Request::EmergencyStop
                } else if p[0] == 0.0 {
                    Request::ResetEstop
                } else {
                    self.text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "flight termination: param1 must be 1 (e-stop) or 0 (reset)",
                        out,
                    );
                    return self.ack(cmd, MavResult::MAV_RESULT_DENIED, out);
                };
                let token = self.token(Pending::Command(cmd));
                out.push(Effect::Ask { token, request });
            }
            MAV_CMD_SET_MESSAGE_INTERVAL => self.set_message_interval(cmd, p, out),
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let interval_us = match Stream::from_message_id(id) {
                    Some(s) => self
                        .streams
                        .interval(s)
                        .map_or(-1, |d| d.as_micros() as i32),
                    None => 0,
                };
                self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, out);
                self.send(
                    &MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us,
                        message_id: id as u16,
                    }),
                    out,
                );
            }
            MAV_CMD_REQUEST_MESSAGE => self.request_message(cmd, p, out),
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, out);
                self.send_autopilot_version(out);
            }
            MAV_CMD_REQUEST_PROTOCOL_VERSION => {
                self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, out);
                self.send(&messages::protocol_version(), out);
            }
            _ => self.ack(cmd, MavResult::MAV_RESULT_UNSUPPORTED, out),
        }
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval in us (0 default,
    /// -1 off).
    fn set_message_interval(&mut self, cmd: MavCmd, p: [f32; 7], out: &mut Vec<Effect>) {
        let id = p[0] as u32;
        let Some(s) = Stream::from_message_id(id).filter(|_| p[0] >= 0.0) else {
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("message {id} is not streamed"),
                out,
            );
            return self.ack(cmd, MavResult::MAV_RESULT_DENIED, out);
        };
        let now = Duration::ZERO; // due at once: the next tick sends it at the new rate
        if p[1] == 0.0 {
            self.streams.reset(s, now);
        } else if p[1] < 0.0 {
            if s == Stream::Heartbeat {
                self.text(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "HEARTBEAT cannot be disabled",
                    out,
                );
                return self.ack(cmd, MavResult::MAV_RESULT_DENIED, out);
            }
            self.streams.set_interval(s, None, now);
        } else {
            let Ok(iv) = Duration::try_from_secs_f64(f64::from(p[1]) * 1e-6) else {
                self.text(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "message interval is not a number",
                    out,
                );
                return self.ack(cmd, MavResult::MAV_RESULT_DENIED, out);
            };
            self.streams.set_interval(s, Some(iv), now);
        }
        self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, out);
    }

    fn send_autopilot_version(&mut self, out: &mut Vec<Effect>) {
        let m = messages::autopilot_version(self.cfg.uid, self.cfg.allow_remote_driving);
        self.send(&m, out);
    }

    /// MAV_CMD_REQUEST_MESSAGE: param1 message id, sent once now. The messages of services
    /// this vehicle does not offer ([`messages::UNSUPPORTED_SERVICE_MESSAGES`]: component
    /// metadata, standard modes) are answered UNSUPPORTED at once and without a STATUSTEXT: a
    /// ground station asks for them on every connect and moves on at the answer.
    fn request_message(&mut self, cmd: MavCmd, p: [f32; 7], out: &mut Vec<Effect>) {
        let id = p[0] as u32;
        if id == messages::AUTOPILOT_VERSION_ID {
            self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, out);
            self.send_autopilot_version(out);
        } else if id == messages::PROTOCOL_VERSION_ID {
            self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, out);
            self.send(&messages::protocol_version(), out);
        } else if p[0] >= 0.0 && messages::UNSUPPORTED_SERVICE_MESSAGES.contains(&id) {
            self.ack(cmd, MavResult::MAV_RESULT_UNSUPPORTED, out);
        } else if let Some(s) = Stream::from_message_id(id) {
            self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, out);
            self.send_stream(s, out);
        } else {
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("message {id} cannot be requested"),
                out,
            );
            self.ack(cmd, MavResult::MAV_RESULT_DENIED, out);
        }
    }

    /// The supervisor's verdict on request `token` (unknown tokens are ignored).
    pub fn complete(&mut self, token: u64, verdict: &Verdict, out: &mut Vec<Effect>) {
        let Some(p) = self.pending.remove(&token) else {
            return;
        };
        match p {
            Pending::Command(cmd) => {
                let result = match verdict.outcome {
                    Outcome::Accepted => MavResult::MAV_RESULT_ACCEPTED,
                    Outcome::TemporarilyRejected => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                    Outcome::Denied => MavResult::MAV_RESULT_DENIED,
                    Outcome::Failed | Outcome::Pending => MavResult::MAV_RESULT_FAILED,
                };
                if !verdict.reason.is_empty() {
                    let sev = if verdict.outcome == Outcome::Accepted {
                        MavSeverity::MAV_SEVERITY_INFO
                    } else {
                        MavSeverity::MAV_SEVERITY_WARNING
                    };
                    let what = match cmd {
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => "arm/disarm",
                        MavCmd::MAV_CMD_DO_FLIGHTTERMINATION => "estop",
                        _ => "command",
                    };
                    self.text(sev, &format!("{what}: {}", verdict.reason), out);
                }
                self.ack(cmd, result, out);
            }
            Pending::Param { index, value } => {
                if verdict.outcome == Outcome::Accepted {
                    self.param_applied(index, value, out);
                } else if verdict.outcome == Outcome::Pending {
                    self.param_pending(index, value, &verdict.reason, out);
                } else {
                    self.stats.params_refused += 1;
                    let name = self
                        .params
                        .get(index)
                        .map_or("", |p| p.name.as_str())
                        .to_string();
                    self.text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("{name}: {}", verdict.reason),
                        out,
                    );
                    self.param_value(index, out);
                }
            }
        }
    }
}
