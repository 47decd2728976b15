//! The gateway's configuration file (TOML).
//!
//! Every section denies unknown keys, and every error names the file, the key (as a dotted path
//! such as `limits.torque_nm`) and the reason, on one line. Parsing (`serde`) catches unknown keys,
//! wrong types and missing required keys; [`GatewayConfig::validate`] then checks ranges and the
//! relations between values (for example that the arming window lies inside the fall limit).
//!
//! The commented example is `config/gateway.example.toml`; `GatewayConfig::default()` equals what
//! that file sets, so a config file only needs the keys it changes (plus `bus` and `dbc`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use crate::mavlink::LinkLossAction;

/// An error in a configuration file: which file, which key, and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: cannot read: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema (unknown key, wrong type, missing
    /// key).
    #[error("config {path}: key `{key}`: {reason}{}", line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The dotted key path (`.` for the document itself).
        key: String,
        /// What is wrong.
        reason: String,
        /// The line of the problem, when known.
        line: Option<usize>,
    },
    /// A value is out of range or inconsistent with another value.
    #[error("config {path}: key `{key}`: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The dotted key path.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GatewayConfig {
    /// The CAN bus.
    pub bus: BusConfig,
    /// The DBC file and the mapping of the gateway's inputs/outputs onto its names.
    pub dbc: DbcConfig,
    /// The controller and its gains.
    #[serde(default)]
    pub controller: ControllerConfig,
    /// The vehicle's geometry and model (`[vehicle]`, the scenario's keys; wheel radius and track
    /// width are used by every controller, the rest by computed torque only).
    #[serde(default)]
    pub vehicle: wipcar_controller::ModelParams,
    /// Loop timing and references.
    #[serde(default)]
    pub control: ControlConfig,
    /// Torque, slew, tilt and speed limits.
    #[serde(default)]
    pub limits: LimitsConfig,
    /// Freshness timeouts per node.
    #[serde(default)]
    pub timeouts: TimeoutsConfig,
    /// When arming is allowed and how a fault is cleared.
    #[serde(default)]
    pub arming: ArmingConfig,
    /// Telemetry endpoints (MAVLink).
    #[serde(default)]
    pub telemetry: TelemetryConfig,
    /// Where run.csv and can.log go.
    #[serde(default)]
    pub log: LogConfig,
    /// Optional real-time scheduling and locked memory.
    #[serde(default)]
    pub realtime: RealtimeConfig,
}

/// `[bus]`: which transport.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// `inproc`, a SocketCAN interface name (`can0`, `vcan0`), or `tcp://HOST:PORT` (socketcand).
    pub interface: String,
}

/// `[dbc]`: the database and the signal mapping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DbcConfig {
    /// Path of the DBC file (relative paths are relative to the config file's directory).
    pub path: PathBuf,
    /// Message and signal names of each node (defaults: the names of `dbc/wipcar.dbc`).
    #[serde(default)]
    pub mapping: SignalMapping,
}

/// Which DBC message and signal names carry each of the gateway's inputs and outputs.
///
/// The defaults are the names of `dbc/wipcar.dbc`; a vehicle whose ECUs use other names keeps
/// the gateway's code and changes only this table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SignalMapping {
    /// IMU tilt message (the frame that triggers a control cycle).
    pub imu_tilt: MessageNames<ImuTiltSignals>,
    /// IMU heading message.
    pub imu_yaw: MessageNames<ImuYawSignals>,
    /// Left wheel command message.
    pub wheel_left_cmd: MessageNames<WheelCmdSignals>,
    /// Right wheel command message.
    pub wheel_right_cmd: MessageNames<WheelCmdSignals>,
    /// Left wheel status message.
    pub wheel_left_status: MessageNames<WheelStatusSignals>,
    /// Right wheel status message.
    pub wheel_right_status: MessageNames<WheelStatusSignals>,
    /// Pedal message.
    pub pedals: MessageNames<PedalSignals>,
    /// Gateway state message (sent).
    pub gateway_state: MessageNames<GatewayStateSignals>,
}

/// A message name and the names of its signals.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MessageNames<S> {
    /// DBC message name.
    pub message: String,
    /// Signal names.
    #[serde(default)]
    pub signals: S,
}

macro_rules! signal_names {
    ($(#[$doc:meta])* $name:ident { $($(#[$fdoc:meta])* $field:ident = $default:literal),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            $($(#[$fdoc])* pub $field: String,)*
        }
        impl Default for $name {
            fn default() -> Self {
                $name { $($field: $default.to_string(),)* }
            }
        }
        impl $name {
            /// (key, DBC signal name) pairs, for checking them against a DBC.
            pub fn pairs(&self) -> Vec<(&'static str, &str)> {
                vec![$((stringify!($field), self.$field.as_str()),)*]
            }
        }
    };
}

