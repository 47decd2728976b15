//! Remote driving: MANUAL_CONTROL and SET_POSITION_TARGET_LOCAL_NED become setpoints for the
//! gateway (when signed where signing is on, finite, and allowed by the configuration).

use std::time::Duration;

use mavlink::dialects::common::*;

use super::super::interface::*;
use super::super::messages;
use super::{Core, Effect};

impl Core {
    pub(super) fn manual_control(
        &mut self,
        now: Duration,
        m: &MANUAL_CONTROL_DATA,
        authentic: bool,
        out: &mut Vec<Effect>,
    ) {
        if m.target != self.cfg.system_id {
            return;
        }
        let speed = f64::from(m.x).clamp(-1000.0, 1000.0) / 1000.0 * self.cfg.remote_max_speed;
        // r > 0 is yaw right (clockwise): a negative heading rate in our convention.
        let rate = -f64::from(m.r).clamp(-1000.0, 1000.0) / 1000.0 * self.cfg.remote_max_yaw_rate;
        self.setpoint(now, speed, HeadingSetpoint::Rate(rate), authentic, out);
    }

    pub(super) fn position_target(
        &mut self,
        now: Duration,
        t: &SET_POSITION_TARGET_LOCAL_NED_DATA,
        authentic: bool,
        out: &mut Vec<Effect>,
    ) {
        if !self.for_us(t.target_system, t.target_component) {
            return;
        }
        type M = PositionTargetTypemask;
        let mask = t.type_mask;
        let body = matches!(
            t.coordinate_frame,
            MavFrame::MAV_FRAME_BODY_NED
                | MavFrame::MAV_FRAME_BODY_OFFSET_NED
                | MavFrame::MAV_FRAME_BODY_FRD
        );
        let speed = if mask.contains(M::POSITION_TARGET_TYPEMASK_VX_IGNORE) {
            0.0
        } else if body {
            f64::from(t.vx)
        } else {
            // Local NED velocity: its component along our current heading.
            let yaw = messages::ned_yaw(self.snap.heading);
            f64::from(t.vx) * yaw.cos() + f64::from(t.vy) * yaw.sin()
        };
        let heading = if !mask.contains(M::POSITION_TARGET_TYPEMASK_YAW_IGNORE) {
            HeadingSetpoint::Absolute(-f64::from(t.yaw))
        } else if !mask.contains(M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) {
            HeadingSetpoint::Rate(-f64::from(t.yaw_rate))
        } else {
            HeadingSetpoint::Rate(0.0)
        };
        self.setpoint(now, speed, heading, authentic, out);
    }

    fn setpoint(
        &mut self,
        now: Duration,
        speed: f64,
        heading: HeadingSetpoint,
        authentic: bool,
        out: &mut Vec<Effect>,
    ) {
        if !authentic {
            self.stats.rx_unsigned_refused += 1;
            return;
        }
        let finite = match heading {
            HeadingSetpoint::Absolute(h) | HeadingSetpoint::Rate(h) => h.is_finite(),
        };
        if !speed.is_finite() || !finite {
            self.stats.rx_setpoints_ignored += 1;
            return; // NaN / infinite setpoints never reach the gateway (not even clamped)
        }
        let speed = speed.clamp(-self.cfg.remote_max_speed, self.cfg.remote_max_speed);
        if !self.cfg.allow_remote_driving {
            self.stats.rx_setpoints_ignored += 1;
            let note_due = self
                .last_ignored_note
                .is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(10));
            if note_due {
                self.last_ignored_note = Some(now);
                self.text(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "remote driving disabled in the configuration",
                    out,
                );
            }
            return;
        }
        self.last_setpoint = Some(now);
        out.push(Effect::Tell(GroundCommand::Setpoint(RemoteSetpoint {
            speed,
            heading,
        })));
    }
}
