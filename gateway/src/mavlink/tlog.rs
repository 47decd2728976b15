//! `telemetry.tlog`: every frame sent and received, each as an 8-byte big-endian timestamp
//! (microseconds since the Unix epoch) followed by the raw packet — the format of MAVProxy's
//! and QGroundControl's telemetry logs, read by pymavlink's `mavlogdump.py`.
//!
//! Writing happens on its own thread behind a bounded queue: a slow disk drops log entries
//! (counted), it never delays the MAVLink service.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Queue length between the service and the writer thread.
const QUEUE: usize = 4096;

/// A tlog file being written.
pub struct TlogWriter {
    tx: Option<SyncSender<(u64, Arc<[u8]>)>>,
    dropped: Arc<AtomicU64>,
    thread: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    path: PathBuf,
}

/// Microseconds since the Unix epoch, now.
pub fn unix_micros() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// One tlog record (timestamp + packet) appended to `out` (for writers without the thread,
/// e.g. a virtual-time run).
pub fn record(out: &mut Vec<u8>, timestamp_us: u64, packet: &[u8]) {
    out.extend_from_slice(&timestamp_us.to_be_bytes());
    out.extend_from_slice(packet);
}

impl TlogWriter {
    /// Create (truncate) the file and start the writer thread.
    pub fn create(path: &Path) -> std::io::Result<TlogWriter> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let file = std::fs::File::create(path)?;
        let (tx, rx) = sync_channel::<(u64, Arc<[u8]>)>(QUEUE);
        let thread = std::thread::Builder::new()
            .name("mavlink-tlog".into())
            .spawn(move || {
                let mut w = std::io::BufWriter::new(file);
                loop {
                    match rx.recv_timeout(Duration::from_millis(500)) {
                        Ok((t, p)) => {
                            w.write_all(&t.to_be_bytes())?;
                            w.write_all(&p)?;
                        }
                        Err(RecvTimeoutError::Timeout) => w.flush()?,
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                }
                w.flush()
            })?;
        Ok(TlogWriter {
            tx: Some(tx),
            dropped: Arc::new(AtomicU64::new(0)),
            thread: Some(thread),
            path: path.to_path_buf(),
        })
    }

    /// Queue one packet, stamped now. Never blocks; a full queue drops it (counted).
    pub fn write(&self, packet: &Arc<[u8]>) {
        self.write_at(unix_micros(), packet);
    }

    /// Queue one packet with a given timestamp (µs since the Unix epoch).
    pub fn write_at(&self, timestamp_us: u64, packet: &Arc<[u8]>) {
        let Some(tx) = &self.tx else { return };
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
            tx.try_send((timestamp_us, packet.clone()))
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Entries dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Flush and close (also done on drop; this reports the error).
    pub fn close(mut self) -> std::io::Result<()> {
        self.finish()
    }

    fn finish(&mut self) -> std::io::Result<()> {
        self.tx = None;
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(std::io::Error::other(format!(
                "{}: tlog writer thread panicked",
                self.path.display()
            ))),
            None => Ok(()),
        }
    }
}

impl Drop for TlogWriter {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            tracing::error!(file = %self.path.display(), error = %e, "tlog not completely written");
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn records_are_timestamp_then_packet() {
        let dir = std::env::temp_dir().join(format!("wipcar-tlog-{}", std::process::id()));
        let path = dir.join("t.tlog");
        let w = TlogWriter::create(&path).unwrap();
        let p: Arc<[u8]> = Arc::from(&[0xFDu8, 1, 2][..]);
        w.write_at(0x0102_0304_0506_0708, &p);
        w.close().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes, [1, 2, 3, 4, 5, 6, 7, 8, 0xFD, 1, 2]);
        let mut v = Vec::new();
        record(&mut v, 0x0102_0304_0506_0708, &[0xFD, 1, 2]);
        assert_eq!(v, bytes);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