signal_names!(
    /// Signals of the IMU tilt message.
    ImuTiltSignals {
        /// IMU status enum.
        status = "IMU_STATUS",
        /// Tilt, rad.
        tilt = "TILT",
        /// Tilt rate, rad/s.
        tilt_rate = "TILT_RATE",
        /// Longitudinal acceleration, m/s^2.
        long_accel = "LONG_ACCEL",
    }
);
signal_names!(
    /// Signals of the IMU heading message.
    ImuYawSignals {
        /// IMU status enum.
        status = "IMU_STATUS",
        /// Heading, wrapped to [0, 2 pi), rad.
        heading = "HEADING",
        /// Yaw rate, rad/s.
        yaw_rate = "YAW_RATE",
    }
);
signal_names!(
    /// Signals of a wheel command message.
    WheelCmdSignals {
        /// Mode enum (0 disabled, 1 torque).
        mode = "MODE",
        /// Torque request, N m.
        torque = "TORQUE_REQ",
    }
);
signal_names!(
    /// Signals of a wheel status message.
    WheelStatusSignals {
        /// Motor state enum.
        state = "MOTOR_STATE",
        /// Wheel speed, rad/s.
        speed = "WHEEL_SPEED",
        /// Encoder angle, rad.
        position = "WHEEL_POS",
        /// Measured torque, N m.
        torque = "MEAS_TORQUE",
        /// Temperature, degC.
        temperature = "TEMPERATURE",
        /// Overcurrent fault bit.
        fault_overcurrent = "FAULT_OVERCURRENT",
        /// Overtemperature fault bit.
        fault_overtemp = "FAULT_OVERTEMP",
        /// Encoder fault bit.
        fault_encoder = "FAULT_ENCODER",
        /// Watchdog fault bit.
        fault_watchdog = "FAULT_WATCHDOG",
    }
);
signal_names!(
    /// Signals of the pedal message.
    PedalSignals {
        /// Pedal node status enum.
        status = "PEDAL_STATUS",
        /// Acceleration pedal, 0..1.
        accel = "ACCEL_PEDAL",
        /// Deceleration pedal, 0..1.
        decel = "DECEL_PEDAL",
        /// Seat position, m.
        seat = "SEAT_POS",
        /// Seat occupied switch.
        seat_occupied = "SW_SEAT_OCCUPIED",
        /// Emergency stop switch.
        estop = "SW_ESTOP",
        /// Arm switch.
        arm = "SW_ARM",
    }
);
signal_names!(
    /// Signals of the gateway state message.
    GatewayStateSignals {
        /// Supervisor state enum.
        state = "SUP_STATE",
        /// Fault code enum.
        fault_code = "FAULT_CODE",
        /// Emergency stop flag.
        estop = "ESTOP",
        /// Speed reference, m/s.
        speed_ref = "SPEED_REF",
        /// Heading reference, rad.
        heading_ref = "HEADING_REF",
    }
);

fn names<S: Default>(message: &str) -> MessageNames<S> {
    MessageNames {
        message: message.to_string(),
        signals: S::default(),
    }
}

impl Default for SignalMapping {
    fn default() -> Self {
        SignalMapping {
            imu_tilt: names("IMU_TILT"),
            imu_yaw: names("IMU_YAW"),
            wheel_left_cmd: names("WHEEL_L_CMD"),
            wheel_right_cmd: names("WHEEL_R_CMD"),
            wheel_left_status: names("WHEEL_L_STATUS"),
            wheel_right_status: names("WHEEL_R_STATUS"),
            pedals: names("PEDALS"),
            gateway_state: names("GW_STATE"),
        }
    }
}

/// (config key, DBC message name, (signal key, DBC signal name) pairs).
pub type MappedMessage<'a> = (&'static str, &'a str, Vec<(&'static str, &'a str)>);

