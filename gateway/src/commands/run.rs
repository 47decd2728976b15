//! `wipcar-gateway run --config FILE`: the gateway service on a vehicle, until SIGINT or
//! SIGTERM; can.log and run.csv in `[log] dir` when set. On the monotonic clock (the default,
//! `[clock] source = "monotonic"`) or, against a simulated vehicle in lockstep, on the bus
//! clock (`source = "bus"`, [`super::run_bus`]).

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Result;

use crate::config::{ClockSource, GatewayConfig};
use crate::control_cycle::{ControlCore, CoreOptions, HeadingRef, SpeedSource};
use crate::live_run::{self, LiveRun, mavlink_start};
use crate::watchdog::Notifier;

/// The service's control core for a checked configuration: its controller, the pedals as the
/// speed source, the heading reference taken at arming (the heading measured then, plus
/// `[control] heading_ref_rad`, turning at `heading_ref_rate`), references timed from arming.
pub fn service_core(cfg: &GatewayConfig, db: &wipcar_dbc::Database) -> Result<ControlCore> {
    let ctrl = super::build_controller(cfg)?;
    let opts = CoreOptions {
        speed_source: SpeedSource::Pedals,
        heading_ref: HeadingRef {
            offset: cfg.control.heading_ref_rad,
            rate: cfg.control.heading_ref_rate,
            from_arming: true,
            ..HeadingRef::default()
        },
        wheel_radius: cfg.vehicle.wheel_radius,
        speed_loop: cfg.controller.speed_loop,
        ref_time_from_arming: true,
    };
    Ok(ControlCore::new(cfg, db, ctrl, opts)?)
}

/// run.mcap in the log directory (when there is one) and the `--foxglove` server.
fn service_mcap(
    log_dir: Option<&Path>,
    foxglove: Option<&str>,
    db: &wipcar_dbc::Database,
) -> Result<Option<crate::run_mcap::RunMcap>> {
    let path = log_dir.map(|d| d.join(crate::run_mcap::FILE_NAME));
    Ok(crate::run_mcap::RunMcap::for_run(
        path.as_deref(),
        foxglove,
        db,
    )?)
}

/// Runs the gateway with the configuration at `path`; with `foxglove` (`HOST:PORT`), run.mcap's
/// channels are also served live over the Foxglove WebSocket protocol.
pub fn run(path: &Path, foxglove: Option<&str>) -> Result<()> {
    if let Some(f) = foxglove {
        crate::run_mcap::live::parse_addr(f).map_err(|e| anyhow::anyhow!(e))?;
    }
    let (mut cfg, db) = super::load_config(path)?;
    // Parameters a ground station saved win over the file's values (then checked again).
    let tlog = cfg.log.dir.as_ref().map(|d| d.join("telemetry.tlog"));
    let mavlink = mavlink_start::parts_for(&mut cfg, tlog)?;
    cfg.validate(path)?;
    crate::os_tuning::lock_memory(&cfg.realtime)?;
    let _cpu_latency = crate::os_tuning::hold_cpu_latency(&cfg.realtime)?;
    let core = service_core(&cfg, &db)?;
    if let Some(d) = &cfg.log.dir {
        std::fs::create_dir_all(d)
            .map_err(|e| anyhow::anyhow!("log.dir {}: cannot create: {e}", d.display()))?;
    }
    // Its Foxglove server's thread starts off the control thread's CPU (`[realtime] cpu`).
    let mcap = {
        let _off = live_run::keep_helpers_off(&cfg.realtime);
        service_mcap(cfg.log.dir.as_deref(), foxglove, &db)?
    };
    if cfg.clock.source == ClockSource::Bus {
        return super::run_bus::run_on_bus_clock(&cfg, core, mavlink, mcap);
    }
    let live = live_run::start(&cfg)?;
    let bus = Arc::new(live_run::open_bus(
        &live.rt,
        &cfg.bus.interface,
        live.clock.clone(),
    )?);
    crate::control_thread::set_filters(&*bus, &core)?;
    let notifier = Notifier::from_env()?;
    let log_dir = cfg.log.dir.clone();
    let outcome = live_run::run_live(
        &live.rt,
        core,
        bus,
        live.clock,
        live.stop,
        LiveRun {
            duration_ref_s: None,
            max_wall: None,
            realtime: cfg.realtime,
            watchdog: Duration::from_secs_f64(cfg.control.watchdog_ms / 1e3),
            control_rate_hz: cfg.control.rate_hz,
            status_period: cfg.control.status_period_s,
            progress_total: None,
            notifier: Some(notifier),
            can_log: log_dir.as_ref().map(|d| d.join("can.log")),
            keep_rows: false,
            rec_addr: Some(cfg.bus.interface.clone()),
            csv: log_dir.as_ref().map(|d| d.join("run.csv")),
            mavlink,
            mcap,
        },
    )?;
    if let Some((c, dropped)) = outcome.mcap {
        eprintln!(
            "run.mcap: {} frames, {} cycles, {} MAVLink packets, {} log events; {dropped} items dropped, {} MAVLink packets dropped, {} messages dropped for Foxglove clients that fell behind",
            c.can_raw, c.controller, c.mavlink, c.log, c.mavlink_dropped, c.foxglove_dropped
        );
    }
    eprintln!(
        "stopped after {} cycles, final state {}",
        outcome.core.timing().cycles(),
        outcome.final_state
    );
    match outcome.output_error {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}
