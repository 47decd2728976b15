//! The gateway running live on a bus, on the monotonic clock: the control thread
//! ([`crate::control_thread`]) and what runs beside it: can.log from a second handle on the bus
//! ([`can_log`]), run.csv and the kept rows ([`row_writer`]), the MAVLink service
//! ([`mavlink_start`]), the terminal's status line and the systemd watchdog ([`monitor`]).
//!
//! `run` uses it on a vehicle; the lab's real-time demo and its bench use it on a simulated
//! vehicle. Nothing here knows which.

pub mod can_log;
pub mod mavlink_start;
pub mod monitor;
pub mod row_writer;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use wipcar_drivers::{Bus, OpenOptions, SharedClock};

use crate::config::{GatewayConfig, RealtimeConfig};
use crate::control_cycle::{ControlCore, CycleReport};
use crate::control_thread::{self, ControlThreadCounters, ControlThreadOptions};
use crate::record::CycleRow;
use crate::supervisor::SupState;
use crate::watchdog::Notifier;

pub use mavlink_start::MavlinkParts;
use monitor::{MonitorOptions, StatusSnapshot};
use row_writer::RowQueue;

/// A live run could not start or ended in an error.
#[derive(Debug, thiserror::Error)]
pub enum LiveRunError {
    /// A file or directory could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory (`log.dir` for the log directory).
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The bus could not be opened.
    #[error("bus.interface {addr}: {reason}")]
    Bus {
        /// The bus's address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// The MAVLink service could not start.
    #[error("telemetry.mavlink: {0}")]
    Mavlink(String),
    /// A thread or the tokio runtime could not start.
    #[error("cannot start the {what}: {source}")]
    Start {
        /// What.
        what: &'static str,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A thread panicked.
    #[error("{0} thread panicked")]
    Panicked(&'static str),
    /// The loop watchdog fired: no control cycle completed within `[control] watchdog_ms`.
    #[error(
        "the control loop stalled (no cycle within control.watchdog_ms = {} ms): the watchdog sent torque off (fault INTERNAL)",
        .0.as_secs_f64() * 1e3
    )]
    Stalled(Duration),
}

/// What a live run does beside the control loop.
pub struct LiveRun {
    /// Stop when the references' time reaches this (demo).
    pub duration_ref_s: Option<f64>,
    /// Stop after this long in any case (a demo whose vehicle never arms must end too).
    pub max_wall: Option<Duration>,
    /// The control thread's real-time scheduling.
    pub realtime: RealtimeConfig,
    /// The loop watchdog's limit (`[control] watchdog_ms`).
    pub watchdog: Duration,
    /// The configured control rate, Hz (sizes the kept rows, paces the progress bar).
    pub control_rate_hz: f64,
    /// Seconds between status lines on stderr (0: none).
    pub status_period: f64,
    /// A progress bar to this reference time, s, on a terminal (demo).
    pub progress_total: Option<f64>,
    /// systemd notifications (READY, WATCHDOG, STOPPING).
    pub notifier: Option<Notifier>,
    /// Where to write can.log.
    pub can_log: Option<PathBuf>,
    /// Keep the rows in memory (with the scenario's time) for the caller.
    pub keep_rows: bool,
    /// Where to write run.csv.
    pub csv: Option<PathBuf>,
    /// Where to open a second handle for can.log (SocketCAN, socketcand; inproc needs none).
    pub rec_addr: Option<String>,
    /// The MAVLink service's configuration and parameter table.
    pub mavlink: Option<MavlinkParts>,
    /// run.mcap and the live Foxglove server, fed from the control thread's hook (cycles) and
    /// the can.log recorder (frames) through a queue that never blocks either.
    pub mcap: Option<crate::run_mcap::RunMcap>,
}

/// What a live run leaves.
pub struct LiveOutcome {
    /// CPU seconds the control thread used.
    pub control_cpu_s: f64,
    /// The core, after the run.
    pub core: ControlCore,
    /// The rows, when kept.
    pub rows: Vec<CycleRow>,
    /// The supervisor's last state.
    pub final_state: SupState,
    /// The transport's and the control thread's counters.
    pub counters: Arc<ControlThreadCounters>,
    /// Rows the writer thread did not keep up with (dropped, counted).
    pub rows_dropped: u64,
    /// run.mcap's messages, and the items its queue dropped.
    pub mcap: Option<(crate::run_mcap::McapCounts, u64)>,
    /// can.log or run.mcap could not be written (the first such error): the caller writes its
    /// other outputs, then fails with it.
    pub output_error: Option<LiveRunError>,
}

/// The side recorders of a live run (the bus recorder for can.log and run.mcap's frames, and
/// run.mcap's thread), closed on whichever path the run ends: by [`SideRecorders::finish`] at
/// its end, and when dropped on a failure path (an early error, a control thread that
/// stalled or panicked): the bus recorder is stopped and given a moment to write its last
/// frames (the torque-off ones), then run.mcap is closed with what it has.
struct SideRecorders {
    stop: Arc<AtomicBool>,
    bus: Option<std::thread::JoinHandle<Option<LiveRunError>>>,
    mcap: Option<crate::run_mcap::LiveRecorder>,
}

/// How long a failure path waits for the bus recorder (it ends 30 ms after the stop).
const RECORDER_GRACE: Duration = Duration::from_millis(500);

impl SideRecorders {
    /// Stops and waits for the bus recorder, at most [`RECORDER_GRACE`] (a recorder held by
    /// whatever held the control thread is left behind); its can.log error.
    fn stop_bus(&mut self) -> Option<LiveRunError> {
        self.stop.store(true, Ordering::Relaxed);
        let h = self.bus.take()?;
        let t0 = std::time::Instant::now();
        while !h.is_finished() && t0.elapsed() < RECORDER_GRACE {
            std::thread::sleep(Duration::from_millis(5));
        }
        if !h.is_finished() {
            tracing::error!("the bus recorder did not end after the stop: left behind");
            return None;
        }
        h.join()
            .unwrap_or(Some(LiveRunError::Panicked("bus recorder")))
    }

