//! The vocabulary of `dbc/wipcar.dbc`: its message and signal names and its value tables as Rust
//! enums, defined once for the drivers, the gateway, its MAVLink service and the simulator.
//!
//! The names are the defaults: a vehicle whose DBC names things differently maps them in its
//! configuration (the drivers' `SignalMap`). The enums carry the raw values of wipcar.dbc
//! ([`ValueTable::raw`]) for places that speak the wipcar numbering (e.g. MAVLink's
//! `custom_mode`); code that reads or writes frames looks their codes up by [`ValueTable::label`]
//! in the loaded DBC at start-up, so another DBC may number them differently.
//!
//! `tests/vocab.rs` checks every name and every enum against wipcar.dbc.
//!
//! ```
//! use wipcar_dbc::vocab::{self, SupState, ValueTable};
//! # fn main() -> Result<(), wipcar_dbc::Error> {
//! let db = vocab::wipcar_database()?;
//! let gw = db.message(vocab::message::GW_STATE)?;
//! let sig = gw.signal(gw.signal_index(vocab::signal::SUP_STATE)?).expect("indexed");
//! assert_eq!(sig.value_of(SupState::Armed.label()), Some(f64::from(SupState::Armed.raw())));
//! assert_eq!(SupState::EStop.name(), "estop");
//! assert_eq!(SupState::from_raw(2), Some(SupState::Armed));
//! # Ok(()) }
//! ```

use std::fmt;

use crate::{Database, LoadError};

pub mod sim;

/// The text of `dbc/wipcar.dbc`, built into the crate.
pub const WIPCAR_DBC: &str = include_str!("../wipcar.dbc");

/// [`WIPCAR_DBC`] loaded (origin `"wipcar.dbc"`).
pub fn wipcar_database() -> Result<Database, LoadError> {
    Database::from_str_with_origin(WIPCAR_DBC, "wipcar.dbc")
}

/// Message names of wipcar.dbc.
pub mod message {
    /// Gateway state, gateway -> every node.
    pub const GW_STATE: &str = "GW_STATE";
    /// IMU tilt, tilt rate and longitudinal acceleration (the control trigger).
    pub const IMU_TILT: &str = "IMU_TILT";
    /// IMU heading and yaw rate.
    pub const IMU_YAW: &str = "IMU_YAW";
    /// Left wheel torque command, gateway -> motor.
    pub const WHEEL_L_CMD: &str = "WHEEL_L_CMD";
    /// Right wheel torque command, gateway -> motor.
    pub const WHEEL_R_CMD: &str = "WHEEL_R_CMD";
    /// Left wheel motor status, motor -> gateway.
    pub const WHEEL_L_STATUS: &str = "WHEEL_L_STATUS";
    /// Right wheel motor status, motor -> gateway.
    pub const WHEEL_R_STATUS: &str = "WHEEL_R_STATUS";
    /// Pedals, seat position and switches.
    pub const PEDALS: &str = "PEDALS";
}

/// Signal names of wipcar.dbc. A name used by several messages (the E2E pair, IMU_STATUS, the
/// wheel signals) is listed once.
pub mod signal {
    /// E2E CRC-8 (every message).
    pub const CHECKSUM: &str = "CHECKSUM";
    /// E2E alive counter (every message).
    pub const COUNTER: &str = "COUNTER";

    /// GW_STATE: supervisor state ([`super::SupState`]).
    pub const SUP_STATE: &str = "SUP_STATE";
    /// GW_STATE: latched fault ([`super::FaultCode`]).
    pub const FAULT_CODE: &str = "FAULT_CODE";
    /// GW_STATE: e-stop latched ([`super::EstopFlag`]).
    pub const ESTOP: &str = "ESTOP";
    /// GW_STATE: speed reference.
    pub const SPEED_REF: &str = "SPEED_REF";
    /// GW_STATE: heading reference.
    pub const HEADING_REF: &str = "HEADING_REF";

