//! The bus clock (`[clock] source = "bus"`): the gateway's time is the simulated time the
//! simulated vehicle publishes on the bus (SIM_CLOCK of `dbc/sim.dbc`), in lockstep with it
//! across processes, PX4/ArduPilot-SITL style (the protocol: [`wipcar_drivers::sim_link`]).
//!
//! The gateway buffers the vehicle frames of a step until its SIM_CLOCK(t, n) arrives, checks n
//! is the expected step, feeds them to the core stamped t and runs the step
//! ([`crate::lockstep_step::gateway_step`], the function the in-process lockstep runs), sends
//! its commands, then SIM_SYNC(n, its next deadline). Every timeout, deadline and rate limit of
//! the core therefore runs on simulated time: a stalled host pauses the world.
//!
//! Until the first SIM_CLOCK the gateway repeats its hello every [`HELLO_EVERY`] (on SocketCAN
//! the simulator may start listening after it) and cannot arm: it has no time to run on. It says
//! so every [`WAITING_WARN_EVERY`], and gives up after [`BusClockOptions::first_clock`] when one
//! is set (the demo, which started the simulator itself). Once the simulator has spoken, only
//! its silence is measured on the wall clock: no SIM_CLOCK for
//! [`PEER_SILENCE`](wipcar_drivers::sim_link::PEER_SILENCE) ends the run with a one-line error,
//! never a hang. Every way the loop ends (the last step, an error, `stop`) writes the torque-off
//! frames ([`ControlCore::shutdown_frames`]) to the bus first.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use wipcar_dbc::CanFrame;
use wipcar_drivers::sim_link::{
    HELLO_STEP, SimClock, SimLink, SimLinkError, SimMessage, SimSync, StepCounter,
};
use wipcar_drivers::{CanBus, RxFrame};

use crate::control_cycle::{ControlCore, CycleReport};
use crate::lockstep_step::{Step, gateway_step};
use crate::supervisor::SupState;

/// Why a bus-clock run ended early.
#[derive(Debug, thiserror::Error)]
pub enum BusClockError {
    /// The lockstep protocol failed (a lost or repeated step, a silent peer, a bad frame).
    #[error(transparent)]
    Link(#[from] SimLinkError),
    /// The bus to the simulator failed or closed.
    #[error("lockstep: the simulator is gone ({0})")]
    Bus(#[from] wipcar_drivers::Error),
    /// A frame could not be sent.
    #[error("lockstep: cannot send to the simulator ({0})")]
    Send(wipcar_drivers::Error),
    /// No SIM_CLOCK came within [`BusClockOptions::first_clock`].
    #[error("{}", no_clock_message(bus, *waited, *other_frames))]
    NoClock {
        /// The bus.
        bus: String,
        /// How long it was waited for.
        waited: Duration,
        /// Frames seen meanwhile that were not the lockstep's.
        other_frames: u64,
    },
    /// More vehicle frames than any step holds came without a SIM_CLOCK.
    #[error(
        "lockstep: {0} frames without a SIM_CLOCK: something on the bus sends on its own clock (a vehicle, or wipcar-sim-ecu without --clock lockstep)"
    )]
    NotAStep(usize),
    /// A step (the core, or the caller's `on_cycle`) panicked; the torque-off frames were sent.
    #[error("lockstep: the control step panicked (torque-off frames sent)")]
    Panicked,
    /// Stopped by a signal, and the torque-off frames could not be sent (the motors' own
    /// command watchdog turns them off).
    #[error("stopped by signal; the torque-off frames could not be sent ({0})")]
    StoppedTorqueOffLost(wipcar_drivers::Error),
    /// The run failed, and the torque-off frames after it could not be sent either (the bus is
    /// gone: the motors' own command watchdog turns them off).
    #[error("{error}; the torque-off frames could not be sent ({send})")]
    TorqueOffLost {
        /// Why the run ended.
        error: Box<BusClockError>,
        /// Why the frames could not be sent.
        send: wipcar_drivers::Error,
    },
}

/// Why the gateway does not arm without its clock.
fn no_clock_message(bus: &str, waited: Duration, other_frames: u64) -> String {
    format!(
        "no SIM_CLOCK frame on {bus} for {:.0} s ({other_frames} other frames seen): not arming, the gateway's time comes from `wipcar-sim-ecu --clock lockstep` on that bus (with `run`: [clock] source = \"bus\"; on a vehicle use \"monotonic\")",
        waited.as_secs_f64()
    )
}

/// How often the hello is repeated until the first SIM_CLOCK, wall clock.
pub const HELLO_EVERY: Duration = Duration::from_millis(200);

/// How often the gateway says it is waiting for its clock, wall clock.
pub const WAITING_WARN_EVERY: Duration = Duration::from_secs(5);

/// The longest wait between two looks at `stop` (and between two hellos).
const STOP_POLL: Duration = Duration::from_millis(100);

/// Vehicle frames buffered for one step at most: beyond, the frames are not a simulator's step
/// (a vehicle, or a simulator on the wall clock, sharing the bus after the lockstep began).
const MAX_STEP_FRAMES: usize = 10_000;

