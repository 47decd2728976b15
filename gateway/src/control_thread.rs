//! The control thread: the control cycle on a dedicated thread that reads the bus itself, with
//! its loop watchdog beside it; the other bus work (MAVLink, logging) in tokio tasks and
//! threads.
//!
//! ```text
//!  control thread: bus.recv_timeout(until deadline) ──▶ core.on_frame / core.cycle
//!                  bus.state() every cycle (bus-off: a fault in that cycle)
//!                  gate.send(wheel L, wheel R, GW_STATE)    (try_send)
//!                  on_cycle: try_send rows, try_lock telemetry
//!  watchdog thread: no cycle for [control] watchdog_ms ──▶ torque-off frames (FAULT, INTERNAL)
//!  MAVLink, signals ── ext channel ──▶ control thread (try_recv each turn)
//! ```
//! The control thread never awaits anything and never waits for a lock held by slow work: it
//! blocks only in the transport's `recv_timeout` until the next frame or its absolute deadline
//! (the frame is handed to it directly by the sender's wake-up, with no thread in between),
//! sends with the non-blocking `try_send`, and hands rows and telemetry on with
//! `try_send`/`try_lock` (a full queue drops the row, counted, never a cycle). The fallback
//! deadline holds whatever arrives: past it, the frames queued before it are read and the
//! cycle runs, however many frames of other ids keep coming. Every way the loop ends
//! (duration, SIGINT/SIGTERM, a closed bus, a panic) writes zero torque + disabled motors +
//! GW_STATE through the [`TorqueOffGate`], so those frames are on the bus before the thread
//! returns; a stalled loop gets them from the watchdog ([`crate::torque_off`]).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use wipcar_dbc::CanFrame;
use wipcar_drivers::{CanBus, IdFilter, RxFrame, SharedClock};

use crate::config::RealtimeConfig;
use crate::control_cycle::ControlCore;
use crate::inbox::Inbox;
use crate::supervisor::{Refusal, Request, SupState};
use crate::torque_off::{LoopWatchdog, TorqueOffGate, Trip, spawn_loop_watchdog};

/// What reaches the control thread from outside (signals, MAVLink, the bus-state task).
#[derive(Debug)]
pub enum ControlEvent {
    /// A supervisor request; the verdict goes back on the channel when given.
    Request(
        Request,
        Option<tokio::sync::oneshot::Sender<Result<SupState, Refusal>>>,
    ),
}

/// Counters of the real-time plumbing.
#[derive(Debug, Default)]
pub struct ControlThreadCounters {
    /// Frames the transport dropped before the control thread read them (its receive queue
    /// was full), as it reported them.
    pub rx_overflows: AtomicU64,
    /// Deadline cycles that started more than one period late.
    pub late_cycles: AtomicU64,
}

impl ControlThreadCounters {
    /// The transport reported `dropped` frames lost to a full receive queue: counted, warned.
    fn overflowed(&self, dropped: u64) {
        self.rx_overflows.fetch_add(dropped, Ordering::Relaxed);
        tracing::warn!(dropped, "the bus's receive queue overflowed: frames lost");
    }
}

/// Options of the control thread.
pub struct ControlThreadOptions {
    /// Stop after this long on the clock (None: until `stop`).
    pub duration: Option<Duration>,
    /// Set to stop (checked at least every 10 ms).
    pub stop: Arc<AtomicBool>,
    /// Real-time scheduling of the thread.
    pub realtime: RealtimeConfig,
    /// The loop watchdog trips when no cycle completed for this long (`[control] watchdog_ms`).
    pub watchdog: Duration,
}

/// Restricts the bus to the core's ids (an unrelated flood never reaches the loop).
pub fn set_filters<B: CanBus>(bus: &B, core: &ControlCore) -> Result<(), wipcar_drivers::Error> {
    set_filters_with(bus, core, &[])
}

/// [`set_filters`] with `more` ids accepted too (the bus clock's SIM_CLOCK).
pub fn set_filters_with<B: CanBus>(
    bus: &B,
    core: &ControlCore,
    more: &[wipcar_dbc::CanId],
) -> Result<(), wipcar_drivers::Error> {
    let filters: Vec<IdFilter> = core
        .rx_ids()
        .iter()
        .chain(more)
        .map(|id| IdFilter::exact(*id))
        .collect();
    bus.set_filters(&filters)
}