    /// At the run's end: run.mcap's counts and the first write error (can.log's, then
    /// run.mcap's).
    fn finish(
        mut self,
    ) -> (
        Option<(crate::run_mcap::McapCounts, u64)>,
        Option<LiveRunError>,
    ) {
        let can_log = self.stop_bus();
        match finish_mcap(self.mcap.take()) {
            Ok(m) => (m, can_log),
            Err(e) => (None, can_log.or(Some(e))),
        }
    }
}

impl Drop for SideRecorders {
    fn drop(&mut self) {
        if let Some(e) = self.stop_bus() {
            tracing::error!("{e}");
        }
        if let Err(e) = finish_mcap(self.mcap.take()) {
            tracing::error!("{e}");
        }
    }
}

/// The bus recorder, for can.log or run.mcap or both, when either is asked for.
fn spawn_can_log(
    rt: &tokio::runtime::Runtime,
    o: &LiveRun,
    bus: &Bus,
    clock: &SharedClock,
    stop: &Arc<AtomicBool>,
    mcap: Option<&crate::run_mcap::LiveRecorder>,
) -> Result<Option<std::thread::JoinHandle<Option<LiveRunError>>>, LiveRunError> {
    let q = mcap.map(|m| m.frames.clone());
    can_log::spawn(
        rt,
        o.can_log.as_deref(),
        bus,
        o.rec_addr.as_deref(),
        clock,
        stop.clone(),
        q,
    )
}

/// run.mcap's thread, when asked for.
fn start_mcap(
    m: Option<crate::run_mcap::RunMcap>,
    run_clock: Arc<AtomicU64>,
) -> Result<Option<crate::run_mcap::LiveRecorder>, LiveRunError> {
    m.map(|m| crate::run_mcap::LiveRecorder::spawn_with_clock(m, run_clock))
        .transpose()
        .map_err(|source| LiveRunError::Start {
            what: "run.mcap thread",
            source,
        })
}

/// Closes run.mcap (once the control thread's hook and can.log's recorder are gone with their
/// threads, the queue's last sender is the recorder's own); its counts and the items its queue
/// dropped (logged when any).
fn finish_mcap(
    m: Option<crate::run_mcap::LiveRecorder>,
) -> Result<Option<(crate::run_mcap::McapCounts, u64)>, LiveRunError> {
    let Some(m) = m else { return Ok(None) };
    let (counts, dropped) = m.finish().map_err(|source| LiveRunError::Io {
        path: crate::run_mcap::FILE_NAME.into(),
        source,
    })?;
    if dropped > 0 {
        tracing::warn!(dropped, "run.mcap: items dropped (its queue was full)");
    }
    Ok(Some((counts, dropped)))
}

/// run.mcap's recorder, and the tap that takes the MAVLink service's packets to its /mavlink
/// channels when both run, stamped with the run's clock as the control thread publishes it
/// (the clock of /log).
fn mcap_with_packets(
    o: &mut LiveRun,
) -> Result<
    (
        Option<crate::run_mcap::LiveRecorder>,
        Option<crate::mavlink::packet_tap::PacketTap>,
    ),
    LiveRunError,
> {
    let run_clock = Arc::new(AtomicU64::new(0));
    let mut m = o.mcap.take();
    let packets = match (m.as_mut(), o.mavlink.is_some()) {
        (Some(m), true) => {
            let (tap, feed) = crate::mavlink::packet_tap::live(run_clock.clone());
            m.set_mavlink(feed);
            Some(tap)
        }
        _ => None,
    };
    Ok((start_mcap(m, run_clock)?, packets))
}

/// What the control thread runs after each cycle: counts it, feeds the MAVLink publisher, the
/// row queue and run.mcap's queue (none of which blocks), keeps the status line's snapshot
/// (when its lock is free) and sets `stop` once the reference time reaches `duration_ref`.
fn cycle_hook(
    (cycles, last_state, stop): (
        Arc<AtomicU64>,
        Arc<std::sync::Mutex<StatusSnapshot>>,
        Arc<AtomicBool>,
    ),
    mut publisher: Option<crate::telemetry_tap::Publisher>,
    queue: RowQueue,
    mcap_tap: crate::run_mcap::CycleTap,
    duration_ref: Option<f64>,
) -> Box<crate::control_cycle::SendCycleHook> {
    Box::new(move |core: &mut ControlCore, r: &CycleReport| {
        cycles.fetch_add(1, Ordering::Relaxed);
        if let Some(p) = publisher.as_mut() {
            p.cycle(core, r);
        }
        queue.push(r);
        mcap_tap.cycle(r);
        if let Ok(mut g) = last_state.try_lock() {
            let ic = core.input_counters();
            *g = StatusSnapshot::of(r, core.timing().rate_hz(), ic.e2e_errors + ic.decode_errors);
        }
        if duration_ref.is_some_and(|d| r.ref_t >= d) {
            stop.store(true, Ordering::Relaxed);
        }
    })
}

/// Runs `core` on `bus` until `stop` is set (signals, the demo's duration) or the control
/// thread ends, with the side threads `o` asks for.
pub fn run_live(
    rt: &tokio::runtime::Runtime,
    core: ControlCore,
    bus: Arc<Bus>,
    clock: SharedClock,
    stop: Arc<AtomicBool>,
    mut o: LiveRun,
) -> Result<LiveOutcome, LiveRunError> {
    let counters = Arc::new(ControlThreadCounters::default());
    let (etx, erx) = crate::inbox::inbox(64);
    let _guard = rt.enter();
    // The helper threads started here (can.log, run.mcap, run.csv) start off the control
    // thread's CPU when it is pinned (`[realtime] cpu`): their formatting and compression do not
    // compete with the loop for it. The control thread pins itself once it runs.
    let off_cpu = keep_helpers_off(&o.realtime);
    let (mcap, packets) = mcap_with_packets(&mut o)?;
    let mut side = SideRecorders {
        stop: stop.clone(),
        bus: None,
        mcap,
    };
    side.bus = spawn_can_log(rt, &o, &bus, &clock, &stop, side.mcap.as_ref())?;
    let mcap_tap = crate::run_mcap::CycleTap::of(side.mcap.as_ref());
    let (queue, rows_rx) = RowQueue::new();
    let dropped = queue.dropped();
    let (publisher, service) = mavlink_start::start(rt, o.mavlink.take(), etx.clone(), packets)?;
    let cycles = Arc::new(AtomicU64::new(0));
    let last_state = Arc::new(std::sync::Mutex::new(StatusSnapshot::INIT));
    let on_cycle = cycle_hook(
        (cycles.clone(), last_state.clone(), stop.clone()),
        publisher,
        queue,
        mcap_tap,
        o.duration_ref_s,
    );
    let rows_hint = o
        .duration_ref_s
        .map_or(0, |d| ((d + 2.0) * o.control_rate_hz).ceil() as usize);
    let writer = row_writer::spawn(rows_rx, o.csv.clone(), o.keep_rows, rows_hint)?;
    drop(off_cpu);
    let control = control_thread::spawn_control_thread(
        core,
        bus.clone(),
        clock.clone(),
        erx,
        ControlThreadOptions {
            duration: o.max_wall,
            stop: stop.clone(),
            realtime: o.realtime,
            watchdog: o.watchdog,
        },
        counters.clone(),
        on_cycle,
    )
    .map_err(|source| LiveRunError::Start {
        what: "control thread",
        source,
    })?;
    watch_until_ended(
        &control,
        &stop,
        &cycles,
        &last_state,
        &MonitorOptions::of(&o),
    );
    if !control.is_finished() {
        tracing::error!(
            "the control thread did not end {} s after the stop: left behind (its torque-off gate is closed)",
            STOP_GRACE.as_secs()
        );
        // `side`, dropped, closes run.mcap with what came before (the thread left behind
        // holds a sender: the recorder is told to close rather than waited for).
        return Err(LiveRunError::Stalled(o.watchdog));
    }
    let joined = control.join();
    // Stop the side threads (can.log, the writer) whatever the join says, so can.log keeps
    // the torque-off frames even after a panic of the loop (`side`, dropped, waits for them).
    stop.store(true, Ordering::Relaxed);
    let Ok(end) = joined else {
        return Err(LiveRunError::Panicked("control"));
    };
    let (core, control_cpu_s, stalled) = (end.core, end.cpu_s, end.watchdog_tripped);
    stop.store(true, Ordering::Relaxed);
    let final_state = last_state.lock().map(|g| g.state).unwrap_or(SupState::Init);
    let rows = writer
        .join()
        .map_err(|_| LiveRunError::Panicked("row writer"))??;
    rt.block_on(async {
        if let Some(svc) = service {
            svc.shutdown().await;
        }
    });
    let (mcap, output_error) = side.finish();
    if stalled {
        if let Some(e) = &output_error {
            tracing::error!("{e}");
        }
        return Err(LiveRunError::Stalled(o.watchdog));
    }
    Ok(LiveOutcome {
        control_cpu_s,
        core,
        rows,
        final_state,
        counters,
        rows_dropped: dropped.load(Ordering::Relaxed),
        mcap,
        output_error,
    })
}

/// The monitor (status line, progress bar, systemd watchdog) until the control thread ends, or
/// until it has not ended [`STOP_GRACE`] after the run was told to stop (a loop stuck for good,
/// whose watchdog has turned torque off and blocks its frames: that thread is then left to the
/// process's exit, never joined). A panic here stops the loop and waits for its torque-off.
fn watch_until_ended(
    control: &std::thread::JoinHandle<control_thread::ControlThreadEnd>,
    stop: &AtomicBool,
    cycles: &AtomicU64,
    last_state: &std::sync::Mutex<StatusSnapshot>,
    opts: &MonitorOptions,
) {
    let guard = StopOnUnwind {
        stop,
        finished: &|| control.is_finished(),
    };
    let stop_seen = std::cell::Cell::new(None::<std::time::Instant>);
    let given_up = || {
        stop.load(Ordering::Acquire)
            && stop_seen
                .get()
                .get_or_insert_with(|| {
                    let t = std::time::Instant::now();
                    stop_seen.set(Some(t));
                    t
                })
                .elapsed()
                >= STOP_GRACE
    };
    monitor::watch(
        || control.is_finished() || given_up(),
        cycles,
        last_state,
        opts,
    );
    drop(guard);
}

/// How long after the stop the control thread may take to end before the run gives up on it.
const STOP_GRACE: Duration = Duration::from_secs(2);

/// While the control thread runs, a panic on this thread (the monitor's) must not end the
/// process before the loop's torque-off: the guard's drop, during the unwinding, stops the loop
/// and waits (at most a second) for the control thread to end, which sends the frames.
struct StopOnUnwind<'a> {
    stop: &'a AtomicBool,
    finished: &'a dyn Fn() -> bool,
}