impl SignalMapping {
    /// The node drivers' names ([`wipcar_drivers::nodes::SignalMap`]) for this mapping. The
    /// drivers' IMU node reads one status signal name in both IMU messages, so
    /// `imu_tilt.signals.status` and `imu_yaw.signals.status` must be equal (the error says so).
    pub fn to_signal_map(&self) -> Result<wipcar_drivers::nodes::SignalMap, String> {
        use wipcar_drivers::nodes::{ImuNames, PedalNames, SignalMap, WheelNames};
        if self.imu_tilt.signals.status != self.imu_yaw.signals.status {
            return Err(format!(
                "imu_tilt.signals.status ({}) and imu_yaw.signals.status ({}) must name the same signal",
                self.imu_tilt.signals.status, self.imu_yaw.signals.status
            ));
        }
        let (t, y) = (&self.imu_tilt.signals, &self.imu_yaw.signals);
        let wheel = |status: &MessageNames<WheelStatusSignals>,
                     cmd: &MessageNames<WheelCmdSignals>| {
            let s = &status.signals;
            WheelNames {
                status_message: status.message.clone(),
                command_message: cmd.message.clone(),
                motor_state: s.state.clone(),
                wheel_speed: s.speed.clone(),
                wheel_pos: s.position.clone(),
                meas_torque: s.torque.clone(),
                temperature: s.temperature.clone(),
                fault_overcurrent: s.fault_overcurrent.clone(),
                fault_overtemp: s.fault_overtemp.clone(),
                fault_encoder: s.fault_encoder.clone(),
                fault_watchdog: s.fault_watchdog.clone(),
                mode: cmd.signals.mode.clone(),
                torque_req: cmd.signals.torque.clone(),
            }
        };
        let p = &self.pedals.signals;
        let g = &self.gateway_state.signals;
        Ok(SignalMap {
            imu: ImuNames {
                tilt_message: self.imu_tilt.message.clone(),
                yaw_message: self.imu_yaw.message.clone(),
                status: t.status.clone(),
                tilt: t.tilt.clone(),
                tilt_rate: t.tilt_rate.clone(),
                long_accel: t.long_accel.clone(),
                heading: y.heading.clone(),
                yaw_rate: y.yaw_rate.clone(),
            },
            wheel_left: wheel(&self.wheel_left_status, &self.wheel_left_cmd),
            wheel_right: wheel(&self.wheel_right_status, &self.wheel_right_cmd),
            pedals: PedalNames {
                message: self.pedals.message.clone(),
                status: p.status.clone(),
                accel_pedal: p.accel.clone(),
                decel_pedal: p.decel.clone(),
                seat_pos: p.seat.clone(),
                seat_occupied: p.seat_occupied.clone(),
                estop: p.estop.clone(),
                arm: p.arm.clone(),
            },
            gateway_state: wipcar_drivers::nodes::GatewayStateNames {
                message: self.gateway_state.message.clone(),
                sup_state: g.state.clone(),
                fault_code: g.fault_code.clone(),
                estop: g.estop.clone(),
                speed_ref: g.speed_ref.clone(),
                heading_ref: g.heading_ref.clone(),
            },
        })
    }

    /// Every (config key, message name, signal names) triple, for checking against a DBC.
    pub fn messages(&self) -> Vec<MappedMessage<'_>> {
        vec![
            (
                "imu_tilt",
                self.imu_tilt.message.as_str(),
                self.imu_tilt.signals.pairs(),
            ),
            (
                "imu_yaw",
                self.imu_yaw.message.as_str(),
                self.imu_yaw.signals.pairs(),
            ),
            (
                "wheel_left_cmd",
                self.wheel_left_cmd.message.as_str(),
                self.wheel_left_cmd.signals.pairs(),
            ),
            (
                "wheel_right_cmd",
                self.wheel_right_cmd.message.as_str(),
                self.wheel_right_cmd.signals.pairs(),
            ),
            (
                "wheel_left_status",
                self.wheel_left_status.message.as_str(),
                self.wheel_left_status.signals.pairs(),
            ),
            (
                "wheel_right_status",
                self.wheel_right_status.message.as_str(),
                self.wheel_right_status.signals.pairs(),
            ),
            (
                "pedals",
                self.pedals.message.as_str(),
                self.pedals.signals.pairs(),
            ),
            (
                "gateway_state",
                self.gateway_state.message.as_str(),
                self.gateway_state.signals.pairs(),
            ),
        ]
    }
}

pub use wipcar_controller::ControllerKind;

fn default_kind() -> ControllerKind {
    ControllerKind::NeuralAdaptive
}

/// `[controller]`: the control law and its gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// `neural-adaptive`, `pd` or `computed-torque`.
    #[serde(default = "default_kind")]
    pub kind: ControllerKind,
    /// Gains: the keys of the controller crate's gain struct for this kind (its defaults are
    /// the tuned defaults for the sampled 500 Hz loop; unknown keys are errors).
    #[serde(default)]
    pub gains: toml::Table,
    /// The outer speed loop (pedals' speed reference -> tilt reference).
    #[serde(default)]
    pub speed_loop: wipcar_controller::SpeedLoopConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            kind: default_kind(),
            gains: toml::Table::new(),
            speed_loop: wipcar_controller::SpeedLoopConfig::default(),
        }
    }
}

