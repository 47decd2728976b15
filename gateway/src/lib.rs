//! wipcar-gateway: the tokio service that closes the WIP-car's control loop over CAN behind a
//! safety supervisor, its MAVLink link to ground stations, and (feature `lab`, on by default)
//! the lab that joins it to the simulated vehicle.
//!
//! The service, each piece pure and tested on its own, then put together by the control-loop
//! core; none of it imports the simulator:
//! - [`config`]: the TOML configuration (every error names the key and reason);
//! - [`supervisor`]: the safety state machine (Init, Standby, Armed, Fault, EStop);
//! - [`speed_ref`]: pedals to a bounded speed reference;
//! - [`limits`]: torque saturation and slew;
//! - [`stats`]: latency and jitter histograms;
//! - [`record`]: run.csv, its row and its one writer;
//! - [`inputs`] / [`outputs`]: the node frames, by the DBC and the signal mapping;
//! - [`core`]: the control-loop core (steppable, allocation-free per cycle);
//! - [`controllers`]: the configured control law (the one controller factory);
//! - [`runtime`]: the control thread; [`live_run`]: it and the threads beside it, live on a bus;
//! - [`watchdog`]: systemd notifications (READY, WATCHDOG);
//! - [`telemetry`]: the tap beside the loop that feeds [`mavlink`];
//! - [`realtime`]: optional mlockall / SCHED_FIFO / CPU pinning;
//! - [`commands`]: `run` and `check`.
//!
//! The lab (`lab`): the demo, lock-step and two-process runs, the bench, the offline study,
//! summary.json and the figures.

pub mod commands;
pub mod config;
pub mod controllers;
pub mod core;
pub mod inputs;
#[cfg(feature = "lab")]
pub mod lab;
pub mod limits;
pub mod live_run;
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
