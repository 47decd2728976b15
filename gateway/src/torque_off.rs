//! Torque off however the live control loop stops: the [`TorqueOffGate`] every frame of the
//! loop goes through, and the [`spawn_loop_watchdog`] thread that trips it when the loop stalls.
//!
//! ```text
//!  control thread ── cycle frames ──▶ gate.send ──▶ bus      (refused once the gate tripped)
//!        │ cycles completed (atomic)
//!        ▼
//!  watchdog thread: no cycle for `limit` ──▶ gate.trip(Watchdog): zero torque, MODE DISABLED,
//!                                            GW_STATE(FAULT, INTERNAL) ──▶ bus
//!  control thread end (stop, duration, error, panic) ──▶ gate.trip(...) ──▶ the same frames
//! ```
//!
//! The gate keeps a second set of encoders ([`Outputs`], cloned at start) and the last frame of
//! each message the loop sent, so the torque-off frames carry the next E2E counter of each
//! message: the motors' sequence check accepts them whoever sends them. Once tripped the gate
//! refuses every later frame of the loop, so a control thread that wakes up after its watchdog
//! fired cannot put torque back on the bus. The motors' own command watchdog (a motor that gets
//! no valid command for its timeout disables itself) stays the last line for what no thread of
//! this process can answer: SIGKILL, a kernel hang, power loss.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use wipcar_dbc::{CanFrame, CanId};
use wipcar_drivers::{CanBus, SharedClock};

use crate::outputs::{EncodeFailed, Outputs};
use crate::supervisor::{FaultCode, SupState};

/// Why the gate tripped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trip {
    /// The loop ended normally (duration, SIGINT/SIGTERM, a closed bus): GW_STATE(ESTOP).
    Shutdown,
    /// The loop panicked: GW_STATE(FAULT, INTERNAL).
    Panic,
    /// No cycle completed within the watchdog's limit: GW_STATE(FAULT, INTERNAL).
    Watchdog,
}

impl Trip {
    /// The state and fault code GW_STATE carries in the torque-off frames.
    pub fn state(self) -> (SupState, FaultCode) {
        match self {
            Trip::Shutdown => (SupState::EStop, FaultCode::EstopRequest),
            Trip::Panic | Trip::Watchdog => (SupState::Fault, FaultCode::Internal),
        }
    }
}

struct Gate {
    outputs: Outputs,
    ids: [CanId; 3],
    last: [Option<CanFrame>; 3],
    tripped: Option<Trip>,
}

/// The one way the live loop's frames reach the bus; see the module docs.
pub struct TorqueOffGate {
    inner: Mutex<Gate>,
    /// Set first thing by a trip, outside the lock: a send that was stuck holding the lock
    /// sees it when it returns, and the loop's later frames are refused.
    tripped: AtomicBool,
}

/// How long a torque-off frame may wait for room in the transmit queue (retried `try_send`s,
/// on this thread: no runtime, whose worker may be what stalled).
pub const SEND_TIMEOUT: Duration = Duration::from_millis(100);
/// How long a trip waits for the gate's lock (held only for one `try_send` of the loop).
pub const LOCK_WAIT: Duration = Duration::from_millis(5);

