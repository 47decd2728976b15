//! The gateway's sending side: every frame the gateway sends (the wheel commands and
//! GW_STATE) is built here, by the drivers crate's node drivers (`WheelCommands`,
//! `GatewayStateTx::frame_saturating`: the DBC's codecs, E2E counter + CRC, buffers allocated
//! once). The wheel commands are one frame per wheel, or one frame for both when the mapping
//! names one command message for both wheels. GW_STATE's cycle time is the DBC's (GenMsgCycleTime). The gateway clamps rather than refuses:
//! every cycle must put its frames on the bus, and the torque limiter has already bounded the
//! values; the clamp only keeps a limit wider than the DBC's from becoming a missing frame.

use std::f64::consts::TAU;
use std::time::Duration;

use wipcar_dbc::{CanFrame, Database};
use wipcar_drivers::nodes::{GatewayState, GatewayStateTx, SignalMap, WheelCommands, WheelMode};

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

/// Builds the frames the gateway sends.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// Both wheels' command messages (their status side is the inputs').
    wheels: WheelCommands,
    state: GatewayStateTx,
    state_cycle: Duration,
}

impl Outputs {
    /// Builds the encoders from the DBC and the mapping (checked by the inputs' mapping check).
    pub fn new(db: &Database, names: &SignalMap) -> Result<Self, MappingError> {
        let node = |source| MappingError::Node {
            dbc: db.origin().to_string(),
            source,
        };
        let wheels = WheelCommands::new(db, &names.wheel_left, &names.wheel_right).map_err(node)?;
        let state = GatewayStateTx::new(db, &names.gateway_state).map_err(node)?;
        let state_cycle = state
            .codec()
            .cycle_time()
            .ok_or_else(|| MappingError::E2e {
                dbc: db.origin().to_string(),
                message: state.codec().name().to_string(),
                reason: "no cycle time (GenMsgCycleTime): the gateway sends it at that period"
                    .into(),
            })?;
        Ok(Outputs {
            wheels,
            state,
            state_cycle,
        })
    }

    /// Both wheels' command frames (one per command message: 2, or 1 when the wheels share
    /// one), torques `[left, right]`; `enabled` false sends MODE = DISABLED with zero torque.
    /// Each frame is built on its own: one that fails does not keep the other off the bus.
    pub fn wheel_commands(
        &mut self,
        enabled: bool,
        torques: [f64; 2],
    ) -> impl Iterator<Item = Result<CanFrame, EncodeFailed>> {
        let (mode, tq) = if enabled {
            (WheelMode::Torque, torques)
        } else {
            (WheelMode::Disabled, [0.0; 2])
        };
        self.wheels
            .frames_saturating([mode; 2], tq)
            .into_results()
            .map(|r| {
                r.map_err(|(message, e)| EncodeFailed {
                    message,
                    reason: e.to_string(),
                })
            })
    }

    /// The ids of the frames built here: left command, right command (the same id when the
    /// wheels share a command message), GW_STATE.
    pub fn ids(&self) -> [wipcar_dbc::CanId; 3] {
        [
            self.wheels.codec(0).id(),
            self.wheels.codec(1).id(),
            self.state.codec().id(),
        ]
    }

    /// Makes the next frame of `last`'s message follow it (its E2E COUNTER plus one): a second
    /// `Outputs`, such as the watchdog's, then continues the sequence another one sent, and
    /// the motors' E2E check accepts its frames. A frame of another id changes nothing.
    pub fn follow(&mut self, last: &CanFrame) {
        if last.id() == self.state.codec().id() {
            self.state.follow(last);
        } else {
            self.wheels.follow(last);
        }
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
            sup_state: state,
            fault_code: fault,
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