impl Drop for StopOnUnwind<'_> {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            return;
        }
        self.stop.store(true, Ordering::Release);
        let t0 = std::time::Instant::now();
        while !(self.finished)() && t0.elapsed() < Duration::from_secs(1) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Opens the bus at `addr` on the runtime `rt`, timestamps from `clock`.
pub fn open_bus(
    rt: &tokio::runtime::Runtime,
    addr: &str,
    clock: SharedClock,
) -> Result<Bus, LiveRunError> {
    let opts = OpenOptions {
        clock,
        ..OpenOptions::default()
    };
    rt.block_on(Bus::open(addr, &opts))
        .map_err(|e| LiveRunError::Bus {
            addr: addr.to_string(),
            reason: e.to_string(),
        })
}

/// Sets `stop` on SIGINT, SIGTERM, SIGHUP or SIGQUIT (the control thread then stops with torque
/// off).
pub fn stop_on_signal(rt: &tokio::runtime::Runtime, stop: Arc<AtomicBool>) {
    use tokio::signal::unix::{SignalKind, signal};
    // SIGHUP (a closed terminal or ssh session) and SIGQUIT would otherwise end the process by
    // their default action, with no torque-off frames: they stop the run like SIGTERM. Each is
    // handled by a task of its own, so one that cannot be registered leaves the others working.
    let _guard = rt.enter();
    for (kind, name) in [
        (SignalKind::interrupt(), "SIGINT"),
        (SignalKind::terminate(), "SIGTERM"),
        (SignalKind::hangup(), "SIGHUP"),
        (SignalKind::quit(), "SIGQUIT"),
    ] {
        match signal(kind) {
            Ok(mut s) => {
                let stop = stop.clone();
                rt.spawn(async move {
                    if s.recv().await.is_some() {
                        tracing::warn!("{name}: stopping (torque off)");
                        stop.store(true, Ordering::Relaxed);
                    }
                });
            }
            Err(e) => tracing::error!(error = %e, signal = name, "cannot handle the signal"),
        }
    }
}

