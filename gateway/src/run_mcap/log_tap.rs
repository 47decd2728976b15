//! The tracing events of a run, for run.mcap's `/log`: a [`tracing_subscriber::Layer`]
//! ([`McapLogLayer`], installed by the binary beside its stderr writer) hands each event to
//! the recorder that [`subscribe`]d, through a bounded queue (`try_send`: a thread that logs,
//! the control thread too, never waits; a full queue drops the event, counted and reported
//! when the file is closed).
//!
//! One recorder at a time per process takes the events (the first to subscribe, until it is
//! dropped); a run started while another records has an empty `/log`. An event is stamped
//! with its own `t` field (seconds on the run's clock, as the supervisor's and the core's
//! events carry), else with the run's clock as last published to [`LogSubscription::set_clock`],
//! else 0.

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, RwLock};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

/// Events a subscription's queue holds.
pub(crate) const QUEUE: usize = 4096;

/// The clock value that means "no clock published".
const NO_CLOCK: u64 = u64::MAX;

/// One tracing event, as `/log` writes it.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRecord {
    /// Time on the run's clock, ns.
    pub t_ns: u64,
    /// foxglove.LogLevel: 1 DEBUG (and TRACE), 2 INFO, 3 WARNING, 4 ERROR.
    pub level: u8,
    /// The message and the event's other fields (`key=value`).
    pub message: String,
    /// The event's target (module path).
    pub target: String,
    /// Source file.
    pub file: Option<String>,
    /// Source line.
    pub line: Option<u32>,
}

struct Tap {
    tx: SyncSender<LogRecord>,
    dropped: Arc<AtomicU64>,
    clock: Arc<Mutex<Arc<AtomicU64>>>,
    id: u64,
}

static TAP: RwLock<Option<Tap>> = RwLock::new(None);
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// A recorder's end of the events: they come while it lives (and it was the first).
pub struct LogSubscription {
    rx: Receiver<LogRecord>,
    dropped: Arc<AtomicU64>,
    clock: Arc<Mutex<Arc<AtomicU64>>>,
    id: u64,
}

/// Subscribes to the process's tracing events (see the module's doc for who gets them).
pub fn subscribe() -> LogSubscription {
    let (tx, rx) = sync_channel(QUEUE);
    let dropped = Arc::new(AtomicU64::new(0));
    let clock = Arc::new(Mutex::new(Arc::new(AtomicU64::new(NO_CLOCK))));
    let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
    if let Ok(mut slot) = TAP.write()
        && slot.is_none()
    {
        *slot = Some(Tap {
            tx,
            dropped: dropped.clone(),
            clock: clock.clone(),
            id,
        });
    }
    LogSubscription {
        rx,
        dropped,
        clock,
        id,
    }
}

impl LogSubscription {
    /// The next queued event, if any.
    pub fn try_recv(&self) -> Option<LogRecord> {
        self.rx.try_recv().ok()
    }

    /// Events dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The run's clock (ns) that stamps events without a `t` field.
    pub fn set_clock(&self, now: Arc<AtomicU64>) {
        if let Ok(mut c) = self.clock.lock() {
            *c = now;
        }
    }
}

impl Drop for LogSubscription {
    fn drop(&mut self) {
        if let Ok(mut slot) = TAP.write()
            && slot.as_ref().is_some_and(|t| t.id == self.id)
        {
            *slot = None;
        }
    }
}

/// Publishes `t` (the run's clock) for events without a `t` field.
pub fn publish_time(clock: &AtomicU64, t: std::time::Duration) {
    clock.store(t.as_nanos() as u64, Ordering::Relaxed);
}

/// The layer that feeds [`subscribe`]rs; it does nothing while nobody subscribed.
#[derive(Debug, Clone, Copy, Default)]
pub struct McapLogLayer;

struct Fields {
    message: String,
    rest: String,
    t: Option<f64>,
}

impl Visit for Fields {
    fn record_f64(&mut self, field: &Field, value: f64) {
        if field.name() == "t" {
            self.t = Some(value);
        }
        let _ = write!(self.rest, " {}={}", field.name(), value);
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            let _ = write!(self.rest, " {}={}", field.name(), value);
        }
    }
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.rest, " {}={:?}", field.name(), value);
        }
    }
}

fn level_of(l: &Level) -> u8 {
    match *l {
        Level::ERROR => 4,
        Level::WARN => 3,
        Level::INFO => 2,
        _ => 1,
    }
}

impl<S: Subscriber> Layer<S> for McapLogLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        // The recorder's own libraries report its failures (a write error, once per message):
        // those go to the terminal, never back into the recorder they are about.
        let target = event.metadata().target();
        if target.starts_with("foxglove") || target.starts_with("mcap") {
            return;
        }
        let Ok(slot) = TAP.read() else { return };
        let Some(tap) = slot.as_ref() else { return };
        let mut f = Fields {
            message: String::new(),
            rest: String::new(),
            t: None,
        };
        event.record(&mut f);
        let clock = tap
            .clock
            .lock()
            .map_or(NO_CLOCK, |c| c.load(Ordering::Relaxed));
        let t_ns = match f.t {
            Some(t) if t.is_finite() && t >= 0.0 => (t * 1e9) as u64,
            _ if clock != NO_CLOCK => clock,
            _ => 0,
        };
        let meta = event.metadata();
        f.message.push_str(&f.rest);
        let rec = LogRecord {
            t_ns,
            level: level_of(meta.level()),
            message: f.message,
            target: meta.target().to_string(),
            file: meta.file().map(str::to_string),
            line: meta.line(),
        };
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tap.tx.try_send(rec) {
            tap.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use tracing_subscriber::layer::SubscriberExt;

    #[test]
    fn events_reach_the_subscriber_with_their_time_and_fields() {
        let sub = tracing_subscriber::registry().with(McapLogLayer);
        tracing::subscriber::with_default(sub, || {
            let s = subscribe();
            let clock = Arc::new(AtomicU64::new(0));
            s.set_clock(clock.clone());
            publish_time(&clock, std::time::Duration::from_millis(1500));
            tracing::warn!(t = 2.5, cause = "imu_silence", "fault");
            tracing::info!("no time of its own");
            let a = s.try_recv().unwrap();
            assert_eq!(a.t_ns, 2_500_000_000);
            assert_eq!(a.level, 3);
            assert!(a.message.starts_with("fault"), "{}", a.message);
            assert!(a.message.contains("cause=imu_silence"), "{}", a.message);
            let b = s.try_recv().unwrap();
            assert_eq!(b.t_ns, 1_500_000_000);
            assert_eq!(b.level, 2);
            assert_eq!(b.message, "no time of its own");
            assert!(s.try_recv().is_none());
        });
    }
}