impl TorqueOffGate {
    /// A gate whose torque-off frames are built by `outputs` (a clone of the core's).
    pub fn new(outputs: Outputs) -> Self {
        let ids = outputs.ids();
        TorqueOffGate {
            inner: Mutex::new(Gate {
                outputs,
                ids,
                last: [None; 3],
                tripped: None,
            }),
            tripped: AtomicBool::new(false),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Gate> {
        // A panic while the lock was held (in a transport's try_send) must not stop the
        // torque-off: the gate's data stays consistent (a frame is recorded only once sent).
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The lock, waited for at most [`LOCK_WAIT`]: a trip never blocks for good on a thread
    /// stuck inside `send` (a transport's `try_send` that hangs), nor deadlocks when the panic
    /// hook runs on the thread that holds the lock (a panic inside `try_send`: the end of the
    /// control thread then trips the gate, after the unwinding released it).
    fn lock_within(&self) -> Option<MutexGuard<'_, Gate>> {
        let until = std::time::Instant::now() + LOCK_WAIT;
        loop {
            match self.inner.try_lock() {
                Ok(g) => return Some(g),
                Err(std::sync::TryLockError::Poisoned(p)) => return Some(p.into_inner()),
                Err(std::sync::TryLockError::WouldBlock) => {
                    if std::time::Instant::now() >= until {
                        return None;
                    }
                    std::thread::yield_now();
                }
            }
        }
    }

    /// The loop's send: `try_send` of `frame`, refused (false) once the gate has tripped.
    /// Allocation-free; an uncontended lock.
    pub fn send<B: CanBus + ?Sized>(&self, bus: &B, frame: CanFrame) -> bool {
        if self.tripped.load(Ordering::Acquire) {
            return false;
        }
        let mut g = self.lock();
        if g.tripped.is_some() || self.tripped.load(Ordering::Acquire) {
            return false;
        }
        let ok = bus.try_send(frame).is_ok();
        if ok && let Some(i) = g.ids.iter().position(|id| *id == frame.id()) {
            g.last[i] = Some(frame);
        }
        ok
    }

    /// Whether the gate tripped (never blocks).
    pub fn is_tripped(&self) -> bool {
        self.tripped.load(Ordering::Acquire)
    }

    /// Trips the gate (the first reason stays) and sends zero torque with MODE DISABLED to
    /// both wheels and GW_STATE with `why`'s state, each following the last frame the loop sent
    /// of its message. A full transmit queue is waited for up to [`SEND_TIMEOUT`] per frame
    /// (`SEND_TIMEOUT`). Returns the frames sent. Sending again after a trip repeats the
    /// torque-off frames (with the next counters): the end of a loop whose watchdog fired
    /// sends them once more. When the lock cannot be had within `LOCK_WAIT` (the loop is stuck
    /// inside a send, or this is the panic hook of the thread that holds it) nothing is sent and
    /// 0 returned: the caller that comes next (the end of the thread, the motors' own command
    /// watchdog) is the line then.
    pub fn trip<B: CanBus + ?Sized>(&self, bus: &B, why: Trip) -> usize {
        self.tripped.store(true, Ordering::Release);
        let Some(mut g) = self.lock_within() else {
            tracing::error!(why = ?why, "torque-off gate busy (a send that does not return): no frames from here");
            return 0;
        };
        let why = *g.tripped.get_or_insert(why);
        let Gate { outputs, last, .. } = &mut *g;
        for f in last.iter().flatten() {
            outputs.follow(f);
        }
        let (state, fault) = why.state();
        // The wheel commands (one frame per command message), then GW_STATE.
        let mut frames: [Option<Result<CanFrame, EncodeFailed>>; 3] = [None, None, None];
        for (slot, f) in frames
            .iter_mut()
            .zip(outputs.wheel_commands(false, [0.0; 2]))
        {
            *slot = Some(f);
        }
        frames[2] = Some(outputs.state(state, fault, 0.0, 0.0));
        let mut sent = 0;
        for f in frames.into_iter().flatten() {
            let f = match f {
                Ok(f) => f,
                Err(e) => {
                    tracing::error!(error = %e, "cannot encode a torque-off frame");
                    continue;
                }
            };
            let until = std::time::Instant::now() + SEND_TIMEOUT;
            let ok = loop {
                if bus.try_send(f).is_ok() {
                    break true;
                }
                if std::time::Instant::now() >= until {
                    break false;
                }
                std::thread::sleep(Duration::from_micros(200));
            };
            if ok {
                sent += 1;
                if let Some(i) = g.ids.iter().position(|id| *id == f.id()) {
                    g.last[i] = Some(f);
                }
            } else {
                tracing::error!(id = f.id().raw(), "could not send a torque-off frame");
            }
        }
        sent
    }
}

/// Limits the watchdog allows before the loop's first cycle.
pub const START_GRACE: u32 = 10;

/// Options of [`spawn_loop_watchdog`].
pub struct LoopWatchdog {
    /// Trip when no cycle completed for this long.
    pub limit: Duration,
    /// Cycles the control thread completed (it adds one after every cycle).
    pub progress: Arc<AtomicU64>,
    /// Set when the control thread has ended (the watchdog then ends too).
    pub done: Arc<AtomicBool>,
    /// Set by the watchdog when it trips (the run then stops).
    pub stop: Arc<AtomicBool>,
    /// SCHED_FIFO priority (the control thread's), best effort.
    pub fifo_priority: Option<u8>,
}

/// Starts the loop watchdog: an independent thread that checks every `limit / 4` that the
/// control thread completed a cycle, and when none completed for `limit` on `clock`, sets
/// `stop`, trips the gate (torque-off frames with GW_STATE(FAULT, INTERNAL)) and ends. Its join
/// returns whether it tripped. Until the loop's first cycle it allows [`START_GRACE`] limits
/// (a thread that is being created and scheduled).
///
/// A watchdog that itself woke more than `limit / 2` late (the whole process was stopped or
/// starved, not the loop alone) takes a fresh look instead of judging the loop on a time it
/// did not watch, once per stall: late again, it judges (a host that delays it every time
/// must not hide a loop stalled for good).
pub fn spawn_loop_watchdog<B: CanBus + 'static>(
    gate: Arc<TorqueOffGate>,
    bus: Arc<B>,
    clock: SharedClock,
    w: LoopWatchdog,
) -> std::io::Result<JoinHandle<bool>> {
    std::thread::Builder::new()
        .name("wipcar-watchdog".into())
        .spawn(move || {
            // One above the control thread: a loop spinning on the same CPU cannot starve it.
            if let Some(p) = w.fifo_priority
                && let Err(e) = wipcar_drivers::rt::set_fifo(p.saturating_add(1).min(99))
            {
                tracing::debug!(error = %e, "loop watchdog stays at normal priority");
            }
            let tick = (w.limit / 4).max(Duration::from_micros(200));
            let mut seen = w.progress.load(Ordering::Acquire);
            let mut since = clock.now();
            let mut woke = since;
            let mut forgiven = false;
            while !w.done.load(Ordering::Acquire) {
                std::thread::sleep(tick);
                let now = clock.now();
                let late = now.saturating_sub(woke) > tick + w.limit / 2;
                woke = now;
                let p = w.progress.load(Ordering::Acquire);
                if p != seen {
                    (seen, since, forgiven) = (p, now, false);
                    continue;
                }
                if late && !forgiven {
                    // Once per stall: the time since the last look was not watched.
                    (since, forgiven) = (now, true);
                    continue;
                }
                let limit = if p == 0 { w.limit * START_GRACE } else { w.limit };
                if now.saturating_sub(since) >= limit && !w.done.load(Ordering::Acquire) {
                    w.stop.store(true, Ordering::Release);
                    let mut sent = gate.trip(&*bus, Trip::Watchdog);
                    tracing::error!(
                        stalled_ms = now.saturating_sub(since).as_secs_f64() * 1e3,
                        frames = sent,
                        "loop watchdog: no control cycle completed in time: torque off (fault INTERNAL)"
                    );
                    // The gate busy (a send that does not return): again every look until the
                    // frames are out or the loop has ended.
                    while sent == 0 && !w.done.load(Ordering::Acquire) {
                        std::thread::sleep(tick);
                        sent = gate.trip(&*bus, Trip::Watchdog);
                    }
                    return true;
                }
            }
            false
        })
}
