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
//! - [`run_mcap`]: run.mcap (Foxglove / PlotJuggler): the run's channels on one time axis;
//! - [`inputs`] / [`outputs`]: the node frames, by the DBC and the signal mapping;
//! - [`inbox`]: requests and ground-link states delivered to the loop without loss;
//! - [`control_cycle`]: the control cycle (steppable, allocation-free per cycle);
//! - [`controllers`]: the configured control law (the one controller factory);
//! - [`bus_clock`]: the control loop on the simulated time the bus publishes (lockstep with a
//!   simulated vehicle in another process);
//! - [`lockstep_step`]: one step of the gateway in lockstep on simulated time;
//! - [`control_thread`]: the control cycle on its own real-time thread; [`live_run`]: it and the
//!   threads beside it, live on a bus;
//! - [`torque_off`]: the gate every live frame goes through and the loop watchdog that turns
//!   torque off when the control thread stalls;
//! - [`watchdog`]: systemd notifications (READY, WATCHDOG);
//! - [`telemetry_tap`]: the tap beside the loop that feeds [`mavlink`];
//! - [`os_tuning`]: optional mlockall, PM QoS CPU latency, and the control thread's real-time
//!   set-up (through `wipcar_drivers::rt`);
//! - [`commands`]: `run` and `check`.
//!
//! The lab (`lab`): the demo, lockstep and two-process runs, the bench, the offline study,
//! summary.json and the figures.

pub mod bus_clock;
pub mod commands;
pub mod config;
pub mod control_cycle;
pub mod control_thread;
pub mod controllers;
pub mod inbox;
pub mod inputs;
#[cfg(feature = "lab")]
pub mod lab;
pub mod limits;
pub mod live_run;
pub mod lockstep_step;
pub mod mavlink;
pub mod os_tuning;
pub mod outputs;
pub mod record;
pub mod run_mcap;
pub mod speed_ref;
pub mod stats;
pub mod supervisor;
pub mod telemetry_tap;
pub mod torque_off;
pub mod watchdog;
