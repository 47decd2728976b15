//! The telemetry tap beside the loop: the gateway's side of the MAVLink module
//! ([`crate::mavlink`]): its parameter table, the service configuration from `[telemetry]`, the
//! per-cycle snapshot publisher (a `try_lock` and a copy, never blocking the loop) and, for
//! virtual time, the tlog recorder the demo drives cycle by cycle.

use std::path::{Path, PathBuf};

use crate::config::GatewayConfig;
use crate::control_cycle::{ControlCore, CycleReport};
use crate::mavlink::bridge::SnapshotBuilder;
use crate::mavlink::offline::TlogRecorder;
use crate::mavlink::{
    ArmedRule, CoreConfig, LoopStats, MavlinkConfig, ParamError, ParamSpec, ParamTable,
    TelemetrySnapshot, TelemetryTap,
};

/// Publish every N-th cycle (500 Hz / 5 = 100 Hz: above every default stream rate).
pub const PUBLISH_EVERY: u64 = 5;

/// Where a parameter's value lives in the configuration.
type ConfigField = fn(&mut GatewayConfig) -> &mut f64;

/// One of the gateway's parameters: name, configuration field, range and description.
struct GatewayParam {
    name: &'static str,
    field: ConfigField,
    min: f32,
    max: f32,
    describe: &'static str,
}

macro_rules! param {
    ($name:literal, $($field:ident).+, $min:expr, $max:expr, $describe:literal) => {
        GatewayParam {
            name: $name,
            field: |c| &mut c.$($field).+,
            min: $min,
            max: $max,
            describe: $describe,
        }
    };
}

/// The gateway's parameters, every one settable while disarmed only.
const PARAMS: [GatewayParam; 13] = [
    param!(
        "CTL_RATE_HZ",
        control.rate_hz,
        50.0,
        2000.0,
        "control rate, Hz"
    ),
    param!(
        "LIM_TORQUE",
        limits.torque_nm,
        1.0,
        300.0,
        "per-wheel torque limit, N m"
    ),
    param!(
        "LIM_SLEW",
        limits.torque_slew_nm_per_s,
        10.0,
        1.0e6,
        "torque slew limit, N m/s"
    ),
    param!(
        "LIM_FALL_TILT",
        limits.fall_tilt_rad,
        0.05,
        1.5,
        "fall limit, rad"
    ),
    param!(
        "LIM_SPEED",
        limits.speed_mps,
        0.0,
        10.0,
        "top speed reference, m/s"
    ),
    param!(
        "LIM_ACCEL",
        limits.accel_mps2,
        0.01,
        10.0,
        "speed reference acceleration bound, m/s^2"
    ),
    param!(
        "LIM_DECEL",
        limits.decel_mps2,
        0.01,
        10.0,
        "speed reference deceleration bound, m/s^2"
    ),
    param!(
        "ARM_TILT",
        arming.tilt_window_rad,
        0.01,
        1.0,
        "arming window, rad"
    ),
    param!(
        "TMO_IMU_MS",
        timeouts.imu_ms,
        1.0,
        1000.0,
        "IMU timeout, ms"
    ),
    param!(
        "TMO_WHEEL_MS",
        timeouts.wheel_ms,
        1.0,
        1000.0,
        "wheel status timeout, ms"
    ),
    param!(
        "TMO_PEDAL_MS",
        timeouts.pedals_ms,
        1.0,
        5000.0,
        "pedal timeout, ms"
    ),
    param!(
        "SPD_KP",
        controller.speed_loop.kp,
        0.0,
        10.0,
        "speed loop P gain, rad per m/s"
    ),
    param!(
        "SPD_KI",
        controller.speed_loop.ki,
        0.0,
        10.0,
        "speed loop I gain, rad per m"
    ),
];

