//! In-process bus: any number of handles on one virtual bus inside one process.
//!
//! Every frame sent is timestamped once from the bus's [`Clock`](crate::Clock) and queued for
//! every other handle whose filters accept it, under one lock, so every handle sees the frames
//! in the same total order (deterministic for a single-threaded lock-step run). Each handle has
//! a bounded queue; a frame that does not fit is dropped for that handle only, counted in
//! [`BusStatus::rx_overflows`] and reported as [`Error::RxOverflow`] by the next receive:
//! never silently. Sending never waits for a receiver (as on a real bus).

use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use wipcar_dbc::CanFrame;

use crate::Error;
use crate::bus::CanBus;
use crate::clock::SharedClock;
use crate::frame::{IdFilter, RxFrame};
use crate::queue::{RxQueue, lock};
use crate::state::BusStatus;

/// Receive queue length of a handle unless set with [`InprocBus::with_capacity`].
pub const DEFAULT_CAPACITY: usize = 4096;

/// One virtual CAN bus. Cloning gives another reference to the same bus.
#[derive(Clone)]
pub struct InprocBus {
    shared: Arc<Shared>,
}

struct Shared {
    clock: SharedClock,
    capacity: usize,
    members: Mutex<Vec<Arc<Member>>>,
    next_id: AtomicU64,
}

struct Member {
    id: u64,
    receive_own: bool,
    queue: RxQueue,
}

impl fmt::Debug for InprocBus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("InprocBus")
            .field("clock", &self.shared.clock)
            .field("capacity", &self.shared.capacity)
            .field("handles", &self.handle_count())
            .finish()
    }
}

impl InprocBus {
    /// A bus timestamping with `clock`, each handle queueing up to [`DEFAULT_CAPACITY`] frames.
    pub fn new(clock: SharedClock) -> Self {
        InprocBus::with_capacity(clock, DEFAULT_CAPACITY)
    }

    /// A bus whose handles queue up to `capacity` frames each (at least 1).
    pub fn with_capacity(clock: SharedClock, capacity: usize) -> Self {
        InprocBus {
            shared: Arc::new(Shared {
                clock,
                capacity: capacity.max(1),
                members: Mutex::new(Vec::new()),
                next_id: AtomicU64::new(0),
            }),
        }
    }

    /// A new handle that does not receive its own frames.
    pub fn handle(&self) -> InprocHandle {
        self.handle_with(false)
    }

    /// A new handle; `receive_own` makes it also receive the frames it sends.
    pub fn handle_with(&self, receive_own: bool) -> InprocHandle {
        let member = Arc::new(Member {
            id: self.shared.next_id.fetch_add(1, Ordering::Relaxed),
            receive_own,
            queue: RxQueue::new(self.shared.capacity),
        });
        lock(&self.shared.members).push(member.clone());
        InprocHandle {
            shared: self.shared.clone(),
            member,
        }
    }

    /// The clock that timestamps frames on this bus.
    pub fn clock(&self) -> &SharedClock {
        &self.shared.clock
    }

    /// Reports a CAN controller error to every handle, as a controller's error frame
    /// (`linux/can/error.h` class bits and data) reaches every socket of its interface: the
    /// in-process bus then shows error-passive, bus-off or a recovery in every handle's
    /// [`CanBus::status`], like a real controller. For simulations and fault-injection tests.
    pub fn report_error(&self, class: u32, data: &[u8; 8]) {
        for m in lock(&self.shared.members).iter() {
            m.queue.with_tracker(|t| t.apply_error_frame(class, data));
        }
    }

    /// How many handles are open.
    pub fn handle_count(&self) -> usize {
        lock(&self.shared.members).len()
    }
}

/// One participant on an [`InprocBus`]. Dropping it leaves the bus.
pub struct InprocHandle {
    shared: Arc<Shared>,
    member: Arc<Member>,
}

impl fmt::Debug for InprocHandle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("InprocHandle")
            .field("id", &self.member.id)
            .field("receive_own", &self.member.receive_own)
            .finish()
    }
}