/// What the control thread returns when it ends (a panic is passed on to its join instead).
pub struct ControlThreadEnd {
    /// The core, after the run.
    pub core: ControlCore,
    /// CPU seconds the thread used.
    pub cpu_s: f64,
    /// Set when the loop watchdog fired: the loop stalled and the watchdog turned torque off.
    pub watchdog_tripped: bool,
}

/// Starts the control thread and its loop watchdog ([`crate::torque_off`]). `on_cycle` runs
/// after every cycle on that thread and must not block (use `try_send` / `try_lock`).
#[allow(clippy::too_many_arguments)]
pub fn spawn_control_thread<B: CanBus + 'static>(
    mut core: ControlCore,
    bus: Arc<B>,
    clock: SharedClock,
    mut inbox: Inbox,
    opts: ControlThreadOptions,
    counters: Arc<ControlThreadCounters>,
    mut on_cycle: Box<crate::control_cycle::SendCycleHook>,
) -> std::io::Result<JoinHandle<ControlThreadEnd>> {
    let gate = Arc::new(TorqueOffGate::new(core.outputs().clone()));
    let progress = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let watchdog = spawn_loop_watchdog(
        gate.clone(),
        bus.clone(),
        clock.clone(),
        LoopWatchdog {
            limit: opts.watchdog,
            progress: progress.clone(),
            done: done.clone(),
            stop: opts.stop.clone(),
            fifo_priority: opts.realtime.fifo_priority,
        },
    )?;
    install_panic_hook();
    let stop_watchdog = done.clone();
    let spawned = std::thread::Builder::new()
        .name("wipcar-control".into())
        .spawn(move || {
            // A panic on this thread sends the torque-off frames from the panic hook, before
            // the hook prints (a backtrace takes tens of ms) and before the unwinding.
            let (pbus, pgate) = (bus.clone(), gate.clone());
            ON_PANIC.with(|f| {
                *f.borrow_mut() = Some(Box::new(move || {
                    pgate.trip(&*pbus, Trip::Panic);
                }));
            });
            for e in crate::os_tuning::setup_control_thread(&opts.realtime) {
                tracing::warn!(error = %e, "real-time set-up of the control thread: refused, going on without it");
            }
            let period = core.period();
            let start = clock.now();
            let end = opts.duration.map(|d| start + d);
            core.start(start);
            let (tx_bus, tx_gate) = (bus.clone(), gate.clone());
            let mut sink = move |f: CanFrame| tx_gate.send(&*tx_bus, f);
            let mut cycle = |core: &mut ControlCore,
                             now: Duration,
                             trigger: Option<Duration>,
                             sink: &mut dyn FnMut(CanFrame) -> bool| {
                // The controller's state every cycle (a non-blocking read of the latest the
                // transport knows): bus-off is a fault in the same cycle.
                core.set_bus_state(bus.state(), now);
                let report = core.cycle(now, trigger, sink);
                on_cycle(core, &report);
                progress.fetch_add(1, Ordering::Release);
            };
            // A frame read while draining for a deadline that came after it: handled next.
            let mut held: Option<RxFrame> = None;
            // A panic anywhere in the loop (the core, the controller, `on_cycle`) still ends
            // with the torque-off frames below; the panic is passed on after them, so the
            // thread's join reports it.
            let ran = catch_unwind(AssertUnwindSafe(|| {
                if let Err(e) = catch_up(&*bus, &mut core, start, &mut held, &counters) {
                    tracing::error!(error = %e, "bus receive failed: stopping");
                    return;
                }
                loop {
                    if opts.stop.load(Ordering::Relaxed) || gate.is_tripped() {
                        break;
                    }
                    let now = clock.now();
                    if end.is_some_and(|e| now >= e) {
                        break;
                    }
                    inbox.drain(&mut core, now);
                    let deadline = core.deadline().unwrap_or(now + period);
                    if !turn(
                        &*bus, &mut core, &clock, deadline, &mut held, &counters, &mut cycle, &mut sink,
                    ) {
                        break;
                    }
                }
            }));
            done.store(true, Ordering::Release);
            // Zero torque + motors disabled + GW_STATE, through the gate (after a watchdog
            // trip: again, with the next counters), waiting for room in the transmit queue: these
            // frames are on the bus (queued to the transport) before the thread returns.
            let why = if ran.is_err() { Trip::Panic } else { Trip::Shutdown };
            let now = clock.now();
            let watchdog_fired = gate.is_tripped();
            if ran.is_err() || watchdog_fired {
                // The gateway's own failure, in the core's record too (summary, logs).
                core.internal_fault(now);
            }
            core.shutdown(now);
            let sent = gate.trip(&*bus, why);
            let watchdog_tripped = watchdog.join().unwrap_or(false);
            if let Err(panic) = ran {
                tracing::error!(frames = sent, "the control loop panicked: torque zero, motors disabled sent (fault INTERNAL)");
                std::panic::resume_unwind(panic);
            }
            tracing::info!(frames = sent, "control thread stopped: torque zero, motors disabled");
            ControlThreadEnd {
                core,
                cpu_s: own_cpu_seconds(),
                watchdog_tripped,
            }
        });
    if spawned.is_err() {
        // No loop to watch: the watchdog ends without judging.
        stop_watchdog.store(true, Ordering::Release);
    }
    spawned
}

