//! The gateway's sending side: both wheel commands and GW_STATE, encoded with the DBC's codecs
//! and protected with E2E (counter + CRC). Encoding reuses buffers allocated once.

use std::f64::consts::TAU;
use std::time::Duration;

use wipcar_dbc::{CanFrame, Database, E2eSender, MessageCodec};

use crate::config::SignalMapping;
use crate::inputs::{MappingError, index, lookup, value_of};
use crate::supervisor::{FaultCode, SupState};

/// A frame could not be built (a value outside its DBC range that clamping could not fix, or
/// a layout problem).
#[derive(Debug, thiserror::Error)]
#[error("encoding {message}: {reason}")]
pub struct EncodeFailed {
    /// The message.
    pub message: String,
    /// Why.
    pub reason: String,
}

#[derive(Debug)]
struct MessageTx {
    codec: MessageCodec,
    e2e: E2eSender,
    values: Vec<f64>,
    frame: CanFrame,
}

impl MessageTx {
    fn new(db: &Database, codec: &MessageCodec) -> Result<Self, MappingError> {
        let e2e = E2eSender::new(codec).map_err(|e| MappingError::E2e {
            dbc: db.origin().to_string(),
            message: codec.name().to_string(),
            reason: e.to_string(),
        })?;
        let values = codec.initial_values();
        let frame = codec.encode(&values).map_err(|e| MappingError::E2e {
            dbc: db.origin().to_string(),
            message: codec.name().to_string(),
            reason: e.to_string(),
        })?;
        Ok(MessageTx {
            codec: codec.clone(),
            e2e,
            values,
            frame,
        })
    }

    /// Clamps a value into its signal's DBC range.
    fn set(&mut self, idx: usize, v: f64) {
        let s = &self.codec.signals()[idx];
        let mut v = if v.is_finite() { v } else { 0.0 };
        if let Some(lo) = s.minimum() {
            v = v.max(lo);
        }
        if let Some(hi) = s.maximum() {
            v = v.min(hi);
        }
        self.values[idx] = v;
    }

    fn build(&mut self) -> Result<CanFrame, EncodeFailed> {
        self.codec
            .encode_into(&self.values, &mut self.frame)
            .and_then(|()| self.e2e.protect(&mut self.frame).map(|_| ()))
            .map_err(|e| EncodeFailed {
                message: self.codec.name().to_string(),
                reason: e.to_string(),
            })?;
        Ok(self.frame)
    }
}

/// Builds the frames the gateway sends.
#[derive(Debug)]
pub struct Outputs {
    wheels: [MessageTx; 2],
    wheel_idx: [(usize, usize); 2], // (mode, torque)
    mode_values: [f64; 2],          // DISABLED, TORQUE
    state: MessageTx,
    state_idx: [usize; 5], // state, fault, estop, speed_ref, heading_ref
    state_cycle: Duration,
}

impl Outputs {
    /// Builds the encoders from the DBC and the mapping.
    pub fn new(db: &Database, m: &SignalMapping) -> Result<Self, MappingError> {
        let wl = lookup(db, "wheel_left_cmd", &m.wheel_left_cmd.message)?;
        let wr = lookup(db, "wheel_right_cmd", &m.wheel_right_cmd.message)?;
        let gs = lookup(db, "gateway_state", &m.gateway_state.message)?;
        let wi = |c: &MessageCodec, key: &str, s: &crate::config::WheelCmdSignals| {
            Ok::<_, MappingError>((
                index(db, c, key, "mode", &s.mode)?,
                index(db, c, key, "torque", &s.torque)?,
            ))
        };
        let wheel_idx = [
            wi(wl, "wheel_left_cmd", &m.wheel_left_cmd.signals)?,
            wi(wr, "wheel_right_cmd", &m.wheel_right_cmd.signals)?,
        ];
        let mode_values = [
            value_of(db, wl, wheel_idx[0].0, "DISABLED")?,
            value_of(db, wl, wheel_idx[0].0, "TORQUE")?,
        ];
        let s = &m.gateway_state.signals;
        let state_idx = [
            index(db, gs, "gateway_state", "state", &s.state)?,
            index(db, gs, "gateway_state", "fault_code", &s.fault_code)?,
            index(db, gs, "gateway_state", "estop", &s.estop)?,
            index(db, gs, "gateway_state", "speed_ref", &s.speed_ref)?,
            index(db, gs, "gateway_state", "heading_ref", &s.heading_ref)?,
        ];
        Ok(Outputs {
            wheels: [MessageTx::new(db, wl)?, MessageTx::new(db, wr)?],
            wheel_idx,
            mode_values,
            state_cycle: gs.cycle_time().unwrap_or(Duration::from_millis(10)),
            state: MessageTx::new(db, gs)?,
            state_idx,
        })
    }

    /// GW_STATE's cycle time (from the DBC).
    pub fn state_cycle(&self) -> Duration {
        self.state_cycle
    }

    /// One wheel's command frame (`side` 0 = left, 1 = right); `enabled` false sends MODE =
    /// DISABLED with zero torque.
    pub fn wheel(
        &mut self,
        side: usize,
        enabled: bool,
        torque: f64,
    ) -> Result<CanFrame, EncodeFailed> {
        let (mode, tq) = self.wheel_idx[side];
        let mode_v = self.mode_values[usize::from(enabled)];
        let tx = &mut self.wheels[side];
        tx.set(mode, mode_v);
        tx.set(tq, if enabled { torque } else { 0.0 });
        tx.build()
    }

    /// The GW_STATE frame.
    pub fn state(
        &mut self,
        state: SupState,
        fault: FaultCode,
        speed_ref: f64,
        heading_ref: f64,
    ) -> Result<CanFrame, EncodeFailed> {
        let [si, fi, ei, vi, hi] = self.state_idx;
        let tx = &mut self.state;
        tx.set(si, f64::from(state.code()));
        tx.set(fi, f64::from(fault.code()));
        tx.set(ei, f64::from(u8::from(state == SupState::EStop)));
        tx.set(vi, speed_ref);
        tx.set(hi, heading_ref.rem_euclid(TAU));
        tx.build()
    }
}
