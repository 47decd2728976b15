//! The telemetry tap beside the loop: the gateway's side of the MAVLink module
//! ([`crate::mavlink`]): its parameter table, the service configuration from `[telemetry]`, the
//! per-cycle snapshot publisher (a `try_lock` and a copy, never blocking the loop) and, for
//! virtual time, the tlog recorder the demo drives cycle by cycle.

use std::path::{Path, PathBuf};

use crate::config::GatewayConfig;
use crate::core::{ControlCore, CycleReport};
use crate::mavlink::bridge::SnapshotBuilder;
use crate::mavlink::offline::TlogRecorder;
use crate::mavlink::{
    ArmedRule, CoreConfig, LoopStats, MavlinkConfig, ParamError, ParamSpec, ParamTable,
    TelemetryTap,
};

/// Publish every N-th cycle (500 Hz / 5 = 100 Hz: above every default stream rate).
pub const PUBLISH_EVERY: u64 = 5;

/// The gateway's parameters as a ground station sees them (the configuration's values; a
/// change is range-checked, saved to the parameter file and takes effect at the next start).
pub fn param_table(cfg: &GatewayConfig) -> Result<ParamTable, ParamError> {
    use ArmedRule::*;
    let l = &cfg.limits;
    let t = &cfg.timeouts;
    ParamTable::new(vec![
        ParamSpec::new(
            "CTL_RATE_HZ",
            cfg.control.rate_hz as f32,
            50.0,
            2000.0,
            DisarmedOnly,
        )
        .describe("control rate, Hz"),
        ParamSpec::new("LIM_TORQUE", l.torque_nm as f32, 1.0, 300.0, DisarmedOnly)
            .describe("per-wheel torque limit, N m"),
        ParamSpec::new(
            "LIM_SLEW",
            l.torque_slew_nm_per_s as f32,
            10.0,
            1.0e6,
            DisarmedOnly,
        )
        .describe("torque slew limit, N m/s"),
        ParamSpec::new(
            "LIM_FALL_TILT",
            l.fall_tilt_rad as f32,
            0.05,
            1.5,
            DisarmedOnly,
        )
        .describe("fall limit, rad"),
        ParamSpec::new("LIM_SPEED", l.speed_mps as f32, 0.0, 10.0, DisarmedOnly)
            .describe("top speed reference, m/s"),
        ParamSpec::new("LIM_ACCEL", l.accel_mps2 as f32, 0.01, 10.0, DisarmedOnly)
            .describe("speed reference acceleration bound, m/s^2"),
        ParamSpec::new("LIM_DECEL", l.decel_mps2 as f32, 0.01, 10.0, DisarmedOnly)
            .describe("speed reference deceleration bound, m/s^2"),
        ParamSpec::new(
            "ARM_TILT",
            cfg.arming.tilt_window_rad as f32,
            0.01,
            1.0,
            DisarmedOnly,
        )
        .describe("arming window, rad"),
        ParamSpec::new("TMO_IMU_MS", t.imu_ms as f32, 1.0, 1000.0, DisarmedOnly)
            .describe("IMU timeout, ms"),
        ParamSpec::new("TMO_WHEEL_MS", t.wheel_ms as f32, 1.0, 1000.0, DisarmedOnly)
            .describe("wheel status timeout, ms"),
        ParamSpec::new(
            "TMO_PEDAL_MS",
            t.pedals_ms as f32,
            1.0,
            5000.0,
            DisarmedOnly,
        )
        .describe("pedal timeout, ms"),
        ParamSpec::new(
            "SPD_KP",
            cfg.controller.speed_loop.kp as f32,
            0.0,
            10.0,
            DisarmedOnly,
        )
        .describe("speed loop P gain, rad per m/s"),
        ParamSpec::new(
            "SPD_KI",
            cfg.controller.speed_loop.ki as f32,
            0.0,
            10.0,
            DisarmedOnly,
        )
        .describe("speed loop I gain, rad per m"),
    ])
}

/// The MAVLink service's configuration from `[telemetry]`; `tlog` is where telemetry.tlog goes.
pub fn mavlink_config(cfg: &GatewayConfig, tlog: Option<PathBuf>) -> MavlinkConfig {
    MavlinkConfig {
        endpoints: cfg.telemetry.mavlink.clone(),
        tlog,
        allow_remote_driving: cfg.telemetry.allow_remote_driving,
        ..MavlinkConfig::default()
    }
}

/// Loop figures for the snapshot.
pub fn loop_stats(core: &ControlCore, report: &CycleReport) -> LoopStats {
    let tm = core.timing();
    LoopStats {
        load: (report.row.cycle_latency_us * 1e-6 / core.period().as_secs_f64()).min(1.0),
        rate_hz: tm.rate_hz(),
        cycles: tm.cycles(),
        overruns: tm.overruns(),
    }
}

/// Publishes snapshots into the MAVLink service's tap every [`PUBLISH_EVERY`] cycles (and on
/// every state change). Runs on the control thread: never blocks.
pub struct Publisher {
    tap: TelemetryTap,
    builder: SnapshotBuilder,
    n: u64,
    last_state: Option<crate::supervisor::SupState>,
}

impl Publisher {
    /// Around the loop's end of the telemetry channel.
    pub fn new(tap: TelemetryTap) -> Self {
        Publisher {
            tap,
            builder: SnapshotBuilder::default(),
            n: 0,
            last_state: None,
        }
    }

    /// After a cycle.
    pub fn cycle(&mut self, core: &ControlCore, report: &CycleReport) {
        self.n += 1;
        let changed = self.last_state != Some(report.decision.state);
        if self.n.is_multiple_of(PUBLISH_EVERY) || changed {
            self.last_state = Some(report.decision.state);
            let snap =
                self.builder
                    .build(report, core.arm_check().is_ok(), loop_stats(core, report));
            self.tap.publish(&snap);
        }
    }
}

/// telemetry.tlog in virtual time: what a silent ground station would have logged.
pub struct VirtualTelemetry {
    rec: TlogRecorder,
    builder: SnapshotBuilder,
    n: u64,
    last_state: Option<crate::supervisor::SupState>,
}

impl VirtualTelemetry {
    /// A recorder for a configuration; tlog time 0 is now (Unix time).
    pub fn new(cfg: &GatewayConfig) -> Result<Self, ParamError> {
        Ok(VirtualTelemetry {
            rec: TlogRecorder::new(
                CoreConfig::default(),
                param_table(cfg)?,
                crate::mavlink::tlog::unix_micros(),
            ),
            builder: SnapshotBuilder::default(),
            n: 0,
            last_state: None,
        })
    }

    /// After a cycle.
    pub fn cycle(&mut self, core: &ControlCore, report: &CycleReport) {
        self.n += 1;
        let changed = self.last_state != Some(report.decision.state);
        if self.n.is_multiple_of(PUBLISH_EVERY) || changed {
            self.last_state = Some(report.decision.state);
            let snap =
                self.builder
                    .build(report, core.arm_check().is_ok(), loop_stats(core, report));
            self.rec.cycle(&snap);
        }
    }

    /// Writes telemetry.tlog.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        self.rec.write(path)
    }
}
