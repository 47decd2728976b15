//! The real-time driver: runs a [`Vehicle`] against the wall clock on any [`CanBus`]
//! (SocketCAN, socketcand TCP, in-process).
//!
//! The timing loop runs on its own blocking thread (`tokio::task::spawn_blocking`): it sleeps
//! to just before the next due frame and spins the last few tens of microseconds, so frames
//! leave at their slot times with the accuracy of the OS's sleep, not that of tokio's
//! millisecond timer wheel. Each wake-up reads every frame the bus has received (commands act
//! from their receive timestamps), advances the vehicle to now and sends what is due. Sends
//! use `try_send` and fall back to the async `send` (through the runtime handle) when a
//! transport's queue is full, so no frame is dropped here.
//!
//! Time zero of the vehicle is the start of [`run`]; receive timestamps of the bus's clock are
//! mapped onto it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use wipcar_drivers::{CanBus, Clock, Error as BusError, SharedClock};

use crate::error::DriverError;
use crate::truth::TruthWriter;
use crate::vehicle::{EmittedFrame, Vehicle};

/// The real-time driver's error (both drivers share [`DriverError`]).
pub type RealtimeError = DriverError;

/// Options of a real-time run.
#[derive(Debug, Clone)]
pub struct RealtimeOptions {
    /// Stop at this scenario time (None: run until `stop` is set). Time on the stand
    /// ([`crate::vehicle::VehicleOptions::hold_until_enabled`]) does not count, but a vehicle
    /// still on its stand after this long (nobody enabled a motor) stops too.
    pub duration: Option<Duration>,
    /// Set to stop the run (checked at every wake-up, at least every `max_sleep`).
    pub stop: Arc<AtomicBool>,
    /// How long before a due time the thread stops sleeping and spins (default 80 us).
    pub spin: Duration,
    /// Longest sleep, so that a stop request is seen promptly (default 10 ms).
    pub max_sleep: Duration,
    /// SCHED_FIFO priority (1..=99) for the timing thread, best effort: when the OS refuses
    /// (no CAP_SYS_NICE), the run goes on with normal scheduling and says so in the log.
    /// Default None (normal scheduling). On a loaded machine this is what keeps the frames on
    /// their slots: the thread sleeps most of the time, so it takes little from others.
    pub fifo_priority: Option<u8>,
    /// Pin the timing thread to this CPU, best effort like `fifo_priority` (default None).
    pub cpu: Option<usize>,
}

impl Default for RealtimeOptions {
    fn default() -> Self {
        RealtimeOptions {
            duration: None,
            stop: Arc::new(AtomicBool::new(false)),
            spin: Duration::from_micros(80),
            max_sleep: Duration::from_millis(10),
            fifo_priority: None,
            cpu: None,
        }
    }
}

/// What a real-time run did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RealtimeReport {
    /// Vehicle time at the end.
    pub end: Duration,
    /// Frames sent.
    pub frames_tx: u64,
    /// Frames received (all ids).
    pub frames_rx: u64,
    /// Frames lost by the bus handle before they were read.
    pub frames_lost: u64,
    /// Largest lateness of a frame behind its due time, us.
    pub max_late_us: f64,
    /// Frames sent more than 100 us late.
    pub late_frames: u64,
    /// Truth rows written.
    pub truth_rows: u64,
    /// Whether the timing thread ran with SCHED_FIFO.
    pub fifo: bool,
    /// The CPU the timing thread was pinned to (None: not asked, or refused).
    pub cpu: Option<usize>,
}

/// Runs `vehicle` on `bus` in real time until `options.duration` or `options.stop`.
/// `clock` is the clock the bus stamps received frames with. Must be called inside a tokio
/// runtime (the loop runs on a blocking thread of it). Returns the vehicle with the report.
pub async fn run<B: CanBus + 'static>(
    vehicle: Vehicle,
    bus: Arc<B>,
    clock: SharedClock,
    truth: Option<TruthWriter<Box<dyn std::io::Write + Send>>>,
    options: RealtimeOptions,
) -> Result<(Vehicle, RealtimeReport), RealtimeError> {
    let handle = tokio::runtime::Handle::current();
    tokio::task::spawn_blocking(move || run_blocking(vehicle, bus, clock, truth, options, handle))
        .await
        .map_err(|e| DriverError::Thread(e.to_string()))?
}

