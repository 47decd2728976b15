//! The gateway's sending side: both wheel commands and GW_STATE, built by the drivers crate's
//! node drivers (`WheelNode::command_saturating`, `GatewayStateTx::frame_saturating`: the DBC's
//! codecs, E2E counter + CRC, buffers allocated once). The gateway clamps rather than refuses:
//! every cycle must put its frames on the bus, and the torque limiter has already bounded the
//! values; the clamp only keeps a limit wider than the DBC's from becoming a missing frame.

use std::f64::consts::TAU;
use std::time::Duration;

use wipcar_dbc::{CanFrame, Database};
use wipcar_drivers::nodes::{self, GatewayState, GatewayStateTx, WheelMode, WheelNode};

use crate::config::SignalMapping;
use crate::inputs::MappingError;
use crate::supervisor::{FaultCode, SupState};

/// A frame could not be built (a layout problem the DBC checks at start did not catch).
#[derive(Debug, thiserror::Error)]
#[error("encoding {message}: {reason}")]
pub struct EncodeFailed {
    /// The message.
    pub message: String,
    /// Why.
    pub reason: String,
}

/// One wheel's command frame from its node driver; `enabled` false sends MODE = DISABLED with
/// zero torque.
pub fn wheel_command(
    node: &mut WheelNode,
    enabled: bool,
    torque: f64,
) -> Result<CanFrame, EncodeFailed> {
    let (mode, tq) = if enabled {
        (WheelMode::Torque, torque)
    } else {
        (WheelMode::Disabled, 0.0)
    };
    node.command_saturating(mode, tq).map_err(|e| EncodeFailed {
        message: node.command_codec().name().to_string(),
        reason: e.to_string(),
    })
}

/// Builds the GW_STATE frames the gateway sends.
#[derive(Debug)]
pub struct Outputs {
    state: GatewayStateTx,
    state_cycle: Duration,
}

impl Outputs {
    /// Builds the encoder from the DBC and the mapping (checked by the inputs' mapping check).
    pub fn new(db: &Database, m: &SignalMapping) -> Result<Self, MappingError> {
        let names = m.to_signal_map().map_err(MappingError::Names)?;
        let state =
            GatewayStateTx::new(db, &names.gateway_state).map_err(|source| MappingError::Node {
                dbc: db.origin().to_string(),
                source,
            })?;
        Ok(Outputs {
            state_cycle: state
                .codec()
                .cycle_time()
                .unwrap_or(Duration::from_millis(10)),
            state,
        })
    }

    /// GW_STATE's cycle time (from the DBC).
    pub fn state_cycle(&self) -> Duration {
        self.state_cycle
    }

    /// The GW_STATE frame.
    pub fn state(
        &mut self,
        state: SupState,
        fault: FaultCode,
        speed_ref: f64,
        heading_ref: f64,
    ) -> Result<CanFrame, EncodeFailed> {
        let frame = GatewayState {
            sup_state: match state {
                SupState::Init => nodes::SupState::Init,
                SupState::Standby => nodes::SupState::Standby,
                SupState::Armed => nodes::SupState::Armed,
                SupState::Fault => nodes::SupState::Fault,
                SupState::EStop => nodes::SupState::EStop,
            },
            fault_code: nodes::FaultCode::from_raw(fault.code())
                .unwrap_or(nodes::FaultCode::Internal),
            estop: state == SupState::EStop,
            speed_ref,
            heading_ref: heading_ref.rem_euclid(TAU),
        };
        self.state
            .frame_saturating(&frame)
            .map_err(|e| EncodeFailed {
                message: self.state.codec().name().to_string(),
                reason: e.to_string(),
            })
    }
}
