//! can.log of a live run: a recorder thread on a second handle of the same bus (it sees both
//! directions), polled every 20 ms, in candump -l format with wall-clock timestamps.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use wipcar_drivers::candump::Recorder;
use wipcar_drivers::{Bus, SharedClock};

use super::LiveRunError;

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
        let mut r = Recorder::new(rec_bus, file, "can0").with_offset(offset);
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
