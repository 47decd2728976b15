//! The cycle rows of a live run: the control thread pushes each cycle's row into a bounded
//! queue without blocking ([`RowQueue`]: a full queue drops the row, counted, never a cycle);
//! the writer thread writes run.csv and keeps the rows the caller asked for.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

use super::LiveRunError;
use crate::control_cycle::CycleReport;
use crate::record::{CycleRow, RunCsv};

/// Rows the queue holds: 16 s at 500 Hz.
const QUEUE_ROWS: usize = 8192;

/// The control thread's end of the row queue: each row with its reference time.
pub struct RowQueue {
    tx: SyncSender<(CycleRow, f64)>,
    dropped: Arc<AtomicU64>,
}

impl RowQueue {
    /// A queue and the writer's end.
    pub fn new() -> (Self, Receiver<(CycleRow, f64)>) {
        let (tx, rx) = sync_channel(QUEUE_ROWS);
        (
            RowQueue {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
            },
            rx,
        )
    }

    /// The count of rows dropped because the queue was full.
    pub fn dropped(&self) -> Arc<AtomicU64> {
        self.dropped.clone()
    }

    /// Queues the cycle's row, or counts it dropped (never blocks).
    pub fn push(&self, r: &CycleReport) {
        if self.tx.try_send((r.row, r.ref_t)).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Starts the writer: run.csv to `csv` (when given); with `keep`, the rows are returned with the
/// scenario's time (since arming) in `t`, room for `rows_hint` of them made up front (no
/// reallocation, a copy and page faults on fresh memory, in the middle of a real-time run).
/// It ends when the queue's sender is dropped (the control thread ended).
pub fn spawn(
    rx: Receiver<(CycleRow, f64)>,
    csv: Option<PathBuf>,
    keep: bool,
    rows_hint: usize,
) -> Result<JoinHandle<Result<Vec<CycleRow>, LiveRunError>>, LiveRunError> {
    std::thread::Builder::new()
        .name("wipcar-rows".into())
        .spawn(move || write_rows(&rx, csv, keep, rows_hint))
        .map_err(|source| LiveRunError::Start {
            what: "row writer thread",
            source,
        })
}

fn write_rows(
    rx: &Receiver<(CycleRow, f64)>,
    csv_path: Option<PathBuf>,
    keep: bool,
    rows_hint: usize,
) -> Result<Vec<CycleRow>, LiveRunError> {
    let name = csv_path
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let io = |source| LiveRunError::Io {
        path: name.clone(),
        source,
    };
    let mut csv = match &csv_path {
        Some(p) => {
            if let Some(parent) = p.parent() {
                std::fs::create_dir_all(parent).map_err(io)?;
            }
            Some(RunCsv::new(BufWriter::new(File::create(p).map_err(io)?)).map_err(io)?)
        }
        None => None,
    };
    let mut rows = Vec::with_capacity(if keep { rows_hint } else { 0 });
    // Polled every 20 ms rather than woken for every row: a wake-up per cycle would cost the
    // control thread a system call each cycle (the queue holds 16 s of rows).
    loop {
        let (mut row, ref_t) = match rx.try_recv() {
            Ok(x) => x,
            Err(TryRecvError::Empty) => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
            Err(TryRecvError::Disconnected) => break,
        };
        // Kept rows (the demo's) carry the scenario time; `run` keeps the clock's.
        if keep {
            row.t = ref_t;
        }
        if let Some(w) = &mut csv {
            w.write(&row).map_err(io)?;
        }
        if keep {
            rows.push(row);
        }
    }
    if let Some(w) = csv {
        w.finish().map_err(io)?;
    }
    Ok(rows)
}