/// `[control]`: timing and references.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Nominal control rate, Hz (the IMU's GenMsgCycleTime should match it).
    pub rate_hz: f64,
    /// How long after the nominal cycle start the fallback timer fires when no IMU frame came,
    /// as a fraction of the period (the cycle then runs on the stale data and the supervisor
    /// sees the timeout on time).
    pub deadline_slack: f64,
    /// Heading reference at start, rad.
    pub heading_ref_rad: f64,
    /// Heading reference rate, rad/s (theta_d = heading_ref_rad + heading_ref_rate * t).
    pub heading_ref_rate: f64,
    /// Consecutive overruns that make a fault (0 = overruns are only counted).
    pub overrun_fault_count: u32,
    /// Period of the one-line status on the terminal, s (0 = off).
    pub status_period_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            rate_hz: 500.0,
            deadline_slack: 0.5,
            heading_ref_rad: 0.0,
            heading_ref_rate: 0.0,
            overrun_fault_count: 0,
            status_period_s: 1.0,
        }
    }
}

/// `[limits]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    /// Per-wheel torque saturation, N m.
    pub torque_nm: f64,
    /// Per-wheel torque slew limit, N m/s.
    pub torque_slew_nm_per_s: f64,
    /// |tilt| beyond which the vehicle counts as fallen: torque off, fault TILT_LIMIT, rad.
    pub fall_tilt_rad: f64,
    /// Largest speed reference the pedals give, m/s (forward; reverse is `reverse_speed_mps`).
    pub speed_mps: f64,
    /// Largest reverse speed reference, m/s (0 = no reverse).
    pub reverse_speed_mps: f64,
    /// Bound on the speed reference's rise, m/s^2.
    pub accel_mps2: f64,
    /// Bound on the speed reference's fall, m/s^2.
    pub decel_mps2: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        LimitsConfig {
            torque_nm: 200.0,
            torque_slew_nm_per_s: 50_000.0,
            fall_tilt_rad: 0.6,
            speed_mps: 3.0,
            reverse_speed_mps: 0.0,
            accel_mps2: 0.5,
            decel_mps2: 1.0,
        }
    }
}

/// `[timeouts]`: a node older than its timeout is stale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeoutsConfig {
    /// IMU (tilt and heading), ms.
    pub imu_ms: f64,
    /// Wheel status, ms.
    pub wheel_ms: f64,
    /// Pedals, ms.
    pub pedals_ms: f64,
    /// Identical IMU samples in a row that count as a stuck sensor (0 = off).
    pub imu_stuck_frames: u32,
}

impl Default for TimeoutsConfig {
    fn default() -> Self {
        TimeoutsConfig {
            imu_ms: 10.0,
            wheel_ms: 10.0,
            pedals_ms: 100.0,
            imu_stuck_frames: 50,
        }
    }
}

/// `[arming]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmingConfig {
    /// Arming only while |tilt| is below this, rad.
    pub tilt_window_rad: f64,
    /// Arm automatically once everything is healthy (the demo; a vehicle keeps it false and
    /// arms with the arm switch or a ground station).
    pub auto_arm: bool,
    /// A fault clears to Standby only after its cause has been gone this long, s.
    pub recovery_hold_s: f64,
    /// Require the seat-occupied switch for arming.
    pub require_seat_occupied: bool,
}

impl Default for ArmingConfig {
    fn default() -> Self {
        ArmingConfig {
            tilt_window_rad: 0.2,
            auto_arm: false,
            recovery_hold_s: 1.0,
            require_seat_occupied: false,
        }
    }
}

/// `[telemetry]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// MAVLink endpoints (`udpout:HOST:PORT`, `udpin:`, `tcpin:`, `serial:`); empty = none.
    pub mavlink: Vec<String>,
    /// Whether ground-station setpoints (heading, speed) may drive the vehicle.
    pub allow_remote_driving: bool,
    /// Parameter file: values set from a ground station are saved here and win over this
    /// configuration at the next start (absent: parameter sets are refused).
    pub params_file: Option<PathBuf>,
    /// MAVLink 2 signing key file: the 32-byte secret as 64 hex digits (absent: no signing).
    /// Only the path is configured; the key itself is read by the MAVLink service and never
    /// logged nor taken from the command line.
    pub key_file: Option<PathBuf>,
    /// GCS heartbeat timeout before the link-loss action, s (0.5..=60; the `GCS_TIMEOUT`
    /// parameter's start value).
    pub gcs_timeout_s: f64,
    /// What a GCS link loss does: `report`, `zero-speed` (speed reference to zero while still
    /// balancing; the default) or `disarm` (bench use: the vehicle falls). The
    /// `GCS_LOSS_ACT` parameter's start value.
    pub link_loss_action: LinkLossAction,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        TelemetryConfig {
            mavlink: vec!["udpout:127.0.0.1:14550".to_string()],
            allow_remote_driving: false,
            params_file: None,
            key_file: None,
            gcs_timeout_s: 3.0,
            link_loss_action: LinkLossAction::ZeroSpeed,
        }
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// Directory for run.csv and can.log (absent = no per-cycle logs).
    pub dir: Option<PathBuf>,
}