thread_local! {
    /// What a panic on this thread does first (the control thread: torque off).
    static ON_PANIC: std::cell::RefCell<Option<Box<dyn Fn()>>> =
        const { std::cell::RefCell::new(None) };
}

/// Installs (once per process) a panic hook that runs the panicking thread's [`ON_PANIC`]
/// before the hook that was there (which prints the message and backtrace).
fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let _ = ON_PANIC.try_with(|f| {
                if let Ok(f) = f.try_borrow()
                    && let Some(f) = f.as_ref()
                {
                    f();
                }
            });
            previous(info);
        }));
    });
}

/// One turn of the loop: the next frame (a held one first) or, by `deadline`, none; then the
/// cycle it calls for, if any. False when the loop must stop (the bus failed).
#[allow(clippy::too_many_arguments)]
fn turn<B: CanBus + ?Sized>(
    bus: &B,
    core: &mut ControlCore,
    clock: &SharedClock,
    deadline: Duration,
    held: &mut Option<RxFrame>,
    counters: &ControlThreadCounters,
    cycle: &mut impl FnMut(
        &mut ControlCore,
        Duration,
        Option<Duration>,
        &mut dyn FnMut(CanFrame) -> bool,
    ),
    sink: &mut dyn FnMut(CanFrame) -> bool,
) -> bool {
    let period = core.period();
    let next = match held.take() {
        Some(rx) => Ok(Some(rx)),
        None => {
            let wait = deadline
                .saturating_sub(clock.now())
                .min(Duration::from_millis(10));
            bus.recv_timeout(wait)
        }
    };
    match next {
        Ok(Some(rx)) => {
            if core.on_frame(&rx.frame, rx.timestamp) {
                cycle(core, clock.now(), Some(rx.timestamp), sink);
                return true;
            }
            let now = clock.now();
            if now < deadline {
                return true;
            }
            // The deadline passed while frames of other ids kept coming (a flood must not
            // starve the fallback cycle). What was queued before the deadline is read first (an
            // IMU frame that came in time behind the flood keeps its node fresh and runs its own
            // cycle); the first frame stamped after it waits for after the deadline's cycle.
            match drain_until(bus, core, clock, deadline, held, counters) {
                Ok(Some(trigger)) => cycle(core, clock.now(), Some(trigger), sink),
                Ok(None) => deadline_cycle(core, now, deadline, period, counters, cycle, sink),
                Err(e) => {
                    tracing::error!(error = %e, "bus receive failed: stopping");
                    return false;
                }
            }
        }
        Ok(None) => {
            let now = clock.now();
            if now >= deadline {
                deadline_cycle(core, now, deadline, period, counters, cycle, sink);
            }
        }
        Err(wipcar_drivers::Error::RxOverflow { dropped }) => counters.overflowed(dropped),
        Err(e) => {
            tracing::error!(error = %e, "bus receive failed: stopping");
            return false;
        }
    }
    true
}