/// Keeps the calling thread, and the threads it spawns while the guard lives, off the control
/// thread's CPU when `[realtime] cpu` pins it (a refusal is logged; the run goes on).
pub fn keep_helpers_off(rt: &RealtimeConfig) -> Option<wipcar_drivers::rt::OffCpu> {
    let cpu = rt.cpu?;
    match wipcar_drivers::rt::keep_off_cpu(cpu) {
        Ok(g) => {
            if g.active() {
                tracing::info!(cpu, "recorder threads start off the control thread's CPU");
            }
            Some(g)
        }
        Err(e) => {
            tracing::warn!(cpu, error = %e, "recorder threads may share the control thread's CPU");
            None
        }
    }
}

/// The gateway's tokio runtime: one I/O worker named `name`, at SCHED_FIFO one below the control
/// thread when `[realtime] fifo_priority` is set (best effort).
pub fn io_runtime(
    rt: &RealtimeConfig,
    name: &str,
) -> Result<tokio::runtime::Runtime, LiveRunError> {
    let prio = rt.fifo_priority.map(|p| p.saturating_sub(1).max(1));
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name(name)
        .on_thread_start(move || {
            if let Some(p) = prio
                && let Err(e) = wipcar_drivers::rt::set_fifo(p)
            {
                tracing::debug!(error = %e, "I/O thread stays at normal priority");
            }
        })
        .enable_all()
        .build()
        .map_err(|source| LiveRunError::Start {
            what: "tokio runtime",
            source,
        })
}

/// A live run's common start: the I/O runtime, the monotonic clock and the stop flag set by
/// SIGINT/SIGTERM.
pub fn start(cfg: &GatewayConfig) -> Result<LiveStart, LiveRunError> {
    let rt = io_runtime(&cfg.realtime, "gw-io")?;
    let clock: SharedClock = Arc::new(wipcar_drivers::MonotonicClock::new());
    let stop = Arc::new(AtomicBool::new(false));
    stop_on_signal(&rt, stop.clone());
    Ok(LiveStart { rt, clock, stop })
}

/// See [`start`].
pub struct LiveStart {
    /// The I/O runtime ("gw-io" threads).
    pub rt: tokio::runtime::Runtime,
    /// The monotonic clock.
    pub clock: SharedClock,
    /// Set to stop the run.
    pub stop: Arc<AtomicBool>,
}
