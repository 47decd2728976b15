//! Pacing a lockstep run to the wall clock: [`wipcar_drivers::pacer`], shared with the simulator
//! (which paces the world when it is the step master of a lockstep across processes).

pub use wipcar_drivers::pacer::*;
