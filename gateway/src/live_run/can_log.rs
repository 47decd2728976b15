//! can.log of a live run: a recorder thread on a second handle of the same bus (it sees both
//! directions), polled every 20 ms, in candump -l format with wall-clock timestamps; each frame
//! also goes to run.mcap's queue, when there is one, with its time on the run's clock.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use std::io::Write;

use wipcar_drivers::candump::{Recorder, format_line};
use wipcar_drivers::{Bus, CanBus, SharedClock};

use super::LiveRunError;
use crate::run_mcap::{LossyQueue, McapItem};

/// Starts the recorder writing `path`, on a second handle of `bus` (in-process), or on a new
/// handle opened at `second_addr` (SocketCAN, socketcand); without one, nothing is recorded.
/// It stops 30 ms after `stop` is set, having written what was left.
pub fn spawn(
    rt: &tokio::runtime::Runtime,
    path: &Path,
    bus: &Bus,
    second_addr: Option<&str>,
    clock: &SharedClock,
    stop: Arc<AtomicBool>,
    mcap: Option<LossyQueue>,
) -> Result<Option<JoinHandle<()>>, LiveRunError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|source| LiveRunError::Io {
            path: format!("log.dir {}", parent.display()),
            source,
        })?;
    }
    let file = BufWriter::new(File::create(path).map_err(|source| LiveRunError::Io {
        path: path.display().to_string(),
        source,
    })?);
    let rec_bus = match (bus, second_addr) {
        (Bus::Inproc(h), _) => Bus::Inproc(h.bus().handle_with(false)),
        (_, Some(addr)) => super::open_bus(rt, addr, clock.clone())?,
        (_, None) => return Ok(None),
    };
    let offset = Recorder::<Bus, BufWriter<File>>::wall_clock_offset(&**clock);
    Ok(Some(std::thread::spawn(move || {
        let mut r = LineWriter {
            bus: rec_bus,
            out: file,
            offset,
            line: String::with_capacity(64),
            mcap,
        };
        while !stop.load(Ordering::Relaxed) {
            if r.record_available().is_err() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(30));
        let _ = r.record_available();
    })))
}

/// The recorder: each frame as a candump -l line (the drivers' [`format_line`], as their
/// `Recorder` writes it) and to run.mcap's queue.
struct LineWriter {
    bus: Bus,
    out: BufWriter<File>,
    offset: Duration,
    line: String,
    mcap: Option<LossyQueue>,
}

impl LineWriter {
    fn record_available(&mut self) -> std::io::Result<()> {
        loop {
            match self.bus.try_recv() {
                Ok(Some(rx)) => {
                    self.line.clear();
                    format_line(
                        &mut self.line,
                        rx.timestamp.saturating_add(self.offset),
                        "can0",
                        &rx.frame,
                    );
                    self.out.write_all(self.line.as_bytes())?;
                    if let Some(q) = &self.mcap {
                        q.push(McapItem::Frame(rx.timestamp, rx.frame));
                    }
                }
                Ok(None) => break,
                Err(wipcar_drivers::Error::RxOverflow { dropped }) => {
                    tracing::warn!(dropped, "can.log recorder: frames lost by the bus handle");
                }
                Err(e) => return Err(std::io::Error::other(e.to_string())),
            }
        }
        self.out.flush()
    }
}
