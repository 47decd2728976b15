//! The gateway's own message: builds GW_STATE.

use wipcar_dbc::{CanFrame, Database, MessageCodec};

use super::channel::TxChannel;
use super::value_codes::ValueCodes;
use super::{FaultCode, GatewayStateNames, SupState};
use crate::Error;

/// GW_STATE content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GatewayState {
    /// Supervisor state.
    pub sup_state: SupState,
    /// The latched fault (`FaultCode::None` when there is none).
    pub fault_code: FaultCode,
    /// E-stop active.
    pub estop: bool,
    /// Speed reference \[m/s\].
    pub speed_ref: f64,
    /// Heading reference \[rad\], in [0, 2 pi).
    pub heading_ref: f64,
}

/// Builds GW_STATE frames.
#[derive(Debug, Clone)]
pub struct GatewayStateTx {
    tx: TxChannel,
    sup_codes: ValueCodes<SupState>,
    fault_codes: ValueCodes<FaultCode>,
    i: [usize; 5],
}

impl GatewayStateTx {
    /// Look up the message and signals named in `names`.
    pub fn new(db: &Database, names: &GatewayStateNames) -> Result<Self, Error> {
        let tx = TxChannel::new(db, &names.message)?;
        let i = [
            tx.index(&names.sup_state)?,
            tx.index(&names.fault_code)?,
            tx.index(&names.estop)?,
            tx.index(&names.speed_ref)?,
            tx.index(&names.heading_ref)?,
        ];
        let sup_codes = ValueCodes::new(&tx.codec, i[0])?;
        let fault_codes = ValueCodes::new(&tx.codec, i[1])?;
        Ok(GatewayStateTx {
            tx,
            sup_codes,
            fault_codes,
            i,
        })
    }

    /// The next GW_STATE frame (range-checked, COUNTER and CHECKSUM filled). Allocation-free.
    pub fn frame(&mut self, state: &GatewayState) -> Result<CanFrame, Error> {
        let i = self.i;
        self.set_codes(state);
        self.tx.values[i[3]] = state.speed_ref;
        self.tx.values[i[4]] = state.heading_ref;
        self.tx.build()
    }

    /// The next GW_STATE frame with the speed and heading references clamped into their DBC
    /// ranges (non-finite values become 0): the state and fault code always go out.
    /// Allocation-free.
    pub fn frame_saturating(&mut self, state: &GatewayState) -> Result<CanFrame, Error> {
        let i = self.i;
        self.set_codes(state);
        self.tx.set_saturating(i[3], state.speed_ref);
        self.tx.set_saturating(i[4], state.heading_ref);
        self.tx.build()
    }

    fn set_codes(&mut self, state: &GatewayState) {
        let i = self.i;
        self.tx.values[i[0]] = self.sup_codes.encode(state.sup_state);
        self.tx.values[i[1]] = self.fault_codes.encode(state.fault_code);
        self.tx.values[i[2]] = if state.estop { 1.0 } else { 0.0 };
    }

    /// Makes the next frame follow `last`, a GW_STATE frame another encoder sent (its COUNTER
    /// plus one), so the nodes' E2E sequence check passes.
    pub fn follow(&mut self, last: &CanFrame) {
        self.tx.follow(last);
    }

    /// The GW_STATE codec.
    pub fn codec(&self) -> &MessageCodec {
        &self.tx.codec
    }
}
