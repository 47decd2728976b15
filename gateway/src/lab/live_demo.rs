//! The demo in real time: the gateway on the monotonic clock ([`crate::live_run`]) with the
//! simulated vehicle in this process (the in-process bus) or as a second process on SocketCAN
//! or socketcand ([`super::sim_process`]); then the vehicle's truth joined to the rows, run.csv,
//! summary.json and the figures.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Result, anyhow};
use wipcar_dbc::Database;
use wipcar_drivers::{Bus, BusAddr};
use wipcar_sim_ecu::scenario::Scenario;

use super::demo::{self, DemoError};
use super::demo_cmd::DemoArgs;
use super::pacer::StallDetector;
use super::sim_process::{SimArgs, SimProcess};
use super::summary::{ClockBlock, RunIdentity, Summary};
use super::truth_merge::{GatewaySide, finish_two_process};
use crate::config::GatewayConfig;
use crate::control_cycle::ControlCore;
use crate::live_run::{self, LiveOutcome, LiveRun, LiveStart, mavlink_start};
use crate::supervisor::FaultRecord;

/// The simulated vehicle of a real-time demo: a task on the gateway's runtime, or a process.
enum SimVehicle {
    Task(tokio::task::JoinHandle<Result<(), String>>),
    Process(SimProcess),
}

/// The core of a real-time run of `scenario`: the demo's references, timed from arming.
pub fn live_core(
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
) -> Result<ControlCore, DemoError> {
    let mut opts = demo::demo_core_options(scenario, cfg);
    opts.ref_time_from_arming = true;
    demo::build_core(cfg, db, opts)
}

/// The simulated vehicle of the paper's test rig in this process, on `inproc`, held on its
/// stand until the gateway enables the motors; it speaks the layout of `map` (the gateway's
/// `[dbc.mapping]`).
pub fn rig_vehicle(
    db: &Database,
    scenario: &Scenario,
    map: &wipcar_drivers::nodes::SignalMap,
) -> Result<wipcar_sim_ecu::vehicle::Vehicle, DemoError> {
    wipcar_sim_ecu::vehicle::Vehicle::with_mapping(
        db,
        scenario,
        wipcar_sim_ecu::vehicle::VehicleOptions {
            hold_until_enabled: true,
            ..Default::default()
        },
        map,
    )
    .map_err(|e| DemoError::Dbc(e.to_string()))
}

/// Runs the real-time demo; returns its summary and the files it wrote.
pub fn run(
    a: &DemoArgs,
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
    duration: f64,
) -> Result<(Summary, Vec<PathBuf>)> {
    let core = live_core(scenario, db, cfg)?;
    let live = live_run::start(cfg)?;
    let stalls = StallDetector::start()?;
    let sim_dir = a.out.join("sim");
    std::fs::create_dir_all(&sim_dir)?;
    // Written by a two-process run only: none left from an earlier run into the same --out.
    let _ = std::fs::remove_file(sim_dir.join("stdout.txt"));
    let addr: BusAddr = a.bus.parse().map_err(|e| anyhow!("--bus: {e}"))?;
    // run.mcap and the MAVLink service's parts before the vehicle starts sending: the loop
    // starts soon after its bus opens (and a bad --foxglove address is refused first).
    // Its Foxglove server's thread starts off the control thread's CPU (`[realtime] cpu`).
    let mcap = {
        let _off = live_run::keep_helpers_off(&cfg.realtime);
        live_mcap(a, db)?
    };
    let mavlink = mavlink_start::parts_for(&mut cfg.clone(), Some(a.out.join("telemetry.tlog")))?;
    let (bus, sim) = start_vehicle(a, &addr, scenario, db, cfg, duration, &live)?;
    crate::control_thread::set_filters(&*bus, &core).ok();
    let outcome = live_run::run_live(
        &live.rt,
        core,
        bus,
        live.clock.clone(),
        live.stop.clone(),
        LiveRun {
            duration_ref_s: Some(duration),
            max_wall: Some(Duration::from_secs_f64(duration + 15.0)),
            realtime: cfg.realtime,
            watchdog: Duration::from_secs_f64(cfg.control.watchdog_ms / 1e3),
            control_rate_hz: cfg.control.rate_hz,
            status_period: 1.0,
            progress_total: Some(duration),
            notifier: None,
            can_log: Some(a.out.join("can.log")),
            keep_rows: true,
            rec_addr: None,
            csv: None,
            mavlink,
            mcap,
        },
    )?;
    live.stop.store(true, Ordering::Relaxed);
    match sim {
        SimVehicle::Task(t) => live
            .rt
            .block_on(t)
            .map_err(|e| anyhow!("simulated vehicle: {e}"))?
            .map_err(|e| anyhow!("simulated vehicle: {e}"))?,
        SimVehicle::Process(p) => {
            p.finish()?;
            let sim_can = sim_dir.join("can.log");
            if sim_can.exists() {
                std::fs::copy(&sim_can, a.out.join("can.log"))?;
            }
        }
    }
    let clock = ClockBlock::wall(&stalls.finish(Duration::from_secs_f64(duration)));
    let transport = transport_name(&addr);
    finish(
        a,
        scenario,
        cfg,
        (duration, clock, transport),
        outcome,
        &sim_dir,
    )
}