/// `[realtime]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// mlockall(MCL_CURRENT | MCL_FUTURE) at start (needs CAP_IPC_LOCK or a big enough
    /// RLIMIT_MEMLOCK).
    pub lock_memory: bool,
    /// SCHED_FIFO priority of the control thread, 1..=99 (absent = normal scheduling; needs
    /// CAP_SYS_NICE).
    pub fifo_priority: Option<u8>,
    /// Pin the control thread to this CPU.
    pub cpu: Option<usize>,
    /// Hold `/dev/cpu_dma_latency` (the kernel's PM QoS request) at this many microseconds
    /// while running, so no CPU sleeps in an idle state slower to leave than that (0: idle
    /// CPUs only poll; cyclictest does the same). Needs root; costs power (absent = the OS's
    /// default).
    pub cpu_dma_latency_us: Option<u32>,
}

impl GatewayConfig {
    /// A configuration with every default, on the given bus and DBC.
    pub fn new(interface: &str, dbc: impl Into<PathBuf>) -> Self {
        GatewayConfig {
            bus: BusConfig {
                interface: interface.to_string(),
            },
            dbc: DbcConfig {
                path: dbc.into(),
                mapping: SignalMapping::default(),
            },
            controller: ControllerConfig::default(),
            vehicle: wipcar_controller::ModelParams::default(),
            control: ControlConfig::default(),
            limits: LimitsConfig::default(),
            timeouts: TimeoutsConfig::default(),
            arming: ArmingConfig::default(),
            telemetry: TelemetryConfig::default(),
            log: LogConfig::default(),
            realtime: RealtimeConfig::default(),
        }
    }

