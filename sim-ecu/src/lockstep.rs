//! The virtual-time lock-step driver: runs a [`Vehicle`] on a bus handle (normally the
//! in-process bus) with a [`VirtualClock`], with no tokio, no timers and no threads, so that a
//! run is a pure function of the scenario, the seed and the frames the other side sends.
//!
//! The caller owns the loop. A gateway demo in `--fast` mode does, in one thread:
//! ```text
//! loop {
//!     let t = min(sim.next_due(), gateway's next deadline);
//!     sim.step_to(t)?;         // commands in, frames due by t out (clock set to each due time)
//!     gateway.poll(t);         // reads those frames, sends its commands stamped t
//! }
//! ```
//! [`LockstepSim::run_until`] is that loop with nobody on the other side (tests, recordings).

use std::time::Duration;

use wipcar_drivers::{CanBus, Clock, Error as BusError, VirtualClock};

use crate::error::DriverError;
use crate::truth::TruthWriter;
use crate::vehicle::{EmittedFrame, GroundTruth, Vehicle};

/// The lock-step driver's error (both drivers share [`DriverError`]).
pub type LockstepError = DriverError;

/// Counts of a lock-step run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LockstepStats {
    /// Frames sent to the bus.
    pub frames_tx: u64,
    /// Frames read from the bus (all ids).
    pub frames_rx: u64,
    /// Frames the bus handle lost before we read them.
    pub frames_lost: u64,
}

/// A [`Vehicle`] on a bus in virtual time. See the module documentation.
pub struct LockstepSim<B: CanBus> {
    vehicle: Vehicle,
    bus: B,
    clock: VirtualClock,
    out: Vec<EmittedFrame>,
    truth: Option<TruthWriter<Box<dyn std::io::Write + Send>>>,
    stats: LockstepStats,
}

impl<B: CanBus> std::fmt::Debug for LockstepSim<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LockstepSim")
            .field("time", &self.vehicle.time())
            .field("stats", &self.stats)
            .finish()
    }
}

impl<B: CanBus> LockstepSim<B> {
    /// Drives `vehicle` on `bus`; `clock` must be the clock the bus stamps frames with.
    pub fn new(vehicle: Vehicle, bus: B, clock: VirtualClock) -> Self {
        LockstepSim {
            vehicle,
            bus,
            clock,
            out: Vec::with_capacity(16),
            truth: None,
            stats: LockstepStats::default(),
        }
    }

    /// Also writes a ground-truth row (see [`crate::truth`]) after every slot.
    pub fn with_truth_log(mut self, out: Box<dyn std::io::Write + Send>) -> std::io::Result<Self> {
        self.truth = Some(TruthWriter::new(out)?);
        Ok(self)
    }

    /// When the vehicle next has a frame due.
    pub fn next_due(&self) -> Duration {
        self.vehicle.next_due()
    }

    /// The vehicle (ground truth, stats).
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// The ground truth now.
    pub fn truth(&self) -> GroundTruth {
        self.vehicle.truth()
    }

    /// Counters.
    pub fn stats(&self) -> LockstepStats {
        self.stats
    }

    /// Reads every frame waiting on the bus into the vehicle (commands act from their
    /// timestamps), then advances to `t`, sending each due frame with the clock set to its due
    /// time (the clock is never moved back, and never beyond `t`). Returns frames sent.
    pub fn step_to(&mut self, t: Duration) -> Result<usize, LockstepError> {
        self.drain()?;
        let mut sent = 0;
        loop {
            let due = self.vehicle.next_due();
            if due > t {
                break;
            }
            self.out.clear();
            self.vehicle.advance_to(due, &mut self.out)?;
            for f in &self.out {
                if f.at > self.clock.now() {
                    self.clock.set(f.at)?;
                }
                self.bus.try_send(f.frame)?;
                sent += 1;
            }
            if let Some(w) = &mut self.truth {
                w.write(&self.vehicle.truth())?;
            }
        }
        self.out.clear();
        self.vehicle.advance_to(t, &mut self.out)?;
        self.stats.frames_tx += sent as u64;
        Ok(sent)
    }

    /// Runs alone (nobody answering, or a peer that reacts inside the same thread through the
    /// bus) until `t`, one slot at a time.
    pub fn run_until(&mut self, t: Duration) -> Result<(), LockstepError> {
        loop {
            let due = self.vehicle.next_due();
            if due > t {
                break;
            }
            self.step_to(due)?;
        }
        self.step_to(t)?;
        if let Some(w) = &mut self.truth {
            w.flush()?;
        }
        Ok(())
    }

    /// Flushes the truth log.
    pub fn flush(&mut self) -> Result<(), LockstepError> {
        if let Some(w) = &mut self.truth {
            w.flush()?;
        }
        Ok(())
    }

    fn drain(&mut self) -> Result<(), LockstepError> {
        loop {
            match self.bus.try_recv() {
                Ok(Some(rx)) => {
                    self.stats.frames_rx += 1;
                    self.vehicle.receive(&rx.frame, rx.timestamp);
                }
                Ok(None) => return Ok(()),
                Err(BusError::RxOverflow { dropped }) => {
                    self.stats.frames_lost += dropped;
                    tracing::warn!(dropped, "sim-ecu: bus handle lost frames");
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}