/// Reads the frames already queued that arrived by `deadline`, feeding each to the core, until
/// one asks for a cycle (its arrival time is returned) or the queue is empty. The first frame
/// that arrived after the deadline goes to `held`. Bounded: every frame it reads arrived before
/// the deadline, and a backlog that takes it past a whole period after the deadline (a loop
/// that cannot keep up) is left for after the cycle, which then runs late but runs.
fn drain_until<B: CanBus + ?Sized>(
    bus: &B,
    core: &mut ControlCore,
    clock: &SharedClock,
    deadline: Duration,
    held: &mut Option<RxFrame>,
    counters: &ControlThreadCounters,
) -> Result<Option<Duration>, wipcar_drivers::Error> {
    let give_up = deadline + core.period();
    loop {
        if clock.now() > give_up {
            return Ok(None);
        }
        match bus.try_recv() {
            Ok(Some(rx)) if rx.timestamp <= deadline => {
                if core.on_frame(&rx.frame, rx.timestamp) {
                    return Ok(Some(rx.timestamp));
                }
            }
            Ok(Some(rx)) => {
                *held = Some(rx);
                return Ok(None);
            }
            Ok(None) => return Ok(None),
            Err(wipcar_drivers::Error::RxOverflow { dropped }) => counters.overflowed(dropped),
            Err(e) => return Err(e),
        }
    }
}

/// Feeds the core the frames queued before the loop started at `start` (the bus was open while
/// the service set up its threads), as inputs, without a cycle for each: they are their nodes'
/// latest values, but a cycle per stale IMU frame would run them back to back and count the
/// set-up as latency (the first cycles would overrun). A frame's arrival is
/// [`RxFrame::arrived`] (on SocketCAN, its read time less its wait in the kernel). The first
/// frame that arrived after `start` goes to `held`. Bounded: every frame it reads arrived
/// before `start`.
fn catch_up<B: CanBus + ?Sized>(
    bus: &B,
    core: &mut ControlCore,
    start: Duration,
    held: &mut Option<RxFrame>,
    counters: &ControlThreadCounters,
) -> Result<(), wipcar_drivers::Error> {
    loop {
        match bus.try_recv() {
            Ok(Some(rx)) if rx.arrived() <= start => {
                core.on_frame(&rx.frame, rx.timestamp);
            }
            Ok(Some(rx)) => {
                *held = Some(rx);
                return Ok(());
            }
            Ok(None) => return Ok(()),
            Err(wipcar_drivers::Error::RxOverflow { dropped }) => counters.overflowed(dropped),
            Err(e) => return Err(e),
        }
    }
}

/// The fallback cycle at `now` for `deadline` (counted late when over a period behind it).
fn deadline_cycle(
    core: &mut ControlCore,
    now: Duration,
    deadline: Duration,
    period: Duration,
    counters: &ControlThreadCounters,
    cycle: &mut impl FnMut(
        &mut ControlCore,
        Duration,
        Option<Duration>,
        &mut dyn FnMut(CanFrame) -> bool,
    ),
    sink: &mut dyn FnMut(CanFrame) -> bool,
) {
    if now.saturating_sub(deadline) > period {
        counters.late_cycles.fetch_add(1, Ordering::Relaxed);
        core.count_overrun();
    }
    cycle(core, now, None, sink);
}

/// CPU seconds (user + system) the calling thread has used, from /proc/thread-self/stat
/// (NaN where that is not available).
pub fn own_cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/thread-self/stat") else {
        return f64::NAN;
    };
    let Some((_, rest)) = stat.rsplit_once(')') else {
        return f64::NAN;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    if f.len() <= 12 {
        return f64::NAN;
    }
    let ticks: f64 = f[11].parse::<f64>().unwrap_or(0.0) + f[12].parse::<f64>().unwrap_or(0.0);
    ticks / 100.0
}

/// Applies one event from outside the loop (a ground-station request, whose verdict goes back
/// on its reply channel; the bus state; remote setpoints; a lost link) to the core at `now`.
pub fn apply_event(core: &mut ControlCore, now: Duration, x: ControlEvent) {
    match x {
        ControlEvent::Request(req, reply) => {
            let res = core.request(now, req);
            if let Some(r) = reply {
                let _ = r.send(res);
            }
        }
    }
}
