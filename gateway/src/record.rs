//! run.csv, one row per control cycle, with exactly the columns of
//! `shared/notes/interfaces.md`: the row type ([`CycleRow`]) and the one writer ([`RunCsv`]),
//! used by `run` on a vehicle and by every run of the lab; and can.log written from the
//! gateway's side of a lockstep ([`SimTimeCanLog`]); and a writer thread ([`WriterThread`])
//! that formats and writes either off the simulation's thread.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

use wipcar_dbc::CanFrame;
use wipcar_drivers::candump::format_line;

/// can.log of a lockstep run (in-process through a [`WriterThread`], or on the bus clock), in
/// candump -l format, each frame stamped with its step's simulated time, in bus order. (The live recorder, [`crate::live_run::can_log`], stamps the
/// wall clock instead.) A write error is kept and returned by [`SimTimeCanLog::finish`]: the
/// control loop never stops for its log.
pub struct SimTimeCanLog {
    w: BufWriter<File>,
    line: String,
    error: Option<io::Error>,
}

impl SimTimeCanLog {
    /// The interface name in the lines (the in-process recorder's, so the files compare).
    pub const IFACE: &'static str = "can0";

    /// Creates `path`.
    pub fn create(path: &Path) -> io::Result<Self> {
        let w = BufWriter::new(File::create(path)?);
        Ok(SimTimeCanLog {
            w,
            line: String::with_capacity(64),
            error: None,
        })
    }

    /// Appends one frame at simulated time `t`.
    pub fn frame(&mut self, t: Duration, f: &CanFrame) {
        self.line.clear();
        format_line(&mut self.line, t, Self::IFACE, f);
        if self.error.is_none()
            && let Err(e) = self.w.write_all(self.line.as_bytes())
        {
            self.error = Some(e);
        }
    }

    /// Flushes the file; the first write error, if any (the caller names the file).
    pub fn finish(mut self) -> io::Result<()> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.w.flush()
    }
}

/// What a [`WriterThread`] does with each item, and at the end.
pub trait Sink<T>: Send + 'static {
    /// Formats and writes one item.
    fn put(&mut self, item: &T) -> io::Result<()>;
    /// Flushes and closes.
    fn close(self) -> io::Result<()>;
}

impl Sink<(Duration, CanFrame)> for SimTimeCanLog {
    fn put(&mut self, (t, f): &(Duration, CanFrame)) -> io::Result<()> {
        self.frame(*t, f);
        match &self.error {
            // The thread stops at the first write error; finish() names the file.
            Some(e) => Err(io::Error::new(e.kind(), e.to_string())),
            None => Ok(()),
        }
    }
    fn close(self) -> io::Result<()> {
        self.finish()
    }
}

impl<W: Write + Send + 'static> Sink<CycleRow> for RunCsv<W> {
    fn put(&mut self, row: &CycleRow) -> io::Result<()> {
        self.write(row)
    }
    fn close(self) -> io::Result<()> {
        self.finish().map(drop)
    }
}

/// Items a [`WriterThread`] takes at a time.
const WRITER_BATCH: usize = 512;

/// Batches queued to a [`WriterThread`] at most; a full queue blocks the sender (backpressure:
/// an unpaced run waits for its logs, nothing is dropped).
const WRITER_QUEUE: usize = 64;

/// A thread that formats and writes items (run.csv rows, can.log frames) off the caller's
/// thread: in an unpaced lockstep run the formatting of floats is most of the work, and the
/// simulation's thread need not wait for it. Items go in batches over a bounded channel. A
/// write error ends the thread (later items are not written); [`WriterThread::finish`]
/// returns it.
pub struct WriterThread<T: Send + 'static> {
    name: String,
    tx: Option<SyncSender<Vec<T>>>,
    batch: Vec<T>,
    handle: Option<JoinHandle<io::Result<()>>>,
}

impl<T: Send + 'static> WriterThread<T> {
    /// Starts the thread `name` writing into `sink`.
    pub fn spawn<S: Sink<T>>(name: &str, mut sink: S) -> io::Result<Self> {
        let (tx, rx) = sync_channel::<Vec<T>>(WRITER_QUEUE);
        let handle = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                for batch in rx {
                    for item in &batch {
                        sink.put(item)?;
                    }
                }
                sink.close()
            })?;
        Ok(WriterThread {
            name: name.to_string(),
            tx: Some(tx),
            batch: Vec::with_capacity(WRITER_BATCH),
            handle: Some(handle),
        })
    }

    /// Queues one item.
    pub fn push(&mut self, item: T) {
        self.batch.push(item);
        if self.batch.len() >= WRITER_BATCH {
            self.send_batch();
        }
    }

    fn send_batch(&mut self) {
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(WRITER_BATCH));
        // A send fails only when the thread ended on a write error, which finish() returns.
        if let Some(tx) = &self.tx
            && tx.send(batch).is_err()
        {
            self.tx = None;
        }
    }

    /// Writes what is queued, closes the sink, ends the thread; its first error.
    pub fn finish(mut self) -> io::Result<()> {
        self.close()
    }

    fn close(&mut self) -> io::Result<()> {
        if !self.batch.is_empty() {
            self.send_batch();
        }
        self.tx = None;
        match self.handle.take() {
            Some(h) => h
                .join()
                .unwrap_or_else(|_| Err(io::Error::other(format!("{} panicked", self.name)))),
            None => Ok(()),
        }
    }
}

