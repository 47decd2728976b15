//! candump log files (`candump -l` format): a recorder that writes every frame seen on a bus,
//! a reader for files written here or by can-utils, and a replayer onto any [`CanBus`].
//!
//! A line is `(SECS.USECS) IFACE ID#DATA`, e.g. `(1700000000.123456) can0 080#0011223344556677`:
//! `ID` is 3 hex digits for a standard id and 8 for an extended one; `DATA` is 0..8 hex byte
//! pairs (can-utils also accepts `.` between bytes). Also accepted from can-utils files: remote
//! frames (`123#R`, `123#R4`), error frames (8-digit id with `CAN_ERR_FLAG` 0x20000000), a
//! `_L` DLC suffix, and a trailing direction flag (` R` or ` T`, written by newer candump).
//! CAN FD frames are `ID##FDATA`: one hex digit of flags `F` (bit rate switch 1, error state
//! indicator 2, as candump writes `CANFD_BRS`/`CANFD_ESI`), then up to 64 data bytes, one of
//! the FD lengths (0..8, 12, 16, 20, 24, 32, 48, 64).

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use wipcar_dbc::CanFrame;

use crate::Error;
use crate::bus::CanBus;
use crate::clock::Clock;
use crate::frame::RxFrame;

mod line;

pub use line::{ERR_FLAG, LogEntry, LogFrame, format_line, parse_line};

/// Read a whole log, stopping at the first bad line (the error names file and line).
/// Lines may end in `\n` or `\r\n`; a line that is not UTF-8 text is an error too.
pub fn read_log(
    mut reader: impl BufRead,
    path: impl Into<PathBuf>,
) -> Result<Vec<LogEntry>, Error> {
    let path = path.into();
    let mut out = Vec::new();
    let mut buf = Vec::new();
    let mut line_no = 0usize;
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|e| Error::io(format!("read {}", path.display()), e))?;
        if n == 0 {
            return Ok(out);
        }
        line_no += 1;
        let bad = |reason: String| Error::Candump {
            path: path.clone(),
            line: line_no,
            reason,
        };
        let text =
            std::str::from_utf8(&buf).map_err(|_| bad("line is not UTF-8 text".to_string()))?;
        match parse_line(text.trim_end_matches(['\n', '\r'])) {
            Ok(Some(e)) => out.push(e),
            Ok(None) => {}
            Err(reason) => return Err(bad(reason)),
        }
    }
}

/// Read a log file.
pub fn read_log_file(path: impl AsRef<Path>) -> Result<Vec<LogEntry>, Error> {
    let path = path.as_ref();
    let f =
        std::fs::File::open(path).map_err(|e| Error::io(format!("open {}", path.display()), e))?;
    read_log(std::io::BufReader::new(f), path)
}

/// What a recorder or replayer did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogStats {
    /// Frames written (recorder) or sent (replayer).
    pub frames: u64,
    /// Frames the recorder's bus handle lost (reported by the bus as overflow).
    pub lost: u64,
    /// Lines not replayed because they are remote or error frames, or on another interface.
    pub skipped: u64,
}

/// Writes every frame a bus handle receives as a `candump -l` line.
///
/// Give it its own handle (opened with "receive own" if it should also log what that handle
/// sends). Timestamps are the handle's receive timestamps plus an offset (default zero; use
/// [`Recorder::wall_clock_offset`] for wall-clock times like candump's).
pub struct Recorder<B, W> {
    bus: B,
    out: W,
    iface: String,
    offset: Duration,
    line: String,
    stats: LogStats,
}

impl<B: CanBus, W: Write> Recorder<B, W> {
    /// A recorder of `bus` writing to `out`, naming the interface `iface` in each line.
    pub fn new(bus: B, out: W, iface: &str) -> Self {
        Recorder {
            bus,
            out,
            iface: iface.to_string(),
            offset: Duration::ZERO,
            line: String::with_capacity(64),
            stats: LogStats::default(),
        }
    }

    /// Add `offset` to every timestamp.
    pub fn with_offset(mut self, offset: Duration) -> Self {
        self.offset = offset;
        self
    }

    /// The offset that turns `clock` times into wall-clock (UNIX) times, as candump writes.
    pub fn wall_clock_offset(clock: &dyn Clock) -> Duration {
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        wall.saturating_sub(clock.now())
    }

