//! Range and consistency checks, one function per section; each error names the dotted key.

use std::path::Path;

use super::{ConfigError, GatewayConfig, mapping};
use crate::mavlink::Endpoint;

/// The slowest control rate accepted, Hz.
const MIN_RATE_HZ: f64 = 1.0;

/// The longest node timeout accepted, ms (a minute: far beyond any node's period).
const MAX_TIMEOUT_MS: f64 = 60_000.0;

/// The longest hold or period accepted, s (a day).
const MAX_SPAN_S: f64 = 86_400.0;

/// Builds the errors of one file.
struct Checker<'a> {
    path: &'a Path,
}

impl Checker<'_> {
    fn bad(&self, key: &str, reason: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            reason: reason.into(),
        }
    }

    fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.bad(key, format!("must be a positive number (got {v})")))
        }
    }

    /// `v` at most `max` (the keys whose values become time spans: beyond, a value is a typo
    /// and would not be representable).
    fn at_most(&self, key: &str, v: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
        if v <= max {
            Ok(())
        } else {
            Err(self.bad(key, format!("must be at most {max} {unit} (got {v:e})")))
        }
    }

    fn non_negative(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.bad(key, format!("must be zero or positive (got {v})")))
        }
    }
}

impl GatewayConfig {
    /// Range and consistency checks; `path` only names the file in errors.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let c = Checker { path };
        self.check_bus_and_dbc(&c)?;
        self.check_control(&c)?;
        self.check_limits(&c)?;
        self.check_timeouts(&c)?;
        self.check_arming(&c)?;
        self.check_telemetry(&c)?;
        self.check_realtime(&c)?;
        self.check_clock(&c)
    }

    fn check_clock(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        if self.clock.source == super::ClockSource::Bus && self.bus.interface.trim() == "inproc" {
            return Err(c.bad(
                "clock.source",
                "\"bus\" takes the time from the simulator's SIM_CLOCK frames, and `run` on inproc has no other node: use a SocketCAN interface or tcp://HOST:PORT that wipcar-sim-ecu --clock lockstep is on",
            ));
        }
        Ok(())
    }

    fn check_bus_and_dbc(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        if self.bus.interface.trim().is_empty() {
            return Err(c.bad(
                "bus.interface",
                "must not be empty (inproc, an interface like can0, or tcp://HOST:PORT)",
            ));
        }
        if self.dbc.path.as_os_str().is_empty() {
            return Err(c.bad("dbc.path", "must not be empty"));
        }
        for m in mapping::messages(&self.dbc.mapping) {
            if m.message.is_empty() {
                return Err(c.bad(
                    &format!("dbc.mapping.{}.message", m.key),
                    "must not be empty",
                ));
            }
            for (skey, sname) in &m.signals {
                if sname.is_empty() {
                    return Err(c.bad(
                        &format!("dbc.mapping.{}.signals.{skey}", m.key),
                        "must not be empty",
                    ));
                }
            }
        }
        // The profile names here; whether each message exists and fits its profile is a
        // question for the DBC (crate::inputs::apply_e2e).
        for (message, e2e) in &self.dbc.e2e {
            wipcar_dbc::E2eProfile::parse_or_none(&e2e.profile)
                .map_err(|e| c.bad(&format!("dbc.e2e.{message}.profile"), e.to_string()))?;
        }
        Ok(())
    }

    fn check_control(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let ctl = &self.control;
        c.positive("control.rate_hz", ctl.rate_hz)?;
        if ctl.rate_hz < MIN_RATE_HZ {
            return Err(c.bad(
                "control.rate_hz",
                format!(
                    "{:e} Hz is too slow to balance a vehicle (at least {MIN_RATE_HZ})",
                    ctl.rate_hz
                ),
            ));
        }
        if ctl.rate_hz > 10_000.0 {
            return Err(c.bad(
                "control.rate_hz",
                format!(
                    "{} Hz is beyond what a CAN bus carries (at most 10000)",
                    ctl.rate_hz
                ),
            ));
        }
        let s = ctl.deadline_slack;
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            return Err(c.bad(
                "control.deadline_slack",
                format!("must be in (0, 1] of a period (got {s})"),
            ));
        }
        if !ctl.heading_ref_rad.is_finite() {
            return Err(c.bad("control.heading_ref_rad", "must be finite"));
        }
        if !ctl.heading_ref_rate.is_finite() {
            return Err(c.bad("control.heading_ref_rate", "must be finite"));
        }
        let w = ctl.watchdog_ms;
        let two_periods_ms = 2e3 / ctl.rate_hz;
        if !(w.is_finite() && w >= two_periods_ms && w <= 10_000.0) {
            return Err(c.bad(
                "control.watchdog_ms",
                format!(
                    "must be from two control periods (at control.rate_hz = {} Hz: {two_periods_ms} ms) to 10000 ms (got {w})",
                    ctl.rate_hz
                ),
            ));
        }
        c.non_negative("control.status_period_s", ctl.status_period_s)?;
        c.at_most(
            "control.status_period_s",
            ctl.status_period_s,
            MAX_SPAN_S,
            "s",
        )
    }

    fn check_limits(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let l = &self.limits;
        c.positive("limits.torque_nm", l.torque_nm)?;
        c.positive("limits.torque_slew_nm_per_s", l.torque_slew_nm_per_s)?;
        c.positive("limits.fall_tilt_rad", l.fall_tilt_rad)?;
        if l.fall_tilt_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(c.bad(
                "limits.fall_tilt_rad",
                format!("must be below pi/2 (got {})", l.fall_tilt_rad),
            ));
        }
        c.non_negative("limits.speed_mps", l.speed_mps)?;
        c.non_negative("limits.reverse_speed_mps", l.reverse_speed_mps)?;
        c.positive("limits.accel_mps2", l.accel_mps2)?;
        c.positive("limits.decel_mps2", l.decel_mps2)
    }

    fn check_timeouts(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let t = &self.timeouts;
        for (key, v) in [
            ("timeouts.imu_ms", t.imu_ms),
            ("timeouts.wheel_ms", t.wheel_ms),
            ("timeouts.pedals_ms", t.pedals_ms),
        ] {
            c.positive(key, v)?;
            c.at_most(key, v, MAX_TIMEOUT_MS, "ms")?;
        }
        let period_ms = 1000.0 / self.control.rate_hz;
        if t.imu_ms < period_ms {
            return Err(c.bad(
                "timeouts.imu_ms",
                format!(
                    "{} ms is shorter than one control period ({period_ms} ms at control.rate_hz = {})",
                    t.imu_ms, self.control.rate_hz
                ),
            ));
        }
        Ok(())
    }

    fn check_arming(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let a = &self.arming;
        c.positive("arming.tilt_window_rad", a.tilt_window_rad)?;
        if a.tilt_window_rad >= self.limits.fall_tilt_rad {
            return Err(c.bad(
                "arming.tilt_window_rad",
                format!(
                    "{} rad must be inside limits.fall_tilt_rad ({} rad)",
                    a.tilt_window_rad, self.limits.fall_tilt_rad
                ),
            ));
        }
        let g = a.motor_enable_grace_ms;
        if !(g.is_finite() && g > 0.0 && g <= 10_000.0) {
            return Err(c.bad(
                "arming.motor_enable_grace_ms",
                format!("must be in (0, 10000] ms (got {g})"),
            ));
        }
        c.non_negative("arming.recovery_hold_s", a.recovery_hold_s)?;
        c.at_most("arming.recovery_hold_s", a.recovery_hold_s, MAX_SPAN_S, "s")
    }

    /// The endpoints go through [`Endpoint::parse`], the parser the MAVLink service starts its
    /// links with, so `check` accepts exactly what `run` accepts.
    fn check_telemetry(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let tel = &self.telemetry;
        for (i, ep) in tel.mavlink.iter().enumerate() {
            if let Err(e) = Endpoint::parse(ep) {
                return Err(c.bad(&format!("telemetry.mavlink[{i}]"), e.to_string()));
            }
        }
        if tel.system_id == 0 {
            return Err(c.bad(
                "telemetry.system_id",
                "0 is MAVLink's broadcast id; use 1..=255",
            ));
        }
        if tel.uid == Some(0) {
            return Err(c.bad(
                "telemetry.uid",
                "0 means \"no uid\" to ground stations; use 1..=9223372036854775807 or leave it out",
            ));
        }
        let g = tel.gcs_timeout_s;
        if !(g.is_finite() && (0.5..=60.0).contains(&g)) {
            return Err(c.bad(
                "telemetry.gcs_timeout_s",
                format!("must be 0.5..=60 s (got {g})"),
            ));
        }
        if tel
            .key_file
            .as_ref()
            .is_some_and(|f| f.as_os_str().is_empty())
        {
            return Err(c.bad(
                "telemetry.key_file",
                "must not be empty (a path to the key file, or leave the key out)",
            ));
        }
        Ok(())
    }

    fn check_realtime(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        if let Some(us) = self.realtime.cpu_dma_latency_us
            && us > 2_000_000_000
        {
            return Err(c.bad(
                "realtime.cpu_dma_latency_us",
                format!("must be 0..=2000000000 (got {us})"),
            ));
        }
        if let Some(p) = self.realtime.fifo_priority
            && !(1..=99).contains(&p)
        {
            return Err(c.bad(
                "realtime.fifo_priority",
                format!("must be 1..=99 (got {p})"),
            ));
        }
        Ok(())
    }
}
