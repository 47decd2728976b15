//! A live run's side of run.mcap: the never-blocking queue the control thread and the bus
//! recorder feed ([`LossyQueue`], [`CycleTap`]) and the thread that polls it and writes the
//! file ([`LiveRecorder`]).

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::time::Duration;

use super::{McapCounts, McapItem, RunMcap, log_tap};
use crate::control_cycle::CycleReport;

/// How long [`LiveRecorder::finish`] waits for the file to close (writing what is queued takes
/// well under a second).
pub const LIVE_CLOSE_WAIT: Duration = Duration::from_secs(10);

/// How long a live recorder sleeps when its queue is empty: about 100 items of a 500 Hz run,
/// against the queue's [`LOSSY_QUEUE`].
const LIVE_POLL: Duration = Duration::from_millis(20);

/// Items a live run's [`LossyQueue`] holds: about 4.5 s of the paper's vehicle (3,150 frames
/// and 500 cycles a second).
pub const LOSSY_QUEUE: usize = 16_384;

/// The control thread's end of a live run's recorder queue: never blocks; a full queue drops
/// the item (counted, reported at the end).
#[derive(Clone)]
pub struct LossyQueue {
    tx: SyncSender<McapItem>,
    dropped: Arc<AtomicU64>,
}

impl LossyQueue {
    /// A queue and the recorder's end.
    pub fn new(capacity: usize) -> (Self, Receiver<McapItem>) {
        let (tx, rx) = sync_channel(capacity);
        (
            LossyQueue {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
            },
            rx,
        )
    }

    /// Queues `item` or counts it dropped.
    pub fn push(&self, item: McapItem) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(item) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Items dropped so far.
    pub fn dropped(&self) -> Arc<AtomicU64> {
        self.dropped.clone()
    }
}

/// The control thread's end of a [`LiveRecorder`] (never blocks), or of none.
pub struct CycleTap(Option<(LossyQueue, Arc<AtomicU64>)>);

impl CycleTap {
    /// What the control thread's hook holds: each cycle to `rec`'s queue, its time to `/log`'s
    /// clock (nothing without a recorder).
    pub fn of(rec: Option<&LiveRecorder>) -> Self {
        CycleTap(rec.map(|r| (r.queue.clone(), r.log_clock.clone())))
    }

    /// Queues a cycle (no truth on a vehicle) and publishes its time for `/log`.
    pub fn cycle(&self, r: &CycleReport) {
        if let Some((queue, log_clock)) = &self.0 {
            queue.push(McapItem::Cycle(*r, None));
            log_tap::publish_time(log_clock, r.now);
        }
    }
}

/// A live run's recorder: its thread takes items from a [`LossyQueue`] until every sender is
/// gone, then closes the file.
pub struct LiveRecorder {
    /// The senders' end (the control thread's hook, the bus recorder): clone it.
    pub queue: LossyQueue,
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
        let (queue, rx) = LossyQueue::new(LOSSY_QUEUE);
        mcap.set_log_clock(log_clock.clone());
        let closing = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let closing_t = closing.clone();
        let thread = std::thread::Builder::new()
            .name("gw-run-mcap".into())
            .spawn(move || {
                // Polled, never waited on: a receiver blocked in `recv` makes every `try_send`
                // of the control thread a futex wake-up (a system call per item, several per
                // cycle); with nobody waiting, a send is a few atomic operations.
                loop {
                    match rx.try_recv() {
                        Ok(item) => mcap.put(&item),
                        Err(TryRecvError::Empty) if closing_t.load(Ordering::Acquire) => break,
                        Err(TryRecvError::Empty) => {
                            mcap.drain_logs();
                            std::thread::sleep(LIVE_POLL);
                        }
                        Err(TryRecvError::Disconnected) => break,
                    }
                }
                // A sender left behind (a stalled control thread) now finds the queue
                // closed: what it sends is counted dropped, not silently lost.
                drop(rx);
                mcap.finish()
            })?;
        Ok(LiveRecorder {
            queue,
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
        let dropped = self.queue.dropped.clone();
        self.closing.store(true, Ordering::Release);
        drop(self.queue);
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
    use wipcar_dbc::{CanFrame, Database};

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
        let left_behind = rec.queue.clone();
        let m = &db.messages()[0];
        let frame = CanFrame::new(m.id(), &vec![0; m.len()]).unwrap();
        for k in 0..100 {
            left_behind.push(McapItem::Frame(Duration::from_millis(k), frame));
        }
        let (counts, dropped) = rec.finish().unwrap();
        assert_eq!((counts.can_raw, dropped), (100, 0));
        left_behind.push(McapItem::Frame(Duration::from_millis(100), frame));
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
