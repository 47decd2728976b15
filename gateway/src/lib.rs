//! wipcar-gateway: the tokio service that closes the WIP-car's control loop over CAN behind a
//! safety supervisor, its MAVLink link to ground stations, and the demo.
//!
//! The pieces, each pure and tested on its own, then put together by the control-loop core:
//! - [`config`]: the TOML configuration (every error names the key and reason);
//! - [`supervisor`]: the safety state machine (Init, Standby, Armed, Fault, EStop);
//! - [`speed_ref`]: pedals to a bounded speed reference;
//! - [`limits`]: torque saturation and slew;
//! - [`stats`]: latency and jitter histograms;
//! - [`record`]: run.csv and summary.json;
//! - [`watchdog`]: systemd notifications (READY, WATCHDOG);
//! - [`realtime`]: optional mlockall / SCHED_FIFO / CPU pinning.

pub mod config;
pub mod limits;
pub mod mavlink;
pub mod realtime;
pub mod record;
pub mod speed_ref;
pub mod stats;
pub mod supervisor;
pub mod watchdog;