/// The gateway's parameters as a ground station sees them (the configuration's values; a
/// change is range-checked, saved to the parameter file and takes effect at the next start).
pub fn param_table(cfg: &GatewayConfig) -> Result<ParamTable, ParamError> {
    let mut values = cfg.clone();
    ParamTable::new(
        PARAMS
            .iter()
            .map(|p| {
                let value = *(p.field)(&mut values) as f32;
                ParamSpec::new(p.name, value, p.min, p.max, ArmedRule::DisarmedOnly)
                    .describe(p.describe)
            })
            .collect(),
    )
}

/// Loads `[telemetry] params_file` into the table (when configured) and applies the stored
/// values to the configuration: the values a ground station set win over the file's defaults.
/// Returns whether a file is in use (parameter sets are then saved to it).
pub fn load_params(cfg: &mut GatewayConfig, table: &mut ParamTable) -> Result<bool, ParamError> {
    let Some(path) = cfg.telemetry.params_file.clone() else {
        return Ok(false);
    };
    table.load_file(&path)?;
    for p in &PARAMS {
        if let Some(x) = table.value(p.name) {
            *(p.field)(cfg) = f64::from(x);
        }
    }
    Ok(true)
}

/// The MAVLink service's configuration from `[telemetry]`; `tlog` is where telemetry.tlog goes.
pub fn mavlink_config(cfg: &GatewayConfig, tlog: Option<PathBuf>) -> MavlinkConfig {
    MavlinkConfig {
        endpoints: cfg.telemetry.mavlink.clone(),
        system_id: cfg.telemetry.system_id,
        uid: cfg.telemetry.uid,
        tlog,
        allow_remote_driving: cfg.telemetry.allow_remote_driving,
        key_file: cfg.telemetry.key_file.clone(),
        gcs_timeout_s: cfg.telemetry.gcs_timeout_s,
        link_loss_action: cfg.telemetry.link_loss_action,
        ..MavlinkConfig::default()
    }
}

/// Reads `[telemetry] key_file` once at start-up (when configured), so that `check` and `run`
/// report a missing or malformed key before anything touches the bus. The key is dropped at
/// once (the MAVLink service reads the file itself); errors name the file, never its content.
pub fn check_key_file(cfg: &GatewayConfig) -> Result<(), crate::mavlink::frame::KeyFileError> {
    if let Some(path) = &cfg.telemetry.key_file {
        crate::mavlink::SigningKey::from_file(path)?;
    }
    Ok(())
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
    snapshots: SnapshotSchedule,
}

/// Which cycles give a snapshot (every `PUBLISH_EVERY`-th, and at every state change), and
/// building it.
#[derive(Default)]
struct SnapshotSchedule {
    builder: SnapshotBuilder,
    n: u64,
    last_state: Option<crate::supervisor::SupState>,
}

impl SnapshotSchedule {
    /// This cycle's snapshot, when one is due.
    fn after(&mut self, core: &ControlCore, report: &CycleReport) -> Option<TelemetrySnapshot> {
        let state = report.decision.state;
        self.n += 1;
        let changed = self.last_state != Some(state);
        if !(self.n.is_multiple_of(PUBLISH_EVERY) || changed) {
            return None;
        }
        self.last_state = Some(state);
        Some(
            self.builder
                .build(report, core.arm_check().is_ok(), loop_stats(core, report)),
        )
    }
}

impl Publisher {
    /// Around the loop's end of the telemetry channel.
    pub fn new(tap: TelemetryTap) -> Self {
        Publisher {
            tap,
            snapshots: SnapshotSchedule::default(),
        }
    }

    /// After a cycle.
    pub fn cycle(&mut self, core: &ControlCore, report: &CycleReport) {
        if let Some(snap) = self.snapshots.after(core, report) {
            self.tap.publish(&snap);
        }
    }
}

/// telemetry.tlog in virtual time: what a silent ground station would have logged.
pub struct VirtualTelemetry {
    rec: TlogRecorder,
    snapshots: SnapshotSchedule,
}

