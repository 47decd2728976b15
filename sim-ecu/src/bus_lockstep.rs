//! Lockstep across processes, the simulator's side: the vehicle is the step master on its bus
//! (socketcand TCP or SocketCAN), the gateway (`[clock] source = "bus"`) follows its SIM_CLOCK
//! (the protocol: [`wipcar_drivers::sim_link`]).
//!
//! Each step mirrors the in-process lockstep run exactly: t = min(the vehicle's next due frame,
//! the gateway's last deadline); past the run's end the last step goes to the end instead. The
//! vehicle sends the frames due at t ([`LockstepSim::step_to`]), then SIM_CLOCK(t, n); the
//! commands that arrive before SIM_SYNC(n) are taken as received at t (as the in-process bus
//! stamps them), and the next step reads them. A [`Pacer`] releases each step at its wall time
//! (or never waits, unpaced); the wall time spent waiting for a stopped peer is a stall it
//! absorbs. Only the gateway's silence is measured on the wall clock.

use std::collections::VecDeque;
use std::future::Future;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use wipcar_dbc::CanFrame;
use wipcar_drivers::pacer::{MonotonicWall, PaceReport, Pacer};
use wipcar_drivers::sim_link::{
    HELLO_STEP, SimClock, SimLink, SimLinkError, SimMessage, SimSync, StepCounter,
};
use wipcar_drivers::{BusStatus, CanBus, Error as BusError, IdFilter, RxFrame, VirtualClock};

use crate::error::DriverError;
use crate::lockstep::LockstepSim;
use crate::vehicle::Vehicle;

