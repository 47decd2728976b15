//! The default demo: lockstep paced to the wall clock ([`super::lockstep_demo`] with a pace),
//! with what a live run has beside it: the MAVLink service on its own runtime (ground stations
//! see the vehicle at the pace of the run; their commands reach the core between cycles), the
//! progress bar or status line, and Ctrl-C (the run ends at the next control period with the
//! torque-off frames and every output written).
//!
//! The control loop, the vehicle and the bus run on one thread on simulated time; only the pacer
//! looks at the wall clock. A host stall therefore pauses the world (counted in summary.json's
//! `clock.stalls`) and can never look like a silent IMU.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::AtomicU64;

use anyhow::{Result, anyhow};
use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;

use super::lockstep_demo::{self, LockstepOptions};
use super::summary::Summary;
use crate::config::GatewayConfig;
use crate::control_cycle::{ControlCore, CycleReport};
use crate::live_run::monitor::{self, MonitorOptions, SimTimeSide, StatusSnapshot};
use crate::live_run::{self, mavlink_start};

/// Ground-station commands queued between two cycles (as many as the live control thread's).
const EVENT_QUEUE: usize = 64;

/// Runs the demo in lockstep at `pace` times real time; returns its summary and the files.
pub fn run(
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
    opts: LockstepOptions,
) -> Result<(Summary, Vec<PathBuf>)> {
    let live = live_run::start(cfg)?;
    // The bridge's tasks are spawned on the I/O runtime.
    let _runtime = live.rt.enter();
    let tlog = opts.out.join("telemetry.tlog");
    let (events_tx, events) = crate::inbox::inbox(EVENT_QUEUE);
    let parts = mavlink_start::parts_for(&mut cfg.clone(), Some(tlog.clone()))?;
    // The service's packets to run.mcap's /mavlink channels, stamped with the simulated time
    // of the last cycle (published by the hook).
    let run_clock = std::sync::Arc::new(AtomicU64::new(0));
    let (packets, feed) = match &parts {
        Some(_) if opts.mcap || opts.foxglove.is_some() => {
            let (tap, feed) = crate::mavlink::packet_tap::live(run_clock.clone());
            (Some(tap), Some(feed))
        }
        _ => (None, None),
    };
    let (publisher, service) = mavlink_start::start(&live.rt, parts, events_tx, packets)?;
    let cycles = AtomicU64::new(0);
    let last = Mutex::new(StatusSnapshot::INIT);
    let duration = opts.duration_s.unwrap_or(scenario.duration_s);
    let opts = LockstepOptions {
        stop: Some(live.stop.clone()),
        mavlink: feed,
        ..opts
    };
    // Stopped at the run's end, before run.mcap closes (its last packets are in both records).
    let service = Mutex::new(service);
    let rt = &live.rt;
    let (cycles, last, opts, run_clock, service_ref) =
        (&cycles, &last, &opts, &run_clock, &service);
    let result = std::thread::scope(|s| {
        let world = std::thread::Builder::new()
            .name("gw-lockstep".into())
            .spawn_scoped(s, move || {
                let mut side = SimTimeSide {
                    publisher,
                    events,
                    cycles,
                    last,
                };
                let mut hook = |core: &mut ControlCore, r: &CycleReport| {
                    crate::run_mcap::log_tap::publish_time(run_clock, r.now);
                    side.cycle(core, r);
                };
                let mut at_end = || {
                    if let Some(svc) = service_ref.lock().ok().and_then(|mut g| g.take()) {
                        rt.block_on(svc.shutdown());
                    }
                };
                lockstep_demo::run_lockstep_then(
                    scenario,
                    db,
                    cfg,
                    opts,
                    Some(&mut hook),
                    Some(&mut at_end),
                )
            })?;
        monitor::watch(
            || world.is_finished(),
            cycles,
            last,
            &MonitorOptions {
                notifier: None,
                progress_total: Some(duration),
                control_rate_hz: cfg.control.rate_hz,
                status_period: 1.0,
            },
        );
        world
            .join()
            .map_err(|_| anyhow!("the lockstep thread panicked"))
    })?;
    // The service's last frames (and the tlog's) out before the runtime goes, also when the run
    // failed (its torque-off frames were sent by the lockstep run itself).
    if let Some(svc) = service.into_inner().ok().flatten() {
        live.rt.block_on(svc.shutdown());
    }
    let r = result?;
    let mut files = r.files;
    files.insert(3.min(files.len()), tlog);
    Ok((r.summary, files))
}
