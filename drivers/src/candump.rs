//! candump log files (`candump -l` format): a recorder that writes every frame seen on a bus,
//! a reader for files written here or by can-utils, and a replayer onto any [`CanBus`].
//!
//! A line is `(SECS.USECS) IFACE ID#DATA`, e.g. `(1700000000.123456) can0 080#0011223344556677`:
//! `ID` is 3 hex digits for a standard id and 8 for an extended one; `DATA` is 0..8 hex byte
//! pairs (can-utils also accepts `.` between bytes). Also accepted from can-utils files: remote
//! frames (`123#R`, `123#R4`), error frames (8-digit id with `CAN_ERR_FLAG` 0x20000000), a
//! `_L` DLC suffix, and a trailing direction flag (` R` or ` T`, written by newer candump).
//! CAN FD lines (`ID##FLAGS...`) are refused with an error naming the line (classic CAN only).

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use wipcar_dbc::{CanFrame, CanId};

use crate::Error;
use crate::bus::CanBus;
use crate::clock::Clock;
use crate::frame::RxFrame;

/// `CAN_ERR_FLAG` in a logged id: the line is an error frame.
pub const ERR_FLAG: u32 = 0x2000_0000;

/// What a log line carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFrame {
    /// A data frame (what replay sends).
    Data(CanFrame),
    /// A remote frame (id, requested length): kept for completeness, not replayed.
    Remote {
        /// The identifier.
        id: CanId,
        /// The requested length.
        dlc: u8,
    },
    /// An error frame (class bits without `CAN_ERR_FLAG`, data): not replayed.
    Error {
        /// Error class (`linux/can/error.h`).
        class: u32,
        /// The error frame's data bytes.
        data: [u8; 8],
    },
}

/// One line of a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogEntry {
    /// The logged time (wall clock seconds for candump, any epoch for logs written here).
    pub timestamp: Duration,
    /// The interface name.
    pub iface: String,
    /// The frame.
    pub frame: LogFrame,
    /// The direction flag if the line had one (`'R'` received, `'T'` transmitted).
    pub direction: Option<char>,
}

fn hex_val(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

fn parse_timestamp(tok: &str) -> Result<Duration, String> {
    let inner = tok
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| format!("timestamp {tok:?} is not (SECS.USECS)"))?;
    let (secs, frac) = inner
        .split_once('.')
        .ok_or_else(|| format!("timestamp {tok:?} has no fractional part"))?;
    let bad = || format!("timestamp {tok:?} is not (SECS.USECS)");
    if secs.is_empty() || frac.is_empty() || frac.len() > 9 {
        return Err(bad());
    }
    if !secs.bytes().all(|b| b.is_ascii_digit()) || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let secs: u64 = secs.parse().map_err(|_| bad())?;
    let mut nanos = 0u32;
    for (i, d) in frac.bytes().enumerate() {
        nanos += u32::from(d - b'0') * 10u32.pow(8 - i as u32);
    }
    Ok(Duration::new(secs, nanos))
}

fn parse_frame(tok: &str) -> Result<LogFrame, String> {
    let (id_s, rest) = tok
        .split_once('#')
        .ok_or_else(|| format!("frame {tok:?} has no '#'"))?;
    if rest.starts_with('#') {
        return Err(format!(
            "frame {tok:?} is CAN FD (##): only classic CAN is supported"
        ));
    }
    if id_s.is_empty() || !id_s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!("CAN id {id_s:?} is not hex"));
    }
    let raw = u32::from_str_radix(id_s, 16).map_err(|_| format!("CAN id {id_s:?} is not hex"))?;
    let mut error_class = None;
    let id = match id_s.len() {
        3 => CanId::standard(raw as u16)
            .map_err(|_| format!("standard CAN id {id_s} is above 7FF"))?,
        8 if raw & ERR_FLAG != 0 => {
            error_class = Some(raw & !ERR_FLAG & 0x1FFF_FFFF);
            CanId::Extended(0)
        }
        8 => {
            CanId::extended(raw).map_err(|_| format!("extended CAN id {id_s} is above 1FFFFFFF"))?
        }
        n => {
            return Err(format!(
                "CAN id {id_s:?} has {n} digits: 3 (standard) or 8 (extended) expected"
            ));
        }
    };
    // Remote frame: `R` with an optional length digit.
    if let Some(r) = rest.strip_prefix('R').or_else(|| rest.strip_prefix('r')) {
        let dlc = match r.as_bytes() {
            [] => 0,
            [d] if d.is_ascii_digit() && *d <= b'8' => d - b'0',
            _ => {
                return Err(format!(
                    "remote frame {tok:?}: length must be one digit 0..8"
                ));
            }
        };
        return Ok(LogFrame::Remote { id, dlc });
    }
    // Optional `_L` raw DLC suffix (len8_dlc): ignored for classic 8-byte frames.
    let data_s = match rest.split_once('_') {
        Some((d, dlc)) if dlc.len() == 1 && dlc.as_bytes()[0].is_ascii_hexdigit() => d,
        Some(_) => return Err(format!("frame {tok:?}: bad '_' DLC suffix")),
        None => rest,
    };
    let mut data = [0u8; 8];
    let mut len = 0usize;
    let mut hi: Option<u8> = None;
    for b in data_s.bytes() {
        if b == b'.' {
            if hi.is_some() {
                return Err(format!("frame {tok:?}: '.' inside a byte"));
            }
            continue;
        }
        let v = hex_val(b).ok_or_else(|| format!("frame {tok:?}: data is not hex"))?;
        match hi.take() {
            None => hi = Some(v),
            Some(h) => {
                if len == 8 {
                    return Err(format!("frame {tok:?}: more than 8 data bytes"));
                }
                data[len] = (h << 4) | v;
                len += 1;
            }
        }
    }
    if hi.is_some() {
        return Err(format!(
            "frame {tok:?}: odd number of hex digits in the data"
        ));
    }
    if let Some(class) = error_class {
        return Ok(LogFrame::Error { class, data });
    }
    CanFrame::new(id, &data[..len])
        .map(LogFrame::Data)
        .map_err(|e| e.to_string())
}