/// run.mcap (unless `--no-mcap`) and the `--foxglove` server of a real-time demo.
fn live_mcap(a: &DemoArgs, db: &Database) -> Result<Option<crate::run_mcap::RunMcap>> {
    let path = (!a.no_mcap).then(|| a.out.join(crate::run_mcap::FILE_NAME));
    Ok(crate::run_mcap::RunMcap::for_run(
        path.as_deref(),
        a.foxglove.as_deref(),
        db,
    )?)
}

/// `bus.transport` of summary.json for a bus address.
pub fn transport_name(addr: &BusAddr) -> &'static str {
    match addr {
        BusAddr::Inproc => "inproc",
        BusAddr::Socketcand { .. } => "tcp",
        BusAddr::SocketCan { .. } => "socketcan",
    }
}

/// Starts the simulated vehicle for `--bus`; returns the gateway's bus and the vehicle.
fn start_vehicle(
    a: &DemoArgs,
    addr: &BusAddr,
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
    duration: f64,
    live: &LiveStart,
) -> Result<(Arc<Bus>, SimVehicle)> {
    // The vehicle's timing thread pinned: --sim-cpu, else the control thread's CPU when that is
    // pinned (as in the bench). On vcan each sender's frames then stay in order (the kernel
    // queues a frame on the CPU that sent it, and a sender that moves between CPUs can be
    // overtaken by itself).
    let sim_cpu = a.sim_cpu.or(cfg.realtime.cpu);
    let sim_dir = a.out.join("sim");
    if let BusAddr::Inproc = addr {
        let inproc = wipcar_drivers::InprocBus::new(live.clock.clone());
        let vehicle = rig_vehicle(db, scenario, &cfg.dbc.mapping)?;
        let truth_file: Box<dyn Write + Send> = Box::new(std::io::BufWriter::new(
            std::fs::File::create(sim_dir.join("truth.csv"))?,
        ));
        let truth = wipcar_sim_ecu::truth::TruthWriter::new(truth_file)?;
        let vbus = Arc::new(inproc.handle());
        let sopts = wipcar_sim_ecu::wall_clock::RealtimeOptions {
            duration: Some(Duration::from_secs_f64(duration + 0.5)),
            stop: live.stop.clone(),
            cpu: sim_cpu,
            ..Default::default()
        };
        let clock = live.clock.clone();
        let task = live.rt.spawn(async move {
            wipcar_sim_ecu::wall_clock::run(vehicle, vbus, clock, Some(truth), sopts)
                .await
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
        return Ok((
            Arc::new(Bus::Inproc(inproc.handle())),
            SimVehicle::Task(task),
        ));
    }
    let (process, gw_addr) = SimProcess::start(&SimArgs {
        bus_arg: &a.bus,
        addr,
        duration_s: duration + 0.5,
        dir: &sim_dir,
        scenario: a.scenario.as_deref(),
        dbc: a.dbc.as_deref(),
        cpu: sim_cpu,
        fifo_priority: cfg.realtime.fifo_priority,
        extra: &[],
        e2e: &cfg.dbc.e2e,
    })?;
    let bus = live_run::open_bus(&live.rt, &gw_addr, live.clock.clone())?;
    Ok((Arc::new(bus), SimVehicle::Process(process)))
}

/// After the run: the faults on the scenario's clock, then run.csv, summary.json, the figures.
fn finish(
    a: &DemoArgs,
    scenario: &Scenario,
    cfg: &GatewayConfig,
    (duration, clock, transport): (f64, ClockBlock, &'static str),
    outcome: LiveOutcome,
    sim_dir: &std::path::Path,
) -> Result<(Summary, Vec<PathBuf>)> {
    let core = outcome.core;
    // The faults' times on the scenario's clock (the rows' t): time since the first arming.
    let origin = core.ref_origin().unwrap_or_default();
    let detected: Vec<_> = core
        .faults()
        .iter()
        .filter(|d| d.cause.name() != "estop_request")
        .map(|d| FaultRecord {
            t: d.t.saturating_sub(origin),
            ..*d
        })
        .collect();
    let dropped = outcome.counters.rx_overflows.load(Ordering::Relaxed);
    if dropped > 0 || outcome.rows_dropped > 0 {
        tracing::warn!(
            dropped,
            rows = outcome.rows_dropped,
            "frames or rows dropped"
        );
    }
    let id = RunIdentity {
        scenario,
        duration_s: duration,
        clock,
        transport,
    };
    let done = finish_two_process(
        &a.out,
        sim_dir,
        cfg,
        &id,
        GatewaySide {
            core: &core,
            faults: &detected,
            final_state: outcome.final_state,
            rows: outcome.rows,
        },
    )?;
    // can.log's or run.mcap's failure fails the demo once the other outputs are written.
    match outcome.output_error {
        Some(e) => Err(e.into()),
        None => Ok(done),
    }
}