impl VirtualTelemetry {
    /// A recorder for a configuration; tlog time 0 is now (Unix time).
    pub fn new(cfg: &GatewayConfig) -> Result<Self, ParamError> {
        Ok(VirtualTelemetry {
            rec: TlogRecorder::new(
                CoreConfig {
                    system_id: cfg.telemetry.system_id,
                    ..CoreConfig::default()
                },
                param_table(cfg)?,
                crate::mavlink::tlog::unix_micros(),
            ),
            snapshots: SnapshotSchedule::default(),
        })
    }

    /// After a cycle.
    pub fn cycle(&mut self, core: &ControlCore, report: &CycleReport) {
        if let Some(snap) = self.snapshots.after(core, report) {
            self.rec.cycle(&snap);
        }
    }

    /// Every packet also to `tap`, at its simulated time (run.mcap's `/mavlink/<MSG>`).
    pub fn set_tap(&mut self, tap: crate::mavlink::packet_tap::PacketTap) {
        self.rec.set_tap(tap);
    }

    /// Writes telemetry.tlog.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        self.rec.write(path)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn stored_parameters_win_over_the_configuration() {
        let dir = std::env::temp_dir().join(format!("wipcar-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("params.txt");
        let _ = std::fs::remove_file(&file);
        let mut cfg = GatewayConfig::new("inproc", "x.dbc");
        let mut table = param_table(&cfg).unwrap();
        assert!(
            !load_params(&mut cfg.clone(), &mut table).unwrap(),
            "no file configured"
        );
        cfg.telemetry.params_file = Some(file.clone());
        // First start: the file is created from the configuration's values.
        let mut t1 = param_table(&cfg).unwrap();
        assert!(load_params(&mut cfg, &mut t1).unwrap());
        assert_eq!(cfg.limits.torque_nm, 200.0);
        // A ground station changed LIM_TORQUE (the service writes the file like this).
        let idx = t1.index_of("LIM_TORQUE").unwrap();
        assert!(idx < t1.len());
        std::fs::write(&file, "LIM_TORQUE 150\n").unwrap();
        let mut cfg2 = cfg.clone();
        let mut t2 = param_table(&cfg2).unwrap();
        load_params(&mut cfg2, &mut t2).unwrap();
        assert_eq!(cfg2.limits.torque_nm, 150.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn telemetry_keys_reach_the_mavlink_service_config() {
        let mut cfg = GatewayConfig::new("inproc", "x.dbc");
        let d = mavlink_config(&cfg, None);
        assert_eq!(d.key_file, None);
        assert_eq!(d.gcs_timeout_s, 3.0);
        assert_eq!(
            d.link_loss_action,
            crate::mavlink::LinkLossAction::ZeroSpeed
        );
        cfg.telemetry.key_file = Some(PathBuf::from("/etc/wipcar/mav.key"));
        cfg.telemetry.gcs_timeout_s = 7.5;
        cfg.telemetry.link_loss_action = crate::mavlink::LinkLossAction::Disarm;
        cfg.telemetry.allow_remote_driving = true;
        let m = mavlink_config(&cfg, Some(PathBuf::from("t.tlog")));
        assert_eq!(m.key_file, Some(PathBuf::from("/etc/wipcar/mav.key")));
        assert_eq!(m.gcs_timeout_s, 7.5);
        assert_eq!(m.link_loss_action, crate::mavlink::LinkLossAction::Disarm);
        assert!(m.allow_remote_driving);
        assert_eq!(m.tlog, Some(PathBuf::from("t.tlog")));
        assert_eq!(m.endpoints, cfg.telemetry.mavlink);
        assert_eq!((d.system_id, d.uid), (1, None));
        cfg.telemetry.system_id = 7;
        cfg.telemetry.uid = Some(42);
        let m = mavlink_config(&cfg, None);
        assert_eq!((m.system_id, m.uid), (7, Some(42)));
    }

    #[test]
    fn table_names_fit_mavlink() {
        let t = param_table(&GatewayConfig::new("inproc", "x.dbc")).unwrap();
        assert!(t.len() >= 10);
        for e in t.entries() {
            assert!(e.name.len() <= 16, "{}", e.name);
        }
    }
}
