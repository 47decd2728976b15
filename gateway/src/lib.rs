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
//! - [`inputs`] / [`outputs`]: the node frames, by the DBC and the signal mapping;
//! - [`core`]: the control-loop core (steppable, allocation-free per cycle);
//! - [`controllers`]: the configured control law;
//! - [`lockstep`]: virtual time, in lock step with the simulated vehicle;
//! - [`watchdog`]: systemd notifications (READY, WATCHDOG);
//! - [`telemetry`]: the tap beside the loop that feeds [`mavlink`];
//! - [`realtime`]: optional mlockall / SCHED_FIFO / CPU pinning.

pub mod config;
pub mod controllers;
pub mod core;
pub mod demo;
pub mod inputs;
pub mod limits;
pub mod lockstep;
pub mod mavlink;
pub mod outputs;
pub mod realtime;
pub mod record;
pub mod runtime;
pub mod speed_ref;
pub mod stats;
pub mod supervisor;
pub mod telemetry;
pub mod watchdog;
