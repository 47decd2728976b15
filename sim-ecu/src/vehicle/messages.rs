//! The messages the emulated nodes send and the wheel commands they receive: codecs, E2E,
//! signal indices looked up once by their names in the vocabulary of wipcar.dbc.

use wipcar_dbc::vocab::{ImuStatus, PedalStatus, WheelMode, message, signal};
use wipcar_dbc::{Database, E2eConfig, E2eReceiver, E2eSender, MessageCodec};

use super::VehicleError;
use crate::scenario::Node;

/// What a sent message carries, with its signal indices (looked up once).
#[derive(Debug, Clone, Copy)]
pub(super) enum Payload {
    ImuTilt {
        status: usize,
        tilt: usize,
        tilt_rate: usize,
        long_accel: usize,
    },
    ImuYaw {
        status: usize,
        heading: usize,
        yaw_rate: usize,
    },
    Wheel {
        side: usize,
        state: usize,
        speed: usize,
        pos: usize,
        torque: usize,
        temperature: usize,
        faults: [usize; 4],
    },
    Pedals {
        status: usize,
        accel: usize,
        decel: usize,
        seat: usize,
        occupied: usize,
        estop: usize,
        arm: usize,
    },
}

/// One message a node sends: codec, E2E sender, values and its schedule.
#[derive(Debug)]
pub(super) struct TxMessage {
    pub(super) codec: MessageCodec,
    pub(super) sender: E2eSender,
    pub(super) node: Node,
    pub(super) payload: Payload,
    pub(super) values: Vec<f64>,
    pub(super) frozen: Option<Vec<f64>>,
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    pub(super) period_ns: u64,
    pub(super) next_ns: u64,
    pub(super) last_release_ns: u64,
}

/// One wheel command the motors receive: codec, E2E receiver and decode buffer.
#[derive(Debug)]
pub(super) struct RxCommand {
    pub(super) codec: MessageCodec,
    pub(super) receiver: E2eReceiver,
    pub(super) mode: usize,
    pub(super) torque: usize,
    pub(super) torque_value: f64,
    pub(super) values: Vec<f64>,
}

pub(super) fn idx(codec: &MessageCodec, name: &str) -> Result<usize, VehicleError> {
    Ok(codec.signal_index(name)?)
}

pub(super) fn value_of(
    codec: &MessageCodec,
    signal: usize,
    entry: &str,
) -> Result<f64, VehicleError> {
    codec
        .signal(signal)
        .and_then(|s| s.value_of(entry))
        .ok_or_else(|| VehicleError::MissingValue {
            message: codec.name().to_string(),
            signal: codec
                .signal(signal)
                .map(|s| s.name().to_string())
                .unwrap_or_default(),
            entry: entry.to_string(),
        })
}

impl TxMessage {
    /// The sender of message `name` for `node`, its signals looked up once.
    pub(super) fn new(
        db: &Database,
        name: &str,
        node: Node,
        step_ns: u64,
    ) -> Result<TxMessage, VehicleError> {
        let codec = db.message(name)?.clone();
        let sender = E2eSender::new(&codec)?;
        let cycle = codec.cycle_time();
        let period_ns = cycle.map(|c| c.as_nanos() as u64).unwrap_or(0);
        if period_ns == 0 || period_ns % step_ns != 0 {
            return Err(VehicleError::CycleTime {
                message: name.to_string(),
                cycle,
                step_us: step_ns / 1000,
            });
        }
        let c = &codec;
        let payload = match name {
            message::IMU_TILT => Payload::ImuTilt {
                status: idx(c, signal::IMU_STATUS)?,
                tilt: idx(c, signal::TILT)?,
                tilt_rate: idx(c, signal::TILT_RATE)?,
                long_accel: idx(c, signal::LONG_ACCEL)?,
            },
            message::IMU_YAW => Payload::ImuYaw {
                status: idx(c, signal::IMU_STATUS)?,
                heading: idx(c, signal::HEADING)?,
                yaw_rate: idx(c, signal::YAW_RATE)?,
            },
            message::PEDALS => Payload::Pedals {
                status: idx(c, signal::PEDAL_STATUS)?,
                accel: idx(c, signal::ACCEL_PEDAL)?,
                decel: idx(c, signal::DECEL_PEDAL)?,
                seat: idx(c, signal::SEAT_POS)?,
                occupied: idx(c, signal::SW_SEAT_OCCUPIED)?,
                estop: idx(c, signal::SW_ESTOP)?,
                arm: idx(c, signal::SW_ARM)?,
            },
            _ => Payload::Wheel {
                side: usize::from(node == Node::WheelRight),
                state: idx(c, signal::MOTOR_STATE)?,
                speed: idx(c, signal::WHEEL_SPEED)?,
                pos: idx(c, signal::WHEEL_POS)?,
                torque: idx(c, signal::MEAS_TORQUE)?,
                temperature: idx(c, signal::TEMPERATURE)?,
                faults: [
                    idx(c, signal::FAULT_OVERCURRENT)?,
                    idx(c, signal::FAULT_OVERTEMP)?,
                    idx(c, signal::FAULT_ENCODER)?,
                    idx(c, signal::FAULT_WATCHDOG)?,
                ],
            },
        };
        let mut values = codec.initial_values();
        // Status enums start at their OK entry.
        let ok_entry = match payload {
            Payload::ImuTilt { status, .. } | Payload::ImuYaw { status, .. } => {
                Some((status, ImuStatus::Ok.label()))
            }
            Payload::Pedals { status, .. } => Some((status, PedalStatus::Ok.label())),
            Payload::Wheel { .. } => None,
        };
        if let Some((i, entry)) = ok_entry {
            values[i] = value_of(c, i, entry)?;
        }
        let (lo, hi): (Vec<f64>, Vec<f64>) = codec
            .signals()
            .iter()
            .map(|s| {
                let (rlo, rhi) = s.representable_range();
                let lo = s.minimum().unwrap_or(f64::NEG_INFINITY).max(rlo);
                let hi = s.maximum().unwrap_or(f64::INFINITY).min(rhi);
                (lo, hi)
            })
            .unzip();
        Ok(TxMessage {
            codec,
            sender,
            node,
            payload,
            values,
            frozen: None,
            lo,
            hi,
            period_ns,
            next_ns: 0,
            last_release_ns: 0,
        })
    }
}

impl RxCommand {
    /// The receiver of wheel command `name`.
    pub(super) fn new(
        db: &Database,
        name: &str,
        e2e: E2eConfig,
    ) -> Result<RxCommand, VehicleError> {
        let codec = db.message(name)?.clone();
        let receiver = E2eReceiver::new(&codec, e2e)?;
        let mode = idx(&codec, signal::MODE)?;
        let torque = idx(&codec, signal::TORQUE_REQ)?;
        let torque_value = value_of(&codec, mode, WheelMode::Torque.label())?;
        let values = vec![0.0; codec.signal_count()];
        Ok(RxCommand {
            codec,
            receiver,
            mode,
            torque,
            torque_value,
            values,
        })
    }
}