impl<T: Send + 'static> Drop for WriterThread<T> {
    fn drop(&mut self) {
        // Not finished (an early return): what was queued is still written.
        if let Err(e) = self.close() {
            tracing::warn!(error = %e, thread = %self.name, "writer thread");
        }
    }
}

/// run.csv's columns, in order (the interface users script against).
pub const RUN_CSV_COLUMNS: [&str; 26] = [
    "t",
    "state",
    "ref_heading",
    "ref_tilt",
    "ref_speed",
    "meas_heading",
    "meas_tilt",
    "meas_heading_rate",
    "meas_tilt_rate",
    "meas_speed",
    "true_heading",
    "true_distance",
    "true_tilt",
    "true_heading_rate",
    "true_speed",
    "true_tilt_rate",
    "cmd_torque_left",
    "cmd_torque_right",
    "applied_torque_left",
    "applied_torque_right",
    "disturbance_heading",
    "disturbance_forward",
    "disturbance_tilt",
    "weight_norm_heading",
    "weight_norm_tilt",
    "cycle_latency_us",
];

/// The simulated vehicle's ground truth at a cycle (absent on a real vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// The true generalised coordinates, the paper's zeta = [heading (rad), distance (m),
    /// tilt (rad)]: run.csv's true_heading, true_distance, true_tilt.
    pub zeta: [f64; 3],
    /// Their rates, zeta_dot = [heading rate (rad/s), speed (m/s), tilt rate (rad/s)]:
    /// true_heading_rate, true_speed, true_tilt_rate.
    pub zeta_dot: [f64; 3],
    /// Torques the motors apply [left, right], N m.
    pub applied_torque: [f64; 2],
    /// Disturbances on the [heading, forward, tilt] rows (N m, N, N m).
    pub disturbance: [f64; 3],
}

/// One control cycle, as logged.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleRow {
    /// Cycle time, s.
    pub t: f64,
    /// Supervisor state name.
    pub state: &'static str,
    /// Heading reference, rad.
    pub ref_heading: f64,
    /// Tilt reference (from the outer speed loop), rad.
    pub ref_tilt: f64,
    /// Speed reference (pedals), m/s.
    pub ref_speed: f64,
    /// Measured (unwrapped) heading, rad.
    pub meas_heading: f64,
    /// Measured tilt, rad.
    pub meas_tilt: f64,
    /// Measured heading rate, rad/s.
    pub meas_heading_rate: f64,
    /// Measured tilt rate, rad/s.
    pub meas_tilt_rate: f64,
    /// Speed from the wheel speeds, m/s.
    pub meas_speed: f64,
    /// Ground truth, when simulated.
    pub truth: Option<Truth>,
    /// Commanded torques after the limits [left, right], N m.
    pub cmd_torque: [f64; 2],
    /// Heading network weight norm.
    pub weight_norm_heading: f64,
    /// Tilt network weight norm.
    pub weight_norm_tilt: f64,
    /// IMU frame to last torque frame, us (compute time in virtual time).
    pub cycle_latency_us: f64,
}

/// Writes run.csv rows (a header first). Allocation-free per row after the first.
///
/// A row is formatted into a reused line, its numbers by `zmij`: the shortest text that reads
/// back as the same `f64` (about four times faster than `Display`), integers with their `.0`
/// (`1.0`, `-0.0`), magnitudes outside 1e-5..1e16 in exponent form (`1e-7`, `1e16`), which
/// every CSV reader takes; `NaN`, `inf`, `-inf` as `Display` writes them. Then the line is
/// written whole.
pub struct RunCsv<W: Write> {
    out: W,
    line: String,
}

/// Appends `v` and a comma: the shortest round-trip text, `NaN` / `inf` / `-inf` when not
/// finite (as `Display` writes them).
fn push_num(line: &mut String, v: f64) {
    if v.is_finite() {
        line.push_str(zmij::Buffer::new().format_finite(v));
    } else {
        use std::fmt::Write as _;
        let _ = write!(line, "{v}");
    }
    line.push(',');
}

