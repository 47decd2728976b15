//! `run` with `[clock] source = "bus"`: the gateway on the bus clock ([`crate::bus_clock`]), in
//! lockstep with `wipcar-sim-ecu --clock lockstep` on the configured bus. The vehicle's code
//! path (the same core, supervisor, MAVLink service, can.log and run.csv in `[log] dir`) on
//! simulated time: every timeout, deadline and rate limit runs on the simulator's clock, so a
//! stalled host pauses the world. Without SIM_CLOCK frames the gateway never arms and says why
//! every few seconds; it ends at the simulator's last step, on SIGINT/SIGTERM (torque off, then
//! SIM_SYNC "done" so the simulator stops too), or when the simulator goes silent.

use std::fs::File;
use std::io::BufWriter;
use std::sync::Mutex;
use std::sync::atomic::AtomicU64;

use anyhow::{Context, Result, anyhow};
use wipcar_drivers::sim_link::SimLink;

use crate::bus_clock::{BusClockOptions, run_bus_clock};
use crate::config::GatewayConfig;
use crate::control_cycle::{ControlCore, CycleReport};
use crate::live_run::monitor::{self, MonitorOptions, SimTimeSide, StatusSnapshot};
use crate::live_run::{self, MavlinkParts};
use crate::record::{RunCsv, SimTimeCanLog};
use crate::watchdog::Notifier;

/// Ground-station commands queued between two cycles (as many as the live control thread's).
const EVENT_QUEUE: usize = 64;

/// run.csv's path (only called with `[log] dir` set).
fn csv_path_of(cfg: &GatewayConfig) -> std::path::PathBuf {
    cfg.log.dir.clone().unwrap_or_default().join("run.csv")
}

/// can.log and run.csv in `[log] dir`, when set.
type Logs = (Option<SimTimeCanLog>, Option<RunCsv<BufWriter<File>>>);

fn open_logs(cfg: &GatewayConfig) -> Result<Logs> {
    let Some(dir) = &cfg.log.dir else {
        return Ok((None, None));
    };
    std::fs::create_dir_all(dir)
        .with_context(|| format!("log.dir {}: cannot create", dir.display()))?;
    let csv_path = csv_path_of(cfg);
    let f = File::create(&csv_path)
        .with_context(|| format!("{}: cannot create", csv_path.display()))?;
    Ok((
        Some(
            SimTimeCanLog::create(&dir.join("can.log"))
                .with_context(|| format!("{}", dir.join("can.log").display()))?,
        ),
        Some(RunCsv::new(BufWriter::new(f)).with_context(|| format!("{}", csv_path.display()))?),
    ))
}

/// Flushes the logs (every one of them, whichever fails); the first write error, naming its
/// file.
fn finish_logs(
    cfg: &GatewayConfig,
    can: Option<SimTimeCanLog>,
    csv: Option<RunCsv<BufWriter<File>>>,
    csv_error: Option<std::io::Error>,
    mcap: McapWriter,
) -> Result<()> {
    let mcap_done = mcap.map_or(Ok(()), |m| m.finish().context("run.mcap"));
    let can_done = can.map_or(Ok(()), |c| {
        let path = cfg.log.dir.clone().unwrap_or_default().join("can.log");
        c.finish().with_context(|| format!("{}", path.display()))
    });
    let csv_path = csv_path_of(cfg);
    let csv_done = match (csv_error, csv) {
        (Some(e), _) => Err(anyhow!("{}: {e}", csv_path.display())),
        (None, Some(w)) => w
            .finish()
            .map(drop)
            .with_context(|| format!("{}", csv_path.display())),
        (None, None) => Ok(()),
    };
    mcap_done.and(can_done).and(csv_done)
}

/// run.mcap's writer thread, when there is one.
type McapWriter = Option<crate::record::WriterThread<crate::run_mcap::McapItem>>;

/// The MAVLink service's packets to run.mcap's /mavlink channels, stamped with the clock the
/// cycles publish.
type PacketTap = Option<crate::mavlink::packet_tap::PacketTap>;

fn mcap_writer(
    mcap: Option<crate::run_mcap::RunMcap>,
    with_mavlink: bool,
) -> Result<(McapWriter, std::sync::Arc<AtomicU64>, PacketTap)> {
    let clock = std::sync::Arc::new(AtomicU64::new(0));
    match mcap {
        Some(mut m) => {
            let tap = with_mavlink.then(|| {
                let (tap, feed) = crate::mavlink::packet_tap::live(clock.clone());
                m.set_mavlink(feed);
                tap
            });
            let (w, clock) =
                crate::run_mcap::lockstep_writer(m, clock).context("run.mcap writer thread")?;
            Ok((Some(w), clock, tap))
        }
        None => Ok((None, clock, None)),
    }
}

