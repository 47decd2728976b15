//! The demo in lockstep: the simulated vehicle and the gateway core on simulated time in one
//! thread ([`super::lockstep_run`]), paced to the wall clock ([`super::pacer`]: the default at
//! real time, `--speed X`) or unpaced (`--fast`, as fast as the machine goes). The pace changes
//! only when each instant is computed, never what: one scenario and seed give the same frames
//! bit for bit at any pace, and a stalled host pauses the world instead of starving a timeout.

use std::fs::File;
use std::io::BufWriter;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::{GroundTruth, Vehicle};

use super::demo::{DemoError, build_core, demo_core_options, figures};
use super::lockstep_run::{LockstepRun, PacedSlices, truth_of};
use super::metrics::RowMetrics;
use super::pacer::{MonotonicWall, Pacer};
use super::summary::{ClockBlock, RunIdentity, Summary, summary, write_summary};
use crate::commands::one_line;
use crate::config::GatewayConfig;
use crate::control_cycle::CycleReport;
use crate::record::{CycleRow, RunCsv, SimTimeCanLog, WriterThread};
use crate::run_mcap::{self, McapSink, RunMcap, log_tap};

/// A row with the ground truth filled in.
pub fn row_with_truth(report: &CycleReport, truth: &GroundTruth) -> CycleRow {
    let mut row = report.row;
    row.truth = Some(truth_of(truth));
    row
}

