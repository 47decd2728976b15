//! Virtual time: the gateway core and the simulated vehicle in lock step, in one thread, on the
//! in-process bus with a [`VirtualClock`] (no tokio, no timers, no races: the same scenario and
//! seed give the same frames, bit for bit).
//!
//! Each step goes to the earlier of the vehicle's next due frame and the gateway's deadline (the
//! periodic fallback, or an IMU or wheel timeout's instant, [`ControlCore::deadline`]). The
//! vehicle sends what is due (the clock set to each frame's due time); the gateway reads its
//! frames, and each accepted IMU_TILT frame runs a cycle stamped with that frame's time; when the
//! deadline comes first, the clock is set to it and that cycle runs.
//! A recorder handle on the same bus feeds can.log and run.mcap, each formatted and written on
//! its own writer thread.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use wipcar_dbc::CanFrame;
use wipcar_drivers::{CanBus, Clock, InprocBus, InprocHandle, VirtualClock};
use wipcar_sim_ecu::dynamics::State;
use wipcar_sim_ecu::lockstep::{LockstepError, LockstepSim};
use wipcar_sim_ecu::vehicle::{GroundTruth, Vehicle};

use super::pacer::{Pacer, WallClock};
use crate::control_cycle::{ControlCore, CycleReport};
use crate::lockstep_step::{Step, gateway_step};
use crate::record::{SimTimeCanLog, Truth, WriterThread};
use crate::run_mcap::McapItem;

/// Something went wrong in the lock-step run.
#[derive(Debug, thiserror::Error)]
pub enum LockstepRunError {
    /// The simulated vehicle failed.
    #[error("simulated vehicle: {0}")]
    Sim(#[from] LockstepError),
    /// The bus failed.
    #[error("bus: {0}")]
    Bus(#[from] wipcar_drivers::Error),
    /// can.log's recorder lost frames (its queue overflowed).
    #[error("can.log: the recorder lost {0} frame(s) of the bus")]
    CanLogLost(u64),
}

/// A recorder's file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// can.log.
    #[error("can.log: {0}")]
    CanLog(std::io::Error),
    /// run.mcap.
    #[error("run.mcap: {0}")]
    Mcap(std::io::Error),
}

/// The ground truth in run.csv's form.
pub fn truth_of(g: &GroundTruth) -> Truth {
    truth_of_state(&g.state, [g.applied.left, g.applied.right], g.disturbance)
}

/// run.csv's truth of a plant state, the torques the motors applied and the disturbances.
pub fn truth_of_state(x: &State, applied_torque: [f64; 2], disturbance: [f64; 3]) -> Truth {
    Truth {
        zeta: [x.heading, x.distance, x.tilt],
        zeta_dot: [x.heading_rate, x.speed, x.tilt_rate],
        applied_torque,
        disturbance,
    }
}

/// How [`LockstepRun::run_paced`] slices and paces a run.
pub struct PacedSlices<'a, C: WallClock> {
    /// The pacer (unpaced for `--fast`).
    pub pacer: &'a mut Pacer<C>,
    /// Simulated time per slice (one control period: the world is never more than one period
    /// ahead of its wall time).
    pub slice: Duration,
    /// Set to end the run early (Ctrl-C), at a slice's end.
    pub stop: Option<&'a AtomicBool>,
}

/// The bus's recorder: a handle on the bus, its frames to can.log's writer thread and to
/// run.mcap's.
struct CanRecorder {
    bus: InprocHandle,
    out: Option<WriterThread<(Duration, CanFrame)>>,
    mcap: Option<WriterThread<McapItem>>,
}

impl CanRecorder {
    /// Every frame on the bus since the last call, with its time. A frame lost by the handle's
    /// queue is an error (can.log never leaves one out silently), after the rest is recorded.
    fn record_available(&mut self) -> Result<(), LockstepRunError> {
        let mut lost = 0;
        loop {
            match self.bus.try_recv() {
                Ok(Some(rx)) => {
                    if let Some(out) = &mut self.out {
                        out.push((rx.timestamp, rx.frame));
                    }
                    if let Some(m) = &mut self.mcap {
                        m.push(McapItem::Frame(rx.timestamp, rx.frame));
                    }
                }
                Ok(None) => break,
                Err(wipcar_drivers::Error::RxOverflow { dropped }) => lost += dropped,
                Err(e) => return Err(e.into()),
            }
        }
        if lost > 0 {
            return Err(LockstepRunError::CanLogLost(lost));
        }
        Ok(())
    }
}

/// The vehicle, the gateway core and a bus recorder in lock step.
pub struct LockstepRun {
    sim: LockstepSim<InprocHandle>,
    gw: InprocHandle,
    clock: VirtualClock,
    recorder: Option<CanRecorder>,
    started: bool,
    frames: Vec<wipcar_drivers::RxFrame>,
}

impl LockstepRun {
    /// Puts `vehicle` and a gateway handle on a new in-process bus with a virtual clock; with
    /// `can_log`, a recorder writes every frame in candump -l format (on a writer thread).
    pub fn new(vehicle: Vehicle, can_log: Option<SimTimeCanLog>) -> std::io::Result<Self> {
        Self::with_recorders(vehicle, can_log, None)
    }