    /// IMU_TILT and IMU_YAW: IMU health ([`super::ImuStatus`]).
    pub const IMU_STATUS: &str = "IMU_STATUS";
    /// IMU_TILT: tilt angle.
    pub const TILT: &str = "TILT";
    /// IMU_TILT: tilt rate.
    pub const TILT_RATE: &str = "TILT_RATE";
    /// IMU_TILT: longitudinal acceleration.
    pub const LONG_ACCEL: &str = "LONG_ACCEL";
    /// IMU_YAW: heading, wrapped to [0, 2 pi).
    pub const HEADING: &str = "HEADING";
    /// IMU_YAW: yaw rate.
    pub const YAW_RATE: &str = "YAW_RATE";

    /// WHEEL_x_CMD: motor mode ([`super::WheelMode`]).
    pub const MODE: &str = "MODE";
    /// WHEEL_x_CMD: torque request.
    pub const TORQUE_REQ: &str = "TORQUE_REQ";

    /// WHEEL_x_STATUS: motor state ([`super::MotorState`]).
    pub const MOTOR_STATE: &str = "MOTOR_STATE";
    /// WHEEL_x_STATUS: wheel angular speed.
    pub const WHEEL_SPEED: &str = "WHEEL_SPEED";
    /// WHEEL_x_STATUS: encoder angle, wrapped every revolution.
    pub const WHEEL_POS: &str = "WHEEL_POS";
    /// WHEEL_x_STATUS: measured torque.
    pub const MEAS_TORQUE: &str = "MEAS_TORQUE";
    /// WHEEL_x_STATUS: winding temperature.
    pub const TEMPERATURE: &str = "TEMPERATURE";
    /// WHEEL_x_STATUS: over-current bit ([`super::FaultBit`]).
    pub const FAULT_OVERCURRENT: &str = "FAULT_OVERCURRENT";
    /// WHEEL_x_STATUS: over-temperature bit ([`super::FaultBit`]).
    pub const FAULT_OVERTEMP: &str = "FAULT_OVERTEMP";
    /// WHEEL_x_STATUS: encoder fault bit ([`super::FaultBit`]).
    pub const FAULT_ENCODER: &str = "FAULT_ENCODER";
    /// WHEEL_x_STATUS: command watchdog bit ([`super::FaultBit`]).
    pub const FAULT_WATCHDOG: &str = "FAULT_WATCHDOG";

    /// PEDALS: pedal box health ([`super::PedalStatus`]).
    pub const PEDAL_STATUS: &str = "PEDAL_STATUS";
    /// PEDALS: acceleration pedal 0..1.
    pub const ACCEL_PEDAL: &str = "ACCEL_PEDAL";
    /// PEDALS: deceleration pedal 0..1.
    pub const DECEL_PEDAL: &str = "DECEL_PEDAL";
    /// PEDALS: seat position.
    pub const SEAT_POS: &str = "SEAT_POS";
    /// PEDALS: seat switch ([`super::SeatSwitch`]).
    pub const SW_SEAT_OCCUPIED: &str = "SW_SEAT_OCCUPIED";
    /// PEDALS: e-stop switch ([`super::EstopSwitch`]).
    pub const SW_ESTOP: &str = "SW_ESTOP";
    /// PEDALS: arm switch ([`super::ArmSwitch`]).
    pub const SW_ARM: &str = "SW_ARM";
}

use signal as sg;

/// The signals of one wheel-status message, in DBC order.
pub const WHEEL_STATUS_SIGNALS: [&str; 11] = [
    sg::CHECKSUM,
    sg::COUNTER,
    sg::MOTOR_STATE,
    sg::WHEEL_SPEED,
    sg::WHEEL_POS,
    sg::MEAS_TORQUE,
    sg::TEMPERATURE,
    sg::FAULT_OVERCURRENT,
    sg::FAULT_OVERTEMP,
    sg::FAULT_ENCODER,
    sg::FAULT_WATCHDOG,
];

/// The signals of one wheel-command message, in DBC order.
pub const WHEEL_CMD_SIGNALS: [&str; 4] = [sg::CHECKSUM, sg::COUNTER, sg::MODE, sg::TORQUE_REQ];