/// Parse one line. `Ok(None)` for a blank line.
pub fn parse_line(line: &str) -> Result<Option<LogEntry>, String> {
    let mut toks = line.split_ascii_whitespace();
    let Some(ts) = toks.next() else {
        return Ok(None);
    };
    let timestamp = parse_timestamp(ts)?;
    let iface = toks.next().ok_or("missing interface name")?;
    let frame = parse_frame(toks.next().ok_or("missing ID#DATA")?)?;
    let direction = match toks.next() {
        None => None,
        Some("R") => Some('R'),
        Some("T") => Some('T'),
        Some(other) => {
            return Err(format!(
                "unexpected {other:?} after the frame (only R or T)"
            ));
        }
    };
    if let Some(extra) = toks.next() {
        return Err(format!("unexpected {extra:?} at the end of the line"));
    }
    Ok(Some(LogEntry {
        timestamp,
        iface: iface.to_string(),
        frame,
        direction,
    }))
}

/// Upper-case hex digits of candump's ids and payloads.
const HEX_UPPER: &[u8; 16] = b"0123456789ABCDEF";

/// Appends `v` in upper-case hex, zero-padded to at least `min_digits` (candump's ids), as
/// `{v:0min_digitsX}` writes it.
fn push_hex(out: &mut String, v: u32, min_digits: u32) {
    let digits = (u32::BITS - v.leading_zeros()).div_ceil(4).max(min_digits);
    for k in (0..digits).rev() {
        out.push(char::from(HEX_UPPER[((v >> (4 * k)) & 15) as usize]));
    }
}

