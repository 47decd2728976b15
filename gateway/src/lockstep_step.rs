//! One step of the gateway in lockstep, on simulated time: the one definition shared by the
//! in-process lockstep run (the lab's `LockstepRun`) and the bus clock
//! ([`crate::bus_clock`], the vehicle as another process), so both give the same frames by
//! construction.
//!
//! A step is an instant `t` the simulated world stepped to: the earlier of the vehicle's next due
//! frame and the deadline the gateway gave before the step ([`ControlCore::deadline`]: its
//! periodic fallback, or a timeout's instant). The vehicle frames of the step (all due at `t`)
//! are fed to the core in bus order; each accepted IMU_TILT frame runs a cycle stamped with its
//! time. When none did and the step is the planned deadline, the deadline cycle runs at it.

use std::time::Duration;

use wipcar_dbc::CanFrame;
use wipcar_drivers::RxFrame;

use crate::control_cycle::{ControlCore, CycleReport};

/// What a step is given.
#[derive(Debug, Clone, Copy)]
pub struct Step<'a> {
    /// The instant the world stepped to.
    pub t: Duration,
    /// The deadline the gateway planned before the step (what the world stepped no further
    /// than).
    pub planned: Duration,
    /// The vehicle frames of the step, in bus order, with their receive times.
    pub frames: &'a [RxFrame],
}

/// The gateway's part of one step (see the module documentation). `clock_to` is called with
/// the deadline before the deadline cycle runs (the in-process bus stamps the cycle's frames
/// with its clock); `sink` takes the frames the core sends; `on_cycle` runs after each cycle.
/// Returns the number of cycles run.
pub fn gateway_step(
    core: &mut ControlCore,
    step: &Step<'_>,
    clock_to: &mut dyn FnMut(Duration),
    sink: &mut dyn FnMut(CanFrame) -> bool,
    on_cycle: &mut dyn FnMut(&mut ControlCore, &CycleReport),
) -> u64 {
    let mut cycles = 0;
    for rx in step.frames {
        if core.on_frame(&rx.frame, rx.timestamp) {
            let report = core.cycle(rx.timestamp, Some(rx.timestamp), sink);
            on_cycle(core, &report);
            cycles += 1;
        }
    }
    if cycles == 0 && core.deadline().is_some_and(|d| d <= step.t) && step.t == step.planned {
        clock_to(step.planned);
        let report = core.cycle(step.planned, None, sink);
        on_cycle(core, &report);
        cycles += 1;
    }
    cycles
}
