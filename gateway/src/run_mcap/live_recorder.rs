//! A live run's side of run.mcap: the never-blocking queues the control thread and the bus
//! recorder feed ([`LossyQueue`], [`CycleTap`]) and the thread that polls them and writes the
//! file ([`LiveRecorder`]).

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::time::Duration;

use wipcar_dbc::CanFrame;

use super::{McapCounts, McapItem, RunMcap, log_tap};
use crate::control_cycle::CycleReport;

/// How long [`LiveRecorder::finish`] waits for the file to close (writing what is queued takes
/// well under a second).
pub const LIVE_CLOSE_WAIT: Duration = Duration::from_secs(10);

/// How long a live recorder sleeps when its queues are empty: about 100 items of a 500 Hz run,
/// against the queues' [`FRAME_QUEUE`] and [`CYCLE_QUEUE`].
const LIVE_POLL: Duration = Duration::from_millis(20);

/// Frames a live run's frame queue holds: about 5 s of the paper's vehicle (3,150 frames a
/// second), 32 bytes each.
pub const FRAME_QUEUE: usize = 16_384;

/// Cycles a live run's cycle queue holds: about 4 s at 500 Hz. A cycle's report is 680 bytes,
/// so cycles and frames have queues of their own (1.9 MB together, allocated as the run starts;
/// one queue of both, sized for the frames, would be 11 MB).
pub const CYCLE_QUEUE: usize = 2_048;

/// A sender's end of a live run's recorder queue: never blocks; a full queue drops the item
/// (counted, reported at the end).
pub struct LossyQueue<T> {
    tx: SyncSender<T>,
    dropped: Arc<AtomicU64>,
}

impl<T> Clone for LossyQueue<T> {
    fn clone(&self) -> Self {
        LossyQueue {
            tx: self.tx.clone(),
            dropped: self.dropped.clone(),
        }
    }
}

impl<T> LossyQueue<T> {
    /// A queue of `capacity` items whose drops count in `dropped`, and the recorder's end.
    pub fn new(capacity: usize, dropped: Arc<AtomicU64>) -> (Self, Receiver<T>) {
        let (tx, rx) = sync_channel(capacity);
        (LossyQueue { tx, dropped }, rx)
    }

    /// Queues `item` or counts it dropped.
    pub fn push(&self, item: T) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(item) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Items dropped so far (all the recorder's queues together).
    pub fn dropped(&self) -> Arc<AtomicU64> {
        self.dropped.clone()
    }
}

/// A frame on the bus at its time on the run's clock (the bus recorder's item).
pub type TimedFrame = (Duration, CanFrame);

/// The control thread's end of a [`LiveRecorder`] (never blocks), or of none.
pub struct CycleTap(Option<(LossyQueue<CycleReport>, Arc<AtomicU64>)>);

impl CycleTap {
    /// What the control thread's hook holds: each cycle to `rec`'s queue, its time to `/log`'s
    /// clock (nothing without a recorder).
    pub fn of(rec: Option<&LiveRecorder>) -> Self {
        CycleTap(rec.map(|r| (r.cycles.clone(), r.log_clock.clone())))
    }

    /// Queues a cycle (no truth on a vehicle) and publishes its time for `/log`.
    pub fn cycle(&self, r: &CycleReport) {
        if let Some((queue, log_clock)) = &self.0 {
            queue.push(*r);
            log_tap::publish_time(log_clock, r.now);
        }
    }
}

/// One of a recorder's queues as its thread sees it: the item taken and not yet written, and
/// whether every sender is gone.
struct Inlet<T> {
    rx: Receiver<T>,
    next: Option<T>,
    closed: bool,
}

impl<T> Inlet<T> {
    fn new(rx: Receiver<T>) -> Self {
        Inlet {
            rx,
            next: None,
            closed: false,
        }
    }

    /// The next item, if one is queued (kept until taken).
    fn peek(&mut self) -> Option<&T> {
        if self.next.is_none() && !self.closed {
            match self.rx.try_recv() {
                Ok(item) => self.next = Some(item),
                Err(TryRecvError::Empty) => {}
                Err(TryRecvError::Disconnected) => self.closed = true,
            }
        }
        self.next.as_ref()
    }
}

/// A live run's recorder: its thread takes frames and cycles from their [`LossyQueue`]s, the
/// earlier first, until every sender is gone (or [`LiveRecorder::finish`]), then closes the
/// file.
pub struct LiveRecorder {
    /// The bus recorder's end: clone it.
    pub frames: LossyQueue<TimedFrame>,
    /// The control thread's end (through a [`CycleTap`]).
    cycles: LossyQueue<CycleReport>,
    /// The run's clock for `/log` (the control thread publishes each cycle's time).
    pub log_clock: Arc<AtomicU64>,
    /// Set by [`LiveRecorder::finish`]: the thread writes what is queued, then closes the file,
    /// even while a sender lives on (a control thread left behind after a stall).
    closing: Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<io::Result<McapCounts>>,
}

impl LiveRecorder {
    /// Starts the thread over `mcap`.
    pub fn spawn(mcap: RunMcap) -> io::Result<Self> {
        Self::spawn_with_clock(mcap, Arc::default())
    }

