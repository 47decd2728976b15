//! The bounded receive queue behind the in-process handles and the socketcand client: filters,
//! overflow accounting, bus state, and an async wait that wakes when a frame arrives.

use std::collections::VecDeque;
use std::sync::{Mutex, MutexGuard};

use tokio::sync::Notify;

use crate::Error;
use crate::frame::{IdFilter, RxFrame};
use crate::state::{BusStateTracker, BusStatus};

pub(crate) struct RxQueue {
    capacity: usize,
    notify: Notify,
    inner: Mutex<Inner>,
}

struct Inner {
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
            inner: Mutex::new(Inner {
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
        drop(q);
        // One wake-up per frame (a stored permit when nobody waits), so several tasks waiting
        // on one handle never sleep while frames are queued.
        self.notify.notify_one();
        Pushed::Queued
    }

    pub(crate) fn try_pop(&self) -> Result<Option<RxFrame>, Error> {
        let mut q = lock(&self.inner);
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
        self.notify.notify_waiters();
        self.notify.notify_one();
    }

    pub(crate) fn is_closed(&self) -> bool {
        lock(&self.inner).closed.is_some()
    }
}