    /// [`LockstepRun::new`], and with `mcap`, every frame and every cycle (with the truth at
    /// its instant) also go to run.mcap's writer thread.
    pub fn with_recorders(
        vehicle: Vehicle,
        can_log: Option<SimTimeCanLog>,
        mcap: Option<WriterThread<McapItem>>,
    ) -> std::io::Result<Self> {
        let clock = VirtualClock::new();
        let bus = InprocBus::with_capacity(clock.shared(), 1 << 16);
        let sim = LockstepSim::new(vehicle, bus.handle(), clock.clone());
        let gw = bus.handle();
        let out = match can_log {
            Some(log) => Some(WriterThread::spawn("gw-can-log", log)?),
            None => None,
        };
        let recorder = (out.is_some() || mcap.is_some()).then(|| CanRecorder {
            bus: bus.handle(),
            out,
            mcap,
        });
        Ok(LockstepRun {
            sim,
            gw,
            clock,
            recorder,
            started: false,
            frames: Vec::with_capacity(16),
        })
    }

    /// The virtual time now.
    pub fn now(&self) -> Duration {
        self.clock.now()
    }

    /// The vehicle's ground truth now.
    pub fn truth(&self) -> GroundTruth {
        self.sim.truth()
    }

    /// The simulated vehicle.
    pub fn vehicle(&self) -> &Vehicle {
        self.sim.vehicle()
    }

    /// Runs until virtual time `end`, calling `on_cycle` after every gateway cycle with its
    /// report and the truth at that instant. `between` runs after every step (the demo's
    /// MAVLink core and requests). Returns the number of cycles.
    pub fn run_until(
        &mut self,
        core: &mut ControlCore,
        end: Duration,
        on_cycle: &mut dyn FnMut(&mut ControlCore, &CycleReport, &GroundTruth),
    ) -> Result<u64, LockstepRunError> {
        if !self.started {
            core.start(self.clock.now());
            self.started = true;
        }
        let gw = &self.gw;
        let mut sink = |f: CanFrame| gw.try_send(f).is_ok();
        let mut cycles = 0u64;
        loop {
            let deadline = core.deadline().unwrap_or(end);
            let t = self.sim.next_due().min(deadline);
            if t > end {
                self.sim.step_to(end)?;
                if self.clock.now() < end {
                    self.clock.set(end)?;
                }
                break;
            }
            self.sim.step_to(t)?;
            self.frames.clear();
            while let Some(rx) = self.gw.try_recv()? {
                self.frames.push(rx);
            }
            let step = Step {
                t,
                planned: deadline,
                frames: &self.frames,
            };
            let clock = &self.clock;
            let sim = &self.sim;
            let mut mcap = self.recorder.as_mut().and_then(|r| r.mcap.as_mut());
            let mut clock_err = None;
            cycles += gateway_step(
                core,
                &step,
                &mut |d| {
                    if clock.now() < d
                        && let Err(e) = clock.set(d)
                    {
                        clock_err = Some(e);
                    }
                },
                &mut sink,
                &mut |core, report| {
                    let truth = sim.truth();
                    on_cycle(core, report, &truth);
                    if let Some(m) = mcap.as_deref_mut() {
                        m.push(McapItem::Cycle(*report, Some(truth_of(&truth))));
                    }
                },
            );
            if let Some(e) = clock_err {
                return Err(e.into());
            }
            if let Some(r) = &mut self.recorder {
                r.record_available()?;
            }
        }
        if let Some(r) = &mut self.recorder {
            r.record_available()?;
        }
        Ok(cycles)
    }

    /// [`LockstepRun::run_until`] in slices of `slice` of simulated time, each slice's end
    /// waited for on `pacer` before the world steps to it (so a paced run shows each instant at
    /// its wall time, and a stalled host pauses the world). Stops early, at a slice's end, once
    /// `stop` is set. Returns the number of cycles. Slicing does not change the frames: the
    /// vehicle integrates on its own fixed step and both sides act only at their due times.
    pub fn run_paced<C: WallClock>(
        &mut self,
        core: &mut ControlCore,
        end: Duration,
        pace: &mut PacedSlices<'_, C>,
        on_cycle: &mut dyn FnMut(&mut ControlCore, &CycleReport, &GroundTruth),
    ) -> Result<u64, LockstepRunError> {
        let mut cycles = 0;
        let mut t = self.clock.now();
        while t < end && !pace.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            t = (t + pace.slice).min(end);
            pace.pacer.wait_for(t);
            cycles += self.run_until(core, t, on_cycle)?;
        }
        Ok(cycles)
    }

    /// Writes the shutdown frames (zero torque, motors disabled) and records them.
    pub fn shutdown(&mut self, core: &mut ControlCore) -> Result<u32, LockstepRunError> {
        let gw = &self.gw;
        let n = core.shutdown_frames(self.clock.now(), &mut |f| gw.try_send(f).is_ok());
        if let Some(r) = &mut self.recorder {
            r.record_available()?;
        }
        Ok(n)
    }

    /// Writes the rest of can.log and closes it (its first write error); then run.mcap's
    /// (its error, named apart).
    pub fn finish(self) -> Result<(), RecorderError> {
        let Some(r) = self.recorder else {
            return Ok(());
        };
        let can = r.out.map_or(Ok(()), WriterThread::finish);
        let mcap = r.mcap.map_or(Ok(()), WriterThread::finish);
        can.map_err(RecorderError::CanLog)?;
        mcap.map_err(RecorderError::Mcap)
    }
}