impl Drop for InprocHandle {
    fn drop(&mut self) {
        lock(&self.shared.members).retain(|m| m.id != self.member.id);
    }
}

impl InprocHandle {
    /// The bus this handle is on.
    pub fn bus(&self) -> InprocBus {
        InprocBus {
            shared: self.shared.clone(),
        }
    }

    /// Frames waiting in this handle's queue.
    pub fn pending(&self) -> usize {
        self.member.queue.len()
    }

    /// Deliver `frames` back to back under the bus lock, each with its own timestamp taken
    /// under that lock (timestamps never decrease in delivery order, and every handle sees the
    /// frames in the same order); every other handle gets them in one push (one wake-up for
    /// the burst). A single frame is a burst of one.
    fn deliver(&self, frames: &[CanFrame]) {
        /// Longest burst delivered in one piece (longer ones go in pieces of this size).
        const PIECE: usize = 32;
        if let [frame] = frames {
            // The common case (one frame): no 32-frame buffer to fill.
            let members = lock(&self.shared.members);
            let rx = [RxFrame::new(*frame, self.shared.clock.now())];
            self.push_to_others(&members, &rx);
            drop(members);
            self.member.queue.count_tx(1);
            return;
        }
        for piece in frames.chunks(PIECE) {
            let members = lock(&self.shared.members);
            let mut rx = [RxFrame::new(piece[0], std::time::Duration::ZERO); PIECE];
            for (slot, f) in rx.iter_mut().zip(piece) {
                *slot = RxFrame::new(*f, self.shared.clock.now());
            }
            self.push_to_others(&members, &rx[..piece.len()]);
            drop(members);
            self.member.queue.count_tx(piece.len() as u64);
        }
    }

    /// Pushes `rx` to every member's queue but this handle's own (unless it receives its own).
    fn push_to_others(&self, members: &[Arc<Member>], rx: &[RxFrame]) {
        for m in members {
            if m.id == self.member.id && !m.receive_own {
                continue;
            }
            m.queue.push_burst(rx);
        }
    }
}

impl CanBus for InprocHandle {
    async fn send(&self, frame: CanFrame) -> Result<(), Error> {
        self.deliver(std::slice::from_ref(&frame));
        Ok(())
    }

    fn try_send(&self, frame: CanFrame) -> Result<(), Error> {
        self.deliver(std::slice::from_ref(&frame));
        Ok(())
    }

    fn try_send_burst(&self, frames: &[CanFrame]) -> Result<(), (usize, Error)> {
        self.deliver(frames);
        Ok(())
    }

    async fn recv(&self) -> Result<RxFrame, Error> {
        self.member.queue.pop().await
    }

    fn try_recv(&self) -> Result<Option<RxFrame>, Error> {
        self.member.queue.try_pop()
    }

    fn recv_timeout(&self, timeout: std::time::Duration) -> Result<Option<RxFrame>, Error> {
        self.member.queue.pop_timeout(timeout)
    }

    fn set_filters(&self, filters: &[IdFilter]) -> Result<(), Error> {
        self.member.queue.set_filters(filters);
        Ok(())
    }

