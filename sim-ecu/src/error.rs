//! The error of the vehicle's drivers ([`crate::lockstep`], [`crate::wall_clock`]).

use wipcar_drivers::Error as BusError;

use crate::vehicle::VehicleError;

/// A driver of the vehicle (lock-step or real-time) failed.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The vehicle could not build a frame.
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    /// The bus refused a frame or failed.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    /// Writing the truth log failed.
    #[error("truth log: {0}")]
    Truth(#[from] std::io::Error),
    /// The real-time driver's thread ended abnormally.
    #[error("driver thread: {0}")]
    Thread(String),
}
