//! The sections of the configuration file, each with its defaults (what
//! `config/gateway.example.toml` sets).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use wipcar_drivers::nodes::SignalMap;

pub use crate::mavlink::LinkLossAction;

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
    /// Message and signal names of each node (defaults: the names of `dbc/wipcar.dbc`), under
    /// the keys of [`super::mapping`].
    #[serde(default, with = "super::mapping")]
    pub mapping: SignalMap,
    /// How each named message is protected, in place of its DBC's `E2EProfile` and
    /// `E2EDataID` attributes (`[dbc.e2e.MESSAGE]`, keyed by DBC message name). Both ends that
    /// build from the database follow it: the gateway's nodes, and in `demo` the simulated
    /// vehicle.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub e2e: BTreeMap<String, E2eSetting>,
}

/// `[dbc.e2e.MESSAGE]`: one message's E2E protection.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct E2eSetting {
    /// `wipcar`, `p01a`, `p01b`, `p01c`, `p05` (wipcar_dbc::E2eProfile), or `none`: no CRC
    /// and no counter, the timeout alone.
    pub profile: String,
    /// The Data ID (0..=65535) in the CRC; without it, the message's `E2EDataID` attribute.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_id: Option<u16>,
    /// The signal that holds the CRC (its position is AUTOSAR's CRCOffset); default `CHECKSUM`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksum: Option<String>,
    /// The signal that holds the counter (CounterOffset); default `COUNTER`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counter: Option<String>,
    /// Profile 1C: the signal that holds the Data ID's nibble; default `DATA_ID_NIBBLE`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_id_nibble: Option<String>,
}

impl E2eSetting {
    /// The E2E fields' signals this setting names (`None` when it names none: the message's
    /// current ones stay).
    pub fn fields(&self) -> Option<wipcar_dbc::E2eFields> {
        if self.checksum.is_none() && self.counter.is_none() && self.data_id_nibble.is_none() {
            return None;
        }
        let d = wipcar_dbc::E2eFields::default();
        Some(wipcar_dbc::E2eFields {
            checksum: self.checksum.clone().unwrap_or(d.checksum),
            counter: self.counter.clone().unwrap_or(d.counter),
            data_id_nibble: self.data_id_nibble.clone().unwrap_or(d.data_id_nibble),
        })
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
    /// The gains `gains` are laid over: `default` (tuned for the 500 Hz loop over the bus) or
    /// `paper` (what the paper prints; see docs/controller.md).
    #[serde(default)]
    pub preset: crate::controllers::Preset,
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
            preset: crate::controllers::Preset::Default,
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
    /// Heading reference of `run`, rad, relative to the heading at arming: at every arming the
    /// car takes the heading it stands at (a running estimate of the IMU's heading) and holds
    /// it plus this; 0 (the default) holds the heading it was armed at, anything else is a
    /// turn by that much after arming (approached at the controllers' bounded turn rate, about
    /// 1.5 rad/s). Not an absolute heading: an IMU's heading has no fixed origin.
    pub heading_ref_rad: f64,
    /// Heading reference rate, rad/s, from arming (theta_d = heading at arming +
    /// heading_ref_rad + heading_ref_rate * time since arming).
    pub heading_ref_rate: f64,
    /// Consecutive overruns that make a fault (0 = overruns are only counted).
    pub overrun_fault_count: u32,
    /// Period of the one-line status on the terminal, s (0 = off).
    pub status_period_s: f64,
    /// The loop watchdog turns torque off when no control cycle completed for this long, ms
    /// (at least two periods; live runs only: simulated time has no stalls to catch). 50 ms by
    /// default: the motors' own command watchdog (20 ms in the simulated ones) takes torque off
    /// a stalled loop first; the gateway's makes the stop explicit (DISABLED, FAULT INTERNAL to
    /// every node) and final (the loop sends nothing more), without tripping on a loaded host's
    /// scheduling delays.
    pub watchdog_ms: f64,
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
            watchdog_ms: 50.0,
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
    /// A motor must report ENABLED this long after arming at the latest, ms (a drive that
    /// takes longer to enable needs more).
    pub motor_enable_grace_ms: f64,
}

impl Default for ArmingConfig {
    fn default() -> Self {
        ArmingConfig {
            tilt_window_rad: 0.2,
            auto_arm: false,
            recovery_hold_s: 1.0,
            require_seat_occupied: false,
            motor_enable_grace_ms: 50.0,
        }
    }
}

/// `[telemetry]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// MAVLink endpoints (`udpout:HOST:PORT`, `udpin:`, `tcpin:`, `serial:`); empty = none.
    pub mavlink: Vec<String>,
    /// MAVLink system id, 1..=255 (default 1). Ground stations tell vehicles apart by it: two
    /// gateways on one network need two ids (with one id they are shown as one vehicle).
    pub system_id: u8,
    /// AUTOPILOT_VERSION.uid, 1..=2^63-1 (absent: derived from the machine's identity and the
    /// system id, see `mavlink::service::machine_uid`). Ground stations key a vehicle's
    /// settings on it.
    pub uid: Option<u64>,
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
            system_id: 1,
            uid: None,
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

/// `[clock]`: where the gateway's time comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ClockConfig {
    /// `monotonic` (the default: a vehicle) or `bus` (a simulated vehicle in lockstep: the
    /// simulator's SIM_CLOCK frames of `dbc/sim.dbc` are the clock; without them the gateway
    /// never arms). See `docs/clocks.md`.
    pub source: ClockSource,
}

/// `clock.source`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ClockSource {
    /// The host's monotonic clock, free-running control thread (a vehicle, HIL with real ECUs).
    #[default]
    Monotonic,
    /// Simulated time from SIM_CLOCK frames on the bus, in lockstep with `wipcar-sim-ecu
    /// --clock lockstep`.
    Bus,
}

impl std::fmt::Display for ClockSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ClockSource::Monotonic => "monotonic",
            ClockSource::Bus => "bus",
        })
    }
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