    fn status(&self) -> BusStatus {
        self.member.queue.status()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::clock::{Clock, VirtualClock};
    use std::time::Duration;
    use wipcar_dbc::CanId;

    fn frame(id: u16, b: u8) -> CanFrame {
        CanFrame::new(CanId::Standard(id), &[b, 0, 0, 0, 0, 0, 0, 0]).unwrap()
    }

    #[test]
    fn handles_see_each_other_not_themselves() {
        let clock = VirtualClock::new();
        let bus = InprocBus::new(clock.shared());
        let a = bus.handle();
        let b = bus.handle();
        let own = bus.handle_with(true);
        clock.advance(Duration::from_millis(3));
        a.try_send(frame(0x80, 1)).unwrap();
        assert_eq!(a.try_recv().unwrap(), None, "no echo without receive_own");
        let rx = b.try_recv().unwrap().unwrap();
        assert_eq!(rx.frame, frame(0x80, 1));
        assert_eq!(rx.timestamp, Duration::from_millis(3));
        assert_eq!(own.try_recv().unwrap().unwrap().frame, frame(0x80, 1));
        own.try_send(frame(0x81, 2)).unwrap();
        assert_eq!(own.try_recv().unwrap().unwrap().frame, frame(0x81, 2));
        assert_eq!(a.try_recv().unwrap().unwrap().frame, frame(0x81, 2));
        assert_eq!(b.try_recv().unwrap().unwrap().timestamp, clock.now());
        assert_eq!(b.try_recv().unwrap(), None);
        assert_eq!(a.status().tx_frames, 1);
        assert_eq!(b.status().rx_frames, 2);
        assert_eq!(bus.handle_count(), 3);
        drop(own);
        assert_eq!(bus.handle_count(), 2);
    }

    #[test]
    fn filters_apply_and_empty_set_blocks() {
        let bus = InprocBus::new(VirtualClock::new().shared());
        let a = bus.handle();
        let b = bus.handle();
        b.set_filters(&[IdFilter::exact(CanId::Standard(0x120))])
            .unwrap();
        a.try_send(frame(0x110, 0)).unwrap();
        a.try_send(frame(0x120, 1)).unwrap();
        assert_eq!(b.try_recv().unwrap().unwrap().frame, frame(0x120, 1));
        assert_eq!(b.try_recv().unwrap(), None);
        b.set_filters(&[]).unwrap();
        a.try_send(frame(0x120, 2)).unwrap();
        assert_eq!(b.try_recv().unwrap(), None);
    }

    #[test]
    fn overflow_is_counted_and_reported_once() {
        let bus = InprocBus::with_capacity(VirtualClock::new().shared(), 2);
        let a = bus.handle();
        let b = bus.handle();
        for i in 0..5 {
            a.try_send(frame(0x80, i)).unwrap();
        }
        match b.try_recv() {
            Err(Error::RxOverflow { dropped }) => assert_eq!(dropped, 3),
            other => panic!("expected overflow, got {other:?}"),
        }
        assert_eq!(b.status().rx_overflows, 3);
        assert_eq!(b.try_recv().unwrap().unwrap().frame, frame(0x80, 0));
        assert_eq!(b.try_recv().unwrap().unwrap().frame, frame(0x80, 1));
        assert_eq!(b.try_recv().unwrap(), None);
    }

    #[tokio::test]
    async fn async_recv_wakes_on_send() {
        let bus = InprocBus::new(crate::clock::MonotonicClock::shared());
        let a = bus.handle();
        let b = Arc::new(bus.handle());
        let b2 = b.clone();
        let task = tokio::spawn(async move { b2.recv().await });
        tokio::task::yield_now().await;
        a.send(frame(0x200, 9)).await.unwrap();
        let rx = task.await.unwrap().unwrap();
        assert_eq!(rx.frame, frame(0x200, 9));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn two_tasks_on_one_handle_share_the_frames() {
        let bus = InprocBus::new(crate::clock::MonotonicClock::shared());
        let tx = bus.handle();
        let rx = Arc::new(bus.handle());
        let (done_tx, mut done_rx) = tokio::sync::mpsc::unbounded_channel();
        for _ in 0..2 {
            let (rx, done) = (rx.clone(), done_tx.clone());
            tokio::spawn(async move {
                while let Ok(f) = rx.recv().await {
                    done.send(f.frame.data()[0]).unwrap();
                }
            });
        }
        let mut seen = [false; 200];
        for round in 0..2u8 {
            for i in 0..100u8 {
                tx.send(frame(0x10, round * 100 + i)).await.unwrap();
            }
            for _ in 0..100 {
                seen[usize::from(done_rx.recv().await.unwrap())] = true;
            }
        }
        assert!(
            seen.iter().all(|s| *s),
            "every frame went to exactly one of the tasks"
        );
        assert_eq!(rx.status().rx_frames, 200);
    }
}