/// Options of a bus-clock run.
#[derive(Debug, Clone)]
pub struct BusClockOptions {
    /// The peer's longest silence on the wall clock, once it has spoken.
    pub silence: Duration,
    /// How long to wait for the first SIM_CLOCK (`None`: until `stop`; a service waits for its
    /// simulator).
    pub first_clock: Option<Duration>,
    /// Ends the run at the next step (or while waiting), with the torque-off frames.
    pub stop: Option<Arc<AtomicBool>>,
    /// The bus's name, in the waiting message.
    pub bus_name: String,
}

impl Default for BusClockOptions {
    fn default() -> Self {
        BusClockOptions {
            silence: wipcar_drivers::sim_link::PEER_SILENCE,
            first_clock: Some(wipcar_drivers::sim_link::PEER_SILENCE),
            stop: None,
            bus_name: String::new(),
        }
    }
}

/// What a bus-clock run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusClockReport {
    /// The supervisor's state after the last step, before the torque-off frames.
    pub final_state: Option<SupState>,
    /// Simulated time at the end.
    pub end: Duration,
    /// Steps run.
    pub steps: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// The run ended on `stop` (SIGINT, SIGTERM) before the simulator's last step.
    pub stopped: bool,
}

/// The gateway on the bus clock over `bus` (see the module documentation). `log` sees every
/// frame of the vehicle's traffic in bus order with its simulated time (the vehicle's frames,
/// then the gateway's of the same step); `on_cycle` runs after every cycle. Runs until the
/// simulator's last step. However it ends early (an error, `stop`, a panic in a step or in
/// `on_cycle`), the torque-off frames are sent first; on `stop` a SIM_SYNC "done" follows, so
/// the simulator ends at once.
pub fn run_bus_clock<B: CanBus>(
    core: &mut ControlCore,
    bus: &B,
    link: &SimLink,
    opts: BusClockOptions,
    log: &mut dyn FnMut(Duration, &CanFrame),
    on_cycle: &mut dyn FnMut(&mut ControlCore, &CycleReport),
) -> Result<BusClockReport, BusClockError> {
    let mut report = BusClockReport::default();
    let ran = catch_unwind(AssertUnwindSafe(|| {
        steps(core, bus, link, &opts, &mut report, log, on_cycle)
    }));
    let result = match ran {
        Ok(r) => r,
        Err(_) => Err(BusClockError::Panicked),
    };
    if result.is_err() || report.stopped {
        if report.final_state.is_none() {
            report.final_state = Some(core.state());
        }
        let mut failed = None;
        // Logged once on the bus (can.log holds what went out, as the in-process recorder's).
        let mut sink = |f: CanFrame| match bus.try_send(f) {
            Ok(()) => {
                log(report.end, &f);
                true
            }
            Err(e) => {
                failed.get_or_insert(e);
                false
            }
        };
        core.shutdown_frames(report.end, &mut sink);
        if let Some(send) = failed {
            // The run's own error first, the lost torque-off frames in the same line.
            return Err(match result {
                Ok(()) => BusClockError::StoppedTorqueOffLost(send),
                Err(error) => BusClockError::TorqueOffLost {
                    error: Box::new(error),
                    send,
                },
            });
        }
    }
    if report.stopped && result.is_ok() {
        // The simulator learns at once that the gateway is gone (it ends with that reason).
        #[allow(clippy::cast_possible_truncation)]
        let done = SimSync {
            step: report.steps as u8,
            done: true,
            deadline: None,
        };
        send(bus, link.sync_frame(&done)?)?;
    }
    result.map(|()| report)
}

fn send(bus: &impl CanBus, frame: CanFrame) -> Result<(), BusClockError> {
    bus.try_send(frame).map_err(BusClockError::Send)
}

/// Waiting for the simulator's next SIM_CLOCK, buffering the vehicle frames before it.
struct ClockWait<'a, B> {
    bus: &'a B,
    link: &'a SimLink,
    opts: &'a BusClockOptions,
    hello: CanFrame,
    started: Instant,
    /// When the last SIM_CLOCK came (`None`: before the first).
    heard: Option<Instant>,
    hello_sent: Instant,
    warned: Instant,
    /// Frames seen before the first SIM_CLOCK, for the waiting message.
    other_frames: u64,
}