/// What a lockstep demo run produced.
#[derive(Debug)]
pub struct LockstepResult {
    /// The summary (also written to summary.json).
    pub summary: Summary,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Options of a lockstep run.
#[derive(Debug, Clone)]
pub struct LockstepOptions {
    /// Output directory (created).
    pub out: PathBuf,
    /// Run length, s (default: the scenario's).
    pub duration_s: Option<f64>,
    /// Draw the figures.
    pub figures: bool,
    /// Write can.log.
    pub can_log: bool,
    /// Write run.mcap.
    pub mcap: bool,
    /// Serve the run's channels live over the Foxglove WebSocket protocol (`HOST:PORT`).
    pub foxglove: Option<String>,
    /// Called with the virtual time every simulated second (progress).
    pub progress: Option<fn(f64, f64)>,
    /// Simulated seconds per wall second; `None`: unpaced (`--fast`).
    pub pace: Option<f64>,
    /// Set (Ctrl-C) to end the run early, with the torque-off frames and every output written.
    pub stop: Option<Arc<AtomicBool>>,
    /// The MAVLink packets of the run (the MAVLink core's or the service's tap), for run.mcap's
    /// `/mavlink/<MSG>`.
    pub mavlink: Option<crate::mavlink::packet_tap::PacketFeed>,
}

impl LockstepOptions {
    /// An unpaced run into `out` of the scenario's length, with can.log and no figures (tests,
    /// the bench).
    pub fn unpaced(out: PathBuf) -> Self {
        LockstepOptions {
            out,
            duration_s: None,
            figures: false,
            can_log: true,
            mcap: true,
            foxglove: None,
            progress: None,
            pace: None,
            stop: None,
            mavlink: None,
        }
    }
}

/// run.mcap's writer thread (and the `--foxglove` server on its channels), as `opts` ask.
fn start_mcap(
    opts: &LockstepOptions,
    db: &Database,
    path: &Path,
    log_clock: &Arc<std::sync::atomic::AtomicU64>,
) -> Result<Option<WriterThread<run_mcap::McapItem>>, DemoError> {
    let out_err = |e: std::io::Error| DemoError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let made = RunMcap::for_run(opts.mcap.then_some(path), opts.foxglove.as_deref(), db);
    let mut mcap = match made {
        Ok(Some(m)) => m,
        Ok(None) => return Ok(None),
        Err(run_mcap::RunForError::File { source, .. }) => return Err(out_err(source)),
        Err(run_mcap::RunForError::Serve(e)) => return Err(DemoError::Config(e)),
    };
    mcap.set_log_clock(log_clock.clone());
    if let Some(feed) = &opts.mavlink {
        mcap.set_mavlink(feed.clone());
    }
    Ok(Some(
        WriterThread::spawn("gw-run-mcap", McapSink::new(mcap)).map_err(out_err)?,
    ))
}

/// The demo in lockstep, paced or not. `hook` runs after every cycle (the MAVLink core in
/// virtual time, or the live service's snapshot and ground commands).
pub fn run_lockstep(
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
    opts: &LockstepOptions,
    hook: Option<&mut crate::control_cycle::CycleHook<'_>>,
) -> Result<LockstepResult, DemoError> {
    run_lockstep_then(scenario, db, cfg, opts, hook, None)
}

/// The run's pacer: at `opts.pace` times real time, or unpaced; `opts.stop` ends its waits.
fn pacer_for(opts: &LockstepOptions) -> Pacer<MonotonicWall> {
    let pacer = match opts.pace {
        Some(p) => Pacer::paced(MonotonicWall::new(), p),
        None => Pacer::unpaced(MonotonicWall::new()),
    };
    match &opts.stop {
        Some(stop) => pacer.with_stop(stop.clone()),
        None => pacer,
    }
}

/// [`run_lockstep`], with `at_end` run after the torque-off frames and before can.log and
/// run.mcap close (the paced demo stops its MAVLink service there, so that run.mcap holds
/// every packet telemetry.tlog does).
pub fn run_lockstep_then(
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
    opts: &LockstepOptions,
    mut hook: Option<&mut crate::control_cycle::CycleHook<'_>>,
    at_end: Option<&mut dyn FnMut()>,
) -> Result<LockstepResult, DemoError> {
    let out_err = |path: &Path| {
        let path = path.to_path_buf();
        move |e: std::io::Error| DemoError::Output {
            path,
            reason: e.to_string(),
        }
    };
    std::fs::create_dir_all(&opts.out).map_err(out_err(&opts.out))?;
    let mut core = build_core(cfg, db, demo_core_options(scenario, cfg))?;
    // The simulated vehicle speaks the layout the gateway reads (its `[dbc.mapping]`).
    let vehicle = Vehicle::with_mapping(db, scenario, Default::default(), &cfg.dbc.mapping)
        .map_err(|e| DemoError::Dbc(one_line(&e.to_string())))?;
    let can_path = opts.out.join("can.log");
    let can = if opts.can_log {
        Some(SimTimeCanLog::create(&can_path).map_err(out_err(&can_path))?)
    } else {
        None
    };
    let mcap_path = opts.out.join(run_mcap::FILE_NAME);
    let log_clock = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let mcap = start_mcap(opts, db, &mcap_path, &log_clock)?;
    let mut run = LockstepRun::with_recorders(vehicle, can, mcap).map_err(out_err(&can_path))?;
    let csv_path = opts.out.join("run.csv");
    let mut csv = File::create(&csv_path)
        .map(BufWriter::new)
        .and_then(RunCsv::new)
        .and_then(|w| WriterThread::spawn("gw-run-csv", w))
        .map_err(out_err(&csv_path))?;
    let mut metrics = RowMetrics::for_scenario(scenario, cfg.limits.fall_tilt_rad);
    let duration = opts.duration_s.unwrap_or(scenario.duration_s);
    let mut next_progress = 1.0;
    let end = Duration::try_from_secs_f64(duration)
        .map_err(|_| DemoError::Run(format!("run length {duration} s: not a time span")))?;
    let mut pacer = pacer_for(opts);
    let mut slices = PacedSlices {
        pacer: &mut pacer,
        slice: Duration::from_secs_f64(1.0 / cfg.control.rate_hz),
        stop: opts.stop.as_deref(),
    };
    let ran = catch_unwind(AssertUnwindSafe(|| {
        run.run_paced(&mut core, end, &mut slices, &mut |core, report, truth| {
            let row = row_with_truth(report, truth);
            log_tap::publish_time(&log_clock, report.now);
            metrics.add(&row);
            csv.push(row);
            if let Some(h) = hook.as_deref_mut() {
                h(core, report);
            }
            if let Some(p) = opts.progress
                && row.t >= next_progress
            {
                p(row.t, duration);
                next_progress += 1.0;
            }
        })
    }));
    // However the run ended (its end, Ctrl-C, an error, a panic), the torque-off frames go on
    // the bus and into can.log before anything is reported.
    let final_state = core.state();
    let shut = run.shutdown(&mut core);
    if let Some(f) = at_end {
        f();
    }
    match ran {
        Ok(r) => r.map_err(|e| DemoError::Run(e.to_string()))?,
        Err(_) => return Err(DemoError::Run("the lockstep run panicked".into())),
    };
    shut.map_err(|e| DemoError::Run(e.to_string()))?;
    let csv_written = csv.finish().map_err(out_err(&csv_path));
    let id = RunIdentity {
        scenario,
        duration_s: duration,
        clock: ClockBlock::lockstep(&pacer.report()),
        transport: "inproc",
    };
    let s = summary(&id, &core, &metrics, core.faults(), final_state);
    let mut files = vec![opts.out.join("summary.json"), csv_path];
    if opts.can_log {
        files.push(can_path.clone());
    }
    if opts.mcap {
        files.push(mcap_path.clone());
    }
    write_summary(&opts.out.join("summary.json"), &s)?;
    csv_written?;
    // The figures are drawn while the recorders' threads write what the loop queued (an
    // unpaced run leaves run.mcap's writer behind the loop); then they are joined.
    let drawn = if opts.figures {
        figures(&opts.out, &format!("gateway {}", core.controller_name()))
    } else {
        Ok(Vec::new())
    };
    // A recorder that failed (can.log, run.mcap) fails the command, after the other outputs
    // are written: summary.json, run.csv and the figures do not depend on it.
    let recorded = run.finish().map_err(|e| DemoError::Output {
        path: match e {
            super::lockstep_run::RecorderError::CanLog(_) => can_path,
            super::lockstep_run::RecorderError::Mcap(_) => mcap_path,
        },
        reason: e.to_string(),
    });
    files.extend(drawn?);
    recorded?;
    Ok(LockstepResult { summary: s, files })
}