/// Why a lockstep run across processes failed.
#[derive(Debug, thiserror::Error)]
pub enum BusLockstepError {
    /// The vehicle or the bus failed.
    #[error(transparent)]
    Driver(#[from] DriverError),
    /// The protocol failed (a lost or repeated step, a silent gateway, a bad frame).
    #[error(transparent)]
    Link(#[from] SimLinkError),
    /// The bus failed.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
}

/// Options of a lockstep run across processes.
#[derive(Debug, Clone, Copy)]
pub struct BusLockstepOptions {
    /// The run's end, simulated time.
    pub end: Duration,
    /// Simulated seconds per wall second; `None`: unpaced.
    pub pace: Option<f64>,
    /// The gateway's longest silence on the wall clock, once it has spoken.
    pub silence: Duration,
    /// How long to wait, wall clock, for the gateway's first SIM_SYNC (a gateway started by
    /// hand after the simulator).
    pub wait_gateway: Duration,
}

/// What a lockstep run across processes did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLockstepReport {
    /// Steps run.
    pub steps: u64,
    /// Vehicle frames sent.
    pub frames_tx: u64,
    /// Frames received from the gateway (without its SIM_SYNC).
    pub frames_rx: u64,
    /// How time ran (stalls of either process show here: the world waited for them).
    pub pace: PaceReport,
}

/// The vehicle's view of the bus: the commands that arrived before the last SIM_SYNC, restamped
/// with their step's time, and nothing else (SIM_ frames never reach the vehicle).
struct CommandTap<B> {
    inner: Arc<B>,
    pending: Arc<Mutex<VecDeque<RxFrame>>>,
}

impl<B> CommandTap<B> {
    fn pop(&self) -> Option<RxFrame> {
        self.pending
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .pop_front()
    }
}

impl<B: CanBus> CanBus for CommandTap<B> {
    fn send(&self, frame: CanFrame) -> impl Future<Output = Result<(), BusError>> + Send {
        self.inner.send(frame)
    }
    fn try_send(&self, frame: CanFrame) -> Result<(), BusError> {
        self.inner.try_send(frame)
    }
    fn recv(&self) -> impl Future<Output = Result<RxFrame, BusError>> + Send {
        let next = self.pop();
        async move { next.ok_or_else(|| BusError::Closed("lockstep: no command waiting".into())) }
    }
    fn try_recv(&self) -> Result<Option<RxFrame>, BusError> {
        Ok(self.pop())
    }
    fn recv_timeout(&self, _timeout: Duration) -> Result<Option<RxFrame>, BusError> {
        Ok(self.pop())
    }
    fn set_filters(&self, filters: &[IdFilter]) -> Result<(), BusError> {
        self.inner.set_filters(filters)
    }
    fn status(&self) -> BusStatus {
        self.inner.status()
    }
}

/// Runs `vehicle` as the step master on `bus` until `opts.end` (see the module documentation).
/// `truth`, when given, gets a ground-truth row after every slot. Returns the vehicle with the
/// report.
pub fn run<B: CanBus>(
    vehicle: Vehicle,
    bus: B,
    link: &SimLink,
    truth: Option<Box<dyn std::io::Write + Send>>,
    opts: BusLockstepOptions,
) -> Result<(LockstepSim<impl CanBus>, BusLockstepReport), BusLockstepError> {
    let inner = Arc::new(bus);
    let pending = Arc::new(Mutex::new(VecDeque::new()));
    let tap = CommandTap {
        inner: inner.clone(),
        pending: pending.clone(),
    };
    let clock = VirtualClock::new();
    let mut sim = LockstepSim::new(vehicle, tap, clock);
    if let Some(w) = truth {
        sim = sim.with_truth_log(w).map_err(DriverError::Truth)?;
    }
    let mut syncs = StepCounter::new("SIM_SYNC", HELLO_STEP);
    let hello_waiter = SyncWaiter {
        bus: &*inner,
        link,
        pending: &pending,
        silence: opts.wait_gateway,
    };
    // The gateway speaks first: nothing is sent before it listens.
    let mut deadline = hello_waiter
        .wait(&mut syncs, Duration::ZERO, false)?
        .deadline;
    let waiter = SyncWaiter {
        silence: opts.silence,
        ..hello_waiter
    };
    // Simulated time starts now: the wait for the gateway is not a stall of the world.
    let mut pacer = match opts.pace {
        Some(p) => Pacer::paced(MonotonicWall::new(), p),
        None => Pacer::unpaced(MonotonicWall::new()),
    };
    let mut report = BusLockstepReport {
        steps: 0,
        frames_tx: 0,
        frames_rx: 0,
        pace: pacer.report(),
    };
    let mut step: u8 = 0;
    loop {
        let mut t = deadline.map_or(sim.next_due(), |d| sim.next_due().min(d));
        let last = t > opts.end;
        if last {
            t = opts.end;
        }
        pacer.wait_for(t);
        report.frames_tx += sim.step_to(t)? as u64;
        inner.try_send(link.clock_frame(&SimClock { t, step, last })?)?;
        // The gateway repeats its hello until it hears step 0 (one may have gone out before
        // this side listened, on SocketCAN): hellos still on the way are not step 255.
        let sync = waiter.wait(&mut syncs, t, report.steps == 0)?;
        report.steps += 1;
        if last {
            break;
        }
        if sync.done {
            return Err(SimLinkError::Frame(format!(
                "the gateway ended at step {step} (t = {:.6} s) before the run's end",
                t.as_secs_f64()
            ))
            .into());
        }
        deadline = sync.deadline;
        step = step.wrapping_add(1);
    }
    sim.flush()?;
    report.frames_rx = sim.stats().frames_rx;
    report.pace = pacer.report();
    Ok((sim, report))
}

/// Waits for the gateway's SIM_SYNC, keeping the commands before it.
struct SyncWaiter<'a, B> {
    bus: &'a B,
    link: &'a SimLink,
    pending: &'a Mutex<VecDeque<RxFrame>>,
    silence: Duration,
}

impl<B: CanBus> SyncWaiter<'_, B> {
    /// The next SIM_SYNC (checked against `syncs`; with `skip_hello`, a repeated hello is
    /// passed over); the frames before it are kept as received at `t`.
    fn wait(
        &self,
        syncs: &mut StepCounter,
        t: Duration,
        skip_hello: bool,
    ) -> Result<SimSync, BusLockstepError> {
        let since = Instant::now();
        loop {
            let waited = since.elapsed();
            if waited >= self.silence {
                return Err(SimLinkError::Silent {
                    peer: "gateway",
                    what: "SIM_SYNC",
                    waited,
                }
                .into());
            }
            let Some(rx) = self.bus.recv_timeout(self.silence - waited)? else {
                continue;
            };
            match self.link.decode(&rx.frame)? {
                None => self
                    .pending
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .push_back(RxFrame::new(rx.frame, t)),
                Some(SimMessage::Sync(s)) if skip_hello && s.step == HELLO_STEP => {}
                Some(SimMessage::Sync(s)) => {
                    syncs.check(s.step)?;
                    return Ok(s);
                }
                Some(SimMessage::Clock(_)) => {}
            }
        }
    }
}