fn run_blocking<B: CanBus>(
    mut vehicle: Vehicle,
    bus: Arc<B>,
    clock: SharedClock,
    mut truth: Option<TruthWriter<Box<dyn std::io::Write + Send>>>,
    options: RealtimeOptions,
    handle: tokio::runtime::Handle,
) -> Result<(Vehicle, RealtimeReport), RealtimeError> {
    let mut report = RealtimeReport::default();
    set_up_thread(&options, &mut report);
    let start = Instant::now();
    let clock0 = clock.now();
    let mut out: Vec<EmittedFrame> = Vec::with_capacity(16);
    let mut burst: Vec<wipcar_dbc::CanFrame> = Vec::with_capacity(16);
    let end = options.duration;
    loop {
        if options.stop.load(Ordering::Relaxed) {
            break;
        }
        let due = vehicle.next_due();
        // Scenario time past the end, or still on the stand after a whole run's length (the
        // peer never enabled a motor): done.
        if end.is_some_and(|e| vehicle.scenario_time_at(due) > e || (vehicle.is_held() && due > e))
        {
            break;
        }
        // Sleep (bounded, so stop requests are seen), then spin to the due time.
        let now = start.elapsed();
        if due > now + options.spin {
            std::thread::sleep((due - now - options.spin).min(options.max_sleep));
            continue;
        }
        while start.elapsed() < due {
            std::hint::spin_loop();
        }
        // Commands first, stamped on the vehicle's time base.
        receive_commands(&*bus, &mut vehicle, clock0, &mut report)?;
        out.clear();
        let now = start.elapsed();
        vehicle.advance_to(now, &mut out)?;
        // The slot's frames leave as one burst (a receiver wakes once for them, as for frames
        // that arrive back to back on a bus, and does not preempt this thread in mid-slot).
        burst.clear();
        for f in &out {
            let late = now.saturating_sub(f.at).as_secs_f64() * 1e6;
            report.max_late_us = report.max_late_us.max(late);
            if late > 100.0 {
                report.late_frames += 1;
            }
            burst.push(f.frame);
        }
        if let Err((sent, e)) = bus.try_send_burst(&burst) {
            match e {
                BusError::TxQueueFull => {
                    for f in &burst[sent..] {
                        handle.block_on(bus.send(*f))?;
                    }
                }
                e => return Err(e.into()),
            }
        }
        report.frames_tx += burst.len() as u64;
        if let Some(w) = &mut truth
            && !out.is_empty()
        {
            w.write(&vehicle.truth())?;
        }
    }
    if let Some(w) = &mut truth {
        w.flush()?;
        report.truth_rows = w.rows();
    }
    report.end = vehicle.time();
    Ok((vehicle, report))
}

/// Timer slack, CPU pin and SCHED_FIFO for the timing thread, as `options` ask, best effort:
/// a send slot must be woken on time (the default 50 us timer slack would make every sleep
/// late). What took effect goes into `report`.
fn set_up_thread(options: &RealtimeOptions, report: &mut RealtimeReport) {
    let setup = wipcar_drivers::rt::setup_realtime_thread(
        options.cpu,
        options.fifo_priority.map(|p| p.clamp(1, 99)),
    );
    if let Err(e) = setup.slack {
        tracing::debug!(%e, "sim-ecu timing thread keeps the default timer slack");
    }
    match setup.pin {
        Some((cpu, Ok(()))) => {
            report.cpu = Some(cpu);
            tracing::info!(cpu, "sim-ecu timing thread pinned");
        }
        Some((cpu, Err(e))) => tracing::warn!(cpu, %e, "sim-ecu timing thread: pinning refused"),
        None => {}
    }
    match setup.fifo {
        Some((prio, Ok(()))) => {
            report.fifo = true;
            tracing::info!(prio, "sim-ecu timing thread: SCHED_FIFO");
        }
        Some((prio, Err(e))) => {
            tracing::warn!(prio, %e, "sim-ecu timing thread: SCHED_FIFO refused, normal scheduling")
        }
        None => {}
    }
}

/// Every frame the bus has received, into the vehicle, stamped on its time base (bus time
/// minus `clock0`).
fn receive_commands<B: CanBus>(
    bus: &B,
    vehicle: &mut Vehicle,
    clock0: Duration,
    report: &mut RealtimeReport,
) -> Result<(), RealtimeError> {
    loop {
        match bus.try_recv() {
            Ok(Some(rx)) => {
                report.frames_rx += 1;
                vehicle.receive(&rx.frame, rx.timestamp.saturating_sub(clock0));
            }
            Ok(None) => break,
            Err(BusError::RxOverflow { dropped }) => {
                report.frames_lost += dropped;
                tracing::warn!(dropped, "sim-ecu: bus handle lost frames");
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok(())
}
