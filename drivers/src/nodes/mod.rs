//! Node drivers: typed, freshness-tracked views of the vehicle's CAN messages, built on the
//! DBC codecs and E2E checks of `wipcar-dbc`.
//!
//! Every message and signal is found by NAME in the DBC at start-up ([`SignalMap`], whose
//! defaults are the names of `dbc/wipcar.dbc`, and which the gateway configuration can
//! override), so the hot path only uses indices and allocates nothing per frame. Enum signals
//! are the value-table enums of [`wipcar_dbc::vocab`], mapped by their labels (e.g.
//! `IMU_STATUS` "OK") to the codes of the loaded DBC, also at start-up.
//!
//! Receiving nodes feed every frame through [`ImuNode::handle`] (etc.) and expose, per message,
//! the latest value whose frame passed the E2E check ([`E2eCheck::Ok`]) and decoded, with its
//! age and whether the E2E state machine considers the stream valid now ([`Latest`]).
//! Sending nodes ([`WheelNode::command`], [`GatewayStateTx::frame`]) encode with range checks
//! and fill COUNTER and CHECKSUM.
//!
//! One file per job: [`names`] (the DBC names), `value_codes` (enum codes of the loaded DBC),
//! `channel` (one received or sent message), [`angle`] (unwrapping), and one file per node:
//! [`imu`], [`wheel`], [`pedals`], [`gateway_state`]; [`wheel_commands`] builds both wheels'
//! commands together, for a DBC that puts both torques in one message.

use std::time::Duration;

use wipcar_dbc::E2eCheck;

pub mod angle;
mod channel;
pub mod gateway_state;
pub mod imu;
pub mod names;
pub mod pedals;
mod value_codes;
pub mod wheel;
pub mod wheel_commands;

pub use angle::AngleUnwrap;
pub use channel::MessageHealth;
pub use gateway_state::{GatewayState, GatewayStateTx};
pub use imu::{ImuNode, ImuTilt, ImuYaw};
pub use names::{GatewayStateNames, ImuNames, PedalNames, SignalMap, WheelNames};
pub use pedals::{PedalNode, Pedals};
pub use wheel::{WheelFaults, WheelNode, WheelStatus};
pub use wheel_commands::{CommandFrames, WheelCommands};
pub use wipcar_dbc::vocab::{FaultCode, ImuStatus, MotorState, PedalStatus, SupState, WheelMode};

/// The latest valid value of a message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latest<T> {
    /// The decoded value.
    pub value: T,
    /// When its frame arrived (the bus clock).
    pub received_at: Duration,
    /// How old it is at the time asked.
    pub age: Duration,
    /// True when the E2E state is Valid and the stream has not timed out at the time asked.
    pub valid: bool,
}

/// What a node's `handle` made of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameCheck {
    /// Not a message of this node.
    NotMine,
    /// One of this node's messages, with its E2E result (only `Ok` updates the value).
    Checked(E2eCheck),
}