/// The signals of IMU_TILT, in DBC order.
pub const IMU_TILT_SIGNALS: [&str; 6] = [
    sg::CHECKSUM,
    sg::COUNTER,
    sg::IMU_STATUS,
    sg::TILT,
    sg::TILT_RATE,
    sg::LONG_ACCEL,
];

/// The signals of IMU_YAW, in DBC order.
pub const IMU_YAW_SIGNALS: [&str; 5] = [
    sg::CHECKSUM,
    sg::COUNTER,
    sg::IMU_STATUS,
    sg::HEADING,
    sg::YAW_RATE,
];

/// The signals of GW_STATE, in DBC order.
pub const GW_STATE_SIGNALS: [&str; 7] = [
    sg::CHECKSUM,
    sg::COUNTER,
    sg::SUP_STATE,
    sg::FAULT_CODE,
    sg::ESTOP,
    sg::SPEED_REF,
    sg::HEADING_REF,
];

/// The signals of PEDALS, in DBC order.
pub const PEDALS_SIGNALS: [&str; 9] = [
    sg::CHECKSUM,
    sg::COUNTER,
    sg::PEDAL_STATUS,
    sg::ACCEL_PEDAL,
    sg::DECEL_PEDAL,
    sg::SEAT_POS,
    sg::SW_SEAT_OCCUPIED,
    sg::SW_ESTOP,
    sg::SW_ARM,
];

/// Every message of wipcar.dbc with its signals, in DBC order.
pub const MESSAGES: [(&str, &[&str]); 8] = [
    (message::GW_STATE, &GW_STATE_SIGNALS),
    (message::IMU_TILT, &IMU_TILT_SIGNALS),
    (message::IMU_YAW, &IMU_YAW_SIGNALS),
    (message::WHEEL_L_CMD, &WHEEL_CMD_SIGNALS),
    (message::WHEEL_R_CMD, &WHEEL_CMD_SIGNALS),
    (message::WHEEL_L_STATUS, &WHEEL_STATUS_SIGNALS),
    (message::WHEEL_R_STATUS, &WHEEL_STATUS_SIGNALS),
    (message::PEDALS, &PEDALS_SIGNALS),
];

/// A wheel of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left wheel (`WHEEL_L_*`).
    Left,
    /// The right wheel (`WHEEL_R_*`).
    Right,
}

impl Side {
    /// Both sides, left first.
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// The wheel's status message (`WHEEL_L_STATUS`, `WHEEL_R_STATUS`).
    pub fn status_message(self) -> &'static str {
        match self {
            Side::Left => message::WHEEL_L_STATUS,
            Side::Right => message::WHEEL_R_STATUS,
        }
    }

    /// The wheel's command message (`WHEEL_L_CMD`, `WHEEL_R_CMD`).
    pub fn command_message(self) -> &'static str {
        match self {
            Side::Left => message::WHEEL_L_CMD,
            Side::Right => message::WHEEL_R_CMD,
        }
    }
}

/// An enum of a DBC value table: its variants with their raw values, DBC labels and
/// lower-case names.
pub trait ValueTable: Copy + Eq + fmt::Debug + 'static {
    /// The signal (in wipcar.dbc) whose value table this is.
    const SIGNAL: &'static str;
    /// Every variant, in raw-value order.
    const ALL: &'static [Self];
    /// The raw value in wipcar.dbc.
    fn raw(self) -> u8;
    /// The value-table label (`"ARMED"`).
    fn label(self) -> &'static str;
    /// The lower-case name used in logs, run.csv and summary.json (`"armed"`).
    fn name(self) -> &'static str;
    /// The variant of a raw value of wipcar.dbc.
    fn from_raw(raw: u8) -> Option<Self> {
        Self::ALL.iter().copied().find(|v| v.raw() == raw)
    }
    /// The variant of a value-table label.
    fn from_label(label: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|v| v.label() == label)
    }
}

