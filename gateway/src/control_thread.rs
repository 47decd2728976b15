//! The control thread: the control cycle on a dedicated thread that reads the bus itself; the other bus
//! work (bus state, MAVLink, logging) in tokio tasks and threads beside it.
//!
//! ```text
//!  control thread: bus.recv_timeout(until deadline) ──▶ core.on_frame / core.cycle
//!                  bus.try_send(wheel L, wheel R, GW_STATE)
//!                  on_cycle: try_send rows, try_lock telemetry
//!  tokio: state task ── bus-off ──▶ ext channel ──▶ control thread (try_recv each turn)
//! ```
//! The control thread never awaits anything and never waits for a lock held by slow work: it
//! blocks only in the transport's `recv_timeout` until the next frame or its absolute deadline
//! (the frame is handed to it directly by the sender's wake-up, with no thread in between),
//! sends with the non-blocking `try_send`, and hands rows and telemetry on with
//! `try_send`/`try_lock` (a full queue drops the row, counted, never a cycle). At the end
//! (duration, SIGINT/SIGTERM, a closed bus) it writes zero torque + disabled motors +
//! GW_STATE(ESTOP) with the blocking `send`, so those frames are on the bus before the process
//! exits.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::thread::JoinHandle;
use std::time::Duration;

use wipcar_dbc::CanFrame;
use wipcar_drivers::{BusState, CanBus, IdFilter, SharedClock};

use crate::config::RealtimeConfig;
use crate::control_cycle::{ControlCore, RemoteDrive};
use crate::supervisor::{Refusal, Request, SupState};

/// What reaches the control thread from outside (signals, MAVLink, the bus-state task).
#[derive(Debug)]
pub enum ControlEvent {
    /// A supervisor request; the verdict goes back on the channel when given.
    Request(
        Request,
        Option<tokio::sync::oneshot::Sender<Result<SupState, Refusal>>>,
    ),
    /// The bus went bus-off or recovered.
    BusOff(bool),
    /// A remote-driving setpoint, or its release.
    Remote(Option<RemoteDrive>),
    /// The ground link was lost / regained.
    LinkLost(bool),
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

/// Options of the control thread.
pub struct ControlThreadOptions {
    /// Stop after this long on the clock (None: until `stop`).
    pub duration: Option<Duration>,
    /// Set to stop (checked at least every 10 ms).
    pub stop: Arc<AtomicBool>,
    /// Real-time scheduling of the thread.
    pub realtime: RealtimeConfig,
    /// Tokio handle for the final blocking sends.
    pub handle: tokio::runtime::Handle,
}

/// Starts the bus-state watcher: reports bus-off to the control thread (every 20 ms).
pub fn spawn_state_task<B: CanBus + 'static>(
    bus: Arc<B>,
    ext: SyncSender<ControlEvent>,
    stop: Arc<AtomicBool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut off = false;
        while !stop.load(Ordering::Relaxed) {
            let now_off = bus.state() == BusState::BusOff;
            if now_off != off {
                off = now_off;
                if off {
                    tracing::error!("CAN bus is bus-off: torque off (fault BUS_OFF)");
                } else {
                    tracing::warn!("CAN bus recovered from bus-off");
                }
                let _ = ext.try_send(ControlEvent::BusOff(off));
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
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

/// Starts the control thread. `on_cycle` runs after every cycle on that thread and must not
/// block (use `try_send` / `try_lock`). Returns the core and the thread's CPU seconds when it
/// ends.
#[allow(clippy::too_many_arguments)]
pub fn spawn_control_thread<B: CanBus + 'static>(
    mut core: ControlCore,
    bus: Arc<B>,
    clock: SharedClock,
    ext: Receiver<ControlEvent>,
    opts: ControlThreadOptions,
    counters: Arc<ControlThreadCounters>,
    mut on_cycle: Box<crate::control_cycle::SendCycleHook>,
) -> std::io::Result<JoinHandle<(ControlCore, f64)>> {
    std::thread::Builder::new()
        .name("wipcar-control".into())
        .spawn(move || {
            for e in crate::os_tuning::setup_control_thread(&opts.realtime) {
                tracing::warn!(error = %e, "real-time set-up of the control thread: refused, going on without it");
            }
            let period = core.period();
            let start = clock.now();
            let end = opts.duration.map(|d| start + d);
            core.start(start);
            let tx_bus = bus.clone();
            let mut sink = move |f: CanFrame| tx_bus.try_send(f).is_ok();
            // A panic anywhere in the loop (the core, the controller, `on_cycle`) still ends
            // with the torque-off frames below; the panic is passed on after them, so the
            // thread's join reports it.
            let ran = catch_unwind(AssertUnwindSafe(|| loop {
                if opts.stop.load(Ordering::Relaxed) {
                    break;
                }
                let now = clock.now();
                if end.is_some_and(|e| now >= e) {
                    break;
                }
                while let Ok(x) = ext.try_recv() {
                    apply_event(&mut core, now, x);
                }
                let deadline = core.deadline().unwrap_or(now + period);
                let wait = deadline.saturating_sub(now).min(Duration::from_millis(10));
                match bus.recv_timeout(wait) {
                    Ok(Some(rx)) => {
                        if core.on_frame(&rx.frame, rx.timestamp) {
                            let now = clock.now();
                            let report = core.cycle(now, Some(rx.timestamp), &mut sink);
                            on_cycle(&mut core, &report);
                        }
                    }
                    Ok(None) => {
                        let now = clock.now();
                        if now >= deadline {
                            if now.saturating_sub(deadline) > period {
                                counters.late_cycles.fetch_add(1, Ordering::Relaxed);
                                core.count_overrun();
                            }
                            let report = core.cycle(now, None, &mut sink);
                            on_cycle(&mut core, &report);
                        }
                    }
                    Err(wipcar_drivers::Error::RxOverflow { dropped }) => {
                        counters.rx_overflows.fetch_add(dropped, Ordering::Relaxed);
                        tracing::warn!(dropped, "the bus's receive queue overflowed: frames lost");
                    }
                    Err(e) => {
                        tracing::error!(error = %e, "bus receive failed: stopping");
                        break;
                    }
                }
            }));
            // Zero torque + motors disabled + GW_STATE(ESTOP), with the blocking send: these
            // frames are on the bus (queued to the transport) before the thread returns.
            let handle = opts.handle.clone();
            let now = clock.now();
            let mut frames_out: Vec<CanFrame> = Vec::with_capacity(3);
            core.shutdown_frames(now, &mut |f| {
                frames_out.push(f);
                true
            });
            for f in frames_out {
                if let Err(e) = handle.block_on(bus.send(f)) {
                    tracing::error!(error = %e, "could not send a shutdown frame");
                }
            }
            if let Err(panic) = ran {
                tracing::error!("the control loop panicked: torque zero, motors disabled sent");
                std::panic::resume_unwind(panic);
            }
            tracing::info!("control thread stopped: torque zero, motors disabled");
            (core, own_cpu_seconds())
        })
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
        ControlEvent::BusOff(off) => core.set_bus_off(off),
        ControlEvent::Remote(sp) => core.set_remote(sp),
        ControlEvent::LinkLost(l) => core.set_link_lost(l),
    }
}
