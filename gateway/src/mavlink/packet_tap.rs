//! What went to and came from ground stations, packet by packet, for a recorder beside the
//! service (run.mcap's `/mavlink/<MSG>` channels): the same packets as telemetry.tlog, each
//! stamped on the run's clock and copied into a fixed-size value (no allocation per packet).
//!
//! A [`PacketTap`] never blocks its caller: live, a full queue drops the packet (counted); in a
//! lockstep run with the MAVLink core on simulated time the queue is unbounded, and holds at
//! most what the in-memory tlog of that run already holds.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The longest MAVLink frame: a MAVLink 2 header (10), a payload of 255, the CRC (2) and a
/// signature (13).
pub const MAX_PACKET: usize = 280;

/// Which way a packet went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Sent by the gateway to its ground stations.
    ToGcs,
    /// Received from a ground station.
    FromGcs,
}

impl Direction {
    /// The name in run.mcap (`to_gcs`, `from_gcs`).
    pub fn name(self) -> &'static str {
        match self {
            Direction::ToGcs => "to_gcs",
            Direction::FromGcs => "from_gcs",
        }
    }
}

/// One packet at its time on the run's clock.
#[derive(Clone, Copy)]
pub struct Packet {
    /// The run's clock, ns.
    pub t_ns: u64,
    /// Which way it went.
    pub dir: Direction,
    len: u16,
    bytes: [u8; MAX_PACKET],
}

impl std::fmt::Debug for Packet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Packet")
            .field("t_ns", &self.t_ns)
            .field("dir", &self.dir)
            .field("len", &self.len)
            .finish()
    }
}

impl Packet {
    /// The frame's bytes (header, payload, CRC, signature if any).
    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

#[derive(Debug, Clone)]
enum Tx {
    Lossy(SyncSender<Packet>),
    Lossless(Sender<Packet>),
}

/// The service's (or the virtual-time recorder's) end: cheap to clone, never blocks.
#[derive(Debug, Clone)]
pub struct PacketTap {
    tx: Tx,
    clock: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

/// The recorder's end (clone it into whatever writes the packets; one reader drains it).
#[derive(Debug, Clone)]
pub struct PacketFeed {
    rx: Arc<Mutex<Receiver<Packet>>>,
    dropped: Arc<AtomicU64>,
}

/// Packets a live tap holds before it drops (telemetry.tlog's writer holds as many).
pub const LIVE_QUEUE: usize = 4096;

/// A tap for a live service: at most [`LIVE_QUEUE`] packets waiting, the rest dropped and
/// counted; [`PacketTap::record`] stamps them with `clock` (the run's time in ns, published by
/// the control loop each cycle).
pub fn live(clock: Arc<AtomicU64>) -> (PacketTap, PacketFeed) {
    let (tx, rx) = std::sync::mpsc::sync_channel(LIVE_QUEUE);
    pair(Tx::Lossy(tx), rx, clock)
}

/// A tap for a run on simulated time whose MAVLink core runs on the run's own thread
/// ([`PacketTap::record_at`] with the packets' simulated times): nothing is dropped.
pub fn lockstep() -> (PacketTap, PacketFeed) {
    let (tx, rx) = std::sync::mpsc::channel();
    pair(Tx::Lossless(tx), rx, Arc::default())
}

fn pair(tx: Tx, rx: Receiver<Packet>, clock: Arc<AtomicU64>) -> (PacketTap, PacketFeed) {
    let dropped = Arc::new(AtomicU64::new(0));
    (
        PacketTap {
            tx,
            clock,
            dropped: dropped.clone(),
        },
        PacketFeed {
            rx: Arc::new(Mutex::new(rx)),
            dropped,
        },
    )
}

impl PacketTap {
    /// Queues `bytes`, stamped with the run's clock as last published.
    pub fn record(&self, dir: Direction, bytes: &[u8]) {
        self.queue(self.clock.load(Ordering::Relaxed), dir, bytes);
    }

    /// Queues `bytes` at run time `t`.
    pub fn record_at(&self, t: Duration, dir: Direction, bytes: &[u8]) {
        self.queue(u64::try_from(t.as_nanos()).unwrap_or(u64::MAX), dir, bytes);
    }

    fn queue(&self, t_ns: u64, dir: Direction, bytes: &[u8]) {
        let mut p = Packet {
            t_ns,
            dir,
            len: 0,
            bytes: [0; MAX_PACKET],
        };
        // Longer is not a MAVLink frame: counted as dropped rather than cut.
        if bytes.len() > MAX_PACKET {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        p.bytes[..bytes.len()].copy_from_slice(bytes);
        p.len = bytes.len() as u16;
        let sent = match &self.tx {
            Tx::Lossy(tx) => match tx.try_send(p) {
                Ok(()) => true,
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
            },
            Tx::Lossless(tx) => tx.send(p).is_ok(),
        };
        if !sent {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl PacketFeed {
    /// The next waiting packet, if any.
    pub fn try_recv(&self) -> Option<Packet> {
        let rx = self.rx.lock().ok()?;
        rx.try_recv().ok()
    }

    /// Packets dropped so far (a full live queue).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_full_live_queue_drops_and_counts_without_blocking() {
        let clock = Arc::new(AtomicU64::new(7));
        let (tap, feed) = live(clock.clone());
        for _ in 0..LIVE_QUEUE + 5 {
            tap.record(Direction::ToGcs, &[0xFD, 1, 2]);
        }
        assert_eq!(feed.dropped(), 5);
        let p = feed.try_recv().unwrap();
        assert_eq!(
            (p.t_ns, p.dir, p.bytes()),
            (7, Direction::ToGcs, &[0xFD, 1, 2][..])
        );
        tap.record(Direction::FromGcs, &[0u8; MAX_PACKET + 1]);
        assert_eq!(feed.dropped(), 6, "an over-long frame is counted, not cut");
    }

    #[test]
    fn a_lockstep_tap_keeps_every_packet_at_its_time() {
        let (tap, feed) = lockstep();
        for i in 0..10_000u64 {
            tap.record_at(Duration::from_micros(i), Direction::ToGcs, &[1]);
        }
        let mut n = 0;
        while let Some(p) = feed.try_recv() {
            assert_eq!(p.t_ns, n * 1000);
            n += 1;
        }
        assert_eq!((n, feed.dropped()), (10_000, 0));
    }
}
