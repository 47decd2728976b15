//! The messages the emulated nodes send and the wheel commands they receive: codecs, E2E,
//! signal indices looked up once by the names of the gateway's [`SignalMap`] (by default those
//! of wipcar.dbc), so the simulated vehicle speaks whatever layout its DBC and mapping describe.
//! A message that carries several of the map's parts (both wheels' status in one frame, both
//! torques in one command) is one [`TxMessage`] with one payload per part, or one
//! [`RxCommand`] with one target per wheel.

use wipcar_dbc::vocab::{ImuStatus, PedalStatus, WheelMode};
use wipcar_dbc::{Database, E2eConfig, E2eReceiver, E2eSender, MessageCodec};
use wipcar_drivers::nodes::{ImuNames, PedalNames, SignalMap, WheelNames};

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
    /// What the message carries, filled in this order (one entry per part of the map).
    pub(super) payloads: Vec<Payload>,
    pub(super) values: Vec<f64>,
    pub(super) frozen: Option<Vec<f64>>,
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    pub(super) period_ns: u64,
    pub(super) next_ns: u64,
    pub(super) last_release_ns: u64,
}

/// One wheel's command in a received command message: its signals and the mode code of TORQUE.
#[derive(Debug, Clone, Copy)]
pub(super) struct CmdTarget {
    pub(super) side: usize,
    pub(super) mode: usize,
    pub(super) torque: usize,
    pub(super) torque_value: f64,
}

/// One wheel command message the motors receive: codec, E2E receiver, decode buffer and the
/// wheel(s) it commands.
#[derive(Debug)]
pub(super) struct RxCommand {
    pub(super) codec: MessageCodec,
    pub(super) receiver: E2eReceiver,
    pub(super) targets: Vec<CmdTarget>,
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

impl Payload {
    fn imu_tilt(c: &MessageCodec, n: &ImuNames) -> Result<Payload, VehicleError> {
        Ok(Payload::ImuTilt {
            status: idx(c, &n.status)?,
            tilt: idx(c, &n.tilt)?,
            tilt_rate: idx(c, &n.tilt_rate)?,
            long_accel: idx(c, &n.long_accel)?,
        })
    }

    fn imu_yaw(c: &MessageCodec, n: &ImuNames) -> Result<Payload, VehicleError> {
        Ok(Payload::ImuYaw {
            status: idx(c, &n.status)?,
            heading: idx(c, &n.heading)?,
            yaw_rate: idx(c, &n.yaw_rate)?,
        })
    }

    fn pedals(c: &MessageCodec, n: &PedalNames) -> Result<Payload, VehicleError> {
        Ok(Payload::Pedals {
            status: idx(c, &n.status)?,
            accel: idx(c, &n.accel_pedal)?,
            decel: idx(c, &n.decel_pedal)?,
            seat: idx(c, &n.seat_pos)?,
            occupied: idx(c, &n.seat_occupied)?,
            estop: idx(c, &n.estop)?,
            arm: idx(c, &n.arm)?,
        })
    }

    fn wheel(c: &MessageCodec, side: usize, n: &WheelNames) -> Result<Payload, VehicleError> {
        Ok(Payload::Wheel {
            side,
            state: idx(c, &n.motor_state)?,
            speed: idx(c, &n.wheel_speed)?,
            pos: idx(c, &n.wheel_pos)?,
            torque: idx(c, &n.meas_torque)?,
            temperature: idx(c, &n.temperature)?,
            faults: [
                idx(c, &n.fault_overcurrent)?,
                idx(c, &n.fault_overtemp)?,
                idx(c, &n.fault_encoder)?,
                idx(c, &n.fault_watchdog)?,
            ],
        })
    }

    /// The node whose part this is (its faults hit the frame that carries it).
    pub(super) fn node(&self) -> Node {
        match *self {
            Payload::Wheel { side, .. } => super::SIDES[side],
            Payload::ImuTilt { .. } | Payload::ImuYaw { .. } => Node::Imu,
            Payload::Pedals { .. } => Node::Pedals,
        }
    }