/// Append one log line (with `\n`) for a data frame: `(SECONDS.MICROS) IFACE ID#DATA`, the id
/// as three hex digits (standard) or eight (extended), as [`CanId`]'s `Display` writes it.
///
/// Written digit by digit rather than through `write!`: a recorder writes one line per frame
/// on the bus (about 3,000 a second live, 100,000 in a 30 s `--fast` demo), and the
/// formatting machinery was most of its thread's time.
pub fn format_line(out: &mut String, timestamp: Duration, iface: &str, frame: &CanFrame) {
    out.push('(');
    out.push_str(itoa::Buffer::new().format(timestamp.as_secs()));
    out.push('.');
    let micros = timestamp.subsec_micros();
    let mut div = 100_000;
    while div > 0 {
        out.push(char::from(b'0' + ((micros / div) % 10) as u8));
        div /= 10;
    }
    out.push_str(") ");
    out.push_str(iface);
    out.push(' ');
    match frame.id() {
        CanId::Standard(id) => push_hex(out, u32::from(id), 3),
        CanId::Extended(id) => push_hex(out, id, 8),
    }
    out.push('#');
    for &b in frame.data() {
        out.push(char::from(HEX_UPPER[usize::from(b >> 4)]));
        out.push(char::from(HEX_UPPER[usize::from(b & 15)]));
    }
    out.push('\n');
}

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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn ids_are_written_as_their_display_writes_them_even_out_of_range() {
        // A standard id is a public u16: one past 11 bits keeps all its digits, as
        // `{:03X}` does, rather than being cut to three.
        for id in [
            CanId::Standard(0x7),
            CanId::Standard(0x7FF),
            CanId::Standard(0x1ABC),
            CanId::Extended(0x1),
            CanId::Extended(0x1FFF_FFFF),
        ] {
            let f = CanFrame::new(id, &[0xAB]).unwrap();
            let mut s = String::new();
            format_line(&mut s, Duration::new(3, 4_000), "can0", &f);
            assert_eq!(s, format!("(3.000004) can0 {id}#AB\n"));
        }
    }

    #[test]
    fn lines_from_can_utils_parse() {
        let e = parse_line("(1700000000.123456) can0 080#0011223344556677")
            .unwrap()
            .unwrap();
        assert_eq!(e.timestamp, Duration::new(1_700_000_000, 123_456_000));
        assert_eq!(e.iface, "can0");
        assert_eq!(
            e.frame,
            LogFrame::Data(
                CanFrame::new(
                    CanId::Standard(0x80),
                    &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]
                )
                .unwrap()
            )
        );
        assert_eq!(e.direction, None);
        let e = parse_line("(0.000001) vcan0 1ABCDEF0# T").unwrap().unwrap();
        assert_eq!(
            e.frame,
            LogFrame::Data(CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[]).unwrap())
        );
        assert_eq!(e.direction, Some('T'));
        let e = parse_line("(1.5) vcan0 123#11.22.33 R").unwrap().unwrap();
        assert_eq!(
            e.frame,
            LogFrame::Data(CanFrame::new(CanId::Standard(0x123), &[0x11, 0x22, 0x33]).unwrap())
        );
        assert_eq!(e.direction, Some('R'));
        assert_eq!(
            parse_line("(1.000000) can0 123#R4").unwrap().unwrap().frame,
            LogFrame::Remote {
                id: CanId::Standard(0x123),
                dlc: 4
            }
        );
        assert_eq!(
            parse_line("(1.000000) can0 20000040#0000000000000000")
                .unwrap()
                .unwrap()
                .frame,
            LogFrame::Error {
                class: 0x40,
                data: [0; 8]
            }
        );
        assert_eq!(
            parse_line("(1.000000) can0 123#1122334455667788_9")
                .unwrap()
                .unwrap()
                .frame,
            LogFrame::Data(
                CanFrame::new(
                    CanId::Standard(0x123),
                    &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]
                )
                .unwrap()
            )
        );
        assert_eq!(parse_line("   ").unwrap(), None);
    }

    #[test]
    fn bad_lines_say_what_is_wrong() {
        for (line, why) in [
            ("1.0 can0 123#00", "(SECS.USECS)"),
            ("(1) can0 123#00", "fractional"),
            ("(1.0)", "interface"),
            ("(1.0) can0", "ID#DATA"),
            ("(1.0) can0 123", "no '#'"),
            ("(1.0) can0 123##0112233", "CAN FD"),
            ("(1.0) can0 12#00", "2 digits"),
            ("(1.0) can0 800#00", "above 7FF"),
            ("(1.0) can0 123#001", "odd number"),
            ("(1.0) can0 123#0011223344556677AA", "more than 8"),
            ("(1.0) can0 123#zz", "not hex"),
            ("(1.0) can0 123#00 X", "only R or T"),
            ("(1.0) can0 123#00 R extra", "end of the line"),
        ] {
            let e = parse_line(line).expect_err(line);
            assert!(e.contains(why), "{line}: {e}");
        }
        let e = read_log(
            &b"(1.0) can0 123#00\r\n(1.0) can0 1\xff3#00\n"[..],
            "bin.log",
        )
        .expect_err("not text");
        assert_eq!(e.to_string(), "bin.log:2: line is not UTF-8 text");
        let text = "(1.0) can0 123#00\n\n(1.1) can0 123#0\n";
        let e = read_log(text.as_bytes(), "demo.log").expect_err("line 3 is bad");
        assert_eq!(
            e.to_string(),
            "demo.log:3: frame \"123#0\": odd number of hex digits in the data"
        );
    }

    #[test]
    fn written_lines_read_back() {
        let frames = [
            CanFrame::new(
                CanId::Standard(0x80),
                &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77],
            )
            .unwrap(),
            CanFrame::new(CanId::Extended(0x1FFF_FFFF), &[]).unwrap(),
            CanFrame::new(CanId::Standard(0), &[0xFF]).unwrap(),
        ];
        let mut s = String::new();
        for (i, f) in frames.iter().enumerate() {
            format_line(
                &mut s,
                Duration::new(1_700_000_000, 123_456_789) + Duration::from_millis(i as u64),
                "can0",
                f,
            );
        }
        assert!(
            s.starts_with("(1700000000.123456) can0 080#0011223344556677\n"),
            "{s}"
        );
        let back = read_log(s.as_bytes(), "<mem>").unwrap();
        assert_eq!(back.len(), 3);
        for (e, f) in back.iter().zip(frames) {
            assert_eq!(e.frame, LogFrame::Data(f));
        }
        assert_eq!(back[2].timestamp, Duration::new(1_700_000_000, 125_456_000));
    }
}