impl<B: CanBus> ClockWait<'_, B> {
    /// The next SIM_CLOCK, its step's vehicle frames in `frames`; `None` when `stop` was set.
    fn next(&mut self, frames: &mut Vec<RxFrame>) -> Result<Option<SimClock>, BusClockError> {
        loop {
            if self
                .opts
                .stop
                .as_ref()
                .is_some_and(|s| s.load(Ordering::Relaxed))
            {
                return Ok(None);
            }
            let wait = match self.heard {
                // Past the limit, one more full poll before silence is declared: after a stop
                // of this process the peer's frame may still be on its way to the queue.
                Some(h) => match self.opts.silence.checked_sub(h.elapsed()) {
                    Some(left) if !left.is_zero() => left.min(STOP_POLL),
                    _ => STOP_POLL,
                },
                None => self.before_first_clock()?,
            };
            let received = self.bus.recv_timeout(wait)?;
            let timed_out = received.is_none();
            if let Some(rx) = received {
                match self.link.decode(&rx.frame)? {
                    Some(SimMessage::Clock(c)) => {
                        self.heard = Some(Instant::now());
                        return Ok(Some(c));
                    }
                    Some(SimMessage::Sync(_)) => {}
                    None if self.heard.is_none() => {
                        // Step 0's frames come just before its SIM_CLOCK; a flood of frames
                        // without one is not a step: kept up to the bound, then dropped.
                        self.other_frames += 1;
                        if frames.len() >= MAX_STEP_FRAMES {
                            frames.clear();
                        }
                        frames.push(rx);
                    }
                    None => {
                        if frames.len() >= MAX_STEP_FRAMES {
                            return Err(BusClockError::NotAStep(frames.len()));
                        }
                        frames.push(rx);
                    }
                }
            }
            // Silence is judged only with nothing left to read: a gateway that was itself
            // stopped finds the simulator's next step waiting, not a dead peer.
            if let Some(h) = self.heard
                && timed_out
                && h.elapsed() >= self.opts.silence
            {
                return Err(SimLinkError::Silent {
                    peer: "simulator",
                    what: "SIM_CLOCK",
                    waited: h.elapsed(),
                }
                .into());
            }
        }
    }

    /// The gateway has answered a step: the simulator's silence counts from now (a gateway that
    /// spent long in its own step must not blame the simulator).
    fn answered(&mut self) {
        if self.heard.is_some() {
            self.heard = Some(Instant::now());
        }
    }

    /// Before the first SIM_CLOCK: the limit, the warning, the repeated hello; how long to wait.
    fn before_first_clock(&mut self) -> Result<Duration, BusClockError> {
        let waited = self.started.elapsed();
        if self.opts.first_clock.is_some_and(|limit| waited >= limit) {
            return Err(BusClockError::NoClock {
                bus: self.opts.bus_name.clone(),
                waited,
                other_frames: self.other_frames,
            });
        }
        if self.warned.elapsed() >= WAITING_WARN_EVERY {
            tracing::warn!(
                "clock.source = bus: {}",
                no_clock_message(&self.opts.bus_name, waited, self.other_frames)
            );
            self.warned = Instant::now();
        }
        if self.hello_sent.elapsed() >= HELLO_EVERY {
            send(self.bus, self.hello)?;
            self.hello_sent = Instant::now();
        }
        Ok(STOP_POLL)
    }
}

fn steps<B: CanBus>(
    core: &mut ControlCore,
    bus: &B,
    link: &SimLink,
    opts: &BusClockOptions,
    report: &mut BusClockReport,
    log: &mut dyn FnMut(Duration, &CanFrame),
    on_cycle: &mut dyn FnMut(&mut ControlCore, &CycleReport),
) -> Result<(), BusClockError> {
    core.start(Duration::ZERO);
    let mut planned = core.deadline();
    let hello = link.sync_frame(&SimSync {
        step: HELLO_STEP,
        done: false,
        deadline: planned,
    })?;
    send(bus, hello)?;
    let started = Instant::now();
    let mut waiter = ClockWait {
        bus,
        link,
        opts,
        hello,
        started,
        heard: None,
        hello_sent: started,
        warned: started,
        other_frames: 0,
    };
    let mut expected = StepCounter::new("SIM_CLOCK", 0);
    let mut frames: Vec<RxFrame> = Vec::with_capacity(16);
    loop {
        let Some(clock) = waiter.next(&mut frames)? else {
            report.stopped = true;
            return Ok(());
        };
        expected.check(clock.step)?;
        let SimClock { t, step, last } = clock;
        report.end = t;
        report.steps += 1;
        for rx in &mut frames {
            rx.timestamp = t;
            log(t, &rx.frame);
        }
        let mut failed = None;
        let mut sink = |f: CanFrame| match bus.try_send(f) {
            Ok(()) => {
                log(t, &f);
                true
            }
            Err(e) => {
                failed.get_or_insert(e);
                false
            }
        };
        let s = Step {
            t,
            planned: planned.unwrap_or(Duration::MAX),
            frames: &frames,
        };
        // The controller's state every step, as the live loop reads it every cycle. A lost
        // connection is the simulator gone, not a bus fault of its world: the run ends with
        // a closed bus, before a step it does not run.
        let status = bus.status();
        if status.connection_lost {
            return Err(BusClockError::Send(wipcar_drivers::Error::Closed(
                "the connection to the simulator was lost".into(),
            )));
        }
        core.set_bus_state(status.state, t);
        report.cycles += gateway_step(core, &s, &mut |_| {}, &mut sink, on_cycle);
        frames.clear();
        if last {
            report.final_state = Some(core.state());
            core.shutdown_frames(t, &mut sink);
        }
        if let Some(e) = failed {
            return Err(BusClockError::Send(e));
        }
        planned = if last { None } else { core.deadline() };
        let sync = SimSync {
            step,
            done: last,
            deadline: planned,
        };
        send(bus, link.sync_frame(&sync)?)?;
        waiter.answered();
        if last {
            return Ok(());
        }
    }
}