    /// The status enum this payload starts at OK (`None`: a wheel, whose state is the motor's).
    fn ok_entry(&self) -> Option<(usize, &'static str)> {
        match *self {
            Payload::ImuTilt { status, .. } | Payload::ImuYaw { status, .. } => {
                Some((status, ImuStatus::Ok.label()))
            }
            Payload::Pedals { status, .. } => Some((status, PedalStatus::Ok.label())),
            Payload::Wheel { .. } => None,
        }
    }
}

/// The messages the nodes send, in slot order: the wheels' status, the pedals, the IMU's yaw
/// message, then its tilt message (the gateway's trigger, last of its slot). A message named
/// by several parts of the map is sent once, carrying all of them.
pub(super) fn senders(
    db: &Database,
    map: &SignalMap,
    step_ns: u64,
) -> Result<Vec<TxMessage>, VehicleError> {
    type Part = fn(&MessageCodec, &SignalMap) -> Result<Payload, VehicleError>;
    let parts: [(&str, Node, Part); 5] = [
        (&map.wheel_left.status_message, Node::WheelLeft, |c, m| {
            Payload::wheel(c, 0, &m.wheel_left)
        }),
        (&map.wheel_right.status_message, Node::WheelRight, |c, m| {
            Payload::wheel(c, 1, &m.wheel_right)
        }),
        (&map.pedals.message, Node::Pedals, |c, m| {
            Payload::pedals(c, &m.pedals)
        }),
        (&map.imu.yaw_message, Node::Imu, |c, m| {
            Payload::imu_yaw(c, &m.imu)
        }),
        (&map.imu.tilt_message, Node::Imu, |c, m| {
            Payload::imu_tilt(c, &m.imu)
        }),
    ];
    let mut tx: Vec<TxMessage> = Vec::new();
    for (name, node, part) in parts {
        match tx.iter_mut().position(|m| m.codec.name() == name) {
            Some(k) => {
                let p = part(&tx[k].codec, map)?;
                tx[k].add(p)?;
                // The message moves to the latest part's place in the slot order.
                let m = tx.remove(k);
                tx.push(m);
            }
            None => {
                let mut m = TxMessage::new(db, name, node, step_ns)?;
                let p = part(&m.codec, map)?;
                m.add(p)?;
                tx.push(m);
            }
        }
    }
    Ok(tx)
}

impl TxMessage {
    /// The sender of message `name` for `node`, without payloads yet ([`TxMessage::add`]).
    fn new(db: &Database, name: &str, node: Node, step_ns: u64) -> Result<TxMessage, VehicleError> {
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
        let values = codec.initial_values();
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
            payloads: Vec::new(),
            values,
            frozen: None,
            lo,
            hi,
            period_ns,
            next_ns: 0,
            last_release_ns: 0,
        })
    }

    /// Adds a part the message carries; its status enum starts at its OK entry.
    fn add(&mut self, p: Payload) -> Result<(), VehicleError> {
        if let Some((i, entry)) = p.ok_entry() {
            self.values[i] = value_of(&self.codec, i, entry)?;
        }
        self.payloads.push(p);
        Ok(())
    }
}

/// The wheel command messages the motors receive: one per distinct command message of the
/// map, each with the wheel(s) it commands.
pub(super) fn receivers(
    db: &Database,
    map: &SignalMap,
    e2e: E2eConfig,
) -> Result<Vec<RxCommand>, VehicleError> {
    let mut rx: Vec<RxCommand> = Vec::new();
    for (side, names) in [&map.wheel_left, &map.wheel_right].into_iter().enumerate() {
        let k = match rx
            .iter()
            .position(|r| r.codec.name() == names.command_message)
        {
            Some(k) => k,
            None => {
                rx.push(RxCommand::new(db, &names.command_message, e2e)?);
                rx.len() - 1
            }
        };
        let r = &mut rx[k];
        let mode = idx(&r.codec, &names.mode)?;
        let target = CmdTarget {
            side,
            mode,
            torque: idx(&r.codec, &names.torque_req)?,
            torque_value: value_of(&r.codec, mode, WheelMode::Torque.label())?,
        };
        r.targets.push(target);
    }
    Ok(rx)
}

impl RxCommand {
    /// The receiver of wheel command message `name`, without targets yet.
    fn new(db: &Database, name: &str, e2e: E2eConfig) -> Result<RxCommand, VehicleError> {
        let codec = db.message(name)?.clone();
        let receiver = E2eReceiver::new(&codec, e2e)?;
        let values = vec![0.0; codec.signal_count()];
        Ok(RxCommand {
            codec,
            receiver,
            targets: Vec::new(),
            values,
        })
    }
}
