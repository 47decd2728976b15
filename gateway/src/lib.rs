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
//! - [`control_cycle`]: the control cycle (steppable, allocation-free per cycle);
//! - [`control_thread`]: the control cycle on its own real-time thread, beside tokio;
//! - [`controllers`]: the configured control law;
//! - [`lockstep`]: virtual time, in lock step with the simulated vehicle;
//! - [`watchdog`]: systemd notifications (READY, WATCHDOG);
//! - [`telemetry_tap`]: the tap beside the loop that feeds [`mavlink`];
//! - [`os_tuning`]: optional mlockall, PM QoS CPU latency, and the control thread's real-time
//!   set-up (through `wipcar_drivers::rt`).

pub mod config;
pub mod control_cycle;
pub mod control_thread;
pub mod controllers;
pub mod demo;
pub mod inputs;
pub mod limits;
pub mod lockstep;
pub mod mavlink;
pub mod os_tuning;
pub mod outputs;
pub mod record;
pub mod speed_ref;
pub mod stats;
pub mod supervisor;
pub mod telemetry_tap;
pub mod watchdog;