    /// Reads, parses and validates a file; a relative `dbc.path` or `log.dir` is made relative
    /// to the file's directory.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg = Self::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        if cfg.dbc.path.is_relative() {
            cfg.dbc.path = base.join(&cfg.dbc.path);
        }
        if let Some(dir) = cfg.log.dir.as_mut()
            && dir.is_relative()
        {
            *dir = base.join(&*dir);
        }
        if let Some(f) = cfg.telemetry.params_file.as_mut()
            && f.is_relative()
        {
            *f = base.join(&*f);
        }
        if let Some(f) = cfg.telemetry.key_file.as_mut()
            && f.is_relative()
        {
            *f = base.join(&*f);
        }
        Ok(cfg)
    }

    /// Parses and validates TOML text; `path` only names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let de = toml::Deserializer::parse(text).map_err(|e| toml_error(path, text, &e, "."))?;
        let cfg: GatewayConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            toml_error(path, text, e.inner(), &key)
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Range and consistency checks; `path` only names the file in errors.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, reason: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            key: key.to_string(),
            reason,
        };
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(key, format!("must be a positive number (got {v})")))
            }
        };
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(key, format!("must be zero or positive (got {v})")))
            }
        };
        if self.bus.interface.trim().is_empty() {
            return Err(bad(
                "bus.interface",
                "must not be empty (inproc, an interface like can0, or tcp://HOST:PORT)".into(),
            ));
        }
        if self.dbc.path.as_os_str().is_empty() {
            return Err(bad("dbc.path", "must not be empty".into()));
        }
        for (key, message, signals) in self.dbc.mapping.messages() {
            if message.is_empty() {
                return Err(bad(
                    &format!("dbc.mapping.{key}.message"),
                    "must not be empty".into(),
                ));
            }
            for (skey, sname) in signals {
                if sname.is_empty() {
                    return Err(bad(
                        &format!("dbc.mapping.{key}.signals.{skey}"),
                        "must not be empty".into(),
                    ));
                }
            }
        }
        if let Err(reason) = self.dbc.mapping.to_signal_map() {
            return Err(bad("dbc.mapping.imu_yaw.signals.status", reason));
        }
        positive("control.rate_hz", self.control.rate_hz)?;
        if self.control.rate_hz > 10_000.0 {
            return Err(bad(
                "control.rate_hz",
                format!(
                    "{} Hz is beyond what a CAN bus carries (at most 10000)",
                    self.control.rate_hz
                ),
            ));
        }
        let s = self.control.deadline_slack;
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            return Err(bad(
                "control.deadline_slack",
                format!("must be in (0, 1] of a period (got {s})"),
            ));
        }
        if !self.control.heading_ref_rad.is_finite() {
            return Err(bad("control.heading_ref_rad", "must be finite".into()));
        }
        if !self.control.heading_ref_rate.is_finite() {
            return Err(bad("control.heading_ref_rate", "must be finite".into()));
        }
        non_negative("control.status_period_s", self.control.status_period_s)?;
        let l = &self.limits;
        positive("limits.torque_nm", l.torque_nm)?;
        positive("limits.torque_slew_nm_per_s", l.torque_slew_nm_per_s)?;
        positive("limits.fall_tilt_rad", l.fall_tilt_rad)?;
        if l.fall_tilt_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(bad(
                "limits.fall_tilt_rad",
                format!("must be below pi/2 (got {})", l.fall_tilt_rad),
            ));
        }
        non_negative("limits.speed_mps", l.speed_mps)?;
        non_negative("limits.reverse_speed_mps", l.reverse_speed_mps)?;
        positive("limits.accel_mps2", l.accel_mps2)?;
        positive("limits.decel_mps2", l.decel_mps2)?;
        let t = &self.timeouts;
        positive("timeouts.imu_ms", t.imu_ms)?;
        positive("timeouts.wheel_ms", t.wheel_ms)?;
        positive("timeouts.pedals_ms", t.pedals_ms)?;
        let period_ms = 1000.0 / self.control.rate_hz;
        if t.imu_ms < period_ms {
            return Err(bad(
                "timeouts.imu_ms",
                format!(
                    "{} ms is shorter than one control period ({period_ms} ms)",
                    t.imu_ms
                ),
            ));
        }
        let a = &self.arming;
        positive("arming.tilt_window_rad", a.tilt_window_rad)?;
        if a.tilt_window_rad >= l.fall_tilt_rad {
            return Err(bad(
                "arming.tilt_window_rad",
                format!(
                    "{} rad must be inside limits.fall_tilt_rad ({} rad)",
                    a.tilt_window_rad, l.fall_tilt_rad
                ),
            ));
        }
        non_negative("arming.recovery_hold_s", a.recovery_hold_s)?;
        for (i, ep) in self.telemetry.mavlink.iter().enumerate() {
            if let Err(e) = crate::mavlink::Endpoint::parse(ep) {
                return Err(bad(&format!("telemetry.mavlink[{i}]"), e.to_string()));
            }
        }
        let g = self.telemetry.gcs_timeout_s;
        if !(g.is_finite() && (0.5..=60.0).contains(&g)) {
            return Err(bad(
                "telemetry.gcs_timeout_s",
                format!("must be 0.5..=60 s (got {g})"),
            ));
        }
        if self
            .telemetry
            .key_file
            .as_ref()
            .is_some_and(|f| f.as_os_str().is_empty())
        {
            return Err(bad(
                "telemetry.key_file",
                "must not be empty (a path to the key file, or leave the key out)".into(),
            ));
        }
        if let Some(us) = self.realtime.cpu_dma_latency_us
            && us > 2_000_000_000
        {
            return Err(bad(
                "realtime.cpu_dma_latency_us",
                format!("must be 0..=2000000000 (got {us})"),
            ));
        }
        if let Some(p) = self.realtime.fifo_priority
            && !(1..=99).contains(&p)
        {
            return Err(bad(
                "realtime.fifo_priority",
                format!("must be 1..=99 (got {p})"),
            ));
        }
        Ok(())
    }

    /// The nominal control period.
    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(1.0 / self.control.rate_hz)
    }
}

/// Builds a one-line parse error: the key path from serde_path_to_error (or, for syntax errors,
/// the key found at the error's position), the message without the snippet, and the line.
fn toml_error(path: &Path, text: &str, e: &toml::de::Error, key: &str) -> ConfigError {
    let line = e
        .span()
        .map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1);
    let mut key = key.to_string();
    if (key == "." || key.is_empty())
        && let Some(l) = line
    {
        key = key_at_line(text, l).unwrap_or_else(|| ".".to_string());
    }
    let reason = e.message().trim().replace('\n', " ");
    ConfigError::Parse {
        path: path.to_path_buf(),
        key,
        reason,
        line,
    }
}

