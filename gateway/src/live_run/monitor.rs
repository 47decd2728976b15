//! Beside a live run, on the caller's thread: the terminal's status line (or the demo's
//! progress bar) and the systemd watchdog, fed only while cycles keep coming.

use std::io::IsTerminal;
use std::io::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use super::LiveRun;
use crate::control_cycle::CycleReport;
use crate::supervisor::SupState;
use crate::watchdog::Notifier;

/// The numbers of the status line, copied by the control thread each cycle (no formatting, no
/// allocation there) and formatted by the monitor.
#[derive(Debug, Clone, Copy)]
pub struct StatusSnapshot {
    /// The supervisor's state.
    pub state: SupState,
    tilt: f64,
    speed: f64,
    heading: f64,
    rate: f64,
    errors: u64,
}

impl StatusSnapshot {
    /// Before the first cycle.
    pub const INIT: StatusSnapshot = StatusSnapshot {
        state: SupState::Init,
        tilt: 0.0,
        speed: 0.0,
        heading: 0.0,
        rate: 0.0,
        errors: 0,
    };

    /// A cycle's numbers, with the loop's rate and the bus errors so far.
    pub fn of(r: &CycleReport, rate: f64, errors: u64) -> Self {
        StatusSnapshot {
            state: r.decision.state,
            tilt: r.row.meas_tilt,
            speed: r.row.meas_speed,
            heading: r.row.meas_heading,
            rate,
            errors,
        }
    }
}

impl std::fmt::Display for StatusSnapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "state {:<7} tilt {:+.4} rad  speed {:+.2} m/s  heading {:+.3} rad  loop {:.0} Hz  bus errors {}",
            self.state.name(),
            self.tilt,
            self.speed,
            self.heading,
            self.rate,
            self.errors
        )
    }
}

/// What the monitor shows and whom it notifies.
pub struct MonitorOptions<'a> {
    /// systemd notifications (READY, WATCHDOG, STOPPING).
    pub notifier: Option<&'a Notifier>,
    /// A progress bar to this reference time, s, on a terminal (demo).
    pub progress_total: Option<f64>,
    /// Cycles per second of the reference time (turns the cycle count into the bar's time).
    pub control_rate_hz: f64,
    /// Seconds between status lines on stderr (0: none).
    pub status_period: f64,
}

impl<'a> MonitorOptions<'a> {
    /// The monitor of a live run.
    pub fn of(o: &'a LiveRun) -> Self {
        MonitorOptions {
            notifier: o.notifier.as_ref(),
            progress_total: o.progress_total,
            control_rate_hz: o.control_rate_hz,
            status_period: o.status_period,
        }
    }
}

/// Until `finished()` says the control loop ended: every 100 ms, feeds the watchdog if cycles came since it last did,
/// and prints the status line or the progress bar. Notifies READY first and STOPPING last.
pub fn watch(
    finished: impl Fn() -> bool,
    cycles: &AtomicU64,
    last: &Mutex<StatusSnapshot>,
    o: &MonitorOptions<'_>,
) {
    if let Some(n) = o.notifier {
        let _ = n.notify("READY=1\nSTATUS=control loop running");
    }
    let tty = std::io::stderr().is_terminal();
    let mut last_cycles = 0;
    let mut last_status = Instant::now();
    let mut last_wd = Instant::now();
    let wd_period = o.notifier.and_then(|n| n.watchdog_period());
    while !finished() {
        std::thread::sleep(Duration::from_millis(100));
        let c = cycles.load(Ordering::Relaxed);
        if let (Some(n), Some(p)) = (o.notifier, wd_period)
            && last_wd.elapsed() >= p
            && c > last_cycles
        {
            let _ = n.notify("WATCHDOG=1");
            last_wd = Instant::now();
            last_cycles = c;
        }
        let line = last.lock().map(|g| g.to_string()).unwrap_or_default();
        if let Some(total) = o.progress_total {
            if tty {
                progress_bar(c as f64 / o.control_rate_hz, total, &line);
            } else if last_status.elapsed() >= Duration::from_secs(5) {
                say(&line);
                last_status = Instant::now();
            }
        } else if o.status_period > 0.0
            && last_status.elapsed() >= Duration::from_secs_f64(o.status_period)
        {
            say(&line);
            last_status = Instant::now();
        }
    }
    if tty && o.progress_total.is_some() {
        say("");
    }
    if let Some(n) = o.notifier {
        let _ = n.notify("STOPPING=1");
    }
}

/// A status line on stderr; a closed stderr is ignored (`eprintln!` would panic on it).
fn say(line: &str) {
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// `[=====     ]  12.3/30 s  <status>` on one rewritten line.
fn progress_bar(done: f64, total: f64, line: &str) {
    let done = done.min(total);
    let w = 30usize;
    let k = (((done / total) * w as f64) as usize).min(w);
    // Written, not `eprint!`: a closed stderr (a pipe whose reader is gone) is no reason to
    // stop, and `eprint!` would panic on it.
    let _ = write!(
        std::io::stderr(),
        "\r[{}{}] {:5.1}/{:.0} s  {}",
        "=".repeat(k),
        " ".repeat(w - k),
        done,
        total,
        line
    );
}

/// What runs beside a loop on simulated time, on the loop's own thread after each cycle (the
/// paced lockstep demo, `run` on the bus clock): the MAVLink publisher, the ground stations'
/// commands applied at the cycle's time, and the numbers the monitor shows.
pub struct SimTimeSide<'a> {
    /// The MAVLink service's publisher, when it runs.
    pub publisher: Option<crate::telemetry_tap::Publisher>,
    /// Ground-station commands for the core.
    pub events: crate::inbox::Inbox,
    /// Cycles run, for the monitor.
    pub cycles: &'a AtomicU64,
    /// The last cycle's numbers, for the monitor.
    pub last: &'a Mutex<StatusSnapshot>,
}

impl SimTimeSide<'_> {
    /// After one cycle (non-blocking: `try_recv`, `try_lock`).
    pub fn cycle(&mut self, core: &mut crate::control_cycle::ControlCore, r: &CycleReport) {
        if let Some(p) = self.publisher.as_mut() {
            p.cycle(core, r);
        }
        self.events.drain(core, r.now);
        self.cycles.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut g) = self.last.try_lock() {
            let ic = core.input_counters();
            *g = StatusSnapshot::of(r, core.timing().rate_hz(), ic.e2e_errors + ic.decode_errors);
        }
    }
}
