//! The lab: everything that joins the simulated vehicle (`wipcar-sim-ecu`) to the gateway, behind
//! the default feature `lab` (`--no-default-features` builds the service alone, for a vehicle).
//!
//! - the demo ([`demo_cmd`]): its shared set-up ([`demo`]), in virtual time ([`lockstep_demo`],
//!   on [`lockstep_run`]), in real time ([`live_demo`], on the service's [`crate::live_run`]),
//!   with the vehicle in this process or as a second one ([`sim_process`]), whose ground truth
//!   is joined to the rows afterwards ([`truth_merge`]); in lockstep across processes
//!   ([`xproc_demo`], on the service's [`crate::bus_clock`]);
//! - what a run leaves besides run.csv: summary.json ([`summary`]) and its metrics ([`metrics`]),
//!   the paper's figures ([`plot`]);
//! - the bench ([`mod@bench`]) and the offline study ([`study`], `wipcar-gateway study ...`).
//!
//! The command functions ([`demo_cmd::demo`], [`bench::bench`], [`study::commands::study`])
//! are the binary's top level: their errors are `anyhow` chains; the pieces below them have
//! typed errors.

pub mod bench;
pub mod demo;
pub mod demo_cmd;
pub mod live_demo;
pub mod lockstep_demo;
pub mod lockstep_run;
pub mod metrics;
pub mod paced_demo;
pub mod pacer;
pub mod plot;
pub mod sim_process;
pub mod study;
pub mod summary;
pub mod truth_merge;
pub mod xproc_demo;

use wipcar_controller::ModelParams;
use wipcar_sim_ecu::dynamics::VehicleParams;

/// The simulated vehicle's parameters as the controller's model of it.
pub fn model_params(p: &VehicleParams) -> ModelParams {
    ModelParams {
        wheel_inertia: p.wheel_inertia,
        wheel_mass: p.wheel_mass,
        body_inertia: p.body_inertia,
        payload_mass: p.payload_mass,
        pendulum_mass: p.pendulum_mass,
        com_length: p.com_length,
        track_width: p.track_width,
        wheel_radius: p.wheel_radius,
        gravity: p.gravity,
    }
}
