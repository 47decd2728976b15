//! wipcar-sim-ecu: the WIP-car's dynamics and its ECUs emulated on a CAN bus, driven by scenario
//! files, with fault injection; also the offline study (controller against the model, no bus)
//! and the paper's figures.

pub mod dynamics;
pub mod error;
pub mod lockstep;
pub mod motor;
pub mod plot;
pub mod realtime;
pub mod scenario;
pub mod study;
pub mod truth;
pub mod vehicle;