    /// [`LiveRecorder::spawn`] with `log_clock` as the run's clock for `/log` (and for the
    /// MAVLink tap stamped with it).
    pub fn spawn_with_clock(mut mcap: RunMcap, log_clock: Arc<AtomicU64>) -> io::Result<Self> {
        let dropped = Arc::new(AtomicU64::new(0));
        let (frames, frx) = LossyQueue::<TimedFrame>::new(FRAME_QUEUE, dropped.clone());
        let (cycles, crx) = LossyQueue::<CycleReport>::new(CYCLE_QUEUE, dropped);
        mcap.set_log_clock(log_clock.clone());
        let closing = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let closing_t = closing.clone();
        let thread = std::thread::Builder::new()
            .name("gw-run-mcap".into())
            .spawn(move || {
                // Polled, never waited on: a receiver blocked in `recv` makes every `try_send`
                // of the control thread a futex wake-up (a system call per item, several per
                // cycle); with nobody waiting, a send is a few atomic operations.
                let (mut f, mut c) = (Inlet::new(frx), Inlet::new(crx));
                loop {
                    // Read before the queues: once it is set, every sender that matters has
                    // sent its last item, so queues found empty after it are empty for good.
                    let closing = closing_t.load(Ordering::Acquire);
                    // The earlier of the two queues' next items, so the file keeps time order
                    // (but for what arrives across a poll).
                    let frame_first = match (f.peek(), c.peek()) {
                        (Some(fr), Some(cy)) => fr.0 <= cy.now,
                        (Some(_), None) => true,
                        (None, Some(_)) => false,
                        (None, None) => {
                            if closing || (f.closed && c.closed) {
                                break;
                            }
                            mcap.drain_logs();
                            std::thread::sleep(LIVE_POLL);
                            continue;
                        }
                    };
                    if frame_first {
                        if let Some((t, frame)) = f.next.take() {
                            mcap.put(&McapItem::Frame(t, frame));
                        }
                    } else if let Some(r) = c.next.take() {
                        mcap.put(&McapItem::Cycle(r, None));
                    }
                }
                // A sender left behind (a stalled control thread) now finds the queues
                // closed: what it sends is counted dropped, not silently lost.
                drop((f, c));
                mcap.finish()
            })?;
        Ok(LiveRecorder {
            frames,
            cycles,
            log_clock,
            closing,
            thread,
        })
    }

    /// Has the thread write what is queued and close the file, and waits for it; the counts
    /// written and the items dropped by a full queue. Call it once the senders that matter
    /// are done (their threads joined): an item sent after it is not written.
    ///
    /// It waits at most [`LIVE_CLOSE_WAIT`]: a recorder that cannot close by then (a disk that
    /// hangs) is left behind, and the error says so.
    pub fn finish(self) -> io::Result<(McapCounts, u64)> {
        let dropped = self.frames.dropped();
        self.closing.store(true, Ordering::Release);
        drop((self.frames, self.cycles));
        let t0 = std::time::Instant::now();
        while !self.thread.is_finished() && t0.elapsed() < LIVE_CLOSE_WAIT {
            std::thread::sleep(Duration::from_millis(5));
        }
        if !self.thread.is_finished() {
            return Err(io::Error::other(format!(
                "the run.mcap thread did not close the file within {} s: left behind",
                LIVE_CLOSE_WAIT.as_secs()
            )));
        }
        let counts = self
            .thread
            .join()
            .unwrap_or_else(|_| Err(io::Error::other("the run.mcap thread panicked")))?;
        Ok((counts, dropped.load(Ordering::Relaxed)))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::super::FILE_NAME;
    use super::*;
    use wipcar_dbc::Database;

    /// A live recorder closes while a sender lives on (a control thread left behind after a
    /// stall holds its hook's queue): everything queued before is in the file, which is whole,
    /// and what is sent after is counted dropped.
    #[test]
    fn a_live_recorder_closes_with_a_sender_left_behind() {
        let dir = std::env::temp_dir().join(format!("wipcar-live-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let db =
            Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap();
        let path = dir.join(FILE_NAME);
        let rec = LiveRecorder::spawn(RunMcap::create(&path, &db).unwrap()).unwrap();
        let left_behind = rec.frames.clone();
        let m = &db.messages()[0];
        let frame = CanFrame::new(m.id(), &vec![0; m.len()]).unwrap();
        for k in 0..100 {
            left_behind.push((Duration::from_millis(k), frame));
        }
        let (counts, dropped) = rec.finish().unwrap();
        assert_eq!((counts.can_raw, dropped), (100, 0));
        left_behind.push((Duration::from_millis(100), frame));
        assert_eq!(left_behind.dropped().load(Ordering::Relaxed), 1);
        let bytes = std::fs::read(&path).unwrap();
        let raw = mcap::MessageStream::new(&bytes)
            .unwrap()
            .filter(|m| m.as_ref().unwrap().channel.topic == "/can/raw")
            .count();
        assert_eq!(raw, 100);
        assert!(
            mcap::Summary::read(&bytes).unwrap().is_some(),
            "closed whole"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
