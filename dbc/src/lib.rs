//! wipcar-dbc: load a DBC file, compile it into checked codecs, and protect frames end to end
//! (AUTOSAR E2E Profile 1 style counter + CRC-8/SAE-J1850).
//!
//! The DBC is the single source of truth for every frame id, scaling, length and cycle time.

pub mod frame;

pub use frame::{CanFrame, CanId, FrameError};
