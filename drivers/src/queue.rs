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
        if !IdFilter::any_matches(&q.filters, rx.frame.id()) {
            return Pushed::Filtered;
        }
        if q.queue.len() >= self.capacity {
            q.dropped_pending = q.dropped_pending.saturating_add(1);
            let s = q.tracker.status_mut();
            s.rx_overflows = s.rx_overflows.saturating_add(1);
            return Pushed::Overflow;
        }
        q.queue.push_back(rx);
        let blocked = q.blocked > 0;
        drop(q);
        if blocked {
            self.ready.notify_one();
        }
        // One wake-up per frame (a stored permit when nobody waits), so several tasks waiting
        // on one handle never sleep while frames are queued.
        self.notify.notify_one();
        Pushed::Queued
    }

    /// Queue several frames under one lock and wake a blocked receiver once, after the last:
    /// a receiver sees the burst whole. Returns how many were queued (the rest were filtered,
    /// or lost and counted).
    pub(crate) fn push_burst(&self, frames: &[RxFrame]) -> usize {
        let mut q = lock(&self.inner);
        let mut queued = 0;
        for rx in frames {
            if !IdFilter::any_matches(&q.filters, rx.frame.id()) {
                continue;
            }
            if q.queue.len() >= self.capacity {
                q.dropped_pending = q.dropped_pending.saturating_add(1);
                let s = q.tracker.status_mut();
                s.rx_overflows = s.rx_overflows.saturating_add(1);
                continue;
            }
            q.queue.push_back(*rx);
            queued += 1;
        }
        let blocked = q.blocked > 0 && (queued > 0 || q.dropped_pending > 0);
        drop(q);
        if blocked {
            self.ready.notify_one();
        }
        for _ in 0..queued {
            self.notify.notify_one();
        }
        queued
    }

    pub(crate) fn try_pop(&self) -> Result<Option<RxFrame>, Error> {
        Self::take(&mut lock(&self.inner))
    }

    /// Blocks the calling thread until a frame is there or `timeout` has passed (`Ok(None)`).
    pub(crate) fn pop_timeout(&self, timeout: Duration) -> Result<Option<RxFrame>, Error> {
        let deadline = Instant::now().checked_add(timeout);
        let mut q = lock(&self.inner);
        loop {
            if let Some(rx) = Self::take(&mut q)? {
                return Ok(Some(rx));
            }
            let left = match deadline {
                Some(d) => match d.checked_duration_since(Instant::now()) {
                    Some(left) if !left.is_zero() => left,
                    _ => return Ok(None),
                },
                None => Duration::from_secs(3600),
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

    fn take(q: &mut Inner) -> Result<Option<RxFrame>, Error> {
        if q.dropped_pending > 0 {
            let dropped = std::mem::take(&mut q.dropped_pending);
            return Err(Error::RxOverflow { dropped });
        }
        match q.queue.pop_front() {
            Some(rx) => {
                let s = q.tracker.status_mut();
                s.rx_frames = s.rx_frames.saturating_add(1);
                Ok(Some(rx))
            }
            None => match &q.closed {
                Some(why) => Err(Error::Closed(why.clone())),
                None => Ok(None),
            },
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

    pub(crate) fn count_tx(&self) {
        self.with_tracker(|t| {
            let s = t.status_mut();
            s.tx_frames = s.tx_frames.saturating_add(1);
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