/// Defines a value-table enum: `Variant = raw, "LABEL", "name"`. Outer attributes (docs, extra
/// derives such as `Default`) pass through; the variants get inherent `raw`, `label`, `name`,
/// `from_raw`, `ALL` and a `Display` of the lower-case name.
macro_rules! value_table {
    (
        $(#[$m:meta])*
        $name:ident for $signal:expr => {
            $($(#[$vm:meta])* $var:ident = $raw:literal, $label:literal, $lower:literal;)+
        }
    ) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $var = $raw),+ }

        impl $name {
            /// Every variant, in raw-value order.
            pub const ALL: &'static [$name] = &[$($name::$var),+];

            /// The raw value in wipcar.dbc.
            pub const fn raw(self) -> u8 {
                self as u8
            }

            /// The value-table label in the DBC.
            pub const fn label(self) -> &'static str {
                match self { $($name::$var => $label),+ }
            }

            /// The lower-case name (logs, run.csv, summary.json).
            pub const fn name(self) -> &'static str {
                match self { $($name::$var => $lower),+ }
            }

            /// The variant of a raw value of wipcar.dbc.
            pub const fn from_raw(raw: u8) -> Option<Self> {
                match raw {
                    $($raw => Some($name::$var),)+
                    _ => None,
                }
            }
        }

        impl ValueTable for $name {
            const SIGNAL: &'static str = $signal;
            const ALL: &'static [Self] = $name::ALL;
            fn raw(self) -> u8 {
                $name::raw(self)
            }
            fn label(self) -> &'static str {
                $name::label(self)
            }
            fn name(self) -> &'static str {
                $name::name(self)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

value_table!(
    /// Supervisor state (`SUP_STATE` of GW_STATE). Torque is non-zero only in `Armed`.
    #[derive(Default)]
    SupState for sg::SUP_STATE => {
        /// Starting: waiting for every node to be heard. Motors disabled.
        #[default]
        Init = 0, "INIT", "init";
        /// Ready, motors disabled.
        Standby = 1, "STANDBY", "standby";
        /// Balancing: torque commands go out.
        Armed = 2, "ARMED", "armed";
        /// A safety condition tripped: motors disabled until the cause is gone.
        Fault = 3, "FAULT", "fault";
        /// Emergency stop: motors disabled until released and reset.
        EStop = 4, "ESTOP", "estop";
    }
);

value_table!(
    /// The fault that put the supervisor into FAULT or ESTOP (`FAULT_CODE` of GW_STATE).
    #[derive(Default)]
    FaultCode for sg::FAULT_CODE => {
        /// No fault.
        #[default]
        None = 0, "NONE", "none";
        /// No valid IMU frame in time.
        ImuTimeout = 1, "IMU_TIMEOUT", "imu_timeout";
        /// IMU frames refused by the E2E check, or the IMU reports a fault.
        ImuE2e = 2, "IMU_E2E", "imu_e2e";
        /// No valid left wheel status in time.
        WheelLTimeout = 3, "WHEEL_L_TIMEOUT", "wheel_l_timeout";
        /// No valid right wheel status in time.
        WheelRTimeout = 4, "WHEEL_R_TIMEOUT", "wheel_r_timeout";
        /// Left wheel status refused by the E2E check.
        WheelLE2e = 5, "WHEEL_L_E2E", "wheel_l_e2e";
        /// Right wheel status refused by the E2E check.
        WheelRE2e = 6, "WHEEL_R_E2E", "wheel_r_e2e";
        /// The left motor reports a fault.
        MotorFaultL = 7, "MOTOR_FAULT_L", "motor_fault_l";
        /// The right motor reports a fault.
        MotorFaultR = 8, "MOTOR_FAULT_R", "motor_fault_r";
        /// The CAN controller is bus-off.
        BusOff = 9, "BUS_OFF", "bus_off";
        /// |tilt| past the fall limit.
        TiltLimit = 10, "TILT_LIMIT", "tilt_limit";
        /// No valid pedals in time.
        PedalsTimeout = 11, "PEDALS_TIMEOUT", "pedals_timeout";
        /// An e-stop was requested (switch, ground station or supervisor).
        EstopRequest = 12, "ESTOP_REQUEST", "estop_request";
        /// Control cycles overran their deadline repeatedly.
        Overrun = 13, "OVERRUN", "overrun";
        /// The ground-station link was lost.
        GcsLinkLoss = 14, "GCS_LINK_LOSS", "gcs_link_loss";
        /// An internal error of the gateway.
        Internal = 15, "INTERNAL", "internal";
    }
);

