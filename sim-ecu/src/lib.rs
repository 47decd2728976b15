//! wipcar-sim-ecu: the WIP-car's dynamics and its ECUs emulated on a CAN bus, driven by scenario
//! files, with fault injection. It knows the vehicle side of the bus only: the gateway's lab
//! (`wipcar-gateway`, feature `lab`) joins it to the gateway, and runs the offline study and
//! the figures.

pub mod bus_lockstep;
pub mod dynamics;
pub mod error;
pub mod lockstep;
pub mod motor;
pub mod scenario;
pub mod truth;
pub mod vehicle;
pub mod wall_clock;