/// Runs `core` on the bus clock until the simulator's last step or a signal.
pub fn run_on_bus_clock(
    cfg: &GatewayConfig,
    mut core: ControlCore,
    mavlink: Option<MavlinkParts>,
    mcap: Option<crate::run_mcap::RunMcap>,
) -> Result<()> {
    let link = SimLink::new()?;
    let live = live_run::start(cfg)?;
    let _runtime = live.rt.enter();
    let bus = live_run::open_bus(&live.rt, &cfg.bus.interface, live.clock.clone())?;
    crate::control_thread::set_filters_with(&bus, &core, &[link.clock_id()])
        .with_context(|| format!("bus.interface {}: kernel filters", cfg.bus.interface))?;
    eprintln!(
        "clock.source = bus: stepping on the SIM_CLOCK frames on {}",
        cfg.bus.interface
    );
    let (mut can, mut csv) = open_logs(cfg)?;
    let (mut mcap, log_clock, packets) = mcap_writer(mcap, mavlink.is_some())?;
    let (mcap_ref, log_clock) = (&mut mcap, &log_clock);
    let (events_tx, events) = crate::inbox::inbox(EVENT_QUEUE);
    let (publisher, service) =
        live_run::mavlink_start::start(&live.rt, mavlink, events_tx, packets)?;
    let notifier = Notifier::from_env()?;
    let cycles = AtomicU64::new(0);
    let last = Mutex::new(StatusSnapshot::INIT);
    let mut csv_error: Option<std::io::Error> = None;
    let opts = BusClockOptions {
        first_clock: None,
        stop: Some(live.stop.clone()),
        bus_name: cfg.bus.interface.clone(),
        ..BusClockOptions::default()
    };
    let (cycles, last, bus, link) = (&cycles, &last, &bus, &link);
    let (can_ref, csv_ref, csv_error_ref) = (&mut can, &mut csv, &mut csv_error);
    let (outcome, core) = std::thread::scope(|s| {
        let world = std::thread::Builder::new()
            .name("gw-bus-clock".into())
            .spawn_scoped(s, move || {
                // This thread sends every frame: the control thread's CPU and priority.
                for e in crate::os_tuning::setup_control_thread(&cfg.realtime) {
                    tracing::warn!(error = %e, "real-time set-up of the bus-clock thread: refused, going on without it");
                }
                let mcap_cell = std::cell::RefCell::new(mcap_ref);
                let mut log = |t, f: &wipcar_dbc::CanFrame| {
                    if let Some(c) = can_ref.as_mut() {
                        c.frame(t, f);
                    }
                    if let Some(m) = mcap_cell.borrow_mut().as_mut() {
                        m.push(crate::run_mcap::McapItem::Frame(t, *f));
                    }
                };
                let mut side = SimTimeSide {
                    publisher,
                    events,
                    cycles,
                    last,
                };
                let mut hook = |core: &mut ControlCore, r: &CycleReport| {
                    side.cycle(core, r);
                    if let Some(m) = mcap_cell.borrow_mut().as_mut() {
                        m.push(crate::run_mcap::McapItem::Cycle(*r, None));
                        crate::run_mcap::log_tap::publish_time(log_clock, r.now);
                    }
                    if let Some(w) = csv_ref.as_mut()
                        && csv_error_ref.is_none()
                        && let Err(e) = w.write(&r.row)
                    {
                        *csv_error_ref = Some(e);
                    }
                };
                let r = run_bus_clock(&mut core, bus, link, opts, &mut log, &mut hook);
                (r, core)
            })?;
        monitor::watch(
            || world.is_finished(),
            cycles,
            last,
            &MonitorOptions {
                notifier: Some(&notifier),
                progress_total: None,
                control_rate_hz: cfg.control.rate_hz,
                status_period: cfg.control.status_period_s,
            },
        );
        world
            .join()
            .map_err(|_| anyhow!("the bus-clock thread panicked"))
    })?;
    // The last frames (torque off, SIM_SYNC) out before the connection goes; then the run's own
    // error first, the logs' after it.
    let flushed = match &bus {
        wipcar_drivers::Bus::Socketcand(client) => live.rt.block_on(client.flush()),
        _ => Ok(()),
    };
    if let Some(svc) = service {
        live.rt.block_on(svc.shutdown());
    }
    let report = outcome.map_err(|e| anyhow!("{e}"))?;
    flushed.map_err(|e| anyhow!("the last frames (torque off) were not sent: {e}"))?;
    finish_logs(cfg, can, csv, csv_error, mcap)?;
    eprintln!(
        "stopped after {} cycles ({} steps, simulated time {:.3} s{}), final state {}",
        report.cycles,
        report.steps,
        report.end.as_secs_f64(),
        if report.stopped { ", by signal" } else { "" },
        report.final_state.unwrap_or_else(|| core.state())
    );
    Ok(())
}
