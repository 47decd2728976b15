//! wipcar-gateway: the tokio service that closes the WIP-car's control loop over CAN behind a
//! safety supervisor, its MAVLink link to ground stations, and the demo.

pub mod mavlink;