/// The dotted key defined on a line (the last `[table]` header above it + the key before `=`).
fn key_at_line(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let this = lines.get(line.checked_sub(1)?)?.trim();
    let mut table = String::new();
    for l in lines[..line - 1].iter().rev() {
        let l = l.trim();
        if l.starts_with('[') {
            table = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            break;
        }
    }
    if this.starts_with('[') {
        return Some(
            this.trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string(),
        );
    }
    let name = this.split('=').next()?.trim();
    if name.is_empty() {
        return None;
    }
    Some(if table.is_empty() {
        name.to_string()
    } else {
        format!("{table}.{name}")
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const MINIMAL: &str = "[bus]\ninterface = \"inproc\"\n[dbc]\npath = \"wipcar.dbc\"\n";

    fn parse(text: &str) -> Result<GatewayConfig, ConfigError> {
        GatewayConfig::parse(text, Path::new("test.toml"))
    }

    #[test]
    fn minimal_file_gets_the_defaults() {
        let cfg = parse(MINIMAL).unwrap();
        assert_eq!(cfg, GatewayConfig::new("inproc", "wipcar.dbc"));
        assert_eq!(cfg.control.rate_hz, 500.0);
        assert_eq!(cfg.period(), std::time::Duration::from_millis(2));
        assert_eq!(cfg.dbc.mapping.imu_tilt.message, "IMU_TILT");
        assert_eq!(cfg.dbc.mapping.imu_tilt.signals.tilt, "TILT");
    }

    #[test]
    fn example_file_parses_and_equals_the_defaults() {
        let text = include_str!("../../config/gateway.example.toml");
        let cfg = parse(text).unwrap();
        let mut expected = GatewayConfig::new("can0", "../dbc/wipcar.dbc");
        expected.log.dir = Some(PathBuf::from("/var/log/wipcar-gateway"));
        assert_eq!(cfg, expected, "the example documents the defaults");
    }

    #[test]
    fn unknown_key_is_named_with_its_table() {
        let err = parse(&format!("{MINIMAL}[limits]\ntorque_nmm = 3.0\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("limits.torque_nmm"), "{err}");
        assert!(err.contains("unknown field"), "{err}");
        assert!(err.contains("line 6"), "{err}");
        assert!(!err.contains('\n'), "one line: {err}");
    }

    #[test]
    fn wrong_type_names_the_key() {
        let err = parse(&format!("{MINIMAL}[control]\nrate_hz = \"fast\"\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("control.rate_hz"), "{err}");
        assert!(!err.contains('\n'), "{err}");
    }

    #[test]
    fn missing_required_key_is_named() {
        let err = parse("[bus]\ninterface = \"inproc\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("dbc"), "{err}");
        assert!(err.contains("missing"), "{err}");
    }

    #[test]
    fn syntax_error_has_a_line() {
        let err = parse("[bus\ninterface = 1").unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
        assert!(!err.contains('\n'), "{err}");
    }

    #[test]
    fn mapping_override_and_unknown_signal_key() {
        let cfg = parse(&format!(
            "{MINIMAL}[dbc.mapping.imu_tilt]\nmessage = \"IMU1\"\nsignals = {{ tilt = \"PITCH\" }}\n"
        ))
        .unwrap();
        assert_eq!(cfg.dbc.mapping.imu_tilt.message, "IMU1");
        assert_eq!(cfg.dbc.mapping.imu_tilt.signals.tilt, "PITCH");
        assert_eq!(cfg.dbc.mapping.imu_tilt.signals.tilt_rate, "TILT_RATE");
        let err = parse(&format!(
            "{MINIMAL}[dbc.mapping.imu_tilt]\nmessage = \"IMU1\"\nsignals = {{ tlt = \"PITCH\" }}\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(err.contains("dbc.mapping.imu_tilt.signals"), "{err}");
        assert!(err.contains("tlt"), "{err}");
    }

    #[test]
    fn range_checks_name_the_key_and_reason() {
        let cases = [
            (
                "[limits]\ntorque_nm = -1.0\n",
                "limits.torque_nm",
                "positive",
            ),
            (
                "[limits]\nfall_tilt_rad = 2.0\n",
                "limits.fall_tilt_rad",
                "pi/2",
            ),
            ("[control]\nrate_hz = 0.0\n", "control.rate_hz", "positive"),
            ("[control]\nrate_hz = 50000.0\n", "control.rate_hz", "10000"),
            (
                "[control]\ndeadline_slack = 1.5\n",
                "control.deadline_slack",
                "(0, 1]",
            ),
            (
                "[timeouts]\nimu_ms = 1.0\n",
                "timeouts.imu_ms",
                "shorter than one control period",
            ),
            (
                "[arming]\ntilt_window_rad = 0.7\n",
                "arming.tilt_window_rad",
                "inside",
            ),
            (
                "[realtime]\nfifo_priority = 0\n",
                "realtime.fifo_priority",
                "1..=99",
            ),
            (
                "[realtime]\ncpu_dma_latency_us = 3000000000\n",
                "realtime.cpu_dma_latency_us",
                "0..=2000000000",
            ),
            (
                "[realtime]\ncpu_dma_latency_us = -1\n",
                "realtime.cpu_dma_latency_us",
                "",
            ),
            (
                "[telemetry]\nmavlink = [\"udp:1.2.3.4\"]\n",
                "telemetry.mavlink[0]",
                "endpoint",
            ),
            (
                "[controller]\nkind = \"lqr\"\n",
                "controller.kind",
                "unknown variant",
            ),
            (
                "[telemetry]\ngcs_timeout_s = 0.1\n",
                "telemetry.gcs_timeout_s",
                "0.5..=60",
            ),
            (
                "[telemetry]\nlink_loss_action = \"land\"\n",
                "telemetry.link_loss_action",
                "unknown variant",
            ),
            (
                "[telemetry]\nkey = \"00\"\n",
                "telemetry.key",
                "unknown field",
            ),
        ];
        for (extra, key, reason) in cases {
            let err = parse(&format!("{MINIMAL}{extra}")).unwrap_err().to_string();
            assert!(err.contains(key), "{extra}: {err}");
            assert!(err.contains(reason), "{extra}: {err}");
            assert!(!err.contains('\n'), "{err}");
        }
    }

    #[test]
    fn mapping_becomes_the_node_drivers_signal_map() {
        let d = SignalMapping::default().to_signal_map().unwrap();
        assert_eq!(
            d,
            wipcar_drivers::nodes::SignalMap::default(),
            "same defaults"
        );
        let cfg = parse(&format!(
            "{MINIMAL}[dbc.mapping.imu_yaw]\nmessage = \"IMU2\"\nsignals = {{ heading = \"YAW\" }}\n[dbc.mapping.wheel_right_cmd]\nmessage = \"WR_CMD\"\nsignals = {{ torque = \"TQ\" }}\n"
        ))
        .unwrap();
        let m = cfg.dbc.mapping.to_signal_map().unwrap();
        assert_eq!(m.imu.yaw_message, "IMU2");
        assert_eq!(m.imu.heading, "YAW");
        assert_eq!(m.wheel_right.command_message, "WR_CMD");
        assert_eq!(m.wheel_right.torque_req, "TQ");
        assert_eq!(m.wheel_right.status_message, "WHEEL_R_STATUS");
        let err = parse(&format!(
            "{MINIMAL}[dbc.mapping.imu_yaw]\nmessage = \"IMU_YAW\"\nsignals = {{ status = \"YAW_STATUS\" }}\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(err.contains("dbc.mapping.imu_yaw.signals.status"), "{err}");
        assert!(err.contains("same signal"), "{err}");
    }

    #[test]
    fn telemetry_signing_and_link_loss_keys() {
        let cfg = parse(&format!(
            "{MINIMAL}[telemetry]\nkey_file = \"/etc/wipcar/mavlink.key\"\ngcs_timeout_s = 5.5\nlink_loss_action = \"disarm\"\n"
        ))
        .unwrap();
        assert_eq!(
            cfg.telemetry.key_file,
            Some(PathBuf::from("/etc/wipcar/mavlink.key"))
        );
        assert_eq!(cfg.telemetry.gcs_timeout_s, 5.5);
        assert_eq!(cfg.telemetry.link_loss_action, LinkLossAction::Disarm);
        let d = parse(MINIMAL).unwrap().telemetry;
        assert_eq!(
            (d.key_file, d.gcs_timeout_s, d.link_loss_action),
            (None, 3.0, LinkLossAction::ZeroSpeed)
        );
        for (text, want) in [
            ("report", LinkLossAction::Report),
            ("zero-speed", LinkLossAction::ZeroSpeed),
        ] {
            let c = parse(&format!(
                "{MINIMAL}[telemetry]\nlink_loss_action = \"{text}\"\n"
            ))
            .unwrap();
            assert_eq!(c.telemetry.link_loss_action, want);
        }
    }

    #[test]
    fn load_resolves_paths_relative_to_the_file() {
        let dir = std::env::temp_dir().join(format!("wipcar-gw-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("gw.toml");
        std::fs::write(
            &file,
            format!(
                "{MINIMAL}[log]\ndir = \"logs\"\n[telemetry]\nkey_file = \"keys/mav.key\"\nparams_file = \"params.txt\"\n"
            ),
        )
        .unwrap();
        let cfg = GatewayConfig::load(&file).unwrap();
        assert_eq!(cfg.dbc.path, dir.join("wipcar.dbc"));
        assert_eq!(cfg.log.dir, Some(dir.join("logs")));
        assert_eq!(cfg.telemetry.key_file, Some(dir.join("keys/mav.key")));
        assert_eq!(cfg.telemetry.params_file, Some(dir.join("params.txt")));
        let missing = GatewayConfig::load(&dir.join("nope.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            missing.contains("nope.toml") && missing.contains("cannot read"),
            "{missing}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