impl<W: Write> RunCsv<W> {
    /// Writes the header.
    pub fn new(mut out: W) -> io::Result<Self> {
        writeln!(out, "{}", RUN_CSV_COLUMNS.join(","))?;
        Ok(RunCsv {
            out,
            line: String::with_capacity(512),
        })
    }

    /// Writes one row.
    pub fn write(&mut self, r: &CycleRow) -> io::Result<()> {
        use std::fmt::Write as _;
        let l = &mut self.line;
        l.clear();
        let _ = write!(l, "{:.4},{},", r.t, r.state);
        for v in [
            r.ref_heading,
            r.ref_tilt,
            r.ref_speed,
            r.meas_heading,
            r.meas_tilt,
            r.meas_heading_rate,
            r.meas_tilt_rate,
            r.meas_speed,
        ] {
            push_num(l, v);
        }
        match &r.truth {
            Some(tr) => tr
                .zeta
                .iter()
                .chain(&tr.zeta_dot)
                .for_each(|&v| push_num(l, v)),
            None => l.push_str(",,,,,,"),
        }
        push_num(l, r.cmd_torque[0]);
        push_num(l, r.cmd_torque[1]);
        match &r.truth {
            Some(tr) => tr
                .applied_torque
                .iter()
                .chain(&tr.disturbance)
                .for_each(|&v| push_num(l, v)),
            None => l.push_str(",,,,,"),
        }
        push_num(l, r.weight_norm_heading);
        push_num(l, r.weight_norm_tilt);
        let _ = writeln!(l, "{:.3}", r.cycle_latency_us);
        self.out.write_all(l.as_bytes())
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn header_is_exactly_the_interface() {
        let csv = RunCsv::new(Vec::new()).unwrap().finish().unwrap();
        let text = String::from_utf8(csv).unwrap();
        assert_eq!(
            text.trim_end(),
            "t,state,ref_heading,ref_tilt,ref_speed,meas_heading,meas_tilt,meas_heading_rate,\
             meas_tilt_rate,meas_speed,true_heading,true_distance,true_tilt,true_heading_rate,\
             true_speed,true_tilt_rate,cmd_torque_left,cmd_torque_right,applied_torque_left,\
             applied_torque_right,disturbance_heading,disturbance_forward,disturbance_tilt,\
             weight_norm_heading,weight_norm_tilt,cycle_latency_us"
        );
    }

    #[test]
    fn rows_have_every_column_with_and_without_truth() {
        let mut w = RunCsv::new(Vec::new()).unwrap();
        let mut row = CycleRow {
            t: 0.002,
            state: "armed",
            ref_heading: 0.1,
            cmd_torque: [1.5, -2.5],
            cycle_latency_us: 12.3456,
            ..CycleRow::default()
        };
        w.write(&row).unwrap();
        row.truth = Some(Truth {
            zeta: [0.25, 0.0, 0.0],
            applied_torque: [1.0, 2.0],
            disturbance: [0.5, 0.6, 0.7],
            ..Truth::default()
        });
        w.write(&row).unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        for l in &lines {
            assert_eq!(l.split(',').count(), RUN_CSV_COLUMNS.len(), "{l}");
        }
        let vehicle: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(vehicle[0], "0.0020");
        assert_eq!(vehicle[1], "armed");
        assert_eq!(vehicle[10], "", "true_heading empty on a vehicle");
        assert_eq!(vehicle[16], "1.5");
        assert_eq!(vehicle[18], "", "applied empty on a vehicle");
        assert_eq!(vehicle[25], "12.346");
        let sim: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(sim[10], "0.25");
        assert_eq!(sim[18], "1.0");
        assert_eq!(sim[22], "0.7");
    }

    #[test]
    fn numbers_read_back_as_the_same_f64() {
        let values = [
            0.1 + 0.2,
            -1e-7,
            1e16,
            f64::MIN_POSITIVE,
            f64::MAX,
            -0.0,
            0.30000000000000004,
            std::f64::consts::PI,
        ];
        let mut w = RunCsv::new(Vec::new()).unwrap();
        for &v in &values {
            w.write(&CycleRow {
                ref_heading: v,
                meas_speed: f64::NAN,
                weight_norm_tilt: f64::NEG_INFINITY,
                ..CycleRow::default()
            })
            .unwrap();
        }
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        for (line, &v) in text.lines().skip(1).zip(&values) {
            let cols: Vec<&str> = line.split(',').collect();
            let back: f64 = cols[2].parse().unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{line}");
            assert_eq!(cols[9], "NaN");
            assert_eq!(cols[24], "-inf");
        }
    }
}
