//! The vocabulary of `dbc/sim.dbc`: the simulation-only messages of lockstep across processes
//! (the simulated vehicle and the gateway stepping together on the bus itself). They are kept
//! out of `dbc/wipcar.dbc` because they never exist on a vehicle; their ids (0x7F0, 0x7F1) are
//! outside wipcar.dbc's.
//!
//! ```
//! use wipcar_dbc::vocab::sim;
//! # fn main() -> Result<(), wipcar_dbc::Error> {
//! let db = sim::sim_database()?;
//! let clock = db.message(sim::message::SIM_CLOCK)?;
//! assert_eq!(clock.id(), wipcar_dbc::CanId::Standard(0x7F0));
//! assert!(clock.signal_index(sim::signal::SIM_TIME_US).is_ok());
//! # Ok(()) }
//! ```

use crate::{Database, LoadError};

/// The text of `dbc/sim.dbc`, built into the crate.
pub const SIM_DBC: &str = include_str!("../../sim.dbc");

/// [`SIM_DBC`] loaded (origin `"sim.dbc"`).
pub fn sim_database() -> Result<Database, LoadError> {
    Database::from_str_with_origin(SIM_DBC, "sim.dbc")
}

/// Message names of sim.dbc.
pub mod message {
    /// Simulator -> gateway, once per step after the step's vehicle frames.
    pub const SIM_CLOCK: &str = "SIM_CLOCK";
    /// Gateway -> simulator, once per step after the step's commands.
    pub const SIM_SYNC: &str = "SIM_SYNC";
}

/// Signal names of sim.dbc.
pub mod signal {
    /// SIM_CLOCK: simulated time of the step, us.
    pub const SIM_TIME_US: &str = "SIM_TIME_US";
    /// SIM_CLOCK: step counter (wraps).
    pub const SIM_STEP: &str = "SIM_STEP";
    /// SIM_CLOCK: 1 on the run's last step.
    pub const SIM_FINAL: &str = "SIM_FINAL";
    /// SIM_SYNC: the step acknowledged.
    pub const SYNC_STEP: &str = "SYNC_STEP";
    /// SIM_SYNC: 1 once the gateway has ended its run.
    pub const SYNC_DONE: &str = "SYNC_DONE";
    /// SIM_SYNC: the gateway's next deadline, us ([`super::DEADLINE_NONE`]: none).
    pub const SYNC_DEADLINE_US: &str = "SYNC_DEADLINE_US";
}

/// Every message of sim.dbc with its signals, in DBC order.
pub const MESSAGES: [(&str, &[&str]); 2] = [
    (
        message::SIM_CLOCK,
        &[signal::SIM_TIME_US, signal::SIM_STEP, signal::SIM_FINAL],
    ),
    (
        message::SIM_SYNC,
        &[
            signal::SYNC_STEP,
            signal::SYNC_DONE,
            signal::SYNC_DEADLINE_US,
        ],
    ),
];

/// The label of SYNC_DEADLINE_US's value table for "no deadline".
pub const DEADLINE_NONE: &str = "NONE";