value_table!(
    /// The e-stop flag of GW_STATE (`ESTOP`).
    EstopFlag for sg::ESTOP => {
        /// No e-stop latched.
        Inactive = 0, "INACTIVE", "inactive";
        /// An e-stop is latched.
        Active = 1, "ACTIVE", "active";
    }
);

value_table!(
    /// IMU health (`IMU_STATUS` of IMU_TILT and IMU_YAW). Only `Ok` measurements are used.
    ImuStatus for sg::IMU_STATUS => {
        /// Measuring.
        Ok = 0, "OK", "ok";
        /// Starting.
        Initialising = 1, "INITIALISING", "initialising";
        /// Reduced quality.
        Degraded = 2, "DEGRADED", "degraded";
        /// Failed.
        Fault = 3, "FAULT", "fault";
    }
);

value_table!(
    /// Wheel command mode (`MODE` of WHEEL_x_CMD).
    WheelMode for sg::MODE => {
        /// Motor disabled (no torque).
        Disabled = 0, "DISABLED", "disabled";
        /// Apply TORQUE_REQ.
        Torque = 1, "TORQUE", "torque";
    }
);

value_table!(
    /// Motor controller state (`MOTOR_STATE` of WHEEL_x_STATUS).
    MotorState for sg::MOTOR_STATE => {
        /// Off.
        Off = 0, "OFF", "off";
        /// Powered, torque off, waiting for TORQUE commands.
        Ready = 1, "READY", "ready";
        /// Applying the commanded torque.
        Enabled = 2, "ENABLED", "enabled";
        /// A fault bit is (or was) set; torque off.
        Fault = 3, "FAULT", "fault";
        /// Torque commands timed out; torque off.
        Watchdog = 4, "WATCHDOG", "watchdog";
    }
);

value_table!(
    /// A wheel-status fault bit (`FAULT_OVERCURRENT`, `FAULT_OVERTEMP`, `FAULT_ENCODER`,
    /// `FAULT_WATCHDOG`; [`ValueTable::SIGNAL`] names the first, the others share the table).
    FaultBit for sg::FAULT_OVERCURRENT => {
        /// No fault.
        Ok = 0, "OK", "ok";
        /// Fault.
        Fault = 1, "FAULT", "fault";
    }
);

value_table!(
    /// Pedal box health (`PEDAL_STATUS` of PEDALS). Pedal values are used only when `Ok`.
    PedalStatus for sg::PEDAL_STATUS => {
        /// Measuring.
        Ok = 0, "OK", "ok";
        /// Failed.
        Fault = 1, "FAULT", "fault";
    }
);

value_table!(
    /// Seat switch (`SW_SEAT_OCCUPIED` of PEDALS).
    SeatSwitch for sg::SW_SEAT_OCCUPIED => {
        /// Nobody on the seat.
        Empty = 0, "EMPTY", "empty";
        /// A rider sits on the seat.
        Occupied = 1, "OCCUPIED", "occupied";
    }
);

value_table!(
    /// Emergency stop switch (`SW_ESTOP` of PEDALS).
    EstopSwitch for sg::SW_ESTOP => {
        /// Not pressed.
        Released = 0, "RELEASED", "released";
        /// Pressed.
        Pressed = 1, "PRESSED", "pressed";
    }
);

value_table!(
    /// Arm switch (`SW_ARM` of PEDALS).
    ArmSwitch for sg::SW_ARM => {
        /// No arm request.
        Off = 0, "OFF", "off";
        /// The rider requests ARMED.
        Arm = 1, "ARM", "arm";
    }
);

/// The fault-bit signals of a wheel status, which share [`FaultBit`]'s table.
pub const FAULT_BIT_SIGNALS: [&str; 4] = [
    sg::FAULT_OVERCURRENT,
    sg::FAULT_OVERTEMP,
    sg::FAULT_ENCODER,
    sg::FAULT_WATCHDOG,
];