    fn write(&mut self, rx: &RxFrame) -> Result<(), Error> {
        self.line.clear();
        format_line(
            &mut self.line,
            rx.timestamp.saturating_add(self.offset),
            &self.iface,
            &rx.frame,
        );
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|e| Error::io("candump recorder: write", e))?;
        self.stats.frames += 1;
        Ok(())
    }

    /// Write everything already received (lock-step use), then flush. Returns lines written.
    pub fn record_available(&mut self) -> Result<u64, Error> {
        let before = self.stats.frames;
        loop {
            match self.bus.try_recv() {
                Ok(Some(rx)) => self.write(&rx)?,
                Ok(None) => break,
                Err(Error::RxOverflow { dropped }) => self.lost(dropped),
                Err(e) => return Err(e),
            }
        }
        self.flush()?;
        Ok(self.stats.frames - before)
    }

    fn lost(&mut self, dropped: u64) {
        self.stats.lost += dropped;
        tracing::warn!(dropped, iface = %self.iface, "candump recorder: frames lost by the bus handle");
    }

    /// Flush the writer.
    pub fn flush(&mut self) -> Result<(), Error> {
        self.out
            .flush()
            .map_err(|e| Error::io("candump recorder: flush", e))
    }

    /// Record until the bus closes (returns the stats) or an I/O error. The writer is flushed
    /// whenever the bus goes quiet.
    pub async fn run_until_closed(mut self) -> Result<LogStats, Error> {
        loop {
            match self.bus.recv().await {
                Ok(rx) => {
                    self.write(&rx)?;
                    self.record_available()?;
                }
                Err(Error::RxOverflow { dropped }) => self.lost(dropped),
                Err(Error::Closed(_)) => {
                    self.flush()?;
                    return Ok(self.stats);
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// What was recorded so far.
    pub fn stats(&self) -> LogStats {
        self.stats
    }

    /// The writer back (flush first).
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// How a replay paces the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing {
    /// Keep the gaps between the logged timestamps.
    Original,
    /// Send as fast as the bus takes them.
    AsFastAsPossible,
}

/// Plays log entries onto a bus, in order. Steppable (`send_due`, for virtual time) or as an
/// async run (`run`).
#[derive(Debug)]
pub struct Replayer {
    entries: Vec<LogEntry>,
    next: usize,
    only_iface: Option<String>,
    stats: LogStats,
}

impl Replayer {
    /// A replayer of `entries` (in file order).
    pub fn new(entries: Vec<LogEntry>) -> Self {
        Replayer {
            entries,
            next: 0,
            only_iface: None,
            stats: LogStats::default(),
        }
    }

    /// Replay only lines of interface `iface` (others are skipped and counted).
    pub fn only_interface(mut self, iface: &str) -> Self {
        self.only_iface = Some(iface.to_string());
        self
    }

    /// The first entry's timestamp: the log's time zero.
    pub fn start_time(&self) -> Option<Duration> {
        self.entries.first().map(|e| e.timestamp)
    }

    /// True when every entry was handled.
    pub fn is_done(&self) -> bool {
        self.next >= self.entries.len()
    }

    /// Time (since the log's start) of the next entry.
    pub fn next_due(&self) -> Option<Duration> {
        let t0 = self.start_time()?;
        self.entries
            .get(self.next)
            .map(|e| e.timestamp.saturating_sub(t0))
    }

    fn step(&mut self, bus: &impl CanBus) -> Result<Option<CanFrame>, Error> {
        let e = &self.entries[self.next];
        self.next += 1;
        let wanted = self.only_iface.as_ref().is_none_or(|i| *i == e.iface);
        match e.frame {
            LogFrame::Data(f) if wanted => bus.try_send(f).map(|_| Some(f)).map_err(|err| {
                if matches!(err, Error::TxQueueFull) {
                    self.next -= 1;
                }
                err
            }),
            _ => {
                self.stats.skipped += 1;
                Ok(None)
            }
        }
    }

    /// Send (with `try_send`) every entry due at `elapsed` since the log's start. Returns how
    /// many frames were sent. On [`Error::TxQueueFull`] the entry stays for the next call.
    pub fn send_due(&mut self, bus: &impl CanBus, elapsed: Duration) -> Result<usize, Error> {
        let mut sent = 0;
        while let Some(due) = self.next_due() {
            if due > elapsed {
                break;
            }
            if self.step(bus)?.is_some() {
                self.stats.frames += 1;
                sent += 1;
            }
        }
        Ok(sent)
    }

    /// Play everything onto `bus` (real time, tokio), then return the stats. With
    /// [`Timing::Original`] each frame goes out at its logged offset from the first one, or up
    /// to one tokio timer tick (1 ms) later; for exact timing use [`send_due`](Self::send_due)
    /// in virtual time.
    pub async fn run(mut self, bus: &impl CanBus, timing: Timing) -> Result<LogStats, Error> {
        let start = tokio::time::Instant::now();
        while let Some(due) = self.next_due() {
            if timing == Timing::Original {
                tokio::time::sleep_until(start + due).await;
            }
            let e = &self.entries[self.next];
            self.next += 1;
            let wanted = self.only_iface.as_ref().is_none_or(|i| *i == e.iface);
            match e.frame {
                LogFrame::Data(f) if wanted => {
                    bus.send(f).await?;
                    self.stats.frames += 1;
                }
                _ => self.stats.skipped += 1,
            }
        }
        Ok(self.stats)
    }

    /// What was replayed so far.
    pub fn stats(&self) -> LogStats {
        self.stats
    }
}
