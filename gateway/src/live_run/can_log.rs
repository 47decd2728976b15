//! can.log of a live run: a recorder thread on a second handle of the same bus (it sees both
//! directions), polled every 20 ms, in candump -l format with wall-clock timestamps; each frame
//! also goes to run.mcap's queue, when there is one, with its time on the run's clock (its
//! arrival, where the transport stamps that). Either output alone is recorded too.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use std::io::Write;

use wipcar_drivers::candump::{Recorder, format_line};
use wipcar_drivers::{Bus, CanBus, SharedClock};

use super::LiveRunError;
use crate::run_mcap::{LossyQueue, TimedFrame};

/// The longest a frame is taken to have waited in the kernel before the recorder read it: the
/// 20 ms poll with room for a late wake-up.
const MAX_KERNEL_WAIT: Duration = Duration::from_millis(250);

/// Starts the recorder writing `path` (can.log, when given) and feeding `mcap` (run.mcap's
/// queue, when given), on a second handle of `bus` (in-process), or on a new handle opened at
/// `second_addr` (SocketCAN, socketcand); without one, or with neither output, nothing is
/// recorded. It stops 30 ms after `stop` is set, having written what was left. A write error
/// ends can.log, not the recorder (run.mcap still gets the frames): the thread returns it.
pub fn spawn(
    rt: &tokio::runtime::Runtime,
    path: Option<&Path>,
    bus: &Bus,
    second_addr: Option<&str>,
    clock: &SharedClock,
    stop: Arc<AtomicBool>,
    mcap: Option<LossyQueue<TimedFrame>>,
) -> Result<Option<JoinHandle<Option<LiveRunError>>>, LiveRunError> {
    if path.is_none() && mcap.is_none() {
        return Ok(None);
    }
    let file = match path {
        Some(path) => {
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent).map_err(|source| LiveRunError::Io {
                    path: format!("log.dir {}", parent.display()),
                    source,
                })?;
            }
            Some(BufWriter::new(File::create(path).map_err(|source| {
                LiveRunError::Io {
                    path: path.display().to_string(),
                    source,
                }
            })?))
        }
        None => None,
    };
    let rec_bus = match (bus, second_addr) {
        (Bus::Inproc(h), _) => Bus::Inproc(h.bus().handle_with(false)),
        (_, Some(addr)) => super::open_bus(rt, addr, clock.clone())?,
        (_, None) => return Ok(None),
    };
    let offset = Recorder::<Bus, BufWriter<File>>::wall_clock_offset(&**clock);
    let can_log_path = path.map(Path::to_path_buf);
    Ok(Some(std::thread::spawn(move || {
        let mut r = LineWriter {
            bus: rec_bus,
            out: file.map(|f| (f, can_log_path.unwrap_or_default())),
            out_error: None,
            offset,
            line: String::with_capacity(64),
            mcap,
            last_mcap_t: Duration::ZERO,
        };
        while !stop.load(Ordering::Relaxed) {
            if let Err(e) = r.record_available() {
                tracing::error!("bus recorder (can.log, run.mcap) stopped: {e}");
                return r.out_error;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(30));
        if let Err(e) = r.record_available() {
            tracing::error!("bus recorder (can.log, run.mcap): {e}");
        }
        r.out_error
    })))
}

/// The recorder: each frame as a candump -l line (the drivers' [`format_line`], as their
/// `Recorder` writes it) and to run.mcap's queue.
struct LineWriter {
    bus: Bus,
    /// can.log and its path, until it is done with or fails.
    out: Option<(BufWriter<File>, PathBuf)>,
    /// can.log's write error.
    out_error: Option<LiveRunError>,
    offset: Duration,
    line: String,
    mcap: Option<LossyQueue<TimedFrame>>,
    /// The last frame's time in run.mcap (its frames' times never go back).
    last_mcap_t: Duration,
}

impl LineWriter {
    /// can.log's write error: the file is given up (reported once), the recording goes on.
    fn can_log_failed(&mut self, e: std::io::Error) {
        if let Some((_, path)) = self.out.take() {
            tracing::error!(
                "{}: {e}; can.log ends here, the run goes on",
                path.display()
            );
            self.out_error = Some(LiveRunError::Io {
                path: path.display().to_string(),
                source: e,
            });
        }
    }

    /// Records what the bus holds; a bus error ends the recording.
    fn record_available(&mut self) -> Result<(), wipcar_drivers::Error> {
        loop {
            match self.bus.try_recv() {
                Ok(Some(rx)) => {
                    if let Some((out, _)) = &mut self.out {
                        self.line.clear();
                        format_line(
                            &mut self.line,
                            rx.timestamp.saturating_add(self.offset),
                            "can0",
                            &rx.frame,
                        );
                        if let Err(e) = out.write_all(self.line.as_bytes()) {
                            self.can_log_failed(e);
                        }
                    }
                    if let Some(q) = &self.mcap {
                        // run.mcap's time axis is the cycles': a frame read up to a poll
                        // period after it arrived is put back at its arrival where the
                        // transport stamped that (SocketCAN's kernel stamp, its wait in the
                        // kernel), never before the frame recorded before it.
                        // (The wait is a wall-clock difference: a clock step can inflate
                        // it, so it is taken at most up to MAX_KERNEL_WAIT.)
                        let arrived = rx.kernel.map_or(rx.timestamp, |k| {
                            rx.timestamp.saturating_sub(k.waited.min(MAX_KERNEL_WAIT))
                        });
                        self.last_mcap_t = arrived.max(self.last_mcap_t);
                        q.push((self.last_mcap_t, rx.frame));
                    }
                }
                Ok(None) => break,
                Err(wipcar_drivers::Error::RxOverflow { dropped }) => {
                    tracing::warn!(dropped, "can.log recorder: frames lost by the bus handle");
                }
                Err(e) => return Err(e),
            }
        }
        if let Some((out, _)) = &mut self.out
            && let Err(e) = out.flush()
        {
            self.can_log_failed(e);
        }
        Ok(())
    }
}
