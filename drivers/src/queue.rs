//! The bounded receive queue behind the in-process handles and the socketcand client: filters,
//! overflow accounting, bus state, an async wait that wakes when a frame arrives, and a
//! blocking wait with a timeout for a dedicated (non-async) thread.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use tokio::sync::Notify;

use crate::Error;
use crate::frame::{IdFilter, RxFrame};
use crate::state::{BusStateTracker, BusStatus};

pub(crate) struct RxQueue {
    capacity: usize,
    notify: Notify,
    /// Blocking waiters ([`RxQueue::pop_timeout`]) sleep on this, with `inner`'s lock.
    ready: Condvar,
    inner: Mutex<Inner>,
}

struct Inner {
    /// Threads blocked in [`RxQueue::pop_timeout`] (so a push wakes the condvar only then).
    blocked: usize,
    queue: VecDeque<RxFrame>,
    filters: Vec<IdFilter>,
    dropped_pending: u64,
    tracker: BusStateTracker,
    closed: Option<String>,
}

impl Inner {
    /// Queue `rx` if the filters accept it and there is room; a full queue counts a loss.
    fn admit(&mut self, capacity: usize, rx: RxFrame) -> Pushed {
        if !IdFilter::any_matches(&self.filters, rx.frame.id()) {
            return Pushed::Filtered;
        }
        if self.queue.len() >= capacity {
            self.dropped_pending = self.dropped_pending.saturating_add(1);
            let s = self.tracker.status_mut();
            s.rx_overflows = s.rx_overflows.saturating_add(1);
            return Pushed::Overflow;
        }
        self.queue.push_back(rx);
        Pushed::Queued
    }

    /// The next frame: a pending overflow report first, then the oldest frame, then `Closed`
    /// once a closed queue is drained.
    fn take(&mut self) -> Result<Option<RxFrame>, Error> {
        if self.dropped_pending > 0 {
            let dropped = std::mem::take(&mut self.dropped_pending);
            return Err(Error::RxOverflow { dropped });
        }
        match self.queue.pop_front() {
            Some(rx) => {
                let s = self.tracker.status_mut();
                s.rx_frames = s.rx_frames.saturating_add(1);
                Ok(Some(rx))
            }
            None => match &self.closed {
                Some(why) => Err(Error::Closed(why.clone())),
                None => Ok(None),
            },
        }
    }
}

/// The end of a blocking receive's wait (`recv_timeout`), shared by the transports.
pub(crate) struct Deadline(Option<Instant>);

impl Deadline {
    /// `timeout` from now (a timeout too long for the clock waits in hour-long steps).
    pub(crate) fn after(timeout: Duration) -> Self {
        Deadline(Instant::now().checked_add(timeout))
    }

    /// Time left to wait, or None once the deadline has passed.
    pub(crate) fn left(&self) -> Option<Duration> {
        match self.0 {
            Some(d) => d
                .checked_duration_since(Instant::now())
                .filter(|left| !left.is_zero()),
            None => Some(Duration::from_secs(3600)),
        }
    }
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // Every critical section is a few plain field updates that cannot be left half done, so a
    // lock poisoned by a panic elsewhere is used as is.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// What [`RxQueue::push`] did with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pushed {
    Queued,
    Filtered,
    Overflow,
}

impl RxQueue {
    pub(crate) fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        RxQueue {
            capacity,
            notify: Notify::new(),
            ready: Condvar::new(),
            inner: Mutex::new(Inner {
                blocked: 0,
                queue: VecDeque::with_capacity(capacity.min(1024)),
                filters: vec![IdFilter::ACCEPT_ALL],
                dropped_pending: 0,
                tracker: BusStateTracker::new(),
                closed: None,
            }),
        }
    }

    /// Queue a frame if the filters accept it and there is room; a full queue counts a loss.
    pub(crate) fn push(&self, rx: RxFrame) -> Pushed {
        let mut q = lock(&self.inner);
        let pushed = q.admit(self.capacity, rx);
        let wake = q.blocked > 0 && pushed != Pushed::Filtered;
        drop(q);
        self.wake(wake, usize::from(pushed == Pushed::Queued));
        pushed
    }

    /// Queue several frames under one lock and wake a blocked receiver once, after the last:
    /// a receiver sees the burst whole. Returns how many were queued (the rest were filtered,
    /// or lost and counted).
    pub(crate) fn push_burst(&self, frames: &[RxFrame]) -> usize {
        let mut q = lock(&self.inner);
        let mut queued = 0;
        let mut lost = false;
        for rx in frames {
            match q.admit(self.capacity, *rx) {
                Pushed::Queued => queued += 1,
                Pushed::Overflow => lost = true,
                Pushed::Filtered => {}
            }
        }
        let wake = q.blocked > 0 && (queued > 0 || lost);
        drop(q);
        self.wake(wake, queued);
        queued
    }

    /// After queueing: signal a thread blocked in `pop_timeout` (when there is one), and give
    /// the async side one wake-up per queued frame (a stored permit when nobody waits), so
    /// several tasks waiting on one handle never sleep while frames are queued.
    fn wake(&self, blocked: bool, queued: usize) {
        if blocked {
            self.ready.notify_one();
        }
        for _ in 0..queued {
            self.notify.notify_one();
        }
    }

    pub(crate) fn try_pop(&self) -> Result<Option<RxFrame>, Error> {
        lock(&self.inner).take()
    }

    /// Blocks the calling thread until a frame is there or `timeout` has passed (`Ok(None)`).
    pub(crate) fn pop_timeout(&self, timeout: Duration) -> Result<Option<RxFrame>, Error> {
        let deadline = Deadline::after(timeout);
        let mut q = lock(&self.inner);
        loop {
            if let Some(rx) = q.take()? {
                return Ok(Some(rx));
            }
            let Some(left) = deadline.left() else {
                return Ok(None);
            };
            q.blocked += 1;
            let (g, _) = self
                .ready
                .wait_timeout(q, left)
                .unwrap_or_else(|p| p.into_inner());
            q = g;
            q.blocked -= 1;
        }
    }

    pub(crate) async fn pop(&self) -> Result<RxFrame, Error> {
        loop {
            let notified = self.notify.notified();
            if let Some(rx) = self.try_pop()? {
                return Ok(rx);
            }
            notified.await;
        }
    }

    pub(crate) fn set_filters(&self, filters: &[IdFilter]) {
        let mut q = lock(&self.inner);
        q.filters.clear();
        q.filters.extend_from_slice(filters);
    }

    pub(crate) fn len(&self) -> usize {
        lock(&self.inner).queue.len()
    }

    pub(crate) fn status(&self) -> BusStatus {
        lock(&self.inner).tracker.status()
    }

    pub(crate) fn with_tracker<R>(&self, f: impl FnOnce(&mut BusStateTracker) -> R) -> R {
        f(&mut lock(&self.inner).tracker)
    }

    pub(crate) fn count_tx(&self, frames: u64) {
        self.with_tracker(|t| {
            let s = t.status_mut();
            s.tx_frames = s.tx_frames.saturating_add(frames);
        });
    }

    /// No more frames will come: once the queue is drained, receives return `Closed(why)`.
    pub(crate) fn close(&self, why: String) {
        let mut q = lock(&self.inner);
        if q.closed.is_none() {
            q.closed = Some(why);
            q.tracker.connection_lost();
        }
        drop(q);
        self.ready.notify_all();
        self.notify.notify_waiters();
        self.notify.notify_one();
    }

    pub(crate) fn is_closed(&self) -> bool {
        lock(&self.inner).closed.is_some()
    }
}
